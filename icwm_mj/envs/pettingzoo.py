"""PettingZoo ``ParallelEnv`` over one world of a :class:`~icwm_mj.envs.core.Sim`.

PettingZoo and gymnasium are the optional ``[pettingzoo]`` extra (``pip install 'icwm-mj[pettingzoo]'``;
``[dev]`` has them too); without them importing this module raises an ``ImportError`` that says so.
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as exc:  # a plain install: name the extra instead of a bare "No module named ..."
    raise ImportError(f"the PettingZoo adapter needs PettingZoo and gymnasium ({exc.name or exc} is missing): "
                      f"pip install 'icwm-mj[pettingzoo]'") from exc

from icwm_mj.envs.core import Sim


class SimParallelEnv(ParallelEnv):
    """Agents ``agent_0 .. agent_{n-1}``; observations are each agent's policy input (float32),
    ``state()`` is the env's full state vector. Episodes end for all agents together."""

    metadata = {"name": "icwm_mj", "render_modes": []}

    def __init__(self, sim: Sim):
        if sim.B != 1:
            raise ValueError(f"SimParallelEnv needs batch=1, got {sim.B}")
        self.sim = sim
        self.possible_agents = [f"agent_{i}" for i in range(sim.n_agents)]
        self.agents = list(self.possible_agents)
        self.render_mode = None
        obs_dim = sim.obs_dim
        self._obs_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, (sim.action_dim,), np.float32)
        self.state_space = spaces.Box(-np.inf, np.inf, (len(sim.schema),), np.float32)
        self._state = sim.state()

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def _obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        o = self.sim.observations(state)[0].astype(np.float32)
        return {a: o[i] for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        self.agents = list(self.possible_agents)
        self._state = self.sim.reset(seed=seed)
        return self._obs(self._state), {a: {} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        """One step of every live agent. An action for each agent in ``self.agents`` is required;
        an unknown or missing key, a wrong shape, or a step after the episode ended (call
        ``reset()``) is an error, never a silent zero action."""
        if not self.agents:
            raise RuntimeError("step() after the episode ended (terminated or truncated): call reset() first")
        if not isinstance(actions, dict):
            raise TypeError(f"actions: expected a dict of agent name -> action, got {type(actions).__name__}")
        unknown = sorted(set(actions) - set(self.agents), key=str)
        if unknown:
            raise KeyError(f"actions for unknown agents {unknown} (agents: {self.agents})")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise KeyError(f"no action for agents {missing}: every live agent must act")
        u = np.zeros((1, self.sim.n_agents, self.sim.action_dim))
        for i, a in enumerate(self.possible_agents):
            act = np.asarray(actions[a], dtype=np.float64)
            if act.shape != (self.sim.action_dim,):
                raise ValueError(f"actions[{a!r}]: expected shape ({self.sim.action_dim},), got {act.shape}")
            u[0, i] = act
        r = self.sim.step(u)
        self._state = r.state
        obs = self._obs(r.state)
        agents = self.agents
        rewards = {a: float(r.reward[0, self.possible_agents.index(a)]) for a in agents}
        term = {a: bool(r.terminated[0]) for a in agents}
        trunc = {a: bool(r.truncated[0]) for a in agents}
        infos = {a: {} for a in agents}
        obs = {a: obs[a] for a in agents}
        if r.terminated[0] or r.truncated[0]:
            self.agents = []
        return obs, rewards, term, trunc, infos

    def state(self) -> np.ndarray:
        return self._state[0].astype(np.float32)

    def render(self) -> None:
        return None

    def close(self) -> None:
        return None
