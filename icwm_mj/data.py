"""The data contract between collection and the world models: a flat set of named transitions.

It sits below every stage (like :mod:`icwm_mj.io`; numpy only): collection produces it
(:meth:`icwm_mj.collect.storage.Dataset.transitions`), the models, baselines and viewers consume it,
and none of them has to import another stage for it. ``icwm_mj.models`` re-exports it.

A :class:`Transitions` holds ``n`` transitions ``(s_t, a_t) -> s_{t+1}`` as plain numpy arrays plus
the episode each row belongs to. Rows of one episode must be contiguous and in time order; that is
all R-ICWM needs to rebuild the lagged history ``x_{t-tau}, ..., x_t`` of every row.
Episode-shaped collections ``(episodes, steps, vars)`` convert with :meth:`Transitions.from_episodes`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np


class DatasetError(ValueError):
    """A transition dataset has the wrong shape, dtype or episode layout."""


def _as_2d(name: str, value: np.ndarray) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim != 2:
        raise DatasetError(f"{name}: expected a 2-D array (n, dims), got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise DatasetError(f"{name}: expected a real numeric array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if not np.all(np.isfinite(arr)):
        raise DatasetError(f"{name}: contains NaN or infinite values")
    return arr


def observed_std(x: np.ndarray, missing: float | None = None) -> np.ndarray:
    """``(d,)`` std of each column of ``x (n, d)`` over its rows that are not ``missing`` (0 for a
    column never observed)."""
    a = np.asarray(x, dtype=np.float64)
    if missing is None:
        return a.std(axis=0)
    return np.array([a[a[:, d] != missing, d].std() if (a[:, d] != missing).any() else 0.0
                     for d in range(a.shape[1])])


@dataclass(frozen=True)
class Transitions:
    """Named transitions for world-model training and evaluation.

    Attributes:
        states: ``(n, d_s)`` current states s_t.
        actions: ``(n, d_a)`` joint actions a_t.
        next_states: ``(n, d_s)`` successor states s_{t+1}.
        episode_ids: ``(n,)`` integer episode of each row; each episode's rows contiguous, in time order.
        state_names: ``d_s`` state variable names (``agent0.x``, ...).
        action_names: ``d_a`` action variable names (``agent0.ux``, ...).
    """

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    episode_ids: np.ndarray
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]

    def __post_init__(self) -> None:
        states = _as_2d("states", self.states)
        actions = _as_2d("actions", self.actions)
        next_states = _as_2d("next_states", self.next_states)
        n, d_s = states.shape
        if n == 0:
            raise DatasetError("states: the dataset has no transitions")
        if actions.shape[0] != n:
            raise DatasetError(f"actions: {actions.shape[0]} rows, states has {n}")
        if next_states.shape != states.shape:
            raise DatasetError(f"next_states: shape {next_states.shape}, states has {states.shape}")
        ids = np.asarray(self.episode_ids)
        if ids.shape != (n,) or not np.issubdtype(ids.dtype, np.integer):
            raise DatasetError(f"episode_ids: expected an integer array of shape ({n},), got {ids.dtype} {ids.shape}")
        starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
        if len(np.unique(ids)) != len(starts):
            raise DatasetError("episode_ids: the rows of each episode must be contiguous")
        state_names = tuple(str(s) for s in self.state_names)
        action_names = tuple(str(s) for s in self.action_names)
        if len(state_names) != d_s:
            raise DatasetError(f"state_names: {len(state_names)} names for {d_s} state columns")
        if len(action_names) != actions.shape[1]:
            raise DatasetError(f"action_names: {len(action_names)} names for {actions.shape[1]} action columns")
        if len(set(state_names + action_names)) != d_s + len(action_names):
            raise DatasetError("state_names/action_names: variable names must be unique")
        for field, value in (("states", states), ("actions", actions), ("next_states", next_states),
                             ("episode_ids", ids.astype(np.int64, copy=False)),
                             ("state_names", state_names), ("action_names", action_names)):
            object.__setattr__(self, field, value)

    @property
    def n(self) -> int:
        """Number of transitions."""
        return self.states.shape[0]

    @property
    def input_names(self) -> tuple[str, ...]:
        """Names of the model input x_t = (s_t, a_t), in column order."""
        return self.state_names + self.action_names

    @property
    def inputs(self) -> np.ndarray:
        """``(n, d_s + d_a)`` model inputs x_t = (s_t, a_t)."""
        return np.concatenate([self.states, self.actions], axis=1)

    def history(self, lag: int) -> tuple[np.ndarray, np.ndarray]:
        """Past frames of every row, oldest first: states ``(n, lag, d_s)``, actions ``(n, lag, d_a)``.

        Frame ``k`` is row ``t - lag + k`` of the same episode; before the episode start the earliest
        frame of the episode is repeated (edge padding), so the first row of an episode sees only itself.
        """
        if lag < 0:
            raise DatasetError(f"lag: must be >= 0, got {lag}")
        ids = self.episode_ids
        rows = np.arange(self.n)
        starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
        first = np.repeat(starts, np.diff(np.r_[starts, self.n]))
        idx = np.maximum(rows[:, None] - np.arange(lag, 0, -1)[None, :], first[:, None])
        return self.states[idx], self.actions[idx]

    def subset(self, rows: np.ndarray | Sequence[int]) -> "Transitions":
        """The rows ``rows`` (kept in the given order; keep episodes contiguous for R-ICWM)."""
        rows = np.asarray(rows)
        return Transitions(self.states[rows], self.actions[rows], self.next_states[rows],
                           self.episode_ids[rows], self.state_names, self.action_names)

    @classmethod
    def from_episodes(cls, states: np.ndarray, actions: np.ndarray, state_names: Sequence[str],
                      action_names: Sequence[str], episode_offset: int = 0) -> "Transitions":
        """Flatten episode arrays: states ``(E, T + 1, d_s)``, actions ``(E, T, d_a)``."""
        states = np.asarray(states, dtype=np.float64)
        actions = np.asarray(actions, dtype=np.float64)
        if states.ndim != 3 or actions.ndim != 3:
            raise DatasetError(f"states/actions: expected (episodes, steps, vars), "
                               f"got {states.shape} and {actions.shape}")
        e, t1, d_s = states.shape
        if actions.shape[:2] != (e, t1 - 1):
            raise DatasetError(f"actions: expected shape ({e}, {t1 - 1}, d_a) for states {states.shape}, "
                               f"got {actions.shape}")
        t = t1 - 1
        ids = np.repeat(np.arange(e, dtype=np.int64) + episode_offset, t)
        return cls(states[:, :-1].reshape(e * t, d_s), actions.reshape(e * t, -1),
                   states[:, 1:].reshape(e * t, d_s), ids, tuple(state_names), tuple(action_names))
