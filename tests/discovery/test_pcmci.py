"""PCMCI+ against tigramite 5.2 on seeded VAR processes, and against a d-separation oracle."""

import numpy as np
import pytest
from tigramite.independence_tests.oracle_conditional_independence import OracleCI

from icwm_mj.discovery import (
    ConstantColumnError,
    DiscoveryInputError,
    InsufficientSamplesError,
    ci_tests,
    lagged_pc,
    pcmciplus,
)
from icwm_mj.discovery.ci_tests import CITest, SampleSet

from ._helpers import assert_same_result, run_tigramite, var_process


def ours(data, **kw):
    return pcmciplus(data, progress=False, **kw)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n_vars", [3, 6])
@pytest.mark.parametrize("tau_max", [1, 2])
@pytest.mark.parametrize("ci_test", ["parcorr", "robust_parcorr"])
def test_matches_tigramite_small(seed, n_vars, tau_max, ci_test):
    data = var_process(n_vars, 600, seed, tau=tau_max)
    ref = run_tigramite(data, ci_test, tau_max=tau_max, pc_alpha=0.1)
    res = ours(data, tau_max=tau_max, pc_alpha=0.1, ci_test=ci_test)
    assert_same_result(res, ref)


@pytest.mark.parametrize("ci_test", ["parcorr", "robust_parcorr"])
def test_matches_tigramite_n12(ci_test):
    data = var_process(12, 2000, 7)
    ref = run_tigramite(data, ci_test, tau_max=1, pc_alpha=0.1)
    res = ours(data, ci_test=ci_test)
    assert_same_result(res, ref)
    assert res["n_samples"] == 2000 - 2
    # the case exercises every phase: contemporaneous links and collider tests
    assert (res["graph"][:, :, 0] != "").sum() > 0


@pytest.mark.parametrize("ci_test", ["parcorr", "robust_parcorr"])
@pytest.mark.parametrize("pattern", ["scattered", "blocks"])
def test_matches_tigramite_missing_values(ci_test, pattern):
    data = var_process(6, 1500, 3)
    rng = np.random.default_rng(11)
    if pattern == "scattered":
        data[rng.uniform(size=data.shape) < 0.01] = -99.0
    else:
        data[300:330, 2] = -99.0
        data[900:1000, [0, 4]] = -99.0
    ref = run_tigramite(data, ci_test, missing_flag=-99.0, tau_max=1, pc_alpha=0.1)
    res = ours(data, ci_test=ci_test, missing_flag=-99.0)
    assert_same_result(res, ref)


@pytest.mark.parametrize("ci_test", ["parcorr", "robust_parcorr"])
@pytest.mark.parametrize("tau_max", [1, 2])
def test_matches_tigramite_multiple_episodes(ci_test, tau_max):
    lengths = np.random.default_rng(0).integers(3, 120, 15)
    episodes = [var_process(5, int(n), s) for s, n in enumerate(lengths)]
    ref = run_tigramite(episodes, ci_test, tau_max=tau_max, pc_alpha=0.1)
    res = ours(episodes, ci_test=ci_test, tau_max=tau_max)
    assert_same_result(res, ref)
    assert res["n_samples"] == sum(max(int(n) - 2 * tau_max, 0) for n in lengths)


@pytest.mark.parametrize("ci_test", ["parcorr", "robust_parcorr"])
def test_missing_at_random_matches_tigramite_without_a_build_per_pattern(ci_test, monkeypatch):
    """1%, 5% and 20% of the values missing at random (sensor drop-outs): every test has its
    own sample set, yet ours equals tigramite's graph, p- and val-matrices, and preparing the
    sets costs no full-design build per validity pattern. Cost unit: (sample, node) values read
    to build moments (``ci_cost['cells_read']``); one full-design pass reads n x k of them (n
    samples, k = 6 variables x 3 lags = 18 nodes), and the per-pattern builds we had read one
    pass per sample set (about 130 passes here). Now ParCorr does one pooled Gram build (the only
    full build, ``full_builds == 1``) and downdates each set from it by its dropped rows (or sums
    its kept rows when it drops most): under 12 passes in all, while the patterns grow from ~30
    to ~800. RobustParCorr's scores depend on the kept rows, so each set is ranked anew, but on
    the nodes of its tests only (no full build; under a third of a pass per set)."""
    base = var_process(6, 1000, 7)
    patterns = []
    for share in (0.01, 0.05, 0.2):
        data = base.copy()
        data[np.random.default_rng(3).uniform(size=data.shape) < share] = -99.0
        ref = run_tigramite(data, ci_test, missing_flag=-99.0, tau_max=1, pc_alpha=0.1)
        res = ours(data, ci_test=ci_test, missing_flag=-99.0)
        assert_same_result(res, ref)
        cost = res["ci_cost"]
        patterns.append(cost["patterns"])
        one_pass = res["n_samples"] * 18
        assert cost["sample_sets"] > 100, cost
        if ci_test == "parcorr":
            assert cost["full_builds"] == 1, cost
            assert cost["cells_read"] < 12 * one_pass, cost
        else:
            assert cost["full_builds"] == 0, cost
            assert cost["cells_read"] < cost["sample_sets"] * one_pass / 3, cost
        if share == 0.01:
            # few patterns: sets named by the patterns they keep; forcing sets named by their
            # node sets (what many patterns get) gives the same result
            monkeypatch.setattr(ci_tests, "_PATTERN_KEYS_MAX", 0)
            assert_same_result(ours(data, ci_test=ci_test, missing_flag=-99.0), ref)
            monkeypatch.undo()
    assert patterns[0] < 64 < patterns[1] and patterns[2] > 20 * patterns[0], patterns


def test_matches_tigramite_episodes_with_missing_values():
    episodes = [var_process(5, 150, s) for s in range(8)]
    episodes[2][7, 1] = -99.0
    episodes[5][10:25, 3] = -99.0
    ref = run_tigramite(episodes, "parcorr", missing_flag=-99.0, tau_max=1, pc_alpha=0.1)
    assert_same_result(ours(episodes, missing_flag=-99.0), ref)


def test_episodes_pool_without_crossing_boundaries():
    """A 3-D array, a list of episodes, and one series with the joins masked agree."""
    episodes = [var_process(4, 200, s) for s in range(5)]
    as_list = ours(episodes, pc_alpha=0.05)
    as_array = ours(np.stack(episodes), pc_alpha=0.05)
    assert_same_result(as_array, as_list, tol=1e-12)
    concatenated = ours(np.concatenate(episodes), pc_alpha=0.05)
    assert concatenated["n_samples"] == as_list["n_samples"] + 4 * 2


@pytest.mark.parametrize("tau_max", [1, 2])
def test_gsquared_matches_tigramite(tau_max):
    data = (var_process(4, 3000, 3, tau=tau_max) > 0).astype(float)
    ref = run_tigramite(data, "gsquared", tau_max=tau_max, pc_alpha=0.1)
    assert_same_result(ours(data, ci_test="gsquared", tau_max=tau_max), ref)


def test_gsquared_three_levels_with_missing_values():
    data = np.digitize(var_process(3, 2500, 4), [-0.7, 0.7]).astype(float)
    data[100:140, 1] = -99.0
    ref = run_tigramite(data, "gsquared", missing_flag=-99.0, tau_max=1, pc_alpha=0.1)
    assert_same_result(ours(data, ci_test="gsquared", missing_flag=-99.0), ref)


@pytest.mark.parametrize("options", [
    dict(contemp_collider_rule="conservative"),
    dict(contemp_collider_rule="none", conflict_resolution=False),
    dict(reset_lagged_links=True),
    dict(max_conds_py=1, max_conds_px=1),
    dict(max_combinations=3, max_conds_dim=2),
    dict(tau_min=1, tau_max=2),
])
def test_options_match_tigramite(options):
    data = var_process(6, 800, 5)
    kw = dict(tau_max=1, pc_alpha=0.1) | options
    assert_same_result(ours(data, **kw), run_tigramite(data, "parcorr", **kw))


def test_link_assumptions_match_tigramite():
    data = var_process(4, 800, 6)
    la = {j: {(i, -1): "-?>" for i in range(4)} for j in range(4)}
    la[0][(1, 0)] = "-->"   # forced contemporaneous link 1 -> 0
    la[2][(3, -1)] = "-->"  # forced lagged link
    la[3][(2, 0)] = "o?o"
    res = ours(data, link_assumptions=la)
    assert_same_result(res, run_tigramite(data, "parcorr", tau_max=1, pc_alpha=0.1,
                                          link_assumptions=la))
    assert res["graph"][1, 0, 0] == "-->" and res["graph"][0, 1, 0] == "<--"
    assert res["graph"][3, 2, 1] == "-->"


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("tau_max", [1, 2])
@pytest.mark.parametrize("ci_test", ["parcorr", "robust_parcorr"])
def test_matches_tigramite_large(seed, tau_max, ci_test):
    data = var_process(12, 20000, 100 + seed, tau=tau_max)
    if seed == 1:
        data[5000:5100, 3] = -99.0
    res = ours(data, ci_test=ci_test, tau_max=tau_max, missing_flag=-99.0)
    try:
        ref = run_tigramite(data, ci_test, missing_flag=-99.0, tau_max=tau_max, pc_alpha=0.1)
    except np.linalg.LinAlgError as err:  # seen: robust, tau 2, seed 0 ("Incompatible dimensions")
        pytest.skip(f"tigramite itself fails on this case: {err}")
    assert_same_result(res, ref)


# --- oracle: with perfect CI answers PCMCI+ recovers the true graph ---------------------------

# x0(t-1) -> x0, x0(t-1) -> x1, x1 -> x2 (contemporaneous), x3(t-1) -> x3, x1 -> x4 <- x3
# (contemporaneous collider), x2(t-1) -> x3
LINKS = {
    0: [(0, -1)],
    1: [(0, -1), (1, -1)],
    2: [(1, 0), (2, -1)],
    3: [(3, -1), (2, -1)],
    4: [(1, 0), (3, 0)],
}


def _oracle_class(links):
    class Oracle(CITest):
        """Answers CI queries by d-separation in the true time-series graph."""

        name = "oracle"

        def __init__(self, samples):
            super().__init__(samples)
            self.oracle = OracleCI(links=links)

        def _build(self, rows):
            return SampleSet(rows.size, np.zeros(self.samples.n_nodes, bool), None, None, None)

        def _compute(self, sset, tests):
            n = self.samples.n_vars
            node = lambda c: (c % n, -(c // n))  # noqa: E731
            return [self.oracle.run_test([node(x)], [node(y)], [node(c) for c in z])
                    for x, y, z in tests]

    return Oracle


@pytest.mark.parametrize("own_past", [False, True])
def test_oracle_recovers_true_graph(own_past):
    data = np.random.default_rng(0).normal(size=(60, 5))
    res = ours(data, ci_test=_oracle_class(LINKS), pc_alpha=0.5, own_past=own_past)
    expected = np.full((5, 5, 2), "", dtype="<U3")
    for j, parents in LINKS.items():
        for i, tau in parents:
            expected[i, j, -tau] = "-->"
            if tau == 0:
                expected[j, i, 0] = "<--"
    np.testing.assert_array_equal(res["graph"], expected)
    assert res["ambiguous_triples"] == []


def test_oracle_leaves_markov_equivalent_edge_unoriented():
    # x0 -> x1 contemporaneous, nothing lagged: the direction is not identifiable ...
    links = {0: [], 1: [(0, 0)], 2: [(2, -1)]}
    res = ours(np.random.default_rng(1).normal(size=(40, 3)), ci_test=_oracle_class(links),
               pc_alpha=0.5)
    assert res["graph"][0, 1, 0] == "o-o" and res["graph"][1, 0, 0] == "o-o"
    assert res["graph"][2, 2, 1] == "-->" and (res["graph"] != "").sum() == 3
    # ... but with autocorrelation in x0, x0(t-1) -> x0(t) o-o x1(t) is oriented by rule R1
    links = {0: [(0, -1)], 1: [(0, 0)]}
    res = ours(np.random.default_rng(1).normal(size=(40, 2)), ci_test=_oracle_class(links),
               pc_alpha=0.5)
    assert res["graph"][0, 1, 0] == "-->" and res["graph"][1, 0, 0] == "<--"


def test_lagged_pc_oracle_and_tigramite():
    res = lagged_pc(np.random.default_rng(0).normal(size=(60, 5)),
                    ci_test=_oracle_class(LINKS), pc_alpha=0.5, progress=False)
    assert res["graph"][1, 4, 0] == "-->" and res["graph"][3, 4, 0] == "-->"
    data = var_process(5, 700, 8)
    assert_same_result(lagged_pc(data, pc_alpha=0.05, progress=False),
                       run_tigramite(data, "parcorr", method="pcalg", tau_max=1, pc_alpha=0.05))


# --- determinism and errors -------------------------------------------------------------------

def test_deterministic_and_reports_tests():
    data = var_process(5, 500, 9)
    a, b = ours(data), ours(data)
    assert_same_result(a, b, tol=0.0)
    assert a["n_tests"] > 0 and a["var_names"] == ["X0", "X1", "X2", "X3", "X4"]


def test_errors_are_clear():
    data = var_process(3, 200, 0)
    with pytest.raises(DiscoveryInputError, match="NaN"):
        bad = data.copy()
        bad[5, 1] = np.nan
        ours(bad)
    with pytest.raises(ConstantColumnError, match="'b'"):
        bad = data.copy()
        bad[:, 1] = 3.0
        ours(bad, var_names=["a", "b", "c"])
    with pytest.raises(DiscoveryInputError, match="var_names"):
        ours(data, var_names=["a", "b"])
    with pytest.raises(DiscoveryInputError, match="episode 0 has 3"):
        ours([data, data[:, :2]])
    with pytest.raises(InsufficientSamplesError):
        ours(data[:5], tau_max=2)
    with pytest.raises(InsufficientSamplesError, match="samples"):
        ours(var_process(8, 12, 1), tau_max=1, pc_alpha=0.9)
    with pytest.raises(ValueError, match="ci_test"):
        ours(data, ci_test="cmiknn")
    with pytest.raises(ValueError, match="pc_alpha"):
        ours(data, pc_alpha=[0.1, 0.2])
    with pytest.raises(DiscoveryInputError, match="link_assumptions"):
        ours(data, link_assumptions={0: {}})


@pytest.mark.parametrize("seed", [0, 1])
def test_lagged_parents_are_tigramites_pc1_parents_strongest_first(seed):
    """The ``lagged_parents`` result key: PC1's parents of every variable, in tigramite's order."""
    import copy

    from tigramite import data_processing as pp
    from tigramite.independence_tests.parcorr import ParCorr
    from tigramite.pcmci import PCMCI

    data = var_process(5, 600, seed, tau=2)
    res = ours(data, tau_max=2, pc_alpha=0.1)
    ref = PCMCI(pp.DataFrame(copy.deepcopy(data)), ParCorr()).run_pc_stable(tau_min=1, tau_max=2, pc_alpha=0.1,
                                                                             max_combinations=1)
    assert res["lagged_parents"] == {j: list(ref[j]) for j in range(5)}
    assert any(res["lagged_parents"].values())
    assert all(tau < 0 for parents in res["lagged_parents"].values() for _, tau in parents)


def test_own_past_when_determined_finds_a_rate_that_its_parents_fix():
    """w is a yaw rate, exact in its parents (w_t = 0.75 w_{t-1} + 0.75 u_{t-1}, observed with 1%
    noise), and the heading h integrates it. With X's parents among the MCI conditions, w_{t-1} is
    a function of them and w -> h shows only through the noise (two_door's missed vyaw -> yaw);
    keeping only X's own past there finds it, and leaves the links both find where they were."""
    rng = np.random.default_rng(0)
    episodes = []
    for _ in range(20):
        u, w, h = rng.uniform(-1, 1, 500), np.zeros(500), np.zeros(500)
        for t in range(1, 500):
            w[t] = 0.75 * w[t - 1] + 0.75 * u[t - 1]
            h[t] = h[t - 1] + 0.05 * w[t - 1] + 0.05 * rng.standard_normal()
        episodes.append(np.column_stack([h, w + 0.01 * w.std() * rng.standard_normal(500), u]))
    kw = dict(tau_min=1, tau_max=1, pc_alpha=0.1, ci_test="parcorr", max_conds_py=3, max_conds_px=None,
              max_conds_dim=3, var_names=["h", "w", "u"], progress=False)
    plain, rule = pcmciplus(episodes, **kw), pcmciplus(episodes, px_own_past_when_determined=1e-3, **kw)
    assert plain["graph"][1, 0, 1] == "" and plain["p_matrix"][1, 0, 1] > 0.5
    assert rule["graph"][1, 0, 1] == "-->" and rule["p_matrix"][1, 0, 1] < 1e-100
    assert abs(plain["val_matrix"][1, 0, 1]) < 0.01 < 0.3 < rule["val_matrix"][1, 0, 1]
    for i, j in [(0, 0), (2, 1)]:      # h -> h and u -> w: X not determined, same test
        assert rule["graph"][i, j, 1] == plain["graph"][i, j, 1] == "-->"
        assert rule["p_matrix"][i, j, 1] == plain["p_matrix"][i, j, 1]
    with pytest.raises(ValueError, match="px_own_past_when_determined"):
        pcmciplus(episodes, px_own_past_when_determined=1.0, **kw)


def test_own_past_finds_a_small_input_into_an_integrator():
    """x integrates v and takes a small direct push from u (as a position does within a physics
    step): u_{t-1} -> x_t is plain in the partial correlation given x_{t-1}, invisible in the
    unconditional test PC1 starts with, so tigramite's PC1 drops it and ``own_past`` keeps it."""
    rng = np.random.default_rng(0)
    episodes = []
    for _ in range(20):
        u, x, v = rng.uniform(-1, 1, 500), np.zeros(500), np.zeros(500)
        x[0] = rng.uniform(-2, 2)
        for t in range(1, 500):
            v[t] = 0.5 * v[t - 1] + 0.1 * u[t - 1] + 0.01 * rng.standard_normal()
            x[t] = x[t - 1] + 0.05 * v[t - 1] + 0.002 * u[t - 1] + 1e-4 * rng.standard_normal()
        episodes.append(np.column_stack([x, v, u]))
    kw = dict(tau_min=1, tau_max=1, pc_alpha=0.1, ci_test="parcorr", max_conds_py=3, max_conds_px=0,
              max_conds_dim=3, var_names=["x", "v", "u"], progress=False)
    plain, own = pcmciplus(episodes, **kw), pcmciplus(episodes, own_past=True, **kw)
    assert plain["p_matrix"][2, 0, 1] > 0.1 and abs(plain["val_matrix"][2, 0, 1]) < 0.05
    assert own["p_matrix"][2, 0, 1] == 0.0 and own["val_matrix"][2, 0, 1] > 0.99
    assert own["graph"][2, 0, 1] == "-->" and plain["graph"][2, 0, 1] == ""
    # the links both find are the same, with the same MCI p-values
    both = (plain["graph"][:, :, 1] == "-->") & (own["graph"][:, :, 1] == "-->")
    assert both[0, 0] and both[1, 1] and both[2, 1]
    assert np.allclose(plain["p_matrix"][:, :, 1][both], own["p_matrix"][:, :, 1][both], atol=1e-12)
