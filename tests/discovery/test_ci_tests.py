"""Single CI tests against tigramite's run_test, hand-checked statistics and edge cases."""

import numpy as np
import pytest
from scipy import stats
from tigramite import data_processing as pp

from icwm_mj.discovery.ci_tests import GSquared, ParCorr, RobustParCorr
from icwm_mj.discovery.data import InsufficientSamplesError, LaggedSamples

from ._helpers import TIGRAMITE_TESTS, var_process

CLASSES = {"parcorr": ParCorr, "robust_parcorr": RobustParCorr, "gsquared": GSquared}


def _samples(data, tau_max, missing_flag=None):
    episodes = data if isinstance(data, list) else [data]
    names = [f"X{i}" for i in range(episodes[0].shape[1])]
    return LaggedSamples([np.array(e, dtype=float) for e in episodes], tau_max, missing_flag,
                         names)


def _tigramite(data, name, missing_flag=None):
    test = TIGRAMITE_TESTS[name]()
    test.set_dataframe(pp.DataFrame(np.array(data), missing_flag=missing_flag))
    return test


QUERIES = [  # (X, Y, Z) in tigramite's node notation
    ((0, -1), (1, 0), []),
    ((0, -1), (1, 0), [(1, -1)]),
    ((2, 0), (1, 0), [(0, -1), (1, -2), (2, -1)]),
    ((3, -2), (0, 0), [(3, -1), (1, 0), (2, -2), (0, -1)]),
]


@pytest.mark.parametrize("name", ["parcorr", "robust_parcorr", "gsquared"])
@pytest.mark.parametrize("missing", [False, True])
def test_single_tests_match_tigramite(name, missing):
    data = var_process(4, 1500, 2)
    if name == "gsquared":
        data = np.digitize(data, [-0.5, 0.5]).astype(float)
    if missing:
        rng = np.random.default_rng(0)
        data[rng.uniform(size=data.shape) < 0.03] = -99.0
    flag = -99.0 if missing else None
    ours = CLASSES[name](_samples(data, tau_max=1, missing_flag=flag))
    ref = _tigramite(data, name, flag)
    col = lambda node: -node[1] * 4 + node[0]  # noqa: E731
    for x, y, z in QUERIES:
        val, pval = ours.run(col(x), col(y), [col(n) for n in z])
        rval, rp = ref.run_test([x], [y], z, tau_max=1)
        assert abs(val - rval) < 1e-10 and abs(pval - rp) < 1e-10, (x, y, z)


def test_parcorr_hand_checked():
    """val equals the residual correlation; p is the two-sided t test with n - 2 - |Z| dof."""
    rng = np.random.default_rng(3)
    z = rng.normal(size=500)
    x = z + rng.normal(size=500)
    y = 0.5 * z + 0.3 * x + rng.normal(size=500)
    ours = ParCorr(_samples(np.column_stack([x, y, z]), tau_max=0))
    val, pval = ours.run(0, 1, [2])
    zc = np.column_stack([z - z.mean()])
    rx = x - zc @ np.linalg.lstsq(zc, x - x.mean(), rcond=None)[0] - x.mean()
    ry = y - zc @ np.linalg.lstsq(zc, y - y.mean(), rcond=None)[0] - y.mean()
    r = np.corrcoef(rx, ry)[0, 1]
    t = r * np.sqrt(497 / (1 - r * r))
    assert val == pytest.approx(r, abs=1e-12)
    assert pval == pytest.approx(2 * stats.t.sf(abs(t), 497), abs=1e-12)


def test_cache_ignores_order_and_swap():
    data = var_process(4, 400, 1)
    ours = ParCorr(_samples(data, tau_max=1))
    first = ours.run(0, 5, [1, 2, 3])
    assert ours.run(5, 0, [3, 1, 2, 1, 0]) == first  # repeats and X inside Z are dropped
    assert ours.n_computed == 1


def test_constant_node_on_the_sample_set_is_independent():
    """A node constant on a test's samples gives val = 0, p = 1 (tigramite), and a constant
    condition is dropped (one more degree of freedom)."""
    data = var_process(3, 300, 4)
    data[:150, 2] = 1.5      # x2 is constant wherever x0 is observed
    data[150:, 0] = -99.0
    samples = _samples(data, tau_max=0, missing_flag=-99.0)
    ours = ParCorr(samples)
    assert ours.run(2, 1, []) != (0.0, 1.0)          # all 300 samples: x2 varies
    assert ours.run(0, 2, []) == (0.0, 1.0)          # 150 samples: x2 constant
    ref = _tigramite(data, "parcorr", -99.0)
    assert ours.run(0, 1, [2]) == pytest.approx(ref.run_test([(0, 0)], [(1, 0)], [(2, 0)]),
                                               abs=1e-12)
    assert ours.run(0, 1, [2]) == pytest.approx(ours.run(0, 1, []), abs=1e-12)


@pytest.mark.parametrize("missing", [False, True])
def test_ranks_break_ties_like_tigramite(missing):
    """Normal scores use rank / n with ties given the largest rank (tigramite's np.interp over
    the sorted values): the ranks of every node on every sample set equal
    rankdata(method="max"), across episodes, lags and missing values, and tests on heavily
    tied data match tigramite's."""
    rng = np.random.default_rng(5)
    data = rng.integers(0, 4, (900, 3)).astype(float)
    data[:, 1] += 0.5 * data[:, 0]
    if missing:
        data[rng.uniform(size=data.shape) < 0.05] = -99.0
    flag = -99.0 if missing else None
    samples = _samples([data[:300], data[300:650], data[650:]], tau_max=1, missing_flag=flag)
    ours = RobustParCorr(samples)
    checked = 0
    for nodes in ([0, 3], [1, 4, 5], list(range(samples.n_nodes))):
        rows = samples.rows_for_key(samples.valid_key(nodes))
        ranks, const = ours._ranks(rows)
        for col in nodes:
            x = samples.column(col, rows)
            assert ranks[col].tolist() == stats.rankdata(x, method="max").astype(int).tolist()
            assert not const[col]
            checked += 1
    assert checked == 2 + 3 + samples.n_nodes
    one = RobustParCorr(_samples(data, tau_max=1, missing_flag=flag))
    ref = _tigramite(data, "robust_parcorr", flag)
    for x, y, z in ((0, 4, []), (0, 4, [3]), (1, 5, [3, 4])):
        rx, ry = ((-(n // 3), n % 3) for n in (x, y))
        val, pval = one.run(x, y, z)
        rval, rp = ref.run_test([(rx[1], rx[0])], [(ry[1], ry[0])],
                                [((c % 3), -(c // 3)) for c in z], tau_max=1)
        assert abs(val - rval) < 1e-10 and abs(pval - rp) < 1e-10, (x, y, z)


def test_gsquared_hand_checked():
    """2x2 table [[30, 10], [10, 30]]: G = 2 sum O log(O/E) with E = 20, dof 1."""
    x = np.array([0] * 40 + [1] * 40, dtype=float)
    y = np.array([0] * 30 + [1] * 10 + [0] * 10 + [1] * 30, dtype=float)
    ours = GSquared(_samples(np.column_stack([x, y]), tau_max=0))
    g, p = ours.run(0, 1, [])
    expected = 2 * (2 * 30 * np.log(30 / 20) + 2 * 10 * np.log(10 / 20))
    assert g == pytest.approx(expected, rel=1e-12)
    assert p == pytest.approx(stats.chi2.sf(expected, 1), rel=1e-12)


def test_too_few_samples_raise():
    ours = ParCorr(_samples(var_process(6, 6, 0), tau_max=0))
    with pytest.raises(InsufficientSamplesError, match="6 samples"):
        ours.run(0, 1, [2, 3, 4, 5])


def test_deterministic_relation_counts_as_independent():
    """pos(t) = pos(t-1) + vel(t) exactly: given both, pos(t) carries nothing more, so the
    test returns val 0, p 1 (tigramite's value here is floating-point noise)."""
    rng = np.random.default_rng(0)
    vel = rng.normal(size=400)
    pos = np.cumsum(vel)
    other = rng.normal(size=400)
    ours = ParCorr(_samples(np.column_stack([pos, vel, other]), tau_max=1))
    n = 3  # node (var, lag) -> lag * 3 + var
    val, pval = ours.run(0, 2, [n + 0, 1])          # pos(t) _|_ other(t) | pos(t-1), vel(t)
    assert (val, pval) == (0.0, 1.0)
    val, pval = ours.run(0, 2, [n + 0])             # not deterministic without vel(t)
    assert 0.0 < pval < 1.0 and val != 0.0


@pytest.mark.parametrize("missing", [False, True])
def test_residual_fraction_is_one_minus_r_squared(missing):
    """1 − R² of a node on others, as an OLS fit on the samples all of them have: x0 = 2 x1 − x2
    plus noise of variance 0.01 against Var(x0) = 5.01 gives 0.002; an independent x3 gives ~1."""
    rng = np.random.default_rng(0)
    x1, x2, x3 = rng.standard_normal((3, 4000))
    x0 = 2 * x1 - x2 + 0.1 * rng.standard_normal(4000)
    data = np.column_stack([x0, x1, x2, x3])
    if missing:
        data[rng.uniform(size=data.shape) < 0.05] = -99.0
    smp = _samples(data, 0, -99.0 if missing else None)
    keep = ~(data[:, :3] == -99.0).any(axis=1)
    a, y = np.column_stack([np.ones(keep.sum()), data[keep, 1:3]]), data[keep, 0]
    resid = y - a @ np.linalg.lstsq(a, y, rcond=None)[0]
    ols = resid.var() / y.var()
    for cls in (ParCorr, RobustParCorr):
        frac = cls(smp).residual_fraction(0, [1, 2])
        assert frac < 0.01
        if cls is ParCorr:
            assert frac == pytest.approx(ols, rel=1e-9)
        assert cls(smp).residual_fraction(3, [1, 2]) > 0.99
        assert cls(smp).residual_fraction(0, []) == 1.0
    with pytest.raises(NotImplementedError, match="gsquared: no residual_fraction"):
        GSquared(_samples(np.round(data), 0)).residual_fraction(0, [1])
