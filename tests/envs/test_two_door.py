import numpy as np
import pytest

from icwm_mj.envs import MISSING, make
from icwm_mj.envs.two_door import FOV_RANGE, TwoDoor
from icwm_mj.scenes.defaults import two_door
from icwm_mj.scenes.shifts import apply_shifts

RED_Y, BLUE_Y = 1.05, 0.75           # door centres of the default layout (rows 3 and 2)


def idle(sim, n=1):
    for _ in range(n):
        r = sim.step(np.zeros((sim.B, 2, 3)))
    return r


def park(sim, agent, pos, yaw, vel=(0.0, 0.0)):
    sim.place(agent, position=pos, velocity=vel)
    sim.set_heading(agent, yaw)
    sim.qvel[:, sim._yv[agent]] = 0.0


def test_schema_follows_the_paper_order_and_spaces():
    sim = make("two_door")
    names = sim.schema.names
    assert names[:7] == ("agent0.x", "agent0.y", "agent0.cos", "agent0.sin", "agent0.vx", "agent0.vy",
                         "agent0.vyaw")
    assert names[7:13] == ("door_red.state", "door_red.x", "door_red.y", "door_blue.state", "door_blue.x",
                           "door_blue.y")
    assert names[13] == "agent1.x" and len(names) == 20
    assert sim.schema.indices(tag="door", dynamic=False) == [8, 9, 11, 12]
    assert sim.action_dim == 3 and sim.action_labels == ("forward", "turn", "interact")
    assert sim.obs_dim == 21
    s = sim.true_state()[0]
    assert np.allclose(s[[8, 9, 11, 12]], [1.35, RED_Y, 2.55, BLUE_Y])
    assert s[7] == 0.0 and s[10] == 0.0                              # both doors start closed
    assert sim.goals().shape == (1, 0, 2)


def test_both_agents_spawn_in_the_left_room_apart():
    sim = make("two_door", batch=64, seed=3)
    p = sim.positions()
    assert (p[..., 0] > 0.4 - 1e-9).all() and (p[..., 0] < 1.1 + 1e-9).all()
    assert (np.linalg.norm(p[:, 0] - p[:, 1], axis=-1) >= 0.25).all()


def test_forward_drives_along_heading_to_terminal_speed():
    sim = make("two_door")
    park(sim, 0, (0.5, 0.5), np.pi / 2)
    park(sim, 1, (1.0, 1.3), 0.0)
    for _ in range(6):
        sim.step(np.array([[[1.0, 0, 0], [0, 0, 0]]]))
    v = sim.velocities()[0, 0]
    assert abs(v[0]) < 1e-9 and 0.3 < v[1] < 0.4                    # terminal 0.4 m/s along +y
    for _ in range(15):                                               # turn only: ~3 rad/s top
        sim.step(np.array([[[0.0, 1.0, 0], [0, 0, 0]]]))
    assert 2.5 < sim.qvel[0, sim._yv[0]] < 3.0


def test_closed_door_blocks_and_open_door_lets_through():
    sim = make("two_door")
    park(sim, 1, (0.5, 0.5), 0.0)
    park(sim, 0, (0.9, RED_Y), 0.0)
    for _ in range(30):
        sim.step(np.array([[[1.0, 0, 0], [0, 0, 0]]]))
    assert sim.positions()[0, 0, 0] < 1.2 - 0.1 + 0.01              # stopped at the door face
    sim.set_door("red", True)
    for _ in range(20):
        sim.step(np.array([[[1.0, 0, 0], [0, 0, 0]]]))
    assert sim.positions()[0, 0, 0] > 1.5 + 0.1                       # in the middle room


def test_interact_needs_the_door_in_reach_and_in_front():
    sim = make("two_door")
    park(sim, 1, (0.5, 0.5), 0.0)
    park(sim, 0, (1.05, RED_Y), np.pi)                                # back to the door
    assert sim.step(np.array([[[0, 0, 1.0], [0, 0, 0]]])).state[0, 7] == 0.0
    park(sim, 0, (0.7, RED_Y), 0.0)                                   # facing but out of reach
    assert sim.step(np.array([[[0, 0, 1.0], [0, 0, 0]]])).state[0, 7] == 0.0
    park(sim, 0, (1.05, RED_Y), 0.0)
    assert sim.step(np.array([[[0, 0, 0.0], [0, 0, 0]]])).state[0, 7] == 0.0   # interact <= 0: no
    r = sim.step(np.array([[[0, 0, 1.0], [0, 0, 0]]]))
    assert r.state[0, 7] == 1.0 and not r.terminated[0] and r.reward[0, 0] == 0.0
    r = sim.step(np.array([[[0, 0, 1.0], [0, 0, 0]]]))               # toggles closed again
    assert r.state[0, 7] == 0.0
    r = sim.step(np.array([[[0, 0, 1.0], [0, 0, 1.0]]]))             # once per step for two agents
    park(sim, 1, (1.05, 1.35), -np.pi / 4)
    r = sim.step(np.array([[[0, 0, 0.0], [0, 0, 0]]]))
    assert r.state[0, 7] == 1.0
    r = sim.step(np.array([[[0, 0, 1.0], [0, 0, 1.0]]]))
    assert r.state[0, 7] == 0.0


def test_blue_before_red_is_failure():
    sim = make("two_door")
    park(sim, 1, (0.5, 0.5), 0.0)
    park(sim, 0, (2.22, BLUE_Y), 0.0)
    r = sim.step(np.array([[[0, 0, 1.0], [0, 0, 0]]]))
    assert r.terminated[0] and sim.outcome[0] == -1
    assert np.all(r.reward == 0.0) and r.state[0, 10] == 1.0          # blue stays open, no reward


def test_blue_after_red_is_success_with_the_minigrid_reward():
    sim = make("two_door")
    park(sim, 1, (0.5, 0.5), 0.0)
    park(sim, 0, (2.22, BLUE_Y), 0.0)
    sim.set_door("red", True)
    idle(sim, 3)
    r = sim.step(np.array([[[0, 0, 1.0], [0, 0, 0]]]))
    assert r.terminated[0] and sim.outcome[0] == 1
    assert np.allclose(r.reward, 1 - 0.9 * 4 / 500)                  # both agents
    assert not idle(sim).reward.any()                                 # paid once


def test_red_and_blue_in_the_same_step_is_failure():
    sim = make("two_door")
    park(sim, 0, (1.05, RED_Y), 0.0)
    park(sim, 1, (2.22, BLUE_Y), 0.0)
    r = sim.step(np.array([[[0, 0, 1.0], [0, 0, 1.0]]]))
    assert r.terminated[0] and sim.outcome[0] == -1 and r.reward.sum() == 0


def test_a_door_does_not_close_on_an_agent_in_its_gap():
    sim = make("two_door")
    sim.set_door("red", True)
    park(sim, 0, (1.35, RED_Y), 0.0)                                  # standing in the doorway
    park(sim, 1, (1.05, 0.95), 0.0)
    assert sim.step(np.array([[[0, 0, 1.0], [0, 0, 1.0]]])).state[0, 7] == 1.0


def scripted_agent0(sim, plan, stage):
    p, yaw = sim.positions()[0, 0], sim.headings()[0, 0]
    kind, target = plan[stage]
    d = np.asarray(target) - p
    ang = (np.arctan2(d[1], d[0]) - yaw + np.pi) % (2 * np.pi) - np.pi
    turn = np.clip(2.0 * ang - 0.3 * sim.qvel[0, sim._yv[0]], -1, 1)
    if kind == "go":
        return [np.clip(2 * np.linalg.norm(d), 0, 1) * (abs(ang) < 0.4), turn, 0], np.linalg.norm(d) < 0.04
    return [0.0, turn, float(abs(ang) < 0.2)], abs(ang) < 0.2


def test_a_scripted_agent_opens_red_then_blue_in_time():
    sim = make("two_door", seed=1)
    plan = [("go", (1.05, RED_Y)), ("face", (1.35, RED_Y)), ("go", (1.65, RED_Y)),
            ("go", (2.22, BLUE_Y)), ("face", (2.55, BLUE_Y))]
    stage = 0
    for t in range(300):  # noqa: B007 (t is read after the loop)
        a, done = scripted_agent0(sim, plan, stage)
        stage += done
        r = sim.step(np.array([[a, [0, 0, 0]]]))
        if r.terminated[0]:
            break
    assert sim.outcome[0] == 1 and t < 200 and r.reward[0, 0] > 0.6


def test_partial_masks_the_peer_outside_the_field_of_view():
    sim = make("two_door", obs="partial")
    park(sim, 0, (0.5, 0.9), 0.0)
    park(sim, 1, (1.0, 1.0), np.pi)                                   # in front of 0, 0.51 m
    s = sim.state()[0]
    assert np.allclose(s, sim.true_state()[0])
    obs = sim.observations(sim.state())[0]
    assert obs[0, -1] == 1.0 and obs[1, -1] == 1.0                    # they face each other
    sim.set_heading(0, np.pi)                                         # 0 turns its back
    s = sim.state()[0]
    assert np.all(s[13:20] == MISSING) and np.all(s[:13] != MISSING)
    obs = sim.observations(sim.state())[0]
    assert obs[0, -1] == 0.0 and np.all(obs[0, 13:20] == 0.0)         # masked for agent 0 ...
    assert obs[1, -1] == 1.0 and np.allclose(obs[1, 13:15], [0.5, 0.9])   # ... not for agent 1
    assert np.allclose(obs[1, :2], [1.0, 1.0])
    park(sim, 0, (1.0 - FOV_RANGE - 0.05, 1.0), 0.0)                  # facing, beyond range
    assert np.all(sim.state()[0, 13:20] == MISSING)
    full = make("two_door")
    park(full, 0, (0.5, 0.9), np.pi)
    assert not np.any(full.state() == MISSING)


def test_wrap_portal_re_enters_the_same_room_with_velocity_kept():
    lay = apply_shifts(two_door(), ["wrapped"])
    sim = make("two_door", layout=lay)
    park(sim, 1, (1.0, 1.3), 0.0)
    park(sim, 0, (0.42, 0.6), np.pi, vel=(-0.4, 0.0))
    r = idle(sim)
    x, y = sim.positions()[0, 0]
    assert 0.9 < x < 1.1 and np.isclose(y, 0.6)                       # re-entered at the east side
    assert np.allclose(sim.velocities()[0, 0], [-0.3, 0.0])            # drag only: no wall impulse
    bounded = make("two_door")
    park(bounded, 1, (1.0, 1.3), 0.0)
    park(bounded, 0, (0.42, 0.6), np.pi, vel=(-0.4, 0.0))
    idle(bounded)
    assert bounded.positions()[0, 0, 0] < 0.45 and bounded.velocities()[0, 0, 0] > -0.3
    assert r.state.shape == (1, 20)


def test_wrap_keeps_bodies_in_their_rooms_under_random_actions():
    lay = apply_shifts(two_door(), ["wrapped"])
    sim = make("two_door", layout=lay, batch=16, seed=2)
    rng = np.random.default_rng(0)
    rooms = [(r.lo, r.hi) for r in lay.rooms]
    r_ = lay.agent_radius
    for _ in range(150):
        u = rng.uniform(-1, 1, (16, 2, 3))
        u[..., 2] = -1.0                                              # doors stay closed
        sim.step(u)
        p = sim.positions().reshape(-1, 2)
        ok = np.zeros(len(p), bool)
        for lo, hi in rooms:
            ok |= ((p >= np.add(lo, r_ - 0.01)) & (p <= np.subtract(hi, r_ - 0.01))).all(-1)
        assert ok.all()
        assert (sim.positions()[..., 0] < 1.2).all()                  # all still in the left room


def test_anti_causal_starts_with_blue_open_and_red_closed():
    lay = apply_shifts(two_door(), ["anti_causal"])
    sim = make("two_door", layout=lay, batch=4)
    s = sim.true_state()
    assert np.all(s[:, 7] == 0.0) and np.all(s[:, 10] == 1.0)
    assert not sim._terminated().any()
    assert np.allclose(sim.qpos[:, sim._door_q[1]], 0.3)              # the blue body slid open
    assert not idle(sim).terminated.any()


def test_same_seed_same_actions_same_trajectory_and_never_blows_up():
    rng = np.random.default_rng(5)
    acts = rng.uniform(-1, 1, (200, 8, 2, 3))
    runs = []
    for _ in range(2):
        sim = make("two_door", batch=8, seed=11)
        states = []
        for a in acts:
            r = sim.step(a)
            states.append(r.state)
            done = r.terminated | r.truncated
            if done.any():
                sim.reset(np.nonzero(done)[0])
        runs.append(np.stack(states))
    assert np.array_equal(runs[0], runs[1]) and np.isfinite(runs[0]).all()


def test_snapshot_restore_and_interventions():
    sim = make("two_door", batch=2, seed=0)
    snap = sim.get_state()
    sim.set_door("red", True, ids=[1])
    assert sim.true_state()[1, 7] == 1.0 and sim.true_state()[0, 7] == 0.0
    sim.set_state(snap)
    assert not sim.door_open.any() and sim.true_state()[1, 7] == 0.0
    assert sim.intervene("door_blue.state", 1.0, ids=[0]) and sim.true_state()[0, 10] == 1.0
    before = sim.true_state()[0, 2:4]
    assert sim.intervene("agent0.sin", 0.1, ids=[0])
    after = sim.true_state()[0, 2:4]
    assert np.isclose(np.hypot(*after), 1.0) and not np.allclose(before, after)
    assert not sim.intervene("door_red.x", 0.1)
    with pytest.raises(KeyError, match="door 'green'"):
        sim.set_door("green", True)


def test_layout_without_both_doors_is_rejected():
    lay = two_door()
    with pytest.raises(ValueError, match="doors"):   # refused by the layout validator already
        TwoDoor(lay.replace(doors=lay.doors[:1]))


def test_adapters_accept_two_door():
    from pettingzoo.test import parallel_api_test
    from torchrl.envs.utils import check_env_specs

    from icwm_mj.envs import pettingzoo_env, torchrl_env
    parallel_api_test(pettingzoo_env("two_door", obs="partial", seed=0), num_cycles=30)
    check_env_specs(torchrl_env("two_door", obs="partial", batch=3, seed=0))


def test_contacts_never_turn_an_agent():
    sim = make("two_door")
    park(sim, 0, (0.5, 0.9), 0.3)
    park(sim, 1, (0.85, 1.0), 2.0)
    for _ in range(20):                                              # 0 drives into 1, then the wall
        sim.step(np.array([[[1.0, 0, 0], [0, 0, 0]]]))
    assert not np.allclose(sim.positions()[0, 1], (0.85, 1.0))        # they did collide
    assert np.array_equal(sim.headings()[0], [0.3, 2.0])
