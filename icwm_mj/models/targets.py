"""The residual target of every world model: Δ = s_{t+1} - b(s_t), predicted as ŝ_{t+1} = b(s_t) + Δ̂.

``b(s) = s`` except where a value is MISSING (the paper's -99 for a masked variable), where
``b = 0``: a variable that is unobserved at t has nothing to add a change to, so the model predicts
its next value directly there. The loss and the metrics score only the entries observed at t and
t + 1 (:func:`observed_targets`): the -99 of a variable masked at t + 1 is no target.
"""

from __future__ import annotations

import numpy as np

from icwm_mj.envs.schema import MISSING


def residual_base(states: np.ndarray) -> np.ndarray:
    """``(n, d)`` base b(s_t) that the residual is added to (MISSING entries -> 0)."""
    states = np.asarray(states, dtype=np.float64)
    return np.where(states == MISSING, 0.0, states)


def observed_targets(data, outputs: np.ndarray) -> np.ndarray | None:
    """``(n, d_out)`` bool: output entries of ``data`` (Transitions) observed at t and t + 1, as the
    metrics score them; None when every entry is (no MISSING anywhere: the loss is the plain mean)."""
    ok = (data.states[:, outputs] != MISSING) & (data.next_states[:, outputs] != MISSING)
    return None if ok.all() else ok


def complete_rows(data) -> np.ndarray:
    """``(n,)`` bool: rows of ``data`` (Transitions) where every variable that is observed anywhere in
    ``data`` is observed at t and t + 1. A variable MISSING in every row (navigation's peer goals
    under partial observation) is a constant and does not count; an agent that is in view only at
    times (two_door) does."""
    hid_t, hid_t1 = data.states == MISSING, data.next_states == MISSING
    never = hid_t.all(axis=0) & hid_t1.all(axis=0)
    return ~(hid_t | hid_t1)[:, ~never].any(axis=1)
