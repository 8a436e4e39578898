"""PettingZoo ``ParallelEnv`` over one world of a :class:`~icwm_mj.envs.core.Sim`."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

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
        u = np.zeros((1, self.sim.n_agents, self.sim.action_dim))
        for i, a in enumerate(self.possible_agents):
            if a in actions:
                u[0, i] = actions[a]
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
