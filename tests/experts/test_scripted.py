"""Scripted experts reach their goals on seeded episodes and are deterministic."""

import numpy as np
import pytest

from icwm_mj.envs import make
from icwm_mj.experts import load_expert
from icwm_mj.experts.score import evaluate_expert
from icwm_mj.experts.scripted import GiveWayScripted, NavigationScripted


@pytest.mark.parametrize("n", [2, 3, 4])
def test_navigation_all_agents_reach_goals(n):
    score = evaluate_expert(NavigationScripted(), "navigation", n_agents=n, episodes=20, seed=11)
    assert score.success_rate == 1.0
    assert score.mean_length < 120            # 100 seeded episodes: 39 / 42 / 51 steps
    assert score.mean_return > 0.9 * n        # sum of goal-distance decreases, minus collisions


def test_give_way_both_reach_goals_noisy_obs():
    score = evaluate_expert(GiveWayScripted(), "give_way", obs="noisy", episodes=8, seed=5)
    assert score.success_rate == 1.0
    assert score.mean_length == 500.0        # give_way never terminates
    assert score.mean_return > 8.5           # 2 x 4.29 m of progress plus the on-goal bonus


def test_give_way_yielder_uses_bay():
    sim = make("give_way", batch=4, seed=2)
    expert = GiveWayScripted()
    obs, max_y1 = sim.observations(sim.state()), 0.0
    for _ in range(200):
        r = sim.step(expert.act(obs, sim))
        obs = r.obs
        max_y1 = max(max_y1, float(sim.positions()[:, 1, 1].min()))
        assert (sim.positions()[:, 0, 1] < 0.05).all()   # the passer stays in the corridor
    assert max_y1 > 0.34                                  # every yielder went into the bay


def test_scripted_is_deterministic_and_in_range():
    for env, n in (("navigation", 3), ("give_way", None)):
        sim = make(env, n_agents=n, batch=16, seed=0)
        sim.step(np.random.default_rng(0).uniform(-1, 1, (16, sim.n_agents, 2)))
        e = load_expert(env, n_agents=n, kind="scripted")
        a, b = e.act(sim.observations(sim.state()), sim), e.act(sim.observations(sim.state()), sim)
        assert a.shape == (16, sim.n_agents, 2) and np.array_equal(a, b)
        assert np.abs(a).max() <= 1.0


@pytest.mark.parametrize("obs", ["full", "partial"])
def test_two_door_red_then_blue(obs):
    score = evaluate_expert(load_expert("two_door", obs=obs, kind="scripted"), "two_door", obs=obs,
                            episodes=12, seed=4)
    assert score.success_rate == 1.0
    assert score.mean_length < 200           # 100 seeded episodes: 97.5 steps
    assert score.mean_return > 0.6           # reward 1 - 0.9 t / 500 at success


def test_two_door_opens_red_before_blue():
    sim = make("two_door", batch=8, seed=9)
    expert = load_expert("two_door", kind="scripted")
    obs, red_first = sim.observations(sim.state()), np.zeros(8, bool)
    for _ in range(300):
        r = sim.step(expert.act(obs, sim))
        obs = r.obs
        red_first |= sim.door_open[:, 0] & ~sim.door_open[:, 1]
        if r.terminated.all():
            break
    assert red_first.all() and (sim.outcome == 1).all()
