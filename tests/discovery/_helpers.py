"""Seeded data generators and tigramite runners shared by the discovery tests."""

from __future__ import annotations

import copy

import numpy as np
from tigramite import data_processing as pp
from tigramite.independence_tests.gsquared import Gsquared
from tigramite.independence_tests.parcorr import ParCorr
from tigramite.independence_tests.robust_parcorr import RobustParCorr
from tigramite.pcmci import PCMCI

TIGRAMITE_TESTS = {"parcorr": ParCorr, "robust_parcorr": RobustParCorr, "gsquared": Gsquared}


def var_process(n_vars: int, n_steps: int, seed: int, tau: int = 1,
                contemp: bool = True) -> np.ndarray:
    """Stable random VAR(tau) with self-links, 1.5 N cross links at random lags and (if
    ``contemp``) a few contemporaneous links i -> j with i < j; Gaussian noise; (T, N)."""
    rng = np.random.default_rng(seed)
    coef = np.zeros((tau, n_vars, n_vars))
    coef[0] = np.diag(rng.uniform(0.3, 0.6, n_vars))
    for _ in range(int(1.5 * n_vars)):
        lag = rng.integers(tau)
        i, j = rng.choice(n_vars, 2, replace=False)
        coef[lag, j, i] = rng.choice([-1, 1]) * rng.uniform(0.2, 0.5)
    radius = np.abs(np.linalg.eigvals(coef.sum(axis=0))).max()
    if radius > 0.8:
        coef *= 0.8 / radius
    cont = np.zeros((n_vars, n_vars))
    if contemp:
        for _ in range(max(1, n_vars // 3)):
            i, j = np.sort(rng.choice(n_vars, 2, replace=False))
            cont[j, i] = rng.choice([-1, 1]) * rng.uniform(0.3, 0.6)
    mix = np.linalg.inv(np.eye(n_vars) - cont)  # x = cont x + lagged + noise
    burn = 100
    x = np.zeros((n_steps + burn, n_vars))
    noise = rng.normal(size=(n_steps + burn, n_vars))
    for t in range(tau, n_steps + burn):
        lagged = sum(coef[k] @ x[t - 1 - k] for k in range(tau))
        x[t] = mix @ (lagged + noise[t])
    return x[burn:]


def run_tigramite(data, ci_test="parcorr", missing_flag=None, method="pcmciplus", **kwargs):
    """tigramite's result on a deep copy of ``data`` (tigramite may write NaN into it)."""
    data = copy.deepcopy(data)
    if isinstance(data, list):
        frame = pp.DataFrame({m: ep for m, ep in enumerate(data)}, analysis_mode="multiple",
                             missing_flag=missing_flag)
    else:
        frame = pp.DataFrame(data, missing_flag=missing_flag)
    pcmci = PCMCI(frame, TIGRAMITE_TESTS[ci_test]())
    if method == "pcmciplus":
        return pcmci.run_pcmciplus(**kwargs)
    if method == "pcalg":
        return pcmci.run_pcalg(**kwargs)
    return pcmci.run_pcalg_non_timeseries_data(**kwargs)


def assert_same_result(ours: dict, ref: dict, tol: float = 1e-8) -> None:
    """Identical graphs; p and val within ``tol``; same sepsets and ambiguous triples."""
    np.testing.assert_array_equal(ours["graph"], ref["graph"])
    np.testing.assert_allclose(ours["p_matrix"], ref["p_matrix"], rtol=0, atol=tol)
    np.testing.assert_allclose(ours["val_matrix"], ref["val_matrix"], rtol=0, atol=tol)
    assert sorted(ours["ambiguous_triples"]) == sorted(ref["ambiguous_triples"])
    assert {k: sorted(v) for k, v in ours["sepsets"].items()} == \
        {k: sorted(v) for k, v in ref["sepsets"].items()}
