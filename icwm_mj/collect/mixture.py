"""Behaviour policies for collection: the paper's sigma-mixture and the adversarial override.

The sigma-mixture (paper, "Stochastic Soft Interventions", Eq. mixture) is
``P^sigma(a^i_t | s_t) = (1 - sigma) pi^i_exp(a^i_t | s_t) + sigma zeta(a^i_t)``: each agent,
independently, each step, takes a uniform random action from its action box [-1, 1]^action_dim
with probability sigma, else the expert's deterministic action. A policy here returns the actions
and a (B, n_agents) flag saying which agents acted randomly, so datasets record the intervention.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Callable, Protocol

import numpy as np

from icwm_mj.envs.core import Sim
from icwm_mj.experts.base import Expert


class Behaviour(Protocol):
    """What the collector calls each step: ``(actions (B, n, action_dim), random (B, n) bool)``."""

    id: str

    def __call__(self, obs: np.ndarray, sim: Sim) -> tuple[np.ndarray, np.ndarray]: ...


INTERVENTIONS = ("uniform", "held", "ou", "disagreement", "cloud")
"""The random-action process ζ of the mixture: i.i.d. uniform each step (the paper), uniform values
held for ``steps`` steps, or an Ornstein–Uhlenbeck process with time scale ``steps`` (issue 29: all
three are independent of the state, so the soft-intervention argument holds; the persistent ones
travel further before the expert takes over); or a targeted π_int (:data:`TARGETED`, the paper's
appendix "Contextual Bandit Formulation"): the argmax of a surrogate of the information gain over
M uniform candidates (:class:`TargetedZeta`)."""

TARGETED = ("disagreement", "cloud")
"""The targeted kinds: query by committee (ensemble disagreement) and uncertainty sampling (the
spine-and-cloud flow's predictive variance); see :mod:`icwm_mj.collect.active`."""


def check_zeta(kind: str, steps: float) -> None:
    """Validate a ζ kind and its time scale (one-line ``ValueError`` naming the field)."""
    if kind not in INTERVENTIONS:
        raise ValueError(f"intervention must be one of {INTERVENTIONS}, got {kind!r}")
    if kind in ("uniform",) + TARGETED and steps:
        raise ValueError(f"intervention_steps: {kind} ζ has no time scale, got {steps!r}")
    if kind in ("held", "ou") and not (isinstance(steps, (int, float)) and not isinstance(steps, bool)
                                       and steps >= 1):
        raise ValueError(f"intervention_steps: {kind} ζ needs a time scale >= 1 step, got {steps!r}")
    if kind == "held" and int(steps) != steps:
        raise ValueError(f"intervention_steps: held ζ holds a whole number of steps, got {steps!r}")


class Zeta:
    """ζ_t of every (world, agent): ``(B, n, action_dim)`` per call, advanced one step per call.

    ``uniform``: a fresh U[-1, 1] draw each step. ``held``: a U[-1, 1] draw kept for ``steps``
    steps (each (world, agent) on its own phase-shifted clock). ``ou``: ζ_{t+1} = a ζ_t +
    √(1 − a²) s ε with a = exp(−1 / steps) and s = 1/√3 (the uniform's sd), clipped to [-1, 1], so
    its marginal is close to the uniform's and its correlation time is ``steps``.
    """

    def __init__(self, kind: str, steps: float, rng: np.random.Generator):
        check_zeta(kind, steps)
        if kind in TARGETED:
            raise ValueError(f"intervention: {kind} ζ depends on the state; use TargetedZeta")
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


class TargetedZeta:
    """A targeted π_int for the mixture's random branch: per world, the agents whose coin came up
    random take the argmax of ``surrogate`` over ``candidates`` joint proposals drawn U[-1, 1] from
    their action boxes (uniform ζ as the proposal); the other agents' actions stay the expert's in
    every candidate, so the surrogate scores the joint action actually taken. All worlds × M
    candidates are scored in one surrogate call. Without a surrogate (the first, uniform round)
    the first candidate is taken: exactly uniform ζ.

    ``surrogate(states (n, d_s), actions (n, n_agents * action_dim)) -> (n,)`` (higher: more
    informative); :mod:`icwm_mj.collect.active` builds the disagreement and cloud-variance ones.
    The candidates are drawn every step from ``rng`` whatever the coins, so the random stream does
    not depend on the outcomes. ``seconds`` accumulates the time spent scoring; ``last`` holds the
    last step's ``(worlds, candidates (W, M, n, a), joint actions (W, M, n, a), scores (W, M))``.
    """

    def __init__(self, kind: str, candidates: int, rng: np.random.Generator,
                 surrogate: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None):
        if kind not in TARGETED:
            raise ValueError(f"intervention: targeted ζ is one of {TARGETED}, got {kind!r}")
        if isinstance(candidates, bool) or not isinstance(candidates, int) or candidates < 2:
            raise ValueError(f"intervention_candidates: needs an integer >= 2, got {candidates!r}")
        self.kind, self.candidates, self.rng, self.surrogate = kind, candidates, rng, surrogate
        self.seconds = 0.0
        self.last: tuple[np.ndarray, ...] | None = None

    @property
    def id(self) -> str:
        return f"{self.kind}(M={self.candidates})" if self.surrogate is not None else f"uniform(round 1 of {self.kind})"

    def choose(self, state: np.ndarray, coin: np.ndarray, others: np.ndarray) -> np.ndarray:
        """Random-branch actions ``(B, n, a)`` for states ``(B, d_s)``, coins ``(B, n)`` and the
        non-random agents' actions ``others (B, n, a)``."""
        B, n, a = others.shape
        cand = self.rng.uniform(-1.0, 1.0, (B, self.candidates, n, a))
        out = cand[:, 0].copy()
        worlds = np.flatnonzero(coin.any(axis=1))
        if self.surrogate is None or not worlds.size:
            return out
        t0 = time.perf_counter()
        joint = np.where(coin[worlds, None, :, None], cand[worlds], others[worlds, None])   # (W, M, n, a)
        W, M = joint.shape[:2]
        scores = np.asarray(self.surrogate(np.repeat(state[worlds], M, axis=0), joint.reshape(W * M, n * a)),
                            dtype=np.float64).reshape(W, M)
        out[worlds] = cand[worlds, scores.argmax(axis=1)]
        self.last = (worlds, cand[worlds], joint, scores)
        self.seconds += time.perf_counter() - t0
        return out


class SigmaMixture:
    """pi^sigma: per agent and step, ζ with probability ``sigma``, else the expert.

    ζ is i.i.d. uniform (the paper) unless a persistent :class:`Zeta` or a :class:`TargetedZeta`
    is given. The coin flips (B, n) and ζ's draws are made every step from ``rng`` whatever sigma
    is, so the random stream does not depend on the outcomes. A targeted ζ needs the state the
    collector holds (``needs_state``: the rollout passes ``state=``; the sim's own ``state()``
    would draw fresh observation noise).
    """

    def __init__(self, expert: Expert, sigma: "float | Sequence[float]", rng: np.random.Generator,
                 zeta: "Zeta | TargetedZeta | None" = None):
        if isinstance(sigma, (list, tuple, np.ndarray)):       # one σ per world (the ground truth's states)
            per_world = np.asarray(sigma, dtype=np.float64)
            if per_world.ndim != 1 or not per_world.size or not ((per_world >= 0) & (per_world <= 1)).all():
                raise ValueError(f"sigma: per-world values must be a non-empty 1-D sequence in [0, 1], got {sigma!r}")
        elif isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not 0.0 <= float(sigma) <= 1.0:
            raise ValueError(f"sigma must be a number in [0, 1], got {sigma!r}")
        else:
            per_world = None
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        self.expert = expert
        self.sigma = per_world if per_world is not None else float(sigma)
        self.rng = rng
        self.zeta = zeta if zeta is not None else Zeta("uniform", 0, rng)
        self.needs_state = isinstance(self.zeta, TargetedZeta)
        if per_world is not None and self.needs_state:
            raise ValueError("sigma: a targeted ζ takes one σ, not one per world")
        kind = "" if self.zeta.kind == "uniform" else f", zeta={self.zeta.id}"
        label = f"{self.sigma:g}" if per_world is None else "per-world(" + ",".join(
            f"{v:g}" for v in per_world) + ")"
        self.id = f"sigma-mixture({expert.id}, sigma={label}{kind})"

    def _expert(self, obs: np.ndarray, sim: Sim) -> np.ndarray:
        shape = (sim.B, sim.n_agents, sim.action_dim)
        expert = np.asarray(self.expert.act(obs, sim), dtype=np.float64)
        if expert.shape != shape:
            raise ValueError(f"expert {self.expert.id!r} returned actions of shape {expert.shape}, expected {shape}")
        return expert

    def __call__(self, obs: np.ndarray, sim: Sim, state: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        shape = (sim.B, sim.n_agents)
        sigma = self.sigma
        if isinstance(sigma, np.ndarray):
            if sigma.size != sim.B:
                raise ValueError(f"sigma: {sigma.size} per-world values for {sim.B} worlds")
            sigma = sigma[:, None]
        coin = self.rng.random(shape) < sigma
        if isinstance(self.zeta, TargetedZeta):
            if state is None:
                raise ValueError("state: a targeted ζ needs the collector's current state (B, n_state)")
            everyone = self.sigma >= 1.0
            expert = np.zeros(shape + (sim.action_dim,)) if everyone else self._expert(obs, sim)
            coin = np.ones(shape, bool) if everyone else coin
            chosen = self.zeta.choose(np.asarray(state, dtype=np.float64), coin, expert)
            return np.where(coin[..., None], chosen, expert), coin
        uniform = self.zeta(shape + (sim.action_dim,))
        if np.all(self.sigma >= 1.0):
            return uniform, np.ones(shape, bool)
        return np.where(coin[..., None], uniform, self._expert(obs, sim)), coin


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
