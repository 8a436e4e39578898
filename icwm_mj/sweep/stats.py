"""The statistics the report uses to test the paper's claims (scipy.stats underneath).

* :func:`stratified_spearman` — Spearman's ρ of x and y *within* groups (each group ranked on its
  own), pooled as the n-weighted mean of the per-group ρ, with a permutation p-value that shuffles
  y within each group (so the between-group differences the paper calls Simpson's paradox never
  enter). This is the paper's "within-cell Spearman".
* :func:`verdict` — agree / disagree / inconclusive from a sign expectation and a p-value.
* :func:`dataset_units` — one unit per (training dataset, model): the claims' independent unit. The K
  members of one ensemble share their dataset, so they are averaged, never counted as K points.
* :func:`paired_wilcoxon` — a paired log-ratio test over datasets (e.g. ICWM vs AWM on each dataset).
* :func:`common_cause` — claim C5's before / after conditioning on σ, per model, on dataset units.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class StratifiedSpearman:
    """Pooled within-group Spearman: ``rho`` (n-weighted mean), two-sided permutation ``p``,
    ``n`` points used, ``groups`` with ≥ 3 points and variation in both x and y, and per-group ρ."""

    rho: float
    p: float
    n: int
    groups: int
    per_group: dict


def _rho(x: np.ndarray, y: np.ndarray) -> float:
    rx, ry = stats.rankdata(x), stats.rankdata(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    den = np.sqrt((rx ** 2).sum() * (ry ** 2).sum())
    return float((rx * ry).sum() / den) if den > 0 else float("nan")


def stratified_spearman(x: Sequence[float], y: Sequence[float], groups: Sequence, *, n_permutations: int = 2000,
                        seed: int = 0) -> StratifiedSpearman:
    """Within-group Spearman of ``x`` and ``y`` pooled over ``groups`` (see the module docstring)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    idx: dict = defaultdict(list)
    for i in np.flatnonzero(ok):
        idx[groups[i]].append(i)
    blocks = {g: np.asarray(v) for g, v in idx.items()
              if len(v) >= 3 and np.ptp(x[v]) > 0 and np.ptp(y[v]) > 0}
    if not blocks:
        return StratifiedSpearman(float("nan"), float("nan"), 0, 0, {})
    per = {g: _rho(x[b], y[b]) for g, b in blocks.items()}
    w = {g: len(b) for g, b in blocks.items()}
    n = sum(w.values())
    obs = sum(w[g] * per[g] for g in blocks) / n
    rng = np.random.default_rng(seed)
    null = np.zeros(n_permutations)
    for g, b in blocks.items():          # vectorized over permutations: ranks of y shuffled in the group
        rx = stats.rankdata(x[b])
        rx = rx - rx.mean()
        ry = stats.rankdata(y[b])
        ry = ry - ry.mean()
        den = np.sqrt((rx ** 2).sum() * (ry ** 2).sum())
        perm = rng.permuted(np.tile(ry, (n_permutations, 1)), axis=1)
        null += w[g] * (perm @ rx) / den
    null /= n
    exceed = int((np.abs(null) >= abs(obs) - 1e-12).sum())
    return StratifiedSpearman(float(obs), (1 + exceed) / (1 + n_permutations), int(n), len(blocks),
                              {str(g): float(r) for g, r in per.items()})


def verdict(effect: float, p: float, expect_sign: int, alpha: float = 0.05) -> str:
    """``agree`` if the effect has the expected sign and p < alpha, ``disagree`` if the opposite
    sign is significant, else ``inconclusive`` (also when the test could not run)."""
    if not np.isfinite(effect) or not np.isfinite(p):
        return "inconclusive"
    if p < alpha and np.sign(effect) == expect_sign:
        return "agree"
    if p < alpha and np.sign(effect) == -expect_sign:
        return "disagree"
    return "inconclusive"


UNIT_KEYS = ("obs", "regime", "agents", "sigma", "replicate", "model", "dataset")


def dataset_units(r, *, eval_set: str, metric: str = "delta_variance") -> list[dict]:
    """One dict per (training dataset, model) on ``eval_set``: ``value`` (the metric averaged over the
    ensemble's members), ``ratio`` (MSE / persistence MSE, members averaged), ``linear_ratio`` (the linear
    fit's), ``graph_error``, ``members`` and the keys of :data:`UNIT_KEYS`. ``r`` is a
    :class:`icwm_mj.sweep.results.Results`."""
    rows = r.where(row_kind="model", eval_set=eval_set)
    rows = rows.mask(rows["member"] >= 0)
    acc: dict[tuple, dict] = {}
    for i in range(len(rows)):
        key = tuple(rows[k][i] for k in UNIT_KEYS)
        u = acc.setdefault(key, {**dict(zip(UNIT_KEYS, key)), "eval_set": eval_set, "_v": [], "_r": [], "_l": [],
                                 "graph_error": float(rows["graph_error"][i])})
        m = rows["metric"][i]
        if m == metric:
            u["_v"].append(rows["value"][i])
        elif m == "persistence_ratio":
            u["_r"].append(rows["value"][i])
            u["_l"].append(rows["linear"][i])
    out = []
    for u in acc.values():
        v, ra, li = (np.asarray(u.pop(k), float) for k in ("_v", "_r", "_l"))
        if not v.size:
            continue
        u.update(value=float(np.mean(v)), members=int(v.size),
                 ratio=float(np.mean(ra)) if ra.size else float("nan"),
                 linear_ratio=float(np.mean(li)) if li.size else float("nan"))
        out.append(u)
    return out


@dataclass(frozen=True)
class PairedTest:
    """Paired comparison over datasets: median ratio a / b, two-sided Wilcoxon signed-rank p on
    log(a / b), n pairs (NaN p when fewer than 5 pairs or every pair equal)."""

    ratio: float
    p: float
    n: int
    identical: bool


def paired_wilcoxon(a: Sequence[float], b: Sequence[float]) -> PairedTest:
    """:class:`PairedTest` of positive paired values ``a`` and ``b`` (one pair per dataset)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    d = np.log(a[ok] / b[ok])
    if not d.size:
        return PairedTest(float("nan"), float("nan"), 0, False)
    identical = bool(np.allclose(d, 0.0, atol=1e-12))
    p = float(stats.wilcoxon(d).pvalue) if d.size >= 5 and not identical else float("nan")
    return PairedTest(float(np.exp(np.median(d))), p, int(d.size), identical)


def common_cause(r, *, eval_set: str = "adversarial", metric: str = "delta_variance") -> list[dict]:
    """Per model, then ``all``: Spearman(graph error of the training dataset, the model's error), one unit
    per dataset (σ > 0), within (obs, regime, agents, model) cells pooling σ (``before``) and within
    (obs, regime, agents, model, σ) cells, i.e. across replicates only (``after``); ``units`` are the
    :func:`dataset_units` each row used."""
    units = [u for u in dataset_units(r, eval_set=eval_set, metric=metric)
             if np.isfinite(u["graph_error"]) and np.isfinite(u["value"]) and u["sigma"] > 0]
    out = []
    for model in sorted({u["model"] for u in units}) + (["all"] if units else []):
        g = units if model == "all" else [u for u in units if u["model"] == model]
        x, y = [u["graph_error"] for u in g], [u["value"] for u in g]
        cell = [(u["obs"], u["regime"], u["agents"], u["model"]) for u in g]
        out.append({"model": model, "units": g, "before": stratified_spearman(x, y, cell),
                    "after": stratified_spearman(x, y, [c + (u["sigma"],) for c, u in zip(cell, g)])})
    return out
