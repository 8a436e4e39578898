"""Structure vs error: pooled and within-cell correlations, the placebo, conditioning on σ."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.evaluation.structure import (
    cell_paired_ratio,
    matched_pairs,
    partial_spearman,
    placebo_test,
    pooled_spearman,
    sigma_conditioning,
    within_cell_spearman,
)


def _confounded(n=300, seed=0):
    """σ drives both the graph error and the OOD error; no direct graph -> error link."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(n):
        s = rng.choice([0.01, 0.25, 0.5, 0.75, 0.99])
        arch = ["awm", "icwm", "ricwm"][k % 3]
        rows.append({"env": "give_way", "obs": "full", "sigma": s, "arch": arch, "seed": k // 3,
                     "eval_set": "adversarial", "graph_error": 1 - s + 0.1 * rng.normal(),
                     "ood_error": np.exp(-s + 0.1 * rng.normal())})
    return rows


def test_pooled_correlation_vanishes_given_sigma():
    rows = _confounded()
    pooled = pooled_spearman(rows)
    assert pooled.rho > 0.6 and pooled.p_value < 1e-10
    c = sigma_conditioning(rows)
    assert c["rho_sigma_graph"] < -0.8 and c["rho_sigma_ood"] < -0.8
    assert abs(c["rho_graph_ood_given_sigma"]) < 0.15


def test_partial_spearman_keeps_a_direct_effect():
    rng = np.random.default_rng(3)
    z = rng.normal(size=400)
    x = z + rng.normal(size=400)
    y = x + 0.5 * z + 0.3 * rng.normal(size=400)
    r = partial_spearman(x, y, z)
    assert r.rho > 0.6 and r.p_value < 1e-10


def test_within_cell_and_placebo():
    rows = _confounded(n=900)
    cells = within_cell_spearman(rows)
    assert cells and all(c["n"] >= 3 for c in cells)
    assert abs(np.median([c["rho"] for c in cells])) < 0.3     # σ fixed inside a cell: no link left
    p = placebo_test(cells)
    assert p["n_awm_cells"] == 5 and p["n_graph_cells"] == 10 and p["p_mannwhitney"] > 0.01


def test_matched_pairs_and_cell_paired_ratio():
    rows = []
    for seed in range(20):
        base = 1 + seed
        rows += [{"env": "e", "obs": "full", "sigma": 0.5, "seed": seed, "eval_set": "adversarial", "arch": "awm",
                  "ood_error": base},
                 {"env": "e", "obs": "full", "sigma": 0.5, "seed": seed, "eval_set": "adversarial", "arch": "icwm",
                  "ood_error": 0.5 * base * (1 + 0.01 * np.sin(seed))}]
    mp = matched_pairs(rows)
    assert set(mp) == {"icwm"} and mp["icwm"].median_ratio == pytest.approx(0.5, rel=0.01) and mp["icwm"].n == 20
    a = np.linspace(1, 2, 30)
    summ, share = cell_paired_ratio(0.8 * a * np.exp(0.01 * np.sin(np.arange(30) * 1.3)), a)
    assert summ.median_ratio == pytest.approx(0.8, rel=0.02) and share == 1.0 and summ.wilcoxon_p < 1e-5
