"""Evaluation metrics of the paper (Appendix "Evaluation Metrics", "World-Model Spatial Error Density").

Point-prediction errors (arrays ``pred``/``target`` of shape ``(n, d)``):

* :func:`mse` — Σ over dims, mean over transitions.
* :func:`delta_variance` — MSE / σ²_D (= 1 - R²): 1 for the mean predictor, > 1 worse than it.
* :func:`rse` — (MSE_model - MSE_{σ=0.5}) / MSE_{σ=0.5}; negative = better than the σ=0.5 model.
* :func:`policy_invariance_gap` — Δ_inv = MSE_OOD - MSE_exp.
* :func:`normalized_error`, :func:`err_dyn`, :func:`err_pos` — the per-dimension standardized
  squared residual err of Eq. (err-dyn), averaged over the dynamic / position dimensions.

Distributional checks: :func:`mmd2_unbiased` and :func:`mmd_permutation_test` (RBF kernel
exp(-γ‖u-v‖²), γ⁻¹ = median pairwise squared distance of the pooled sample), :func:`kde_tv_distance`
(fixed-bandwidth isotropic Gaussian KDE, total variation on a grid), :func:`interval_coverage`.

Multiple testing and summaries (scipy.stats underneath): :func:`benjamini_hochberg`,
:func:`bootstrap_ci`, :func:`log_ratio_summary` (median ratio, bootstrap CI, Wilcoxon),
:func:`zone_ratio_test` (in/out ratio, one-sided Mann–Whitney).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy import stats
from scipy.spatial.distance import cdist, pdist


class MetricInputError(ValueError):
    """Metric inputs with mismatched shapes or invalid values; names the argument."""


def _pair(pred: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(pred, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    if t.ndim == 1:
        t = t[:, None]
    if p.ndim == 1:
        p = p[:, None]
    if t.ndim != 2 or t.shape[0] == 0:
        raise MetricInputError(f"target: expected a non-empty (n, d) array, got shape {t.shape}")
    if p.shape != t.shape:
        raise MetricInputError(f"pred: shape {p.shape} does not match target {t.shape}")
    return p, t


def observed(pred: np.ndarray, target: np.ndarray, missing: float | None,
             states: np.ndarray | None = None) -> np.ndarray:
    """(n, d) bool: entries where neither ``pred`` nor ``target`` (nor, when given, the current
    ``states``) holds the ``missing`` sentinel (all True when ``missing`` is None). With ``states``,
    a variable that enters view at t+1 is left out for every predictor alike: no model can know
    where a hidden agent appears, and persistence would predict the sentinel there."""
    p, t = _pair(pred, target)
    if missing is None:
        return np.ones(t.shape, bool)
    ok = (p != missing) & (t != missing)
    if states is not None:
        ok &= _pair(states, target)[0] != missing
    return ok


def mse(pred: np.ndarray, target: np.ndarray, missing: float | None = None,
        states: np.ndarray | None = None) -> float:
    """Mean over transitions of the squared L2 error: (1/N) Σ_k Σ_d (ŝ_kd - s_kd)². Shapes ``(n, d)``.

    With ``missing`` (the MISSING sentinel of a hidden variable), each dimension's mean runs over the
    rows where it is observed in both (and in ``states``, see :func:`observed`): a -99 counted as a
    value would dominate the error (two_door's partial persistence MSE was 1,413 from the ≈ 2% of rows
    where an agent enters or leaves view)."""
    p, t = _pair(pred, target)
    if missing is None:
        return float(((p - t) ** 2).sum(axis=1).mean())
    ok = observed(p, t, missing, states)
    sq = np.where(ok, (p - t) ** 2, 0.0).sum(axis=0)
    cnt = ok.sum(axis=0)
    return float(np.sum(sq[cnt > 0] / cnt[cnt > 0]))


def target_variance(target: np.ndarray, missing: float | None = None) -> float:
    """σ²_D = (1/N) Σ_k Σ_d (s_kd - s̄_d)²: the MSE of the input-agnostic mean predictor (with
    ``missing``: per dimension over its observed rows)."""
    _, t = _pair(target, target)
    if missing is None:
        return float(((t - t.mean(axis=0)) ** 2).sum(axis=1).mean())
    total = 0.0
    for d in range(t.shape[1]):
        v = t[t[:, d] != missing, d]
        total += float(v.var()) if v.size else 0.0
    return total


def delta_variance(pred: np.ndarray, target: np.ndarray, missing: float | None = None,
                   states: np.ndarray | None = None) -> float:
    """Δ_variance = MSE / σ²_D (equivalently 1 - R²); scale-free, 1 = the mean predictor. With
    ``missing`` (and ``states``), over the observed entries as :func:`mse` counts them."""
    var = target_variance(target, missing)
    if var <= 0.0:
        raise MetricInputError("target: has zero variance, Δ_variance is undefined")
    return mse(pred, target, missing, states) / var


def nearest_training_distance(train: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(n_points,) Euclidean distance from each row of ``points`` to its nearest row of ``train``,
    both ``(n, d)`` and in the same (standardized) units: how far an evaluation state lies outside
    what the model was trained on.

    An exact brute-force search in BLAS-sized blocks (scikit-learn's): on states of 16-20
    dimensions a k-d tree prunes little, least for the far-off adversarial states: it took 3-9x
    longer on real two_door / navigation sets (most of a baseline cell's time), 8-26x on Gaussian
    ones (``benchmarks/coverage.py``). The neighbour is found so, its distance recomputed
    from the difference (exact for near-duplicates too)."""
    from sklearn.neighbors import NearestNeighbors

    tr, pt = np.asarray(train, np.float64), np.asarray(points, np.float64)
    if tr.ndim != 2 or pt.ndim != 2 or tr.shape[1] != pt.shape[1] or not len(tr):
        raise MetricInputError(f"train/points: need (n, d) arrays with one d, got {tr.shape} and {pt.shape}")
    if not len(pt):
        return np.zeros(0)
    idx = NearestNeighbors(n_neighbors=1, algorithm="brute").fit(tr).kneighbors(pt, return_distance=False)[:, 0]
    diff = pt - tr[idx]          # the distance again from the difference: |a|² + |b|² - 2ab loses tiny ones
    return np.sqrt(np.einsum("ij,ij->i", diff, diff))


def rse(mse_model: float, mse_reference: float) -> float:
    """RSE = (MSE_model - MSE_ref) / MSE_ref, MSE_ref from the σ = 0.5 model; < 0 means better."""
    if not mse_reference > 0.0:
        raise MetricInputError(f"mse_reference: must be > 0, got {mse_reference}")
    return (float(mse_model) - float(mse_reference)) / float(mse_reference)


def policy_invariance_gap(mse_ood: float, mse_expert: float) -> float:
    """Δ_inv = MSE_OOD - MSE_exp: the error added by leaving the expert's policy; 0 = invariant."""
    return float(mse_ood) - float(mse_expert)


def normalized_error(pred: np.ndarray, target: np.ndarray, sigma: np.ndarray,
                     dims: Sequence[int] | None = None, eps: float = 1e-6, missing: float | None = None,
                     states: np.ndarray | None = None) -> np.ndarray:
    """Per-transition err = (1/|D|) Σ_{d∈D} ((ŝ_d - s_d) / (σ_d + ε))², shape ``(n,)``.

    Args:
        pred, target: ``(n, d)``.
        sigma: ``(d,)`` marginal std of each dimension (e.g. of the training targets).
        dims: the dimension indices D (e.g. ``schema.indices(tag="position")``); None = all.
        missing, states: with ``missing`` (the MISSING sentinel), the mean runs over the dims of D
            observed in the row (:func:`observed`, with the current ``states`` when given); NaN for
            a row with none observed.
    """
    p, t = _pair(pred, target)
    sigma = np.asarray(sigma, dtype=np.float64)
    if sigma.shape != (t.shape[1],) or np.any(sigma < 0):
        raise MetricInputError(f"sigma: expected a non-negative ({t.shape[1]},) array, got {sigma.shape}")
    idx = np.arange(t.shape[1]) if dims is None else np.asarray(list(dims), dtype=np.int64)
    if idx.size == 0 or idx.min() < 0 or idx.max() >= t.shape[1]:
        raise MetricInputError(f"dims: need indices in [0, {t.shape[1]}), got {list(idx)}")
    z = (p[:, idx] - t[:, idx]) / (sigma[idx] + eps)
    if missing is None:
        return (z ** 2).mean(axis=1)
    ok = observed(p, t, missing, states)[:, idx]
    cnt = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, np.where(ok, z ** 2, 0.0).sum(axis=1) / np.maximum(cnt, 1), np.nan)


def err_dyn(pred: np.ndarray, target: np.ndarray, sigma: np.ndarray, dynamic_dims: Sequence[int]) -> float:
    """err̄_dyn: mean normalized error over the dynamic (position and velocity) dimensions."""
    return float(normalized_error(pred, target, sigma, dynamic_dims).mean())


def err_pos(pred: np.ndarray, target: np.ndarray, sigma: np.ndarray, position_dims: Sequence[int]) -> float:
    """err̄_pos: the same statistic restricted to the moving agent's position dimensions."""
    return float(normalized_error(pred, target, sigma, position_dims).mean())


# ---- kernel two-sample test ---------------------------------------------------------------------
def _samples(name: str, x: np.ndarray) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] < 2 or not np.all(np.isfinite(a)):
        raise MetricInputError(f"{name}: expected >= 2 finite samples of shape (m, d), got {a.shape}")
    return a


def median_heuristic_gamma(z: np.ndarray) -> float:
    """γ = 1 / median pairwise squared distance of ``z (N, d)`` (1.0 if all points coincide)."""
    med = float(np.median(pdist(_samples("z", z), "sqeuclidean")))
    return 1.0 / med if med > 0 else 1.0


def _mmd2_from_kernel(k0: np.ndarray, a: np.ndarray, m: int, n: int) -> np.ndarray:
    """Unbiased MMD² for indicator rows ``a (P, N)`` of X over a zero-diagonal pooled kernel ``k0``."""
    b = 1.0 - a
    ka = a @ k0
    s_xx = (ka * a).sum(axis=1)
    s_xy = (ka * b).sum(axis=1)
    s_yy = ((b @ k0) * b).sum(axis=1)
    return s_xx / (m * (m - 1)) + s_yy / (n * (n - 1)) - 2.0 * s_xy / (m * n)


def mmd2_unbiased(x: np.ndarray, y: np.ndarray, gamma: float | None = None) -> float:
    """Unbiased U-statistic MMD²(X, Y) with the RBF kernel exp(-γ‖u - v‖²).

    ``x (m, d)``, ``y (n, d)``; ``gamma`` None = median heuristic on the pooled sample.
    """
    x, y = _samples("x", x), _samples("y", y)
    z = np.vstack([x, y])
    g = median_heuristic_gamma(z) if gamma is None else float(gamma)
    k0 = np.exp(-g * cdist(z, z, "sqeuclidean"))
    np.fill_diagonal(k0, 0.0)
    a = np.r_[np.ones(len(x)), np.zeros(len(y))][None]
    return float(_mmd2_from_kernel(k0, a, len(x), len(y))[0])


@dataclass(frozen=True)
class MMDTest:
    """Result of :func:`mmd_permutation_test`."""

    mmd2: float
    p_value: float
    gamma: float
    n_permutations: int


def mmd_permutation_test(x: np.ndarray, y: np.ndarray, n_permutations: int = 1000,
                         gamma: float | None = None, seed: int = 0) -> MMDTest:
    """MMD² with a permutation p-value, p = (1 + #{perm ≥ observed}) / (1 + P).

    The kernel bandwidth is fixed once on the pooled sample (median heuristic unless ``gamma``)
    and the pooled kernel matrix is reused by every permutation.
    """
    if n_permutations < 1:
        raise MetricInputError(f"n_permutations: must be >= 1, got {n_permutations}")
    x, y = _samples("x", x), _samples("y", y)
    m, n = len(x), len(y)
    z = np.vstack([x, y])
    g = median_heuristic_gamma(z) if gamma is None else float(gamma)
    k0 = np.exp(-g * cdist(z, z, "sqeuclidean"))
    np.fill_diagonal(k0, 0.0)
    observed = float(_mmd2_from_kernel(k0, np.r_[np.ones(m), np.zeros(n)][None], m, n)[0])
    rng = np.random.default_rng(seed)
    exceed = 0
    for start in range(0, n_permutations, 256):
        p = min(256, n_permutations - start)
        order = rng.permuted(np.tile(np.arange(m + n), (p, 1)), axis=1)
        a = (order < m).astype(np.float64)
        exceed += int((_mmd2_from_kernel(k0, a, m, n) >= observed).sum())
    return MMDTest(observed, (1 + exceed) / (1 + n_permutations), g, n_permutations)


# ---- kernel density total variation -------------------------------------------------------------
def kde_density(samples: np.ndarray, points: np.ndarray, bandwidth: float) -> np.ndarray:
    """Fixed-bandwidth isotropic Gaussian KDE of ``samples (n, d)`` at ``points (g, d)`` -> ``(g,)``."""
    s = _samples("samples", samples)
    q = np.asarray(points, dtype=np.float64).reshape(-1, s.shape[1])
    if not bandwidth > 0:
        raise MetricInputError(f"bandwidth: must be > 0, got {bandwidth}")
    d = s.shape[1]
    kern = np.exp(-cdist(q, s, "sqeuclidean") / (2.0 * bandwidth ** 2))
    return kern.mean(axis=1) / (2.0 * np.pi * bandwidth ** 2) ** (d / 2.0)


def kde_tv_distance(x: np.ndarray, y: np.ndarray, bandwidth: float,
                    axes: Sequence[np.ndarray] | None = None, n_points: int = 64) -> float:
    """TV(p̂_x, p̂_y) = ½ Σ_{z∈G} |p̂_x(z) - p̂_y(z)| Δz on a regular grid G.

    Args:
        x, y: ``(m, d)`` and ``(n, d)`` samples.
        bandwidth: the fixed KDE bandwidth h (fixed for comparability across locations).
        axes: one evenly spaced 1-D grid per dimension; None = ``n_points`` points per dimension
            spanning the pooled range ± 4h.
    """
    x, y = _samples("x", x), _samples("y", y)
    if x.shape[1] != y.shape[1]:
        raise MetricInputError(f"y: has {y.shape[1]} dims, x has {x.shape[1]}")
    if axes is None:
        z = np.vstack([x, y])
        axes = [np.linspace(lo - 4 * bandwidth, hi + 4 * bandwidth, n_points)
                for lo, hi in zip(z.min(axis=0), z.max(axis=0))]
    axes = [np.asarray(a, dtype=np.float64) for a in axes]
    if len(axes) != x.shape[1] or any(a.ndim != 1 or a.size < 2 for a in axes):
        raise MetricInputError(f"axes: need {x.shape[1]} 1-D grids of >= 2 points")
    cell = float(np.prod([a[1] - a[0] for a in axes]))
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))
    return 0.5 * float(np.abs(kde_density(x, grid, bandwidth) - kde_density(y, grid, bandwidth)).sum() * cell)


def interval_coverage(samples: np.ndarray, target: np.ndarray, level: float = 0.9) -> np.ndarray:
    """Per-dimension share of targets inside the central ``level`` interval of the draws.

    ``samples (n_draws, n, d)``, ``target (n, d)`` -> ``(d,)``.
    """
    s = np.asarray(samples, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    if s.ndim != 3 or s.shape[1:] != t.shape:
        raise MetricInputError(f"samples: expected (n_draws, {t.shape}), got {s.shape}")
    if not 0.0 < level < 1.0:
        raise MetricInputError(f"level: must be in (0, 1), got {level}")
    lo, hi = np.quantile(s, [(1 - level) / 2, (1 + level) / 2], axis=0)
    return ((t >= lo) & (t <= hi)).mean(axis=0)


# ---- multiple testing and summaries (scipy.stats) -----------------------------------------------
def benjamini_hochberg(p_values: np.ndarray, q: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """BH-FDR: (reject ``(m,)`` bool at level ``q``, BH-adjusted p-values ``(m,)``)."""
    p = np.asarray(p_values, dtype=np.float64)
    if p.ndim != 1 or p.size == 0 or np.any((p < 0) | (p > 1)) or np.any(~np.isfinite(p)):
        raise MetricInputError("p_values: expected a non-empty 1-D array of values in [0, 1]")
    adjusted = stats.false_discovery_control(p, method="bh")
    return adjusted <= q, adjusted


def bootstrap_ci(values: np.ndarray, statistic: Callable[[np.ndarray], float] = np.median,
                 confidence: float = 0.95, n_resamples: int = 4000, seed: int = 0) -> tuple[float, float]:
    """BCa bootstrap CI of ``statistic`` (called with an ``axis`` argument) over ``values (n,)``
    (scipy.stats.bootstrap)."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or v.size < 2:
        raise MetricInputError(f"values: expected >= 2 values in a 1-D array, got shape {v.shape}")
    res = stats.bootstrap((v,), lambda a, axis: statistic(a, axis=axis), confidence_level=confidence,
                          n_resamples=n_resamples, method="BCa", rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


@dataclass(frozen=True)
class RatioSummary:
    """Paired ratios num/den: median ratio, bootstrap CI of it, two-sided Wilcoxon p on the log ratios."""

    median_ratio: float
    ci_low: float
    ci_high: float
    wilcoxon_p: float
    n: int


def log_ratio_summary(numerator: np.ndarray, denominator: np.ndarray, n_resamples: int = 4000,
                      seed: int = 0) -> RatioSummary:
    """Summarize paired positive errors (e.g. err_shifted vs err_source, the shift ratio ρ)."""
    a = np.asarray(numerator, dtype=np.float64)
    b = np.asarray(denominator, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or a.size < 2:
        raise MetricInputError(f"numerator/denominator: need paired 1-D arrays, got {a.shape} and {b.shape}")
    if np.any(a <= 0) or np.any(b <= 0):
        raise MetricInputError("numerator/denominator: ratios need positive values")
    logr = np.log(a / b)
    lo, hi = bootstrap_ci(logr, np.median, n_resamples=n_resamples, seed=seed)
    p = float(stats.wilcoxon(logr).pvalue) if np.any(logr != 0) else 1.0
    return RatioSummary(float(np.exp(np.median(logr))), float(np.exp(lo)), float(np.exp(hi)), p, a.size)


@dataclass(frozen=True)
class ZoneTest:
    """In-zone vs out-of-zone errors: ratio of means r_z and the one-sided Mann–Whitney p (in > out)."""

    ratio: float
    p_value: float


def zone_ratio_test(in_zone: np.ndarray, out_zone: np.ndarray) -> ZoneTest:
    """r_z = mean(in) / mean(out) with scipy's one-sided Mann–Whitney U test that in-zone errors are higher."""
    a = np.asarray(in_zone, dtype=np.float64)
    b = np.asarray(out_zone, dtype=np.float64)
    if a.ndim != 1 or b.ndim != 1 or a.size == 0 or b.size == 0:
        raise MetricInputError("in_zone/out_zone: need non-empty 1-D arrays")
    if b.mean() <= 0:
        raise MetricInputError("out_zone: mean error must be > 0 for a ratio")
    return ZoneTest(float(a.mean() / b.mean()), float(stats.mannwhitneyu(a, b, alternative="greater").pvalue))
