"""The dm_env adapter: dm_env's own conformance mixin over every env (episodes reach LAST), specs
named from the schema, the same trajectory as the simulator stepped directly, discount 0 on a
terminated episode and 1 on a truncated one, and the PettingZoo adapter's action checks."""

from __future__ import annotations

import unittest

import dm_env
import numpy as np
import pytest
from dm_env import test_utils

from icwm_mj.envs import ActionError, dm_env_env, make

SHORT = 7   # a step limit short enough that the mixin's 20-step sequence crosses two episode ends


def _short(env: str, **kw):
    e = dm_env_env(env, seed=3, **kw)
    e.sim.max_steps = SHORT       # an instance override of the class limit: episodes end (truncation)
    return e


class _Conformance(test_utils.EnvironmentTestMixin):
    env_name = ""
    kwargs: dict = {}

    def make_object_under_test(self):
        return _short(self.env_name, **self.kwargs)

    def make_action_sequence(self):
        rng = np.random.default_rng(0)
        for _ in range(20):
            yield {a: rng.uniform(-1, 1, s.shape) for a, s in self.environment.action_spec().items()}


class NavigationConformance(_Conformance, unittest.TestCase):
    env_name, kwargs = "navigation", {"n_agents": 3, "obs": "partial"}


class GiveWayConformance(_Conformance, unittest.TestCase):
    env_name, kwargs = "give_way", {"obs": "noisy"}


class TwoDoorConformance(_Conformance, unittest.TestCase):
    env_name, kwargs = "two_door", {"obs": "partial"}


def test_specs_are_named_from_the_schema():
    env = dm_env_env("two_door", seed=0)
    sim = env.sim
    acts = env.action_spec()
    assert list(acts) == ["agent_0", "agent_1"]
    assert acts["agent_1"].name == "agent1.forward,agent1.turn,agent1.interact"
    assert all(s.shape == (3,) and s.minimum.min() == -1 and s.maximum.max() == 1 for s in acts.values())
    obs = env.observation_spec()
    assert set(obs) == {"agent_0", "agent_1", "state"}
    assert obs["state"].shape == (len(sim.schema),) and env.state_names == sim.schema.names
    assert obs["agent_0"].shape == (sim.obs_dim,)
    assert set(env.reward_spec()) == set(acts)


@pytest.mark.parametrize("env_name,obs", [("navigation", "full"), ("give_way", "noisy"), ("two_door", "partial")])
def test_the_adapter_steps_the_same_trajectory_as_the_simulator(env_name, obs):
    env, sim = dm_env_env(env_name, obs=obs, seed=5), make(env_name, obs=obs, seed=5)
    ts = env.reset()
    np.testing.assert_array_equal(ts.observation["state"], sim.reset()[0])
    rng = np.random.default_rng(1)
    for _ in range(30):
        u = rng.uniform(-1, 1, (1, sim.n_agents, sim.action_dim))
        ts = env.step({a: u[0, i] for i, a in enumerate(env.agents)})
        r = sim.step(u)
        np.testing.assert_array_equal(ts.observation["state"], r.state[0])
        for i, a in enumerate(env.agents):
            np.testing.assert_array_equal(ts.observation[a], r.obs[0, i])
            assert ts.reward[a] == r.reward[0, i]
        assert ts.mid()


def test_termination_has_discount_zero_and_truncation_discount_one():
    env = dm_env_env("navigation", seed=0)
    env.reset()
    zero = {a: np.zeros(2) for a in env.agents}
    for i in range(env.sim.n_agents):                  # every agent onto its goal: the task is done
        env.sim.place(i, position=env.sim.goals()[0, i], velocity=(0.0, 0.0))
    ts = env.step(zero)
    assert ts.last() and ts.discount == 0.0
    assert env.step(zero).first()                      # the contract: after LAST, step() restarts

    env = _short("give_way")
    ts = env.reset()
    for _ in range(SHORT):
        ts = env.step({a: np.zeros(2) for a in env.agents})
    assert ts.last() and ts.step_type is dm_env.StepType.LAST and ts.discount == 1.0


def test_bad_actions_are_errors():
    env = dm_env_env("give_way", seed=0)
    env.reset()
    ok = {a: np.zeros(2) for a in env.agents}
    with pytest.raises(KeyError, match="agent_1"):
        env.step({"agent_0": np.zeros(2)})
    with pytest.raises(KeyError, match="agnet_1"):
        env.step({**ok, "agnet_1": np.zeros(2)})
    with pytest.raises(ValueError, match="agent_0"):
        env.step({**ok, "agent_0": np.zeros(3)})
    with pytest.raises(ActionError, match="agent1.ux"):
        env.step({**ok, "agent_1": np.array([1.5, 0.0])})
    with pytest.raises(TypeError, match="dict"):
        env.step(np.zeros((2, 2)))
    assert env.step(ok).mid()
