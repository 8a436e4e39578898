import numpy as np
import pytest

from icwm_mj.envs import make
from icwm_mj.envs.give_way import NOISE


def test_start_and_goals_as_vmas():
    sim = make("give_way", batch=50, seed=0)
    p = sim.positions()
    assert np.all(np.abs(p[:, 0] - [-2.0, 0.0]) <= 0.02) and np.all(np.abs(p[:, 1] - [2.0, 0.0]) <= 0.02)
    assert np.array_equal(sim.goals()[0], [[2.29, 0.0], [-2.29, 0.0]])
    assert sim.schema.names[-2:] == ("rel.dx", "rel.dy") and len(sim.schema) == 10


def test_velocity_controller_tracks_and_saturates_at_half_a_metre_per_second():
    sim = make("give_way", batch=1, seed=0)
    top = 0.0
    for _ in range(80):
        sim.step(np.array([[[1.0, 0.0], [-0.4, 0.0]]]))
        top = max(top, np.abs(sim.velocities()).max())
    v = sim.velocities()[0]
    assert top <= 0.5                                          # clamp per component
    assert 0.47 < v[0, 0] <= 0.5                               # PID (+ integral) against friction
    assert -0.2 < v[1, 0] < -0.17                              # tracks 0.5 * u, friction lags it
    for _ in range(120):                                       # u = 0: friction (0.1 N) stops them
        sim.step(np.zeros((1, 2, 2)))
    assert np.abs(sim.velocities()).max() < 1e-12


def test_free_motion_matches_vmas():
    """Our give_way vs VMAS's own give_way (if installed): same start, same actions along the
    corridor, 80 steps; VMAS computes in float32."""
    vmas = pytest.importorskip("vmas")
    import torch
    env = vmas.make_env("give_way", num_envs=1, continuous_actions=True, seed=0, device="cpu")
    env.reset()
    agents = env.agents
    sim = make("give_way", batch=1, seed=0)
    for i, a in enumerate(agents):
        sim.place(i, a.state.pos[0].numpy().astype(float), [0.0, 0.0])
    rng = np.random.default_rng(0)
    worst = 0.0
    for t in range(80):
        u = rng.uniform(-1, 1, (1, 2, 2))
        u[..., 1] = 0.0
        if t % 20 == 19:
            u[:] = 0.0
        env.step([torch.tensor(0.5 * u[0, i:i + 1], dtype=torch.float32) for i in range(2)])
        sim.step(u)
        ref = np.stack([np.concatenate([a.state.pos[0].numpy(), a.state.vel[0].numpy()]) for a in agents])
        ours = np.concatenate([sim.positions()[0], sim.velocities()[0]], axis=1)
        worst = max(worst, np.abs(ref - ours).max())
    assert worst < 1e-5


def test_noise_is_uniform_within_bounds_and_only_on_kinematics():
    clean = make("give_way", batch=200, seed=3)
    noisy = make("give_way", obs="noisy", batch=200, seed=3)
    true = noisy.true_state()
    assert np.array_equal(true, clean.true_state())
    obs = noisy.state()
    err = obs[:, :8] - true[:, :8]
    assert np.abs(err).max() <= NOISE and np.abs(err).max() > 0.9 * NOISE
    assert abs(err.mean()) < 0.003 and np.std(err) == pytest.approx(NOISE / np.sqrt(3), rel=0.1)
    assert np.allclose(obs[:, 8], np.abs(obs[:, 0] - obs[:, 4]))   # separation from noisy positions
    assert np.array_equal(clean.state(), clean.true_state())


def test_reward_is_shared_progress_plus_final_bonus():
    sim = make("give_way", batch=1, seed=0)
    sim.place(0, [2.29, 0.0], [0, 0])
    sim.place(1, [-2.29, 0.0], [0, 0])
    r = sim.step(np.zeros((1, 2, 2)))
    assert np.allclose(r.reward, 0.01) and not r.terminated[0]
    sim.reset()
    d0 = np.linalg.norm(sim.positions() - sim.goals(), axis=-1).sum()
    r = sim.step(np.array([[[1.0, 0.0], [-1.0, 0.0]]]))
    d1 = np.linalg.norm(sim.positions() - sim.goals(), axis=-1).sum()
    assert np.allclose(r.reward, d0 - d1) and d0 - d1 > 0


def test_episode_is_500_steps():
    sim = make("give_way", batch=2, seed=0)
    for t in range(500):
        r = sim.step(np.zeros((2, 2, 2)))
        assert r.truncated.all() == (t == 499)
