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


INTERVENTIONS = ("uniform", "held", "ou")
"""The random-action process ζ of the mixture: i.i.d. uniform each step (the paper), uniform values
held for ``steps`` steps, or an Ornstein–Uhlenbeck process with time scale ``steps`` (issue 29: all
three are independent of the state, so the soft-intervention argument holds; the persistent ones
travel further before the expert takes over)."""


class Zeta:
    """ζ_t of every (world, agent): ``(B, n, action_dim)`` per call, advanced one step per call.

    ``uniform``: a fresh U[-1, 1] draw each step. ``held``: a U[-1, 1] draw kept for ``steps``
    steps (each (world, agent) on its own phase-shifted clock). ``ou``: ζ_{t+1} = a ζ_t +
    √(1 − a²) s ε with a = exp(−1 / steps) and s = 1/√3 (the uniform's sd), clipped to [-1, 1], so
    its marginal is close to the uniform's and its correlation time is ``steps``.
    """

    def __init__(self, kind: str, steps: float, rng: np.random.Generator):
        if kind not in INTERVENTIONS:
            raise ValueError(f"intervention must be one of {INTERVENTIONS}, got {kind!r}")
        if kind == "uniform" and steps:
            raise ValueError(f"intervention_steps: uniform ζ has no time scale, got {steps!r}")
        if kind != "uniform" and not (isinstance(steps, (int, float)) and not isinstance(steps, bool)
                                      and steps >= 1):
            raise ValueError(f"intervention_steps: {kind} ζ needs a time scale >= 1 step, got {steps!r}")
        if kind == "held" and int(steps) != steps:
            raise ValueError(f"intervention_steps: held ζ holds a whole number of steps, got {steps!r}")
        self.kind, self.steps, self.rng = kind, steps, rng
        self.value: np.ndarray | None = None
        self.age: np.ndarray | None = None

    @property
    def id(self) -> str:
        return "uniform" if self.kind == "uniform" else f"{self.kind}({self.steps:g})"

    def __call__(self, shape: tuple[int, ...]) -> np.ndarray:
        fresh = self.rng.uniform(-1.0, 1.0, shape)        # drawn every step whatever the kind
        if self.kind == "uniform":
            return fresh
        if self.value is None or self.value.shape != shape:
            self.value = fresh.copy()
            self.age = self.rng.integers(0, int(np.ceil(self.steps)), shape[:2])   # desynchronized clocks
            return self.value.copy()
        if self.kind == "held":
            self.age = self.age + 1
            renew = self.age >= self.steps
            self.age[renew] = 0
            self.value[renew] = fresh[renew]
        else:
            a = np.exp(-1.0 / self.steps)
            eps = self.rng.standard_normal(shape)
            self.value = np.clip(a * self.value + np.sqrt(1 - a * a) * eps / np.sqrt(3.0), -1.0, 1.0)
        return self.value.copy()


class SigmaMixture:
    """pi^sigma: per agent and step, ζ with probability ``sigma``, else the expert.

    ζ is i.i.d. uniform (the paper) unless a persistent :class:`Zeta` is given. The coin flips
    (B, n) and ζ's draws are made every step from ``rng`` whatever sigma is, so the random stream
    does not depend on the outcomes.
    """

    def __init__(self, expert: Expert, sigma: float, rng: np.random.Generator, zeta: Zeta | None = None):
        if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not 0.0 <= float(sigma) <= 1.0:
            raise ValueError(f"sigma must be a number in [0, 1], got {sigma!r}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        self.expert = expert
        self.sigma = float(sigma)
        self.rng = rng
        self.zeta = zeta if zeta is not None else Zeta("uniform", 0, rng)
        kind = "" if self.zeta.kind == "uniform" else f", zeta={self.zeta.id}"
        self.id = f"sigma-mixture({expert.id}, sigma={self.sigma:g}{kind})"

    def __call__(self, obs: np.ndarray, sim: Sim) -> tuple[np.ndarray, np.ndarray]:
        shape = (sim.B, sim.n_agents)
        coin = self.rng.random(shape) < self.sigma
        uniform = self.zeta(shape + (sim.action_dim,))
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
