"""Structure-vs-error study (paper, Appendix "Towards Pearl's framework").

Each world-model run is joined to the structural error of the graph discovered on its training
dataset (AWM, which gets no graph, is joined to the same dataset's graph: the placebo). This
module computes, on plain rows (dicts with ``graph_error``, ``ood_error``, ``sigma``, ``arch`` and
the cell keys):

* the pooled Spearman correlation (:func:`pooled_spearman`);
* the within-cell Spearman correlations (cell = env, obs, σ, arch; cells with fewer than
  ``min_n`` runs are skipped) and their median per model group (:func:`within_cell_spearman`);
* the AWM placebo: Mann-Whitney test of the graph models' per-cell correlations against AWM's
  (:func:`placebo_test`);
* conditioning on σ: the partial Spearman correlation of graph error and OOD error given σ (rank
  residuals, :func:`partial_spearman`), beside σ's own correlations with both;
* the matched-pair graph vs no-graph comparison: per architecture, the paired log-ratio summary of
  its error against AWM's on the same dataset and evaluation set (:func:`matched_pairs`);
* the cell-paired ICWM/AWM ratio on one probe set (the stretched two_door exception):
  :func:`cell_paired_ratio`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np
from scipy import stats

from icwm_mj.evaluation.metrics import MetricInputError, RatioSummary, log_ratio_summary

GRAPH_FREE = ("awm",)
CELL_KEYS = ("env", "obs", "sigma", "arch")


@dataclass(frozen=True)
class Correlation:
    rho: float
    p_value: float
    n: int


def _spearman(x: Sequence[float], y: Sequence[float]) -> Correlation:
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return Correlation(float("nan"), float("nan"), int(x.size))
    r = stats.spearmanr(x, y)
    return Correlation(float(r.statistic), float(r.pvalue), int(x.size))


def pooled_spearman(rows: Iterable[Mapping]) -> Correlation:
    """Spearman ρ of graph error against OOD error over all rows."""
    rows = list(rows)
    return _spearman([r["graph_error"] for r in rows], [r["ood_error"] for r in rows])


def within_cell_spearman(rows: Iterable[Mapping], keys: Sequence[str] = CELL_KEYS,
                         min_n: int = 3) -> list[dict]:
    """Spearman ρ inside each cell of ``keys`` with at least ``min_n`` runs."""
    cells: dict[tuple, list[Mapping]] = {}
    for r in rows:
        cells.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for key, rs in sorted(cells.items(), key=lambda kv: tuple(map(str, kv[0]))):
        if len(rs) < min_n:
            continue
        c = _spearman([r["graph_error"] for r in rs], [r["ood_error"] for r in rs])
        if np.isfinite(c.rho):
            out.append({**dict(zip(keys, key)), "rho": c.rho, "p": c.p_value, "n": c.n})
    return out


def placebo_test(cells: Sequence[Mapping], arch_key: str = "arch") -> dict[str, float]:
    """Median within-cell ρ of the graph models and of AWM, and the two-sided Mann-Whitney p."""
    g = np.array([c["rho"] for c in cells if c[arch_key] not in GRAPH_FREE])
    a = np.array([c["rho"] for c in cells if c[arch_key] in GRAPH_FREE])
    out = {"median_rho_graph": float(np.median(g)) if g.size else float("nan"),
           "median_rho_awm": float(np.median(a)) if a.size else float("nan"),
           "n_graph_cells": int(g.size), "n_awm_cells": int(a.size), "p_mannwhitney": float("nan")}
    if g.size and a.size:
        out["p_mannwhitney"] = float(stats.mannwhitneyu(g, a, alternative="two-sided").pvalue)
    return out


def partial_spearman(x: Sequence[float], y: Sequence[float], z: Sequence[float]) -> Correlation:
    """Spearman correlation of x and y given z: Pearson correlation of the ranks' residuals after
    a linear fit on z's ranks; p from the t distribution with n - 3 degrees of freedom."""
    x, y, z = (np.asarray(v, dtype=np.float64) for v in (x, y, z))
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
    x, y, z = x[ok], y[ok], z[ok]
    n = x.size
    if n < 4 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return Correlation(float("nan"), float("nan"), int(n))
    rx, ry, rz = (stats.rankdata(v) for v in (x, y, z))
    design = np.c_[np.ones(n), rz]
    ex = rx - design @ np.linalg.lstsq(design, rx, rcond=None)[0]
    ey = ry - design @ np.linalg.lstsq(design, ry, rcond=None)[0]
    if np.allclose(ex, 0) or np.allclose(ey, 0):
        return Correlation(float("nan"), float("nan"), int(n))
    r = float(np.corrcoef(ex, ey)[0, 1])
    t = r * np.sqrt((n - 3) / max(1e-300, 1 - r * r))
    p = float(2 * stats.t.sf(abs(t), n - 3))
    return Correlation(r, p, int(n))


def sigma_conditioning(rows: Iterable[Mapping]) -> dict[str, float]:
    """σ vs graph error, σ vs OOD error, and graph error vs OOD error given σ (Spearman).

    When the graph error is constant within every σ stratum (one training dataset per σ), it is a
    function of σ and nothing is left to correlate given σ: the conditional correlation is NaN and
    ``graph_determined_by_sigma`` is 1.
    """
    rows = list(rows)
    s = [r["sigma"] for r in rows]
    g = [r["graph_error"] for r in rows]
    o = [r["ood_error"] for r in rows]
    a, b, c = _spearman(s, g), _spearman(s, o), partial_spearman(g, o, s)
    strata: dict[float, set] = {}
    for r in rows:
        strata.setdefault(float(r["sigma"]), set()).add(float(r["graph_error"]))
    determined = bool(rows) and all(len(v) == 1 for v in strata.values())
    return {"rho_sigma_graph": a.rho, "p_sigma_graph": a.p_value, "rho_sigma_ood": b.rho,
            "p_sigma_ood": b.p_value, "rho_graph_ood_given_sigma": float("nan") if determined else c.rho,
            "p_graph_ood_given_sigma": float("nan") if determined else c.p_value, "n": c.n,
            "graph_determined_by_sigma": float(determined)}


def matched_pairs(rows: Iterable[Mapping], pair_keys: Sequence[str] = ("env", "obs", "sigma", "seed", "eval_set"),
                  reference: str = "awm") -> dict[str, RatioSummary]:
    """Per architecture: the paired log-ratio summary of its OOD error over the reference's on the
    same dataset and evaluation set (median ratio < 1: receiving a graph helps)."""
    by: dict[tuple, dict[str, float]] = {}
    for r in rows:
        by.setdefault(tuple(r.get(k) for k in pair_keys), {})[str(r["arch"])] = float(r["ood_error"])
    archs = sorted({a for v in by.values() for a in v} - {reference})
    out = {}
    for arch in archs:
        pairs = [(v[arch], v[reference]) for v in by.values() if arch in v and reference in v]
        pairs = [(a, b) for a, b in pairs if a > 0 and b > 0]
        if len(pairs) >= 2:
            num, den = map(np.asarray, zip(*pairs))
            out[arch] = log_ratio_summary(num, den, n_resamples=2000)
    return out


def cell_paired_ratio(err_a: np.ndarray, err_b: np.ndarray) -> tuple[RatioSummary, float]:
    """Cell-paired median ratio a/b (bootstrap CI, Wilcoxon) and the share of cells where a < b."""
    a, b = np.asarray(err_a, dtype=np.float64), np.asarray(err_b, dtype=np.float64)
    if a.shape != b.shape:
        raise MetricInputError(f"err_b: shape {b.shape} does not match err_a {a.shape}")
    ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    return log_ratio_summary(a[ok], b[ok], n_resamples=2000), float(np.mean(a[ok] < b[ok]))


__all__ = ["CELL_KEYS", "Correlation", "GRAPH_FREE", "cell_paired_ratio", "matched_pairs", "partial_spearman",
           "placebo_test", "pooled_spearman", "sigma_conditioning", "within_cell_spearman"]
