"""Spine and cloud: calibration on known heteroscedastic noise, summaries, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.evaluation import interval_coverage
from icwm_mj.models import (
    CVAE,
    ICWM,
    FlowConfig,
    ModelConfig,
    NotFittedError,
    SpineCloud,
    TrainConfig,
    Transitions,
    cloud_widths,
    summarize_uncertainty,
)


def heteroscedastic(n: int, rng: np.random.Generator, lo: float = -1.0, hi: float = 1.0):
    """x' = 0.8 x + 0.5 u + (0.05 + 0.25|x|) ξ, y' = sin 2y + (0.1 + 0.1 [u > 0]) ξ; returns data, noise std."""
    s = rng.uniform(lo, hi, size=(n, 2))
    a = rng.uniform(-1, 1, size=(n, 1))
    mean = np.c_[0.8 * s[:, 0] + 0.5 * a[:, 0], np.sin(2 * s[:, 1])]
    std = np.c_[0.05 + 0.25 * np.abs(s[:, 0]), 0.1 + 0.1 * (a[:, 0] > 0)]
    data = Transitions(s, a, mean + std * rng.normal(size=(n, 2)), np.arange(n) // 50, ("agent0.x", "agent0.y"),
                       ("agent0.u",))
    return data, std


@pytest.fixture(scope="module")
def cloud_and_data():
    rng = np.random.default_rng(0)
    (train, _), (val, _), (test, std) = (heteroscedastic(4000, rng), heteroscedastic(1000, rng),
                                         heteroscedastic(300, rng))
    spine = ICWM(train=TrainConfig(epochs=30, batch_size=256, progress=False)).fit(train, val, np.ones(3))
    cloud = SpineCloud(spine, FlowConfig(transforms=2, hidden_features=(32, 32)),
                       TrainConfig(epochs=30, patience=5, batch_size=256, progress=False)).fit(train, val)
    return cloud, train, test, std, rng


def test_cloud_is_calibrated_in_distribution(cloud_and_data) -> None:
    cloud, _, test, std, _ = cloud_and_data
    draws = cloud.sample(test.states, test.actions, n_draws=1000, seed=1)
    assert draws.shape == (1000, test.n, 2)
    coverage = interval_coverage(draws, test.next_states, level=0.9)
    assert np.all((coverage >= 0.85) & (coverage <= 0.95)), coverage  # measured [0.88, 0.91]
    # the cloud tracks the known noise level: width vs true std, per dimension
    width = cloud_widths(draws, np.ones(2))
    assert np.corrcoef(width[:, 0], std[:, 0])[0, 1] > 0.9
    assert np.corrcoef(width[:, 1], std[:, 1])[0, 1] > 0.6
    # the frozen spine is untouched: the draws are centred on its prediction
    np.testing.assert_allclose(np.median(draws, axis=0).mean(0), cloud.spine.predict(test.states, test.actions).mean(0),
                               atol=0.02)


def test_ood_inflation_summary(cloud_and_data) -> None:
    cloud, _, test, _, rng = cloud_and_data
    ood, _ = heteroscedastic(200, rng, 1.5, 3.0)  # x outside training range, where the noise is larger
    summary = summarize_uncertainty(cloud, test.subset(np.arange(100)), ood.subset(np.arange(100)), n_draws=1000)
    assert summary.state_names == ("agent0.x", "agent0.y")
    assert summary.inflation[0] > 1.5 and summary.share_inflated == 0.5
    np.testing.assert_allclose(summary.inflation, summary.width_ood / summary.width_id)
    assert summary.rows()[0]["dim"] == "agent0.x"


def test_cloud_save_load_samples_identically(cloud_and_data, tmp_path) -> None:
    cloud, _, test, _, _ = cloud_and_data
    cloud.save(tmp_path / "sc")
    again = SpineCloud.load(tmp_path / "sc")
    a = cloud.sample(test.states[:20], test.actions[:20], n_draws=50, seed=3)
    np.testing.assert_array_equal(again.sample(test.states[:20], test.actions[:20], n_draws=50, seed=3), a)


def test_cvae_posterior_summary(cloud_and_data) -> None:
    _, train, test, _, rng = cloud_and_data
    cvae = CVAE(ModelConfig(), TrainConfig(epochs=3, progress=False)).fit(train, test, np.ones(3))
    draws = cvae.sample(test.states[:10], test.actions[:10], n_draws=200)
    assert draws.shape == (200, 10, 2) and np.all(draws.std(axis=0) > 0)
    ood, _ = heteroscedastic(50, rng, 1.5, 3.0)
    summary = summarize_uncertainty(cvae, test.subset(np.arange(50)), ood, n_draws=200)
    assert summary.width_id.shape == (2,) and np.all(summary.width_id > 0)


def test_cloud_needs_a_fitted_spine() -> None:
    with pytest.raises(NotFittedError):
        SpineCloud(ICWM())
