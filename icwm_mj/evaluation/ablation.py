"""Causal-mask ablation (paper, Appendix "Causal-Mask Ablation Study").

The same model is trained under four masks: ``ground_truth`` (the simulator's adjacency), ``discovered``
(the PCMCI+ soft mask), ``corrupted`` (the discovered mask with 30% of its gates softened and 30%
flipped, seeded: :func:`corrupt_mask`) and ``dense`` (no mask). The metric is the relative error
MSE / Var(target) on the held-out evaluation sets. :func:`ablation_summary` gives per (env,
observation) group the median error per mask, the median paired corrupted / discovered ratio (the
corruption cost) with a bootstrap CI, the absolute error corruption adds with a bootstrap CI of its
median, and two-sided paired Wilcoxon tests (corrupted vs discovered, ground truth vs discovered,
corrupted vs dense); :func:`corruption_vs_sigma` the cost per training σ with its IQR.

Softening follows the paper's stress test ("soft edges, confidence 0.2"): a softened gate keeps
20% of its value (g -> 0.2 g); a flipped gate becomes 1 - g. The two sets are disjoint.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np
from scipy import stats

from icwm_mj.evaluation.metrics import MetricInputError, bootstrap_ci

MASKS = ("ground_truth", "discovered", "corrupted", "dense")
SOFT_CONFIDENCE = 0.2


def corrupt_mask(mask: np.ndarray, soften: float = 0.3, flip: float = 0.3, seed: int = 0,
                 confidence: float = SOFT_CONFIDENCE) -> np.ndarray:
    """A corrupted copy of ``mask`` (any shape, values in [0, 1]).

    ``round(soften * n)`` gates, drawn with ``seed``, are softened (g -> ``confidence`` * g) and a
    disjoint ``round(flip * n)`` flipped (g -> 1 - g).
    """
    m = np.asarray(mask, dtype=np.float64)
    if m.size == 0 or not np.all(np.isfinite(m)) or m.min() < 0 or m.max() > 1:
        raise MetricInputError("mask: expected a non-empty array of values in [0, 1]")
    if not (0 <= soften <= 1 and 0 <= flip <= 1 and soften + flip <= 1):
        raise MetricInputError(f"soften/flip: need fractions with soften + flip <= 1, got {soften}, {flip}")
    flat = m.ravel().copy()
    n = flat.size
    order = np.random.default_rng(seed).permutation(n)
    k_soft, k_flip = int(round(soften * n)), int(round(flip * n))
    soft_idx, flip_idx = order[:k_soft], order[k_soft:k_soft + k_flip]
    flat[soft_idx] *= confidence
    flat[flip_idx] = 1.0 - flat[flip_idx]
    return flat.reshape(m.shape)


def open_share(mask: np.ndarray | None, threshold: float = 0.5) -> float:
    """Share of gates at or above ``threshold`` (1.0 for the dense model)."""
    if mask is None:
        return 1.0
    return float(np.mean(np.asarray(mask, dtype=np.float64) >= threshold))


def _wilcoxon(a: np.ndarray, b: np.ndarray) -> float:
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    if d.size < 2 or not np.any(d != 0):
        return 1.0
    return float(stats.wilcoxon(a, b).pvalue)


@dataclass(frozen=True)
class GroupSummary:
    """Mask ablation of one (env, observation) group."""

    env: str
    obs: str
    n_pairs: int
    median: dict[str, float]
    cost: float
    cost_ci: tuple[float, float]
    added: float
    added_ci: tuple[float, float]
    p_corrupted_vs_discovered: float
    p_gt_vs_discovered: float
    p_corrupted_vs_dense: float
    gt_ratio: float
    ordering_holds: bool

    def row(self) -> dict[str, float | str]:
        out: dict[str, float | str] = {"env": self.env, "obs": self.obs, "n_pairs": self.n_pairs}
        out.update({f"median_{k}": v for k, v in self.median.items()})
        out.update({"corruption_cost": self.cost, "cost_ci_low": self.cost_ci[0], "cost_ci_high": self.cost_ci[1],
                    "added_error": self.added, "added_ci_low": self.added_ci[0], "added_ci_high": self.added_ci[1],
                    "p_corrupted_vs_discovered": self.p_corrupted_vs_discovered,
                    "p_gt_vs_discovered": self.p_gt_vs_discovered, "p_corrupted_vs_dense": self.p_corrupted_vs_dense,
                    "gt_over_discovered": self.gt_ratio, "ordering_holds": float(self.ordering_holds)})
        return out


PAIR_KEYS = ("arch", "sigma", "replicate", "seed")
"""A pair: one model configuration trained on one dataset (replicate) under every mask. Its evaluation
sets are one unit (their relative errors' geometric mean): the sets of one trained model are not
independent."""


def _paired(rows: Sequence[Mapping], keys: Sequence[str] = PAIR_KEYS) -> dict[str, np.ndarray]:
    """Per mask, the relative errors of the configurations every mask has, in one order (several rows of
    one configuration and mask, e.g. its evaluation sets, averaged geometrically)."""
    by: dict[tuple, dict[str, list[float]]] = {}
    for r in rows:
        by.setdefault(tuple(r.get(k, 0) for k in keys), {}).setdefault(str(r["mask"]), []).append(
            float(r["rel_error"]))
    common = sorted(k for k, v in by.items() if all(m in v for m in MASKS))
    return {m: np.array([float(np.exp(np.mean(np.log(np.maximum(by[k][m], 1e-300))))) for k in common])
            for m in MASKS}


def _ci(values: np.ndarray, seed: int) -> tuple[float, float]:
    if values.size < 3 or np.ptp(values) == 0:
        v = float(np.median(values)) if values.size else float("nan")
        return v, v
    return bootstrap_ci(values, np.median, n_resamples=2000, seed=seed)


def ablation_summary(rows: Iterable[Mapping], seed: int = 0) -> list[GroupSummary]:
    """Summaries per (env, obs) of rows with keys env, obs, arch, sigma, seed, eval_set, mask,
    rel_error (one row per trained model and evaluation set)."""
    rows = list(rows)
    groups: dict[tuple[str, str], list[Mapping]] = {}
    for r in rows:
        groups.setdefault((str(r["env"]), str(r["obs"])), []).append(r)
    out = []
    for (env, obs), rs in sorted(groups.items()):
        p = _paired(rs)
        n = len(p["discovered"])
        if n == 0:
            continue
        disc = np.maximum(p["discovered"], 1e-12)
        ratio = p["corrupted"] / disc
        added = p["corrupted"] - p["discovered"]
        lr = np.log(ratio)
        lo, hi = _ci(lr, seed)
        med = {m: float(np.median(p[m])) for m in MASKS}
        out.append(GroupSummary(
            env, obs, n, med, float(np.exp(np.median(lr))), (float(np.exp(lo)), float(np.exp(hi))),
            float(np.median(added)), _ci(added, seed),
            _wilcoxon(p["corrupted"], p["discovered"]), _wilcoxon(p["ground_truth"], p["discovered"]),
            _wilcoxon(p["corrupted"], p["dense"]), float(np.median(p["ground_truth"] / disc)),
            bool(med["ground_truth"] <= med["discovered"] <= med["corrupted"])))
    return out


def corruption_vs_sigma(rows: Iterable[Mapping]) -> list[dict[str, float | str]]:
    """Per (env, obs, σ): median and IQR of the paired corrupted / discovered ratio."""
    rows = list(rows)
    groups: dict[tuple[str, str, float], list[Mapping]] = {}
    for r in rows:
        groups.setdefault((str(r["env"]), str(r["obs"]), float(r["sigma"])), []).append(r)
    out = []
    for (env, obs, sigma), rs in sorted(groups.items()):
        p = _paired(rs)
        if len(p["discovered"]) == 0:
            continue
        ratio = p["corrupted"] / np.maximum(p["discovered"], 1e-12)
        q1, q2, q3 = np.quantile(ratio, [0.25, 0.5, 0.75])
        out.append({"env": env, "obs": obs, "sigma": sigma, "median_ratio": float(q2), "q25": float(q1),
                    "q75": float(q3), "n": int(ratio.size)})
    return out


def sigma_trend(curve: Sequence[Mapping]) -> tuple[float, float]:
    """Spearman ρ and p of the median corruption ratio against σ (NaN with < 3 σ values)."""
    if len(curve) < 3:
        return float("nan"), float("nan")
    res = stats.spearmanr([c["sigma"] for c in curve], [c["median_ratio"] for c in curve])
    return float(res.statistic), float(res.pvalue)


__all__ = ["MASKS", "GroupSummary", "ablation_summary", "corrupt_mask", "corruption_vs_sigma", "open_share",
           "sigma_trend"]
