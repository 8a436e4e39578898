"""Every world model trains, saves, loads and predicts identically; bad input gets typed errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from icwm_mj.evaluation import mse
from icwm_mj.models import (
    MODEL_KINDS,
    CheckpointError,
    ConfigError,
    DatasetError,
    MaskError,
    ModelConfig,
    NotFittedError,
    TrainConfig,
    load_model,
    make_model,
)

FAST = TrainConfig(epochs=4, batch_size=64, progress=False, seed=3)
SOFT = np.full((5, 2), 0.8)
BINARY = np.array([[1, 1], [0, 1], [1, 0], [0, 1], [0, 0]], dtype=float)
ZOO = [  # (kind, gate, mask, ensemble size)
    ("awm", "input", None, 1), ("focus", "input", BINARY, 1), ("bcwm", "input", BINARY, 2),
    ("icwm", "input", SOFT, 1), ("icwm", "matrix", SOFT, 2), ("ricwm", "input", SOFT, 1),
    ("ricwm", "matrix", BINARY, 2), ("cvae", "input", SOFT, 1), ("cvae", "matrix", BINARY, 2),
]


@pytest.mark.parametrize("kind,gate,mask,k", ZOO, ids=[f"{z[0]}-{z[1]}-k{z[3]}" for z in ZOO])
def test_train_save_load_predict_identically(kind, gate, mask, k, small_split, tmp_path) -> None:
    train, val = small_split
    cfg = ModelConfig(gate=gate, lag=2)
    model = make_model(kind, cfg, FAST.__class__(**{**FAST.__dict__, "ensemble_size": k})).fit(train, val, mask)
    pred = model.predict_dataset(val)
    assert pred.shape == (val.n, 2) and np.all(np.isfinite(pred))
    assert model.predict_members(val.states, val.actions, model.history_for(val)).shape == (k, val.n, 2)
    assert model.record.epochs_run == 4 and len(model.record.val_score) == 4
    # training reduced the validation error below the mean predictor's (Δ_variance < 1)
    assert mse(pred, val.next_states) < mse(np.broadcast_to(train.next_states.mean(0), pred.shape), val.next_states)
    model.save(tmp_path / "ckpt")
    manifest = json.loads((tmp_path / "ckpt" / "manifest.json").read_text())
    assert manifest["kind"] == kind and manifest["state_names"] == list(train.state_names)
    again = load_model(tmp_path / "ckpt")
    assert type(again) is type(model) and again.config == model.config
    np.testing.assert_array_equal(again.predict_dataset(val), pred)


@pytest.mark.parametrize("kind", sorted(MODEL_KINDS))
def test_same_seed_same_model(kind, small_split) -> None:
    train, val = small_split
    mask = None if kind == "awm" else BINARY
    a = make_model(kind, train=FAST).fit(train, val, mask).predict_dataset(val)
    b = make_model(kind, train=FAST).fit(train, val, mask).predict_dataset(val)
    c = make_model(kind, train=TrainConfig(epochs=4, batch_size=64, progress=False, seed=4)).fit(train, val, mask)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c.predict_dataset(val))


def test_ensemble_member_equals_the_model_trained_alone(small_split) -> None:
    """Member k of a batched ensemble is the model trained alone with seed + k."""
    train, val = small_split
    ens = make_model("icwm", ModelConfig(gate="matrix"), TrainConfig(epochs=5, progress=False, seed=10,
                                                                     ensemble_size=3)).fit(train, val, SOFT)
    alone = make_model("icwm", ModelConfig(gate="matrix"), TrainConfig(epochs=5, progress=False, seed=11)).fit(
        train, val, SOFT)
    members = ens.predict_members(val.states, val.actions)
    np.testing.assert_allclose(members[1], alone.predict_dataset(val), atol=1e-5)
    assert np.abs(members[0] - members[1]).max() > 1e-3


def test_early_stopping_is_recorded_and_restores_the_best_epoch(small_split) -> None:
    train, val = small_split
    model = make_model("awm", train=TrainConfig(epochs=200, lr=3e-2, patience=3, progress=False)).fit(train, val)
    rec = model.record
    assert rec.stopped_early and rec.epochs_run < 200
    best = rec.best_epoch[0]
    assert rec.epochs_run - 1 - best >= 3
    assert rec.val_score[best][0] == min(v[0] for v in rec.val_score)
    # the selection score is the training loss: the standardized residual MSE of the restored weights
    delta_std = (train.next_states - train.states).std(axis=0)
    vmse = ((((model.predict_dataset(val) - val.next_states) / delta_std) ** 2).mean())
    np.testing.assert_allclose(vmse, rec.val_score[best][0], rtol=1e-3)
    assert rec.n_params == model.n_params == (5 * 32 + 32) + 2 * (32 * 32 + 32) + (32 * 2 + 2)


def test_matrix_gate_output_ignores_closed_inputs(small_split) -> None:
    """With Γ[:, 0] closing a1 and a2, output 0 does not move when they change."""
    train, val = small_split
    model = make_model("icwm", ModelConfig(gate="matrix"), FAST).fit(train, val, BINARY)
    acts = val.actions.copy()
    acts[:, 1:] += 3.0
    before, after = model.predict(val.states, val.actions), model.predict(val.states, acts)
    np.testing.assert_array_equal(before[:, 0], after[:, 0])
    assert np.abs(before[:, 1] - after[:, 1]).max() > 1e-3  # a1 -> p1 is open


def test_bad_input_gets_typed_errors(small_split, tmp_path) -> None:
    train, val = small_split
    with pytest.raises(MaskError, match="mask"):
        make_model("awm", train=FAST).fit(train, val, SOFT)
    with pytest.raises(MaskError, match="binary"):
        make_model("focus", train=FAST).fit(train, val, SOFT)
    with pytest.raises(MaskError, match="needs a causal mask"):
        make_model("icwm", train=FAST).fit(train, val)
    with pytest.raises(MaskError, match="shape"):
        make_model("icwm", train=FAST).fit(train, val, np.ones((4, 2)))
    with pytest.raises(MaskError, match=r"\[0, 1\]"):
        make_model("icwm", train=FAST).fit(train, val, np.full(5, 1.5))
    with pytest.raises(ConfigError, match="kind"):
        make_model("transformer")
    with pytest.raises(ConfigError, match="gate"):
        ModelConfig(gate="block")
    with pytest.raises(ConfigError, match="batch_size"):
        TrainConfig(batch_size=0)
    with pytest.raises(NotFittedError):
        make_model("awm").predict(val.states, val.actions)
    model = make_model("ricwm", ModelConfig(lag=2), FAST).fit(train, val, SOFT)
    with pytest.raises(DatasetError, match="history"):
        model.predict(val.states, val.actions)
    with pytest.raises(DatasetError, match="actions"):
        model.predict(val.states, val.actions[:, :2], model.history_for(val))
    model.save(tmp_path / "m")
    weights = tmp_path / "m" / "weights.pt"
    blob = bytearray(weights.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    weights.write_bytes(bytes(blob))
    with pytest.raises(CheckpointError, match="weights_sha256"):
        load_model(tmp_path / "m")
    with pytest.raises(CheckpointError, match="cannot read"):
        load_model(tmp_path / "missing")
