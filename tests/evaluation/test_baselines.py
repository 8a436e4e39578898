"""Persistence and ridge baselines: exact on what they can represent, the models' target and outputs."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.evaluation import mse
from icwm_mj.evaluation.baselines import Ridge, baseline_errors, persistence, persistence_normalized
from icwm_mj.evaluation.metrics import MetricInputError
from icwm_mj.models import NotFittedError, Transitions

NAMES = ("agent0.x", "agent0.y", "agent1.x", "agent1.y", "rel.dx", "rel.dy")


def linear_two_agents(n: int, seed: int, scale: float = 1.0) -> Transitions:
    """p_i' = p_i + 0.1 u_i (+ 0.02 p_i of drift); rel.* = |p0 - p1| per axis."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 4)) * scale
    u = rng.uniform(-1, 1, (n, 4))
    nxt = p + 0.1 * u + 0.02 * p
    def full(q):
        return np.c_[q, np.abs(q[:, 0] - q[:, 2]), np.abs(q[:, 1] - q[:, 3])]
    return Transitions(full(p), u, full(nxt), np.arange(n) // 50, NAMES,
                       ("agent0.ux", "agent0.uy", "agent1.ux", "agent1.uy"))


def test_persistence_is_the_current_state() -> None:
    data = linear_two_agents(100, 0)
    pred = persistence(data.states, data.actions)
    np.testing.assert_array_equal(pred, data.states)
    assert pred is not data.states
    assert persistence_normalized(2.0, 4.0) == 0.5
    with pytest.raises(MetricInputError, match="mse_persistence"):
        persistence_normalized(1.0, 0.0)


def test_ridge_is_exact_on_linear_dynamics_and_rebuilds_derived_outputs() -> None:
    train, test = linear_two_agents(2000, 1), linear_two_agents(500, 2, scale=3.0)   # test: out of range
    ridge = Ridge().fit(train)
    pred = ridge.predict(test.states, test.actions)
    assert mse(pred, test.next_states) < 1e-10 * mse(persistence(test.states), test.next_states)
    np.testing.assert_allclose(pred[:, 4], np.abs(pred[:, 0] - pred[:, 2]))          # rel.dx from positions
    # a rel column predicted linearly instead is wrong wherever the sign of x0 - x1 flips
    plain = Ridge(rebuild_derived=False).fit(train).predict(test.states, test.actions)
    assert mse(plain, test.next_states) > 1e3 * mse(pred, test.next_states)


def test_baseline_errors_table_and_typed_errors() -> None:
    train = linear_two_agents(500, 3)
    ridge = Ridge().fit(train)
    table = baseline_errors(ridge, {"val": linear_two_agents(200, 4)})
    assert set(table["val"]) == {"persistence", "ridge"}
    assert table["val"]["persistence"]["persistence_normalized"] == 1.0
    assert table["val"]["ridge"]["persistence_normalized"] < 1e-6
    with pytest.raises(NotFittedError):
        Ridge().predict(train.states, train.actions)
    with pytest.raises(ValueError, match="alpha"):
        Ridge(alpha=-1.0)


def hidden_peer(n: int, seed: int, share: float = 0.3) -> Transitions:
    """linear_two_agents without rel.*, agent 1 MISSING (-99) at t and at t + 1 in ``share`` of the rows each."""
    from icwm_mj.envs.schema import MISSING

    d = linear_two_agents(n, seed)
    rng = np.random.default_rng(seed + 100)
    s, nxt = d.states[:, :4].copy(), d.next_states[:, :4].copy()
    s[rng.random(n) < share, 2:] = MISSING
    nxt[rng.random(n) < share, 2:] = MISSING
    return Transitions(s, d.actions, nxt, d.episode_ids, NAMES[:4], d.action_names)


def test_ridge_fits_each_output_where_it_is_observed() -> None:
    train, test = hidden_peer(3000, 5), hidden_peer(800, 6)
    from icwm_mj.envs.schema import MISSING

    pred = Ridge().fit(train).predict_dataset(test)
    # scored on the entries observed at t and t + 1 (as every metric is): exact, as without MISSING
    e_ridge = mse(pred, test.next_states, MISSING, test.states)
    e_persist = mse(persistence(test.states), test.next_states, MISSING, test.states)
    assert e_ridge < 1e-5 * e_persist < 1.0        # the -99 is in neither the fit nor the score
