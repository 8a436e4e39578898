"""The paper's two metric toy studies as assertions, plus checks of each metric against its definition."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from icwm_mj.evaluation import (
    MetricInputError,
    benjamini_hochberg,
    bootstrap_ci,
    delta_variance,
    err_dyn,
    err_pos,
    interval_coverage,
    kde_density,
    kde_tv_distance,
    log_ratio_summary,
    median_heuristic_gamma,
    mmd2_unbiased,
    mmd_permutation_test,
    mse,
    normalized_error,
    policy_invariance_gap,
    rse,
    target_variance,
    zone_ratio_test,
)

# ---- toy study 1: validating Δ_variance (linear system s' = A s + ε, two-agent navigation) ---------
A = np.array([[0.9, 0.2, 0.0], [-0.1, 0.8, 0.3], [0.0, 0.2, 0.7]])


def _linear(n: int, rng: np.random.Generator, a: np.ndarray = A, scale: np.ndarray | None = None,
            rotate: float = 0.0):
    s = rng.normal(size=(n, 3)) * (1.0 if scale is None else scale)
    c, si = np.cos(rotate), np.sin(rotate)
    s = s @ np.array([[c, -si, 0], [si, c, 0], [0, 0, 1]]).T
    return s, s @ a.T + 0.1 * rng.normal(size=(n, 3))


def test_delta_variance_is_scale_invariant() -> None:
    s, nxt = _linear(2000, np.random.default_rng(0))
    pred = s @ A.T
    dv, dv100 = delta_variance(pred, nxt), delta_variance(100 * pred, 100 * nxt)
    np.testing.assert_allclose(dv100, dv, rtol=1e-12)          # exact up to float rounding
    np.testing.assert_allclose(mse(100 * pred, 100 * nxt), 1e4 * mse(pred, nxt), rtol=1e-12)


def test_delta_variance_three_regimes() -> None:
    """q = 0 true dynamics (< 1), q = 1 the mean predictor (exactly 1), q = 2 sign-flipped (> 1)."""
    s, nxt = _linear(2000, np.random.default_rng(1))
    true, mean = s @ A.T, np.broadcast_to(nxt.mean(axis=0), nxt.shape)
    flipped = 2 * mean - true

    def blend(q: float) -> np.ndarray:
        return (1 - q) * true + q * mean if q <= 1 else (2 - q) * mean + (q - 1) * flipped

    curve = [delta_variance(blend(q), nxt) for q in np.linspace(0, 2, 21)]
    assert curve[0] < 0.05                                      # noise 0.1² per dim over a much larger variance
    assert curve[10] == pytest.approx(1.0, abs=1e-12)
    assert curve[20] > 3.0
    assert np.all(np.diff(curve) > 0)
    np.testing.assert_allclose(target_variance(nxt), mse(mean, nxt), rtol=1e-12)


def test_delta_variance_rises_under_distribution_shift() -> None:
    rng = np.random.default_rng(2)
    s, nxt = _linear(2000, rng)
    x = np.c_[s, np.ones(len(s))]
    w = np.linalg.lstsq(x, nxt, rcond=None)[0]
    s_id, n_id = _linear(1000, rng)
    shifted_a = A + np.array([[0, 0.3, 0], [0.3, 0, 0], [0, 0, -0.4]])
    s_sh, n_sh = _linear(1000, rng, shifted_a, scale=np.array([3.0, 1.0, 2.0]), rotate=0.7)
    dv_id = delta_variance(np.c_[s_id, np.ones(1000)] @ w, n_id)
    dv_sh = delta_variance(np.c_[s_sh, np.ones(1000)] @ w, n_sh)
    assert dv_id < 0.05 and dv_sh > 5 * dv_id


def _navigation(n, rng, g1, g2, step, c):
    """Agent 1 steps toward g1; agent 2 steps toward g2 plus c times agent 1's move."""
    p1, p2 = rng.uniform(-1, 1, (n, 2)), rng.uniform(-1, 1, (n, 2))
    d1 = step * (g1 - p1) + 0.02 * rng.normal(size=(n, 2))
    d2 = step * (g2 - p2) + c * d1 + 0.02 * rng.normal(size=(n, 2))
    return np.c_[p1, p2, np.ones(n)], np.c_[p1 + d1, p2 + d2]


def test_delta_variance_on_the_adversarial_navigation_toy() -> None:
    rng = np.random.default_rng(3)
    x, y = _navigation(2000, rng, np.array([0.5, 0.5]), np.array([-0.5, 0.5]), 0.2, 0.8)
    w = np.linalg.lstsq(x, y, rcond=None)[0]
    x_id, y_id = _navigation(1000, rng, np.array([0.5, 0.5]), np.array([-0.5, 0.5]), 0.2, 0.8)
    x_adv, y_adv = _navigation(1000, rng, np.array([-0.5, -0.5]), np.array([0.5, -0.5]), 0.4, -0.8)
    assert delta_variance(x_id @ w, y_id) < 0.01                # measured 0.0024
    assert delta_variance(x_adv @ w, y_adv) > 1.0               # measured 1.10: worse than the mean


# ---- toy study 2: a zonal fault that keeps mean and variance, changes the shape ------------------
CELLS = [(i, j) for i in range(8) for j in range(8)]
ZONE = [(5, 5), (5, 6), (6, 5), (6, 6)]
CONTROL = [(1, 1), (1, 2), (2, 1), (2, 2)]          # size-matched, out of the zone
SIGMA, PULL, PRIMARY = 0.1, 0.3, np.array([4.0, 4.0])


def _zonal_world(budget: int, rng: np.random.Generator, adversarial: bool) -> dict:
    """Per cell: (secondary's next positions (budget, 2), the normal-world mean prediction (2,))."""
    out = {}
    for cell in CELLS:
        pos = np.array(cell, dtype=float) + 0.5
        mean = pos + PULL * (PRIMARY - pos)
        if adversarial and cell in ZONE:   # two-point law per axis (four lobes): same mean, same variance
            noise = SIGMA * rng.choice([-1.0, 1.0], size=(budget, 2))
        else:
            noise = SIGMA * rng.normal(size=(budget, 2))
        out[cell] = (mean + noise, mean)
    return out


def _pooled_residuals(world: dict, cells: list) -> np.ndarray:
    return np.vstack([world[c][0] - world[c][1] for c in cells])


@pytest.mark.parametrize("budget,detected", [(5, False), (10, False), (50, True), (200, True)])
def test_mmd_flags_the_zone_at_a_sufficient_budget(budget, detected) -> None:
    rng = np.random.default_rng(budget)
    normal, adversarial = _zonal_world(budget, rng, False), _zonal_world(budget, rng, True)
    p_zone = mmd_permutation_test(_pooled_residuals(normal, ZONE), _pooled_residuals(adversarial, ZONE),
                                  n_permutations=500, seed=1).p_value
    p_ctrl = mmd_permutation_test(_pooled_residuals(normal, CONTROL), _pooled_residuals(adversarial, CONTROL),
                                  n_permutations=500, seed=1).p_value
    assert (p_zone < 0.05) == detected, p_zone
    assert p_ctrl > 0.05, p_ctrl                                 # the negative control never fires


def test_delta_variance_is_blind_to_the_zonal_fault_and_kde_is_not() -> None:
    rng = np.random.default_rng(11)
    normal, adversarial = _zonal_world(200, rng, False), _zonal_world(200, rng, True)
    for cells in (ZONE, CONTROL):
        # per cell, the normal world's true mean against each world's samples, averaged over the cells
        dv = [np.mean([delta_variance(np.tile(world[c][1], (200, 1)), world[c][0]) for c in cells])
              for world in (normal, adversarial)]
        assert dv[0] == pytest.approx(1.0, abs=0.05) and dv[1] == pytest.approx(dv[0], abs=0.05), (cells, dv)
    tv_zone = kde_tv_distance(_pooled_residuals(normal, ZONE), _pooled_residuals(adversarial, ZONE), 0.05)
    tv_ctrl = kde_tv_distance(_pooled_residuals(normal, CONTROL), _pooled_residuals(adversarial, CONTROL), 0.05)
    assert tv_zone > 0.3 and tv_zone > 5 * tv_ctrl                # measured 0.36 vs 0.04


# ---- metric definitions -------------------------------------------------------------------------
def test_mse_rse_gap_definitions() -> None:
    pred, target = np.array([[1.0, 2.0], [0.0, 0.0]]), np.array([[0.0, 0.0], [0.0, 1.0]])
    assert mse(pred, target) == pytest.approx((1 + 4 + 0 + 1) / 2)
    assert rse(0.5, 2.0) == pytest.approx(-0.75)
    assert policy_invariance_gap(3.0, 1.0) == pytest.approx(2.0)
    with pytest.raises(MetricInputError, match="pred"):
        mse(pred[:1], target)
    with pytest.raises(MetricInputError, match="mse_reference"):
        rse(1.0, 0.0)
    with pytest.raises(MetricInputError, match="zero variance"):
        delta_variance(target, np.ones((3, 2)))


def test_normalized_error_per_dimension() -> None:
    pred = np.array([[1.0, 0.0, 4.0], [0.0, 0.0, 0.0]])
    target = np.zeros((2, 3))
    sigma = np.array([1.0, 1.0, 2.0])
    np.testing.assert_allclose(normalized_error(pred, target, sigma, eps=0.0), [(1 + 0 + 4) / 3, 0.0])
    assert err_dyn(pred, target, sigma, [0, 2]) == pytest.approx(((1 + 4) / 2 + 0) / 2, rel=1e-5)
    assert err_pos(pred, target, sigma, [0]) == pytest.approx(0.5, rel=1e-5)
    with pytest.raises(MetricInputError, match="dims"):
        err_pos(pred, target, sigma, [3])
    with pytest.raises(MetricInputError, match="sigma"):
        normalized_error(pred, target, sigma[:2])


def test_mmd_matches_the_u_statistic_and_the_median_heuristic() -> None:
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(30, 2)), rng.normal(0.5, 1.0, size=(40, 2))
    z = np.vstack([x, y])
    d2 = ((z[:, None] - z[None]) ** 2).sum(-1)
    gamma = 1.0 / np.median(d2[np.triu_indices(70, 1)])
    assert median_heuristic_gamma(z) == pytest.approx(gamma)
    k = np.exp(-gamma * d2)
    kxx, kyy, kxy = k[:30, :30], k[30:, 30:], k[:30, 30:]
    expected = ((kxx.sum() - np.trace(kxx)) / (30 * 29) + (kyy.sum() - np.trace(kyy)) / (40 * 39)
                - 2 * kxy.mean())
    assert mmd2_unbiased(x, y) == pytest.approx(expected, rel=1e-10)
    test = mmd_permutation_test(x, y, n_permutations=200, seed=0)
    assert test.mmd2 == pytest.approx(expected, rel=1e-10) and 1 / 201 <= test.p_value <= 1
    same = mmd_permutation_test(x, rng.normal(size=(40, 2)), n_permutations=200, seed=0)
    assert same.p_value > 0.05


def test_kde_density_integrates_to_one_and_tv_bounds() -> None:
    rng = np.random.default_rng(5)
    x = rng.normal(size=(300, 2))
    axes = [np.linspace(-6, 6, 121)] * 2
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 2)
    assert kde_density(x, grid, 0.3).sum() * 0.1 ** 2 == pytest.approx(1.0, abs=1e-3)
    assert kde_tv_distance(x, x, 0.3, axes) == pytest.approx(0.0, abs=1e-12)
    far = kde_tv_distance(x, x + 20.0, 0.3, n_points=200)
    assert far == pytest.approx(1.0, abs=0.02)


def test_benjamini_hochberg_matches_the_step_up_rule() -> None:
    p = np.array([0.001, 0.008, 0.039, 0.041, 0.042, 0.06, 0.074, 0.205, 0.212, 0.216])
    reject, adjusted = benjamini_hochberg(p, 0.05)
    # largest k with p_(k) <= k q / m: k = 2 (0.008 <= 0.01; 0.039 > 0.015, ..., 0.042 > 0.025)
    assert reject.tolist() == [True, True] + [False] * 8
    np.testing.assert_allclose(adjusted[:2], [0.01, 0.04])
    with pytest.raises(MetricInputError, match="p_values"):
        benjamini_hochberg(np.array([0.5, 1.5]))


def test_summaries_use_scipy() -> None:
    rng = np.random.default_rng(6)
    v = rng.normal(2.0, 1.0, size=200)
    lo, hi = bootstrap_ci(v, np.mean, n_resamples=2000, seed=0)
    assert lo < 2.0 < hi and hi - lo < 0.4
    src = rng.uniform(0.5, 1.5, size=40)
    summary = log_ratio_summary(3.0 * src * np.exp(0.1 * rng.normal(size=40)), src, n_resamples=1000)
    assert summary.median_ratio == pytest.approx(3.0, rel=0.1)
    assert summary.ci_low < summary.median_ratio < summary.ci_high
    assert summary.wilcoxon_p < 1e-6 and summary.n == 40
    inside, outside = rng.exponential(2.0, 60), rng.exponential(1.0, 60)
    zone = zone_ratio_test(inside, outside)
    assert zone.ratio == pytest.approx(inside.mean() / outside.mean())
    assert zone.p_value == stats.mannwhitneyu(inside, outside, alternative="greater").pvalue < 0.05


def test_interval_coverage_of_exact_quantiles() -> None:
    rng = np.random.default_rng(7)
    draws = rng.normal(size=(2000, 500, 1))
    target = rng.normal(size=(500, 1))
    assert interval_coverage(draws, target, 0.9)[0] == pytest.approx(0.9, abs=0.04)
    assert interval_coverage(draws, target + 10.0, 0.9)[0] == 0.0


def test_errors_skip_the_missing_sentinel_and_entries_entering_view():
    from icwm_mj.evaluation.metrics import delta_variance, mse, observed, target_variance

    M = -99.0
    states = np.array([[0.0, 1.0], [0.0, M], [0.0, 1.0], [0.0, 2.0]])
    target = np.array([[0.1, 1.0], [0.2, 1.5], [0.3, M], [0.4, 2.0]])     # row 1: enters view; row 2: leaves
    pred = states.copy()                                                   # persistence
    ok = observed(pred, target, M, states)
    assert ok.tolist() == [[True, True], [True, False], [True, False], [True, True]]
    # column 0 over 4 rows: (0.01 + 0.04 + 0.09 + 0.16) / 4; column 1 over rows 0 and 3: 0
    assert np.isclose(mse(pred, target, M, states), 0.075)
    assert mse(pred, target) > 1000                                        # the sentinel counted as a value
    assert np.isclose(target_variance(target, M), np.var([0.1, 0.2, 0.3, 0.4]) + np.var([1.0, 1.5, 2.0]))
    assert np.isclose(delta_variance(pred, target, M), mse(pred, target, M) / target_variance(target, M))


def test_nearest_training_distance_is_the_exact_nearest_neighbour() -> None:
    from scipy.spatial import cKDTree

    from icwm_mj.evaluation.metrics import nearest_training_distance

    rng = np.random.default_rng(0)
    train, points = rng.normal(size=(3000, 18)), rng.normal(size=(500, 18)) * 3.0
    points[:5] = train[:5] + 1e-6                                   # near-duplicates: tiny distances exact too
    d = nearest_training_distance(train, points)
    ref = np.sqrt(((points[:, None, :] - train[None, :, :]) ** 2).sum(-1)).min(axis=1)
    assert d.shape == (500,) and np.allclose(d, ref, rtol=1e-10, atol=1e-12)
    assert np.allclose(d, cKDTree(train).query(points)[0], rtol=1e-10, atol=1e-12)
    assert np.allclose(d[:5], 1e-6 * np.sqrt(18), rtol=1e-6)
    assert nearest_training_distance(train, points[:0]).shape == (0,)
    with pytest.raises(Exception, match="train/points"):
        nearest_training_distance(train, points[:, :3])


def test_hidden_entries_leave_the_normalized_error_and_delta_variance():
    """Row 0 is seen everywhere; in row 1 the target hides dim 1 (-99), in row 2 the current state
    hides dim 0 (the variable enters view), in row 3 everything is hidden. A -99 counted as a value
    would give errors near 1e4; over the observed entries they are the plain squared errors."""
    from icwm_mj.evaluation.metrics import delta_variance, normalized_error

    m = -99.0
    target = np.array([[1.0, 2.0], [1.0, m], [3.0, 2.0], [m, m]])
    pred = np.array([[2.0, 2.0], [1.0, 5.0], [0.0, 4.0], [1.0, 1.0]])
    states = np.array([[0.0, 0.0], [0.0, 0.0], [m, 0.0], [m, m]])
    err = normalized_error(pred, target, np.ones(2), eps=0.0, missing=m, states=states)
    assert err[:3].tolist() == [0.5, 0.0, 4.0] and np.isnan(err[3])
    assert normalized_error(pred, target, np.ones(2), eps=0.0)[1] == pytest.approx(104.0 ** 2 / 2)
    # dim 0 over rows 0 and 1 (row 2's state hides it): (1 + 0) / 2; dim 1 over rows 0 and 2: (0 + 4) / 2
    var = np.var([1.0, 1.0, 3.0]) + np.var([2.0, 2.0])
    assert delta_variance(pred, target, m, states) == pytest.approx((0.5 + 2.0) / var)
