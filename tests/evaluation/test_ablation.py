"""Mask ablation: the seeded corruption and the paired summaries."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.evaluation.ablation import MASKS, ablation_summary, corrupt_mask, corruption_vs_sigma, open_share


def test_corrupt_mask_softens_and_flips_disjoint_seeded_sets():
    m = 0.3 + 0.01 * np.arange(40)            # 0.2 m, 1 - m and m all differ elementwise
    c = corrupt_mask(m, seed=3)
    assert np.array_equal(c, corrupt_mask(m, seed=3)) and not np.array_equal(c, corrupt_mask(m, seed=4))
    soft, flip, kept = np.isclose(c, 0.2 * m), np.isclose(c, 1 - m), np.isclose(c, m)
    assert (soft.sum(), flip.sum(), kept.sum()) == (12, 12, 16)
    assert not np.any(soft & flip) and c.min() >= 0 and c.max() <= 1
    mat = np.ones((5, 4))
    cm = corrupt_mask(mat, seed=0)
    assert cm.shape == (5, 4) and np.isclose(cm, 0.2).sum() == 6 and np.isclose(cm, 0.0).sum() == 6
    assert open_share(cm) == pytest.approx(8 / 20) and open_share(None) == 1.0


def _rows(cost=1.3, n_seeds=5, sigmas=(0.01, 0.5, 0.99), rng=None):
    rng = rng or np.random.default_rng(0)
    rows = []
    for arch in ("icwm", "ricwm"):
        for s in sigmas:
            for seed in range(n_seeds):
                for ev in ("adversarial", "random"):
                    base = rng.uniform(0.1, 1.0)
                    vals = {"ground_truth": base * 0.9, "discovered": base,
                            "corrupted": base * cost * (1 + s), "dense": base * 1.05}
                    rows += [{"env": "give_way", "obs": "full", "arch": arch, "sigma": s, "seed": seed,
                              "eval_set": ev, "mask": m, "rel_error": vals[m]} for m in MASKS]
    return rows


def test_ablation_summary_orders_masks_and_measures_the_cost():
    (g,) = ablation_summary(_rows())
    assert g.n_pairs == 30 and g.ordering_holds     # one pair per trained model: its two sets are one unit
    assert g.cost == pytest.approx(1.3 * 1.5, rel=0.01)         # median (1 + σ) over σ = 0.01, 0.5, 0.99
    assert g.cost_ci[0] <= g.cost <= g.cost_ci[1]
    assert g.p_corrupted_vs_discovered < 1e-6 and g.p_gt_vs_discovered < 1e-6 and g.gt_ratio == pytest.approx(0.9)
    assert g.added > 0 and g.row()["median_dense"] > g.row()["median_discovered"]
    curve = corruption_vs_sigma(_rows())
    assert [c["sigma"] for c in curve] == [0.01, 0.5, 0.99]
    assert [c["median_ratio"] for c in curve] == pytest.approx([1.3 * 1.01, 1.3 * 1.5, 1.3 * 1.99])


def test_no_effect_is_not_significant():
    rng = np.random.default_rng(1)
    rows = _rows(cost=1.0, sigmas=(0.0,), rng=rng)
    for r in rows:
        r["rel_error"] *= rng.uniform(0.8, 1.25)
    (g,) = ablation_summary(rows)
    assert g.p_corrupted_vs_discovered > 0.01 and 0.8 < g.cost < 1.25
