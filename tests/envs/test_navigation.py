import numpy as np
import pytest

from icwm_mj.envs import MISSING, make
from icwm_mj.scenes.defaults import navigation


def test_free_motion_matches_the_closed_form_vmas_update():
    """200 steps of random forces on a free agent vs VMAS's update: v *= 0.75 once per step, then
    per substep v += u * 0.05, x += v * 0.05 (semi-implicit Euler), with the radial clip."""
    lay = navigation(2).replace(walls=())
    sim = make("navigation", layout=lay, batch=1, seed=0)
    sim.pin(1, position=[-0.9, -0.9])
    sim.place(0, position=[0.0, 0.0], velocity=[0.0, 0.0])
    rng = np.random.default_rng(0)
    x, v = np.zeros(2), np.zeros(2)
    worst = 0.0
    for _ in range(200):
        u = rng.uniform(-1, 1, 2)
        sim.step(np.stack([u, np.zeros(2)])[None])
        u = u / max(1.0, np.linalg.norm(u))
        v = v * 0.75
        for _ in range(2):
            v = v + u * 0.05
            x = x + v * 0.05
        worst = max(worst, np.abs(sim.positions()[0, 0] - x).max(), np.abs(sim.velocities()[0, 0] - v).max())
    assert worst <= 1e-5
    assert np.abs(x).max() > 0.3  # it really moved


def test_terminal_speed_is_point_four():
    sim = make("navigation", layout=navigation(2).replace(walls=()), batch=1)
    sim.pin(1, position=[0.9, 0.9])
    sim.place(0, position=[-5.0, -0.5], velocity=[0.0, 0.0])
    for _ in range(60):
        sim.step(np.array([[[1.0, 0.0], [0.0, 0.0]]]))
    assert sim.velocities()[0, 0, 0] == pytest.approx(0.4, abs=1e-6)


def test_goal_reward_and_termination():
    sim = make("navigation", batch=1, seed=0)
    for i, (p, g) in enumerate([([0.5, 0.5], [0.5, 0.52]), ([-0.5, -0.5], [-0.5, -0.46])]):
        sim.place(i, position=p, velocity=[0, 0])
        sim.set_goal(i, g)
    r = sim.step(np.zeros((1, 2, 2)))
    assert np.allclose(r.reward, 0.01)          # shaping 0 (no motion) + final reward, shared
    assert r.terminated[0]
    sim.set_goal(1, [-0.5, -0.2])               # agent 1 off its goal (0.3 away)
    r = sim.step(np.zeros((1, 2, 2)))
    assert np.allclose(r.reward, 0.0) and not r.terminated[0]


def test_shaping_reward_is_the_shared_decrease_in_goal_distance():
    sim = make("navigation", batch=1, seed=0)
    sim.place(0, position=[0.0, 0.0], velocity=[0, 0])
    sim.set_goal(0, [0.8, 0.0])
    sim.place(1, position=[0.0, -0.8], velocity=[0, 0])
    sim.set_goal(1, [0.0, 0.8])
    d0 = np.linalg.norm(sim.positions() - sim.goals(), axis=-1).sum()
    r = sim.step(np.array([[[1.0, 0.0], [0.0, 1.0]]]))
    d1 = np.linalg.norm(sim.positions() - sim.goals(), axis=-1).sum()
    # each agent moves 0.05*0.05 + 0.1*0.05 = 0.0075 m straight at its goal in the first step
    assert np.allclose(r.reward, d0 - d1) and d0 - d1 == pytest.approx(2 * 0.0075, abs=1e-12)


def test_collision_penalty():
    sim = make("navigation", batch=1, seed=0)
    sim.place(0, position=[0.0, 0.0], velocity=[0, 0])
    sim.place(1, position=[0.201, 0.0], velocity=[0, 0])   # surface gap 0.001 <= 0.005
    sim.set_goal(0, [-0.9, 0.9])
    sim.set_goal(1, [0.9, 0.9])
    r = sim.step(np.zeros((1, 2, 2)))
    d = np.linalg.norm(sim.positions()[0, 0] - sim.positions()[0, 1]) - 0.2
    assert d <= 0.005
    assert np.allclose(r.reward - r.reward.mean(), 0) and r.reward[0, 0] < -0.9


def test_walls_keep_agents_in_the_arena():
    sim = make("navigation", n_agents=4, batch=16, seed=2)
    rng = np.random.default_rng(0)
    for t in range(300):
        push = np.sign(rng.uniform(-1, 1, (16, 4, 2))) if t % 50 < 40 else rng.uniform(-1, 1, (16, 4, 2))
        sim.step(push)
        assert np.abs(sim.positions()).max() <= 1.0 + 0.02    # soft contacts: <= 2 cm into a wall


def test_state_layout_and_partial_masking():
    full = make("navigation", batch=2, seed=4)
    part = make("navigation", obs="partial", batch=2, seed=4)
    names = full.schema.names
    assert len(names) == 2 * (4 + 4 + 12) and full.obs_dim == 20      # the paper's actor input 20
    s_full, s_part = full.state(), part.state()
    peer = [names.index(n) for n in ("agent0.goal1.dx", "agent0.goal1.dy", "agent1.goal0.dx", "agent1.goal0.dy")]
    own = [names.index(n) for n in ("agent0.goal0.dx", "agent1.goal1.dy")]
    assert (s_part[:, peer] == MISSING).all()
    assert np.array_equal(s_part[:, own], s_full[:, own])
    assert np.array_equal(np.delete(s_part, peer, axis=1), np.delete(s_full, peer, axis=1))
    assert (part.observations(s_part)[:, 0, 6:8] == 0).all()           # policy input shows 0
    off = s_full[:, names.index("agent0.goal1.dx")]
    assert np.allclose(off, full.positions()[:, 0, 0] - full.goals()[:, 1, 0])


def test_spawn_keeps_agents_and_goals_apart():
    sim = make("navigation", n_agents=4, batch=64, seed=0)
    pts = np.concatenate([sim.positions(), sim.goals()], axis=1)
    d = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=-1) + np.eye(8) * 9
    assert d.min() >= 0.25 and np.abs(pts).max() <= 1.0
