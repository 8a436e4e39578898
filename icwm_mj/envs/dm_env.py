"""A multi-agent ``dm_env.Environment`` over one world of a :class:`~icwm_mj.envs.core.Sim`.

DeepMind's environment API (the one dm_control's suite and Acme speak), made multi-agent the way
its nested specs allow: every spec, action, observation and reward is a dict keyed by agent name
(``agent_0 .. agent_{n-1}``, as the PettingZoo adapter names them).

* ``action_spec()``: ``{agent: BoundedArray((action_dim,), float64, -1, 1)}``, each spec named by
  the agent's action variables in the schema (``"agent0.ux,agent0.uy"``).
* ``observation_spec()``: ``{agent: Array((obs_dim,), float64)}`` (the agent's policy input, a
  masked value shown as 0) plus ``"state"``: ``Array((n_state,), float64)``, the env's state
  vector in its :class:`~icwm_mj.envs.schema.Schema` (``state_names``; the observation mode applied,
  a masked value is ``MISSING``).
* ``reward_spec()``: ``{agent: Array((), float64)}``; ``discount_spec()``: a scalar in [0, 1].

Episodes end for all agents together: a terminated episode (success or failure) ends with
``discount`` 0, one cut by the step limit with ``discount`` 1 (``dm_env.truncation``). As the
``dm_env`` contract asks, ``step()`` on a fresh environment or after a ``LAST`` step starts a new
episode (and ignores its action). Actions are checked as the PettingZoo adapter checks them: every
agent's key present, none unknown, the right shape; out-of-range values raise the simulator's
:class:`~icwm_mj.envs.core.ActionError`.

>>> env = dm_env_env("give_way", seed=0)
>>> ts = env.reset()
>>> ts = env.step({"agent_0": np.zeros(2), "agent_1": np.zeros(2)})
"""

from __future__ import annotations

from typing import Any

import dm_env
import numpy as np
from dm_env import specs

from icwm_mj.envs.core import Sim


class SimDmEnv(dm_env.Environment):
    """``dm_env`` view of ``sim`` (batch 1); see the module docstring for the specs."""

    def __init__(self, sim: Sim):
        if sim.B != 1:
            raise ValueError(f"SimDmEnv needs batch=1, got {sim.B}")
        self.sim = sim
        self.agents = tuple(f"agent_{i}" for i in range(sim.n_agents))
        self.state_names = sim.schema.names
        self.action_names = sim.action_schema.names
        d = sim.action_dim
        self._action_spec = {a: specs.BoundedArray((d,), np.float64, -1.0, 1.0,
                                                   name=",".join(self.action_names[i * d:(i + 1) * d]))
                             for i, a in enumerate(self.agents)}
        obs = {a: specs.Array((sim.obs_dim,), np.float64, name=a) for a in self.agents}
        self._observation_spec = {**obs, "state": specs.Array((len(sim.schema),), np.float64, name="state")}
        self._reward_spec = {a: specs.Array((), np.float64, name=f"{a}.reward") for a in self.agents}
        self._reset_next = True

    # ------------------------------------------------------------------ specs
    def action_spec(self) -> dict[str, specs.BoundedArray]:
        return dict(self._action_spec)

    def observation_spec(self) -> dict[str, specs.Array]:
        return dict(self._observation_spec)

    def reward_spec(self) -> dict[str, specs.Array]:
        return dict(self._reward_spec)

    def discount_spec(self) -> specs.BoundedArray:
        return specs.BoundedArray((), np.float64, 0.0, 1.0, name="discount")

    # ------------------------------------------------------------------ stepping
    def _observation(self, state: np.ndarray) -> dict[str, np.ndarray]:
        o = self.sim.observations(state)[0]
        out = {a: np.asarray(o[i], np.float64) for i, a in enumerate(self.agents)}
        out["state"] = np.asarray(state[0], np.float64)
        return out

    def reset(self) -> dm_env.TimeStep:
        """Start a new episode (the simulator's generator continues: seeded once, at construction)."""
        self._reset_next = False
        return dm_env.restart(self._observation(self.sim.reset()))

    def _actions(self, action: Any) -> np.ndarray:
        if not isinstance(action, dict):
            raise TypeError(f"action: expected a dict of agent name -> action, got {type(action).__name__}")
        unknown = sorted(set(action) - set(self.agents), key=str)
        if unknown:
            raise KeyError(f"actions for unknown agents {unknown} (agents: {list(self.agents)})")
        missing = [a for a in self.agents if a not in action]
        if missing:
            raise KeyError(f"no action for agents {missing}: every agent must act")
        u = np.zeros((1, self.sim.n_agents, self.sim.action_dim))
        for i, a in enumerate(self.agents):
            act = np.asarray(action[a], dtype=np.float64)
            if act.shape != (self.sim.action_dim,):
                raise ValueError(f"action[{a!r}]: expected shape ({self.sim.action_dim},), got {act.shape}")
            u[0, i] = act
        return u

    def step(self, action: dict[str, np.ndarray]) -> dm_env.TimeStep:
        if self._reset_next:
            return self.reset()
        r = self.sim.step(self._actions(action))
        obs = self._observation(r.state)
        reward = {a: np.float64(r.reward[0, i]) for i, a in enumerate(self.agents)}
        if r.terminated[0]:
            self._reset_next = True
            return dm_env.termination(reward, obs)
        if r.truncated[0]:
            self._reset_next = True
            return dm_env.truncation(reward, obs)
        return dm_env.transition(reward, obs)

    def close(self) -> None:
        return None

