"""Uncertainty pooling: widths, inflation vs σ, the sorted profile and the inflated share (C6)."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.evaluation.metrics import MetricInputError
from icwm_mj.evaluation.uncertainty import (
    Fit,
    inflated_share,
    inflation_vs_sigma,
    most_inflated,
    sorted_profile,
    width_table,
)

DIMS = tuple(f"d{i}" for i in range(10))


def _fit(model, sigma, factor):
    wid = np.full(10, 0.05)
    wood = wid.copy()
    wood[:3] *= factor            # three of ten axes inflate
    return Fit(model, sigma, "full", DIMS, wid, wood)


def test_inflation_share_profile_and_trend():
    fits = [_fit("icwm", s, f) for s, f in ((0.01, 3.0), (0.5, 2.0), (0.99, 1.0))] + [_fit("cvae", 0.5, 1.0)]
    assert fits[0].share_inflated() == pytest.approx(0.3) and fits[2].share_inflated() == 0.0
    assert [d for d, _ in most_inflated(fits[0], 3)] == ["d0", "d1", "d2"]
    trend = [r for r in inflation_vs_sigma(fits) if r["model"] == "icwm"]
    assert [r["sigma"] for r in trend] == [0.01, 0.5, 0.99]
    assert [r["q75"] for r in trend] == pytest.approx([0.75 * 3.0 + 0.25, 0.75 * 2.0 + 0.25, 1.0])
    prof = sorted_profile(fits)
    med = prof["icwm"]["median"]
    assert np.all(np.diff(med) <= 1e-12) and med[0] == pytest.approx(2.0) and med[-1] == pytest.approx(1.0)
    share = {r["model"]: r["median_share"] for r in inflated_share(fits)}
    assert share == {"cvae": 0.0, "icwm": pytest.approx(0.3)}
    wt = {r["model"]: r for r in width_table(fits)}
    assert wt["icwm"]["width_id"] == pytest.approx(0.05) and wt["icwm"]["width_ood"] > 0.05


def test_fit_checks_shapes():
    with pytest.raises(MetricInputError):
        Fit("icwm", 0.5, "full", DIMS, np.ones(3), np.ones(3))


def test_c6_fails_when_the_clouds_do_not_widen():
    from icwm_mj.evaluation.uncertainty import Fit, c6_test

    dims = tuple(f"d{k}" for k in range(10))
    rng = np.random.default_rng(0)
    widen = [Fit("icwm", 0.5, "full", dims, np.ones(10), 1.2 + 0.1 * rng.random(10)) for _ in range(8)]
    narrow = [Fit("awm", 0.5, "full", dims, np.ones(10), 0.6 + 0.1 * rng.random(10)) for _ in range(8)]
    spread = [Fit("ricwm", 0.5, "full", dims, np.ones(10), np.r_[np.full(5, 3.0), np.full(5, 1.1)]) for _ in range(8)]
    out = {r["model"]: r for r in c6_test(widen + narrow + spread)}
    assert out["icwm"]["verdict"] == "agree" and out["icwm"]["p_inflates"] < 0.01 and out["icwm"]["n_fits"] == 8
    assert out["awm"]["verdict"] == "disagree" and out["awm"]["median_share"] == 0.0   # no dimension inflates
    assert out["ricwm"]["verdict"] == "disagree" and out["ricwm"]["median_share"] == 0.5


def test_c6_draws_no_verdict_from_fewer_than_five_fits():
    """One fit whose every dimension inflates 3x is no finding: the share alone used to say disagree."""
    from icwm_mj.evaluation.uncertainty import MIN_FITS, Fit, c6_test, c6_verdict

    dims = tuple(f"d{k}" for k in range(4))
    for n in range(1, MIN_FITS):
        (row,) = c6_test([Fit("focus", 0.5, "full", dims, np.ones(4), np.full(4, 3.0))] * n)
        assert row["median_share"] == 1.0 and row["n_fits"] == n and row["verdict"] == "inconclusive"
    (row,) = c6_test([Fit("focus", 0.5, "full", dims, np.ones(4), np.full(4, 3.0))] * MIN_FITS)
    assert row["p_inflates"] == pytest.approx(1 / 32) and row["verdict"] == "disagree"   # share 1.0 > 0.2
    assert c6_verdict(5, 0.01, 0.99, 0.2) == "agree" and c6_verdict(5, 0.2, 0.8, 0.1) == "inconclusive"
