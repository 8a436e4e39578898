"""The seeded evaluation of an expert over K episodes, scored by each env's task success.

Success (an episode succeeds if the env's :meth:`~icwm_mj.envs.core.Sim.success` holds at any step
before it ends; each env defines it in its own module):
- navigation: the env's termination, every agent within 0.1 (its radius) of its own goal at the
  same step, before the 500-step truncation.
- give_way: both agents within 0.08 of their goals at the same step (the env's +0.01 condition;
  give_way never terminates, so episodes run the full 500 steps).
- two_door: the env's outcome flag ``sim.outcome == 1`` (blue opened while red was open).

The return of an episode is the sum over its steps of the agents' mean reward; its length is the
number of steps until termination or truncation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icwm_mj.envs import make
from icwm_mj.envs.core import Sim
from icwm_mj.experts.base import Expert
from icwm_mj.settings import check_args


@dataclass(frozen=True)
class Score:
    """Seeded evaluation of one expert: per-episode arrays and their summaries."""

    success: np.ndarray     # (K,) bool
    returns: np.ndarray     # (K,) sum over steps of the agents' mean reward
    lengths: np.ndarray     # (K,) steps until the episode ended
    first: np.ndarray       # (K,) step count at which success first held (-1: never)

    @property
    def success_rate(self) -> float:
        return float(self.success.mean())

    @property
    def mean_return(self) -> float:
        return float(self.returns.mean())

    @property
    def mean_length(self) -> float:
        return float(self.lengths.mean())

    @property
    def mean_steps_to_success(self) -> float | None:
        """Mean step count at which success first held, over the successful episodes."""
        return float(self.first[self.success].mean()) if self.success.any() else None

    def to_dict(self) -> dict:
        return {"episodes": int(self.success.size), "success_rate": self.success_rate,
                "mean_return": self.mean_return, "mean_length": self.mean_length,
                "mean_steps_to_success": self.mean_steps_to_success}


def evaluate_expert(expert: Expert, env: str, *, n_agents: int | None = None, obs: str = "full",
                    episodes: int = 100, seed: int = 0, batch: int = 100) -> Score:
    """Run ``episodes`` fresh episodes of ``expert`` (``batch`` worlds at a time, world k of chunk c
    seeded by ``seed`` + c) and score them with the env's ``Sim.success``."""
    check_args(env)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    parts: list[tuple[np.ndarray, ...]] = []
    done_eps = 0
    chunk = 0
    while done_eps < episodes:
        B = min(batch, episodes - done_eps)
        sim = make(env, n_agents=n_agents, obs=obs, batch=B, seed=seed + chunk)
        parts.append(_rollout(expert, sim))
        done_eps += B
        chunk += 1
    s, r, n, f = (np.concatenate(x) for x in zip(*parts))
    return Score(success=s, returns=r, lengths=n, first=f)


def _rollout(expert: Expert, sim: Sim) -> tuple[np.ndarray, ...]:
    B = sim.B
    obs = sim.observations(sim.state())
    alive = np.ones(B, bool)
    ok = np.zeros(B, bool)
    ret = np.zeros(B)
    length = np.zeros(B, np.int64)
    first = np.full(B, -1, np.int64)
    while alive.any():
        r = sim.step(expert.act(obs, sim))
        ret += np.where(alive, r.reward.mean(axis=1), 0.0)
        length += alive
        hit = alive & sim.success(r)
        first = np.where(hit & ~ok, length, first)
        ok |= hit
        alive &= ~(r.terminated | r.truncated)
        obs = r.obs
    return ok, ret, length, first
