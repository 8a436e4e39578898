"""Spine and cloud: calibration on known heteroscedastic noise, summaries, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.envs.schema import MISSING
from icwm_mj.evaluation import interval_coverage
from icwm_mj.io import read_manifest, write_manifest
from icwm_mj.models import (
    AWM,
    CVAE,
    ICWM,
    DatasetError,
    FlowConfig,
    ModelConfig,
    NotFittedError,
    SpineCloud,
    TrainConfig,
    Transitions,
    cloud_widths,
    load_model,
    summarize_uncertainty,
    width_unit,
)
from icwm_mj.models.targets import complete_rows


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


def with_hidden_peer(n: int, rng: np.random.Generator, hidden: float = 0.8):
    """:func:`heteroscedastic` plus agent1.x' = 0.9 agent1.x + 0.1 ξ, MISSING at t and t + 1 in a
    share ``hidden`` of the rows (an agent out of view), and a column MISSING in every row."""
    data, _ = heteroscedastic(n, rng)
    x1 = rng.uniform(-1, 1, size=n)
    nx1 = 0.9 * x1 + 0.1 * rng.normal(size=n)
    out = rng.random(n) < hidden
    never = np.full(n, MISSING)
    s = np.c_[data.states, np.where(out, MISSING, x1), never]
    s1 = np.c_[data.next_states, np.where(out, MISSING, nx1), never]
    return Transitions(s, data.actions, s1, data.episode_ids, data.state_names + ("agent1.x", "agent1.goal0.dx"),
                       data.action_names)


def test_complete_rows_ignore_a_variable_hidden_everywhere() -> None:
    s = np.array([[0.0, MISSING, MISSING], [1.0, 2.0, MISSING], [2.0, 3.0, MISSING], [3.0, 5.0, MISSING]])
    s1 = np.array([[1.0, MISSING, MISSING], [2.0, MISSING, MISSING], [3.0, 4.0, MISSING], [5.0, 4.0, MISSING]])
    data = Transitions(s, np.zeros((4, 1)), s1, np.zeros(4, int), ("a", "b", "c"), ("u",))
    # row 0: b hidden at t; row 1: b leaves view at t + 1; c is hidden in every row and does not count
    np.testing.assert_array_equal(complete_rows(data), [False, False, True, True])
    assert width_unit(data.subset([2, 3])) is None                 # no hidden entry that counts
    # std of s_{t+1} over rows 2-3: a (3, 5) -> 1; b (4, 4) constant and c never seen -> 1
    np.testing.assert_allclose(width_unit(data), [1.0, 1.0, 1.0])
    np.testing.assert_allclose(width_unit(Transitions(s, np.zeros((4, 1)), s1 * [2, 1, 1], np.zeros(4, int),
                                                      ("a", "b", "c"), ("u",))), [2.0, 1.0, 1.0])


def test_target_std_is_over_observed_entries(tmp_path) -> None:
    data = with_hidden_peer(2000, np.random.default_rng(4))
    model = AWM(train=TrainConfig(epochs=1, batch_size=256, progress=False)).fit(data, data)
    seen = data.next_states[:, 2] != MISSING
    assert 0.15 < seen.mean() < 0.25
    np.testing.assert_allclose(model.target_std[2], data.next_states[seen, 2].std(), rtol=1e-6)
    np.testing.assert_allclose(model.target_std[:2], data.next_states[:, :2].std(axis=0), rtol=1e-6)
    assert model.target_std[3] == 1.0                  # never seen: no spread, the unit is 1
    loaded = load_model(model.save(tmp_path / "m"))
    assert loaded.target_std_observed
    np.testing.assert_array_equal(loaded.target_std, model.target_std)
    # a checkpoint saved before the std dropped hidden entries has no target_std_over: flagged
    content = read_manifest(tmp_path / "m" / "manifest.json")
    del content["target_std_over"]
    write_manifest(tmp_path / "m" / "manifest.json", content)
    assert not load_model(tmp_path / "m").target_std_observed


def test_cloud_on_hidden_entries_fits_the_observed_rows() -> None:
    rng = np.random.default_rng(3)
    train, val, test = with_hidden_peer(4000, rng), with_hidden_peer(1000, rng), with_hidden_peer(600, rng)
    spine = ICWM(train=TrainConfig(epochs=30, batch_size=256, progress=False)).fit(train, val, np.ones(5))
    cloud = SpineCloud(spine, FlowConfig(transforms=2, hidden_features=(32, 32)),
                       TrainConfig(epochs=100, patience=10, batch_size=64, progress=False)).fit(train, val)
    unit = width_unit(train)
    np.testing.assert_array_equal(cloud.target_std, unit)
    # agent1.x: 0.9 * U(-1, 1) + noise, std ~0.53 over the complete rows and over every row it is seen
    # in (the spine's unit; with the -99 counted it was ~40x that)
    assert 0.48 < unit[2] < 0.58 and abs(spine.target_std[2] / unit[2] - 1) < 0.1
    summary = summarize_uncertainty(cloud, test, test, n_draws=500)
    # each physical width is the spine's residual std on the complete rows in that unit (agent1.x:
    # its 0.1 noise / 0.53 plus the spine's error; measured 0.91-1.2x)
    keep = complete_rows(test)
    resid = (test.next_states - spine.predict_dataset(test))[keep].std(axis=0) / unit
    ratio = summary.width_id[:3] / resid[:3]
    assert np.all((ratio > 0.75) & (ratio < 1.35)), ratio
    np.testing.assert_allclose(summary.inflation[:3], 1.0)       # the same rows in and out
    # agent1 entering view (row 0) and leaving it (row 1): seen, but in no complete row
    s, s1 = test.states[:2].copy(), test.next_states[:2].copy()
    s[0, 2], s1[0, 2], s[1, 2], s1[1, 2] = MISSING, 0.5, 0.5, MISSING
    half_seen = Transitions(s, test.actions[:2], s1, test.episode_ids[:2], test.state_names, test.action_names)
    with pytest.raises(DatasetError, match="id_data"):
        summarize_uncertainty(cloud, half_seen, test, n_draws=50)
