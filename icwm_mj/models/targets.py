"""The residual target of every world model: Δ = s_{t+1} - b(s_t), predicted as ŝ_{t+1} = b(s_t) + Δ̂.

``b(s) = s`` except where a value is MISSING (the paper's -99 for a masked variable), where
``b = 0``: a variable that is unobserved at t has nothing to add a change to, so the model predicts
its next value directly there (and the -99 of a variable masked at t + 1 is its target).
"""

from __future__ import annotations

import numpy as np

from icwm_mj.envs.schema import MISSING


def residual_base(states: np.ndarray) -> np.ndarray:
    """``(n, d)`` base b(s_t) that the residual is added to (MISSING entries -> 0)."""
    states = np.asarray(states, dtype=np.float64)
    return np.where(states == MISSING, 0.0, states)
