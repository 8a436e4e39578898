"""Uncertainty of the spine-and-cloud fits (paper, Appendix "Uncertainty and Neural density").

The fits themselves are :class:`icwm_mj.models.SpineCloud` (C-VAE: its own latent posterior) and
their per-dimension summaries :func:`icwm_mj.models.summarize_uncertainty` (width = std of 1,000
draws in normalized units, inflation = OOD width / ID width). This module pools the summaries of
many fits: the widths per model in and out of distribution (:func:`width_table`), inflation vs σ
per model with its IQR (:func:`inflation_vs_sigma`), the sorted per-dimension inflation profile on
a common rank scale (:func:`sorted_profile`) and the share of dimensions inflating more than 1.5x
(claim C6, :func:`inflated_share`). Medians and IQRs throughout (the paper: BC-WM's widths make
means meaningless).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from icwm_mj.evaluation.metrics import MetricInputError

THRESHOLD = 1.5


@dataclass(frozen=True)
class Fit:
    """One spine-and-cloud fit's summary.

    Attributes:
        model: architecture (``icwm``, ``awm``, ...).
        sigma: training σ.
        obs: observation mode.
        dims: named state dimensions.
        width_id, width_ood: ``(d,)`` mean cloud widths (normalized units).
    """

    model: str
    sigma: float
    obs: str
    dims: tuple[str, ...]
    width_id: np.ndarray
    width_ood: np.ndarray

    def __post_init__(self) -> None:
        a, b = np.asarray(self.width_id, dtype=np.float64), np.asarray(self.width_ood, dtype=np.float64)
        if a.shape != (len(self.dims),) or b.shape != a.shape:
            raise MetricInputError(f"width_id/width_ood: expected ({len(self.dims)},) arrays")
        object.__setattr__(self, "width_id", a)
        object.__setattr__(self, "width_ood", b)

    @property
    def inflation(self) -> np.ndarray:
        return self.width_ood / np.maximum(self.width_id, 1e-12)

    def share_inflated(self, threshold: float = THRESHOLD) -> float:
        return float(np.mean(self.inflation > threshold))


def _quart(v: np.ndarray) -> tuple[float, float, float]:
    q = np.quantile(v, [0.25, 0.5, 0.75])
    return float(q[0]), float(q[1]), float(q[2])


def width_table(fits: Iterable[Fit]) -> list[dict]:
    """Per model: median (IQR) over fits of the mean per-dimension width ID and OOD, median inflation."""
    by: dict[str, list[Fit]] = {}
    for f in fits:
        by.setdefault(f.model, []).append(f)
    out = []
    for m, fs in sorted(by.items()):
        wid = np.array([f.width_id.mean() for f in fs])
        wood = np.array([f.width_ood.mean() for f in fs])
        infl = np.array([np.median(f.inflation) for f in fs])
        a, b = _quart(wid), _quart(wood)
        out.append({"model": m, "n_fits": len(fs), "width_id": a[1], "width_id_q25": a[0], "width_id_q75": a[2],
                    "width_ood": b[1], "width_ood_q25": b[0], "width_ood_q75": b[2],
                    "median_inflation": float(np.median(infl))})
    return out


def inflation_vs_sigma(fits: Iterable[Fit]) -> list[dict]:
    """Per (model, σ): median and IQR over fits and dimensions of the inflation ratio."""
    by: dict[tuple[str, float], list[np.ndarray]] = {}
    for f in fits:
        by.setdefault((f.model, float(f.sigma)), []).append(f.inflation)
    out = []
    for (m, s), vals in sorted(by.items()):
        v = np.concatenate(vals)
        q1, q2, q3 = _quart(v)
        out.append({"model": m, "sigma": s, "median": q2, "q25": q1, "q75": q3, "n_fits": len(vals)})
    return out


def sorted_profile(fits: Sequence[Fit], n_ranks: int = 21) -> dict[str, dict[str, np.ndarray]]:
    """Per model: each fit's ratios sorted in decreasing order, mapped to ranks in [0, 1]
    (linear interpolation on ``n_ranks`` points), then median and IQR over fits."""
    by: dict[str, list[np.ndarray]] = {}
    grid = np.linspace(0, 1, n_ranks)
    for f in fits:
        r = np.sort(f.inflation)[::-1]
        x = np.linspace(0, 1, r.size) if r.size > 1 else np.zeros(1)
        by.setdefault(f.model, []).append(np.interp(grid, x, r) if r.size > 1 else np.full(n_ranks, r[0]))
    out = {}
    for m, curves in sorted(by.items()):
        c = np.stack(curves)
        out[m] = {"rank": grid, "median": np.median(c, axis=0), "q25": np.quantile(c, 0.25, axis=0),
                  "q75": np.quantile(c, 0.75, axis=0)}
    return out


def inflated_share(fits: Iterable[Fit], threshold: float = THRESHOLD) -> list[dict]:
    """Per model: median (IQR) over fits of the share of dimensions inflating > ``threshold``."""
    by: dict[str, list[float]] = {}
    for f in fits:
        by.setdefault(f.model, []).append(f.share_inflated(threshold))
    out = []
    for m, v in sorted(by.items()):
        q1, q2, q3 = _quart(np.asarray(v))
        out.append({"model": m, "median_share": q2, "q25": q1, "q75": q3, "n_fits": len(v)})
    return out


MIN_FITS = 5
"""The fewest fits a C6 verdict is drawn from: below it the signed-rank test has no power (its smallest
one-sided p at n = 4 is 1/16) and a median share over 1–4 fits is not a finding either way."""


def c6_verdict(n_fits: int, p_inflates: float, p_narrows: float, median_share: float,
               max_share: float = 0.2) -> str:
    """C6's verdict from its statistics: agree when the clouds widen (p < 0.05) and the median share
    is ≤ ``max_share``; disagree when they narrow (p < 0.05) or the share exceeds ``max_share``;
    inconclusive otherwise, and always with fewer than ``MIN_FITS`` fits (no test ran)."""
    if n_fits < MIN_FITS:
        return "inconclusive"
    if np.isfinite(p_inflates) and p_inflates < 0.05 and median_share <= max_share:
        return "agree"
    if (np.isfinite(p_narrows) and p_narrows < 0.05) or median_share > max_share:
        return "disagree"
    return "inconclusive"


def c6_test(fits: Iterable[Fit], threshold: float = THRESHOLD, max_share: float = 0.2) -> list[dict]:
    """Claim C6 as the paper states it, per model: the clouds widen out of distribution (each fit's
    median inflation > 1: one-sided Wilcoxon signed-rank of log inflation > 0, one unit per fit, i.e.
    per training dataset) while few dimensions inflate strongly (median share > ``threshold``x ≤
    ``max_share``); ``verdict`` by :func:`c6_verdict`."""
    from scipy import stats

    by: dict[str, list[Fit]] = {}
    for f in fits:
        by.setdefault(f.model, []).append(f)
    out = []
    for m, fs in sorted(by.items()):
        li = np.log(np.array([max(float(np.median(f.inflation)), 1e-12) for f in fs]))
        share = float(np.median([f.share_inflated(threshold) for f in fs]))
        if li.size >= MIN_FITS and np.any(li != 0):
            p_up = float(stats.wilcoxon(li, alternative="greater").pvalue)
            p_down = float(stats.wilcoxon(li, alternative="less").pvalue)
        else:
            p_up = p_down = float("nan")
        out.append({"model": m, "n_fits": len(fs), "median_inflation": float(np.exp(np.median(li))),
                    "p_inflates": p_up, "p_narrows": p_down, "median_share": share,
                    "verdict": c6_verdict(len(fs), p_up, p_down, share, max_share)})
    return out


def most_inflated(fit: Fit, k: int = 3) -> list[tuple[str, float]]:
    """The ``k`` dimensions with the largest inflation and their ratios."""
    order = np.argsort(fit.inflation)[::-1][:k]
    return [(fit.dims[i], float(fit.inflation[i])) for i in order]


__all__ = ["MIN_FITS", "THRESHOLD", "Fit", "c6_test", "c6_verdict", "inflated_share", "inflation_vs_sigma",
           "most_inflated", "sorted_profile", "width_table"]
