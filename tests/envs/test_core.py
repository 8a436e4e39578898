"""Behaviour every env shares: determinism, batched = looped, errors, pins, snapshots, adapters."""

import numpy as np
import pytest

from icwm_mj.envs import ActionError, PhysicsError, make, pettingzoo_env, torchrl_env

CASES = [("navigation", "full", 2), ("navigation", "partial", 3), ("navigation", "full", 4),
         ("give_way", "full", None), ("give_way", "noisy", None)]


def _rollout(sim, steps, seed):
    rng = np.random.default_rng(seed)
    out = [sim.state()]
    for _ in range(steps):
        r = sim.step(rng.uniform(-1, 1, (sim.B, sim.n_agents, sim.action_dim)))
        out += [r.state, r.reward]
    return out


@pytest.mark.parametrize("env, obs, n", CASES)
def test_same_seed_same_trajectory(env, obs, n):
    a = _rollout(make(env, obs=obs, n_agents=n, batch=3, seed=7), 40, 1)
    b = _rollout(make(env, obs=obs, n_agents=n, batch=3, seed=7), 40, 1)
    c = _rollout(make(env, obs=obs, n_agents=n, batch=3, seed=8), 40, 1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize("env, n", [("navigation", 2), ("navigation", 4), ("give_way", None)])
def test_batched_equals_looped_bit_for_bit(env, n):
    B, steps = 6, 60
    batched = make(env, n_agents=n, batch=B, seed=3)
    singles = []
    for b in range(B):
        s = make(env, n_agents=n, batch=1, seed=100 + b)
        s.sim.state[0] = batched.sim.state[b]       # same start state, including goals
        s.sim.forward()
        s._after_placement(np.arange(1))
        singles.append(s)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        u = rng.uniform(-1, 1, (B, batched.n_agents, 2))
        rb = batched.step(u)
        for b, s in enumerate(singles):
            rs = s.step(u[b:b + 1])
            assert np.array_equal(rs.state[0], rb.state[b])
            assert np.array_equal(rs.reward[0], rb.reward[b])
    assert np.array_equal(np.stack([s.sim.state[0] for s in singles]), batched.sim.state)


def test_bad_actions_are_refused_with_the_agent_named():
    sim = make("navigation", batch=2)
    u = np.zeros((2, 2, 2))
    with pytest.raises(ActionError, match=r"shape"):
        sim.step(np.zeros((2, 2)))
    u[1, 1, 0] = np.nan
    with pytest.raises(ActionError, match=r"actions\[1\] agent1\.ux"):
        sim.step(u)
    u[1, 1, 0] = 0.0
    u[0, 0, 1] = 1.5
    with pytest.raises(ActionError, match=r"actions\[0\] agent0\.uy = 1\.5"):
        sim.step(u)


def test_blow_up_is_reported_not_continued():
    sim = make("give_way", batch=3)
    sim.place(1, velocity=[np.inf, 0.0], ids=[2])
    with pytest.raises(PhysicsError) as err:
        sim.step(np.zeros((3, 2, 2)))
    assert err.value.worlds == [2]


def test_pin_and_place_control_the_start_state():
    sim = make("navigation", batch=2, seed=0)
    sim.place(0, position=[0.5, -0.5], velocity=[0.1, 0.0])
    sim.set_goal(0, [0.5, 0.5])
    sim.pin(1, position=[-0.5, 0.5])
    assert np.allclose(sim.positions()[:, 0], [0.5, -0.5])
    assert np.allclose(sim.goals()[:, 0], [0.5, 0.5])
    for _ in range(30):
        sim.step(np.ones((2, 2, 2)))
    assert np.array_equal(sim.positions()[:, 1], [[-0.5, 0.5]] * 2)
    assert np.array_equal(sim.velocities()[:, 1], np.zeros((2, 2)))
    assert sim.positions()[0, 0, 0] > 0.5 + 0.1
    sim.reset()
    assert not sim.pinned.any()


@pytest.mark.parametrize("env, obs, n", CASES)
def test_snapshot_restores_exactly(env, obs, n):
    sim = make(env, obs=obs, n_agents=n, batch=2, seed=1)
    _rollout(sim, 10, 0)
    snap = sim.get_state()
    first = _rollout(sim, 10, 5)
    sim.set_state(snap)
    second = _rollout(sim, 10, 5)
    assert all(np.array_equal(x, y) for x, y in zip(first, second))


@pytest.mark.parametrize("env, obs, n", CASES)
def test_pettingzoo_api(env, obs, n):
    from pettingzoo.test import parallel_api_test
    parallel_api_test(pettingzoo_env(env, obs=obs, n_agents=n), num_cycles=520)


@pytest.mark.parametrize("env, obs, n", CASES)
def test_torchrl_specs(env, obs, n):
    from torchrl.envs.utils import check_env_specs
    e = torchrl_env(env, obs=obs, n_agents=n, batch=4)
    check_env_specs(e)
    td = e.rollout(5)
    assert td["agents", "observation"].shape == (4, 5, e.n_agents, e.sim.obs_dim)
    assert td["next", "agents", "reward"].shape == (4, 5, e.n_agents, 1)


def test_torchrl_partial_reset_only_touches_masked_worlds():
    import torch
    e = torchrl_env("navigation", batch=3, seed=0)
    e.reset()
    before = e.sim.positions().copy()
    e.reset(e.full_done_spec.zero().update({"_reset": torch.tensor([[False], [True], [False]])}))
    after = e.sim.positions()
    assert np.array_equal(before[[0, 2]], after[[0, 2]]) and not np.array_equal(before[1], after[1])


def test_make_rejects_bad_arguments():
    with pytest.raises(ValueError, match="unknown"):
        make("soccer")
    with pytest.raises(ValueError, match="obs"):
        make("give_way", obs="partial")
    with pytest.raises(ValueError, match="n_agents"):
        make("navigation", n_agents=17)          # the scene's limit (SceneRules.agent_range)
