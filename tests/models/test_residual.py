"""The residual target, the selection score, capacity matching and the hard gate, on small systems."""

from __future__ import annotations

import numpy as np

from icwm_mj.evaluation import mse
from icwm_mj.models import (
    ModelConfig,
    TrainConfig,
    Transitions,
    capacity_matched_width,
    make_model,
    mlp_params,
)

FAST = TrainConfig(epochs=15, batch_size=64, progress=False, seed=0, patience=None)


def slow_drift(n: int, seed: int) -> Transitions:
    """Positions spread ~1 that a step moves by ~0.01: s' = s + 0.01 a (+ 0.002 s0 on s1)."""
    rng = np.random.default_rng(seed)
    s, a = rng.normal(size=(n, 2)), rng.uniform(-1, 1, (n, 2))
    nxt = s + 0.01 * a + np.c_[np.zeros(n), 0.002 * s[:, 0]]
    return Transitions(s, a, nxt, np.arange(n) // 25, ("agent0.x", "agent0.y"), ("agent0.ux", "agent0.uy"))


def test_residual_target_beats_the_absolute_one_on_slow_dynamics() -> None:
    train, val = slow_drift(1500, 0), slow_drift(500, 1)
    res = make_model("awm", ModelConfig(), FAST).fit(train, val)
    absolute = make_model("awm", ModelConfig(residual=False), FAST).fit(train, val)
    e_res, e_abs = mse(res.predict_dataset(val), val.next_states), mse(absolute.predict_dataset(val), val.next_states)
    assert e_res < 0.05 * e_abs
    assert e_res < 0.05 * mse(val.states, val.next_states)          # and far below persistence


def test_capacity_matched_width_reaches_the_target_count() -> None:
    target = 8 * mlp_params(12, 32, 3, 1)                              # 8 per-output networks
    w = capacity_matched_width(target, 12, 8)
    assert mlp_params(12, w, 3, 8) >= target > mlp_params(12, w - 1, 3, 8)
    data = slow_drift(200, 2)
    model = make_model("awm", ModelConfig(width=w), TrainConfig(epochs=1, progress=False)).fit(data, data)
    assert model.n_params == mlp_params(4, w, 3, 2)


def test_hard_input_gate_closes_an_input_exactly_the_soft_one_only_attenuates_it() -> None:
    """a1 (which does drive s1) has a gate of 0.005: the soft model still reads a little of it, the
    hard one nothing at all."""
    train, val = slow_drift(1500, 3), slow_drift(300, 4)
    gate = np.array([1.0, 1.0, 1.0, 0.005])
    acts = val.actions.copy()
    acts[:, 1] += 1.0
    moved = {}
    for kind in ("input", "input_hard"):
        m = make_model("icwm", ModelConfig(gate=kind), FAST).fit(train, val, gate)
        moved[kind] = np.abs(m.predict(val.states, acts) - m.predict(val.states, val.actions)).max()
    assert moved["input_hard"] == 0.0 and moved["input"] > 1e-6


def test_missing_targets_are_not_learned() -> None:
    """Agent 1 MISSING (-99) at t or t + 1 in 30% of rows each: the loss skips those entries, so the
    model learns the physics of the observed ones (as the metrics score them) instead of the -99 jump."""
    from icwm_mj.envs.schema import MISSING
    from icwm_mj.evaluation.baselines import persistence

    def data(n, seed):
        d = slow_drift(n, seed)
        rng = np.random.default_rng(seed + 7)
        s = np.c_[d.states, d.states + 0.5]
        nxt = np.c_[d.next_states, d.next_states + 0.5]
        s[rng.random(n) < 0.3, 2:] = MISSING
        nxt[rng.random(n) < 0.3, 2:] = MISSING
        return Transitions(s, d.actions, nxt, d.episode_ids, ("agent0.x", "agent0.y", "agent1.x", "agent1.y"),
                           d.action_names)

    train, val = data(2000, 0), data(600, 1)
    model = make_model("awm", ModelConfig(), FAST).fit(train, val)
    e_model = mse(model.predict_dataset(val), val.next_states, MISSING, val.states)
    e_persist = mse(persistence(val.states), val.next_states, MISSING, val.states)
    assert e_model < 0.2 * e_persist < 1e-3        # persistence's error is ~1e-4: no -99 anywhere in the score
