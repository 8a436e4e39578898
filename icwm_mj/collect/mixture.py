"""Behaviour policies for collection: the paper's sigma-mixture and the adversarial override.

The sigma-mixture (paper, "Stochastic Soft Interventions", Eq. mixture) is
``P^sigma(a^i_t | s_t) = (1 - sigma) pi^i_exp(a^i_t | s_t) + sigma zeta(a^i_t)``: each agent,
independently, each step, takes a uniform random action from its action box [-1, 1]^action_dim
with probability sigma, else the expert's deterministic action. A policy here returns the actions
and a (B, n_agents) flag saying which agents acted randomly, so datasets record the intervention.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from icwm_mj.envs.core import Sim
from icwm_mj.experts.base import Expert


class Behaviour(Protocol):
    """What the collector calls each step: ``(actions (B, n, action_dim), random (B, n) bool)``."""

    id: str

    def __call__(self, obs: np.ndarray, sim: Sim) -> tuple[np.ndarray, np.ndarray]: ...


class SigmaMixture:
    """pi^sigma: per agent and step, uniform random with probability ``sigma``, else the expert.

    Both the coin flips (B, n) and the uniform actions (B, n, action_dim) are drawn every step
    from ``rng`` whatever sigma is, so the random stream does not depend on the outcomes.
    """

    def __init__(self, expert: Expert, sigma: float, rng: np.random.Generator):
        if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not 0.0 <= float(sigma) <= 1.0:
            raise ValueError(f"sigma must be a number in [0, 1], got {sigma!r}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        self.expert = expert
        self.sigma = float(sigma)
        self.rng = rng
        self.id = f"sigma-mixture({expert.id}, sigma={self.sigma:g})"

    def __call__(self, obs: np.ndarray, sim: Sim) -> tuple[np.ndarray, np.ndarray]:
        shape = (sim.B, sim.n_agents)
        coin = self.rng.random(shape) < self.sigma
        uniform = self.rng.uniform(-1.0, 1.0, shape + (sim.action_dim,))
        if self.sigma >= 1.0:
            return uniform, np.ones(shape, bool)
        expert = np.asarray(self.expert.act(obs, sim), dtype=np.float64)
        if expert.shape != shape + (sim.action_dim,):
            raise ValueError(f"expert {self.expert.id!r} returned actions of shape {expert.shape}, "
                             f"expected {shape + (sim.action_dim,)}")
        return np.where(coin[..., None], uniform, expert), coin


class FixedActionOverride:
    """Wrap a behaviour so that agents ``agents`` always take ``action`` (flagged as not random).

    Used for the adversarial navigation set: half of the agents drive north-east throughout.
    """

    def __init__(self, inner: Behaviour, agents: tuple[int, ...], action: tuple[float, ...]):
        self.inner = inner
        self.agents = tuple(int(a) for a in agents)
        self.action = np.asarray(action, dtype=np.float64)
        if np.any(np.abs(self.action) > 1.0):
            raise ValueError(f"action {action!r} must lie in [-1, 1]")
        self.id = f"{inner.id} + agents {list(self.agents)} fixed at {self.action.round(4).tolist()}"

    def __call__(self, obs: np.ndarray, sim: Sim) -> tuple[np.ndarray, np.ndarray]:
        if self.action.shape != (sim.action_dim,):
            raise ValueError(f"fixed action has {self.action.shape[0]} entries, env action_dim is {sim.action_dim}")
        actions, random = self.inner(obs, sim)
        actions, random = actions.copy(), random.copy()
        actions[:, self.agents] = self.action
        random[:, self.agents] = False
        return actions, random


class UniformRandom:
    """sigma = 1 without an expert: every agent, every step, uniform in [-1, 1]^action_dim."""

    id = "uniform-random"

    def __init__(self, rng: np.random.Generator):
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        self.rng = rng

    def __call__(self, obs: np.ndarray, sim: Sim) -> tuple[np.ndarray, np.ndarray]:
        shape = (sim.B, sim.n_agents)
        return self.rng.uniform(-1.0, 1.0, shape + (sim.action_dim,)), np.ones(shape, bool)
