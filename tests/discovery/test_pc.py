"""PC-stable on i.i.d. samples against tigramite's run_pcalg_non_timeseries_data."""

import numpy as np
import pytest

from icwm_mj.discovery import pc_stable

from ._helpers import assert_same_result, run_tigramite


def linear_sem(n_vars: int, n_samples: int, seed: int) -> np.ndarray:
    """Random linear-Gaussian DAG in the variable order (edge prob 0.3), (T, N)."""
    rng = np.random.default_rng(seed)
    weights = np.tril(rng.uniform(0.4, 0.9, (n_vars, n_vars)) * rng.choice([-1, 1], (n_vars,
                      n_vars)) * (rng.uniform(size=(n_vars, n_vars)) < 0.3), k=-1)
    x = np.zeros((n_samples, n_vars))
    noise = rng.normal(size=(n_samples, n_vars))
    for j in range(n_vars):
        x[:, j] = x @ weights[j] + noise[:, j]
    return x


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("ci_test", ["parcorr", "robust_parcorr"])
def test_pc_stable_matches_tigramite(seed, ci_test):
    data = linear_sem(7, 1500, seed)
    ref = run_tigramite(data, ci_test, method="pcalg_iid", pc_alpha=0.05)
    res = pc_stable(data, alpha=0.05, ci_test=ci_test, progress=False)
    assert_same_result(res, ref)
    assert res["graph"].shape == (7, 7, 1)


def test_pc_stable_max_cond_dim_and_episodes():
    data = linear_sem(6, 1200, 3)
    ref = run_tigramite(data, "parcorr", method="pcalg_iid", pc_alpha=0.1, max_conds_dim=1)
    assert_same_result(pc_stable(data, alpha=0.1, max_cond_dim=1, progress=False), ref)
    # i.i.d. rows: splitting into blocks changes nothing (tau_max = 0 loses no samples)
    whole = pc_stable(data, alpha=0.1, progress=False)
    blocks = pc_stable([data[:500], data[500:]], alpha=0.1, progress=False)
    assert_same_result(blocks, whole, tol=1e-12)
    assert blocks["n_samples"] == 1200


def test_pc_stable_recovers_collider():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 5000))
    c = a + b + rng.normal(size=5000)
    res = pc_stable(np.column_stack([a, b, c]), alpha=0.01, var_names=["a", "b", "c"],
                    progress=False)
    g = res["graph"][:, :, 0]
    assert g[0, 2] == "-->" and g[1, 2] == "-->" and g[0, 1] == ""
    assert res["var_names"] == ["a", "b", "c"]
