"""D^N_sigma and evaluation sets: exact cardinality, faithful episodes, paper start states, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.collect.datasets import (
    EVAL_SIGMA,
    NORTH_EAST,
    PROFILES,
    CollectSpec,
    collect,
    eval_specs,
    train_specs,
)
from icwm_mj.collect.storage import save_dataset
from icwm_mj.envs import make
from icwm_mj.scenes.defaults import default_layout


def _replay(env, ds, e, n_agents=2):
    """Re-simulate episode ``e`` in a fresh single world from its first frame and recorded actions."""
    sim = make(env, n_agents=n_agents, batch=1, seed=123)
    ep = ds.episode(e)
    s0, names = ep["states"][0], sim.schema.names
    col = {n: k for k, n in enumerate(names)}
    for i in range(n_agents):
        pos = s0[[col[f"agent{i}.x"], col[f"agent{i}.y"]]]
        sim.place(i, pos, velocity=s0[[col[f"agent{i}.vx"], col[f"agent{i}.vy"]]])
    if env == "navigation":
        p0 = s0[[col["agent0.x"], col["agent0.y"]]]
        for j in range(n_agents):
            sim.set_goal(j, p0 - s0[[col[f"agent0.goal{j}.dx"], col[f"agent0.goal{j}.dy"]]])
    states, rewards = [sim.state()[0]], []
    for a in ep["actions"]:
        res = sim.step(a.reshape(1, n_agents, -1))
        states.append(res.state[0])
        rewards.append(res.reward[0])
    return np.array(states), np.array(rewards), ep


@pytest.mark.parametrize("env", ["navigation", "give_way"])
def test_exact_cardinality_and_episodes_replay(env, expert):
    spec = CollectSpec(env, "train", sigma=0.25, transitions=1_537, batch=8, seed=3)
    ds = collect(spec, expert(env), progress=False)
    assert ds.n_transitions == 1_537
    lengths = ds.lengths
    assert lengths.min() >= 1 and lengths[:-1].max() <= 500
    for e in range(ds.n_episodes):
        ep = ds.episode(e)
        done = ep["terminated"] | ep["truncated"]
        assert done[-1] and not done[:-1].any(), e          # a boundary only at each episode's end
    # an episode that started after a reset in the middle of the run replays exactly
    e = ds.n_episodes // 2 if env == "navigation" else 2
    states, rewards, ep = _replay(env, ds, e)
    assert np.allclose(states, ep["states"], atol=1e-9)
    assert np.allclose(rewards, ep["rewards"], atol=1e-9)


def test_last_episode_is_cut_to_the_target(expert):
    ds = collect(CollectSpec("give_way", "train", sigma=0.5, transitions=1_200, batch=2), expert("give_way"),
                 progress=False)
    assert ds.lengths.tolist() == [500, 500, 200]          # give_way never terminates: 500-step episodes
    last = ds.episode(2)
    assert last["truncated"][-1] and not last["terminated"].any()


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path, expert):
    spec = CollectSpec("navigation", "train", obs="partial", sigma=0.5, transitions=600, batch=4, seed=11)
    m1 = save_dataset(collect(spec, expert("navigation"), progress=False), tmp_path / "a.arrow")
    m2 = save_dataset(collect(spec, expert("navigation"), progress=False), tmp_path / "b.arrow")
    assert (tmp_path / "a.arrow").read_bytes() == (tmp_path / "b.arrow").read_bytes()
    assert m1["sha256"] == m2["sha256"]
    other = CollectSpec("navigation", "train", obs="partial", sigma=0.5, transitions=600, batch=4, seed=12)
    m3 = save_dataset(collect(other, expert("navigation"), progress=False), tmp_path / "c.arrow")
    assert m3["sha256"] != m1["sha256"]


def test_collected_random_rate_matches_sigma(expert):
    ds = collect(CollectSpec("navigation", "train", n_agents=3, sigma=0.75, transitions=4_000, batch=16),
                 expert("navigation"), progress=False)
    rnd = ds.random[ds._action_rows()]
    n = len(rnd)
    assert np.all(np.abs(rnd.mean(axis=0) - 0.75) < 4 * np.sqrt(0.75 * 0.25 / n))
    assert not ds.random[ds.offsets[1:] - 1].any()          # last frames carry no action


def test_partial_observation_masks_peer_goals(expert):
    ds = collect(CollectSpec("navigation", "train", obs="partial", sigma=0.0, transitions=300, batch=4),
                 expert("navigation"), progress=False)
    names = ds.schema.names
    masked = [names.index("agent0.goal1.dx"), names.index("agent1.goal0.dy")]
    own = [names.index("agent0.goal0.dx")]
    assert np.all(ds.states[:, masked] == -99.0) and np.all(ds.states[:, own] != -99.0)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_adversarial_navigation_starts_on_the_next_agents_goal(n, expert):
    spec = CollectSpec("navigation", "adversarial", n_agents=n, episodes=6, max_steps=20, batch=4)
    ds = collect(spec, expert("navigation"), progress=False)
    col = {name: k for k, name in enumerate(ds.schema.names)}
    starts = ds.states[ds.offsets[:-1]]
    for i in range(n):
        j = (i + 1) % n                                     # 2 agents: 0 on goal 1, 1 on goal 0
        assert np.allclose(starts[:, [col[f"agent{i}.goal{j}.dx"], col[f"agent{i}.goal{j}.dy"]]], 0.0)
        assert np.allclose(starts[:, [col[f"agent{i}.vx"], col[f"agent{i}.vy"]]], 0.0)
    acts = ds.actions[ds._action_rows()].reshape(-1, n, 2)
    ne = n // 2
    assert np.allclose(acts[:, :ne], NORTH_EAST)             # half of the agents drive north-east
    assert not ds.random.any() and ds.n_episodes == 6 and ds.lengths.tolist() == [20] * 6
    assert not np.allclose(acts[:, ne:], NORTH_EAST)


def test_adversarial_give_way_same_side_green_left_of_blue(expert):
    ds = collect(CollectSpec("give_way", "adversarial", episodes=12, max_steps=5, batch=6),
                 expert("give_way"), progress=False)
    s = ds.states[ds.offsets[:-1]]
    blue_x, green_x = s[:, 0], s[:, 4]                      # agent0 = blue, agent1 = green (VMAS)
    assert np.all(np.sign(blue_x) == np.sign(green_x))
    assert np.all(green_x < blue_x) and np.all(np.abs(blue_x + green_x) / 2 > 1.9)
    assert {-1.0, 1.0} == set(np.sign(blue_x))              # both ends occur
    assert np.all(np.abs(s[:, [2, 3, 6, 7]]) == 0.0)


def test_adversarial_two_door_red_open_blue_closed(expert):
    ds = collect(CollectSpec("two_door", "adversarial", episodes=4, max_steps=5, batch=4),
                 expert("two_door"), progress=False)
    col = {name: k for k, name in enumerate(ds.schema.names)}
    s = ds.states[ds.offsets[:-1]]
    assert np.all(s[:, col["door_red.state"]] == 1.0) and np.all(s[:, col["door_blue.state"]] == 0.0)
    left = default_layout("two_door").rooms[0]
    for i in range(2):
        assert np.all((s[:, col[f"agent{i}.x"]] > left.lo[0]) & (s[:, col[f"agent{i}.x"]] < left.hi[0]))
    train = collect(CollectSpec("two_door", "train", sigma=0.5, transitions=50, batch=2),
                    expert("two_door"), progress=False)
    assert np.all(train.states[train.offsets[:-1], col["door_red.state"]] == 0.0)


def test_eval_set_specs_and_paper_cardinalities():
    specs = eval_specs("navigation", "paper", n_agents=3)
    assert [(s.kind, s.sigma, s.episodes) for s in specs] == [(k, v, 50) for k, v in EVAL_SIGMA.items()]
    assert [s.sigma for s in train_specs("give_way", "paper")] == [0.0, 0.01, 0.25, 0.5, 0.75, 0.99]
    paper = PROFILES["paper"]
    got = {(e, n, o): paper.train_transitions(e, n, o) for e, n, o in
           [("give_way", 2, "noisy"), ("two_door", 2, "partial"), ("navigation", 2, "full"),
            ("navigation", 2, "partial"), ("navigation", 3, "full"), ("navigation", 4, "partial")]}
    assert list(got.values()) == [30_030, 84_000, 315_700, 285_285, 35_376, 74_496]
    assert PROFILES["paper-high"].train_transitions("two_door", 2, "full") == 2_021_250
    assert PROFILES["paper-high"].train_transitions("give_way", 2, "full") == 119_886
    with pytest.raises(ValueError, match="no cardinality"):
        PROFILES["paper-high"].train_transitions("navigation", 2, "full")
    assert len(PROFILES["paper"].cardinality) == 6 and len(PROFILES["paper-high"].cardinality) == 2
    assert PROFILES["paper"].train_transitions("navigation", 2, "partial") == 285_285


def test_bad_specs_name_the_field(expert):
    with pytest.raises(ValueError, match="obs"):
        CollectSpec("give_way", obs="partial", transitions=10)
    with pytest.raises(ValueError, match="exactly one"):
        CollectSpec("give_way", transitions=10, episodes=2)
    with pytest.raises(ValueError, match="n_agents"):
        CollectSpec("navigation", n_agents=5, transitions=10)
    with pytest.raises(ValueError, match="sigma"):
        CollectSpec("navigation", sigma=-0.1, transitions=10)
    with pytest.raises(ValueError, match="expert"):
        collect(CollectSpec("navigation", transitions=10), expert("give_way"), progress=False)


@pytest.mark.slow
def test_paper_cardinality_give_way_full(expert):
    """The paper's normal give_way size, collected end to end (about 10 s)."""
    ds = collect(train_specs("give_way", "paper", sigmas=(0.5,))[0], expert("give_way"), progress=False)
    assert ds.n_transitions == 30_030 and ds.n_episodes == 61 and ds.lengths[-1] == 30
