"""The two baselines every world-model error is reported beside: persistence and ridge regression.

* :func:`persistence`: ŝ_{t+1} = s_t. Any model worse than this has learned nothing usable.
* :class:`Ridge`: a linear least-squares fit on the same target as the world models: the
  standardized residual Δ = s_{t+1} - s_t of the physical outputs, from standardized (s_t, a_t) plus
  an unpenalized intercept; derived outputs (lidar, ``rel.*``, goal offsets) are rebuilt from the
  predicted positions exactly as the models do (:mod:`icwm_mj.models.derived`). ``alpha`` is the
  ridge penalty in standardized units (per row: the solve uses ``X'X + alpha * n * I``), small by
  default so it is a least-squares fit that stays well posed when columns are collinear (give_way's
  ``rel.*`` at σ = 0.99).
* :func:`persistence_normalized`: MSE / MSE of persistence, reported beside the paper's Δ_variance
  (which can look like R² = 0.98 for a model 200x worse than persistence).

>>> ridge = Ridge().fit(train)
>>> errs = baseline_errors(ridge, {"val": val, "adversarial": adv})   # {"val": {"persistence": ...}}
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icwm_mj.data import Transitions
from icwm_mj.evaluation.metrics import MetricInputError, delta_variance, mse
from icwm_mj.models.derived import DerivedOutputs
from icwm_mj.models.errors import DatasetError, NotFittedError
from icwm_mj.models.targets import observed_targets, residual_base


def persistence(states: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
    """ŝ_{t+1} = s_t: ``(n, d_s)`` (``actions`` is accepted and ignored, for a uniform call)."""
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2:
        raise DatasetError(f"states: expected shape (n, d_s), got {states.shape}")
    return states.copy()


def persistence_normalized(mse_model: float, mse_persistence: float) -> float:
    """MSE / MSE of persistence: < 1 beats s_{t+1} = s_t, > 1 is worse than standing still."""
    if not mse_persistence > 0.0:
        raise MetricInputError(f"mse_persistence: must be > 0, got {mse_persistence}")
    return float(mse_model) / float(mse_persistence)


@dataclass
class Ridge:
    """Linear least squares on the standardized residual of the physical outputs.

    Attributes:
        alpha: ridge penalty per row in standardized units (1e-6: effectively least squares).
        rebuild_derived: rebuild derived outputs from predicted positions (as the world models do).
    """

    alpha: float = 1e-6
    rebuild_derived: bool = True

    def __post_init__(self) -> None:
        if not (self.alpha >= 0 and np.isfinite(self.alpha)):
            raise ValueError(f"alpha: must be finite and >= 0, got {self.alpha}")
        self.coef_: np.ndarray | None = None

    def fit(self, train: Transitions) -> "Ridge":
        """Fit on ``train``; returns self."""
        if not isinstance(train, Transitions):
            raise TypeError(f"train: expected Transitions, got {type(train).__name__}")
        self.state_names, self.action_names = train.state_names, train.action_names
        self.derived = DerivedOutputs(train.state_names, rebuild=self.rebuild_derived)
        phys = self.derived.physical
        x = train.inputs
        self.x_mean = x.mean(axis=0)
        sd = x.std(axis=0)
        self.x_std = np.where(sd > 1e-8, sd, 1.0)
        delta = train.next_states[:, phys] - residual_base(train.states)[:, phys]
        z = (x - self.x_mean) / self.x_std
        seen = observed_targets(train, phys)
        if seen is None:
            self.y_mean = delta.mean(axis=0)
            ysd = delta.std(axis=0)
            self.y_std = np.where(ysd > 1e-12, ysd, 1.0)
            y = (delta - self.y_mean) / self.y_std
            gram = z.T @ z + self.alpha * len(z) * np.eye(z.shape[1])
            self.coef_ = np.linalg.lstsq(gram, z.T @ y, rcond=None)[0]       # centred: no intercept needed
            return self
        # MISSING at t or t + 1 (an agent out of view): each output is fitted on the rows where it is
        # observed, as the world models' loss and the metrics treat it; columns that share a pattern
        # share one solve
        self.y_mean, self.y_std = np.zeros(len(phys)), np.ones(len(phys))
        self.coef_ = np.zeros((z.shape[1], len(phys)))
        patterns: dict[bytes, list[int]] = {}
        for j in range(len(phys)):
            patterns.setdefault(np.packbits(seen[:, j]).tobytes(), []).append(j)
        for cols in patterns.values():
            rows = seen[:, cols[0]]
            d = delta[rows][:, cols]
            if not len(d):
                continue
            self.y_mean[cols] = d.mean(axis=0)
            ysd = d.std(axis=0)
            self.y_std[cols] = np.where(ysd > 1e-12, ysd, 1.0)
            zr = z[rows] - z[rows].mean(axis=0)      # centred on these rows: no intercept needed
            gram = zr.T @ zr + self.alpha * len(zr) * np.eye(z.shape[1])
            coef = np.linalg.lstsq(gram, zr.T @ ((d - self.y_mean[cols]) / self.y_std[cols]), rcond=None)[0]
            self.coef_[:, cols] = coef
            # predictions use z - 0 (the full-data mean): move the row-mean shift into y_mean
            self.y_mean[cols] -= (z[rows].mean(axis=0) @ coef) * self.y_std[cols]
        return self

    def predict(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """ŝ_{t+1} ``(n, d_s)`` for states ``(n, d_s)`` and actions ``(n, d_a)``."""
        if self.coef_ is None:
            raise NotFittedError("Ridge: call fit() first")
        states = np.asarray(states, dtype=np.float64)
        actions = np.asarray(actions, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != len(self.state_names):
            raise DatasetError(f"states: expected shape (n, {len(self.state_names)}), got {states.shape}")
        if actions.shape != (states.shape[0], len(self.action_names)):
            raise DatasetError(f"actions: expected shape ({states.shape[0]}, {len(self.action_names)}), "
                               f"got {actions.shape}")
        z = (np.concatenate([states, actions], axis=1) - self.x_mean) / self.x_std
        delta = (z @ self.coef_) * self.y_std + self.y_mean
        phys = self.derived.physical
        return self.derived.complete(states, residual_base(states)[:, phys] + delta)

    def predict_dataset(self, data: Transitions) -> np.ndarray:
        return self.predict(data.states, data.actions)


def errors(pred: np.ndarray, data: Transitions, mse_persistence: float | None = None) -> dict[str, float]:
    """``{"mse", "delta_variance", "persistence_normalized"}`` of ``pred`` on ``data``'s next states."""
    m = mse(pred, data.next_states)
    p = mse(persistence(data.states), data.next_states) if mse_persistence is None else mse_persistence
    return {"mse": m, "delta_variance": delta_variance(pred, data.next_states),
            "persistence_normalized": persistence_normalized(m, p) if p > 0 else float("nan")}


def baseline_errors(ridge: Ridge, sets: dict[str, Transitions]) -> dict[str, dict[str, dict[str, float]]]:
    """``{set: {"persistence": errors, "ridge": errors}}`` for every evaluation set."""
    out = {}
    for name, data in sets.items():
        p = mse(persistence(data.states), data.next_states)
        out[name] = {"persistence": errors(persistence(data.states), data, p),
                     "ridge": errors(ridge.predict_dataset(data), data, p)}
    return out
