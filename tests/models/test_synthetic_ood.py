"""A causal mask beats the dense model out of distribution on systems with spurious inputs."""

from __future__ import annotations

import numpy as np

from icwm_mj.evaluation import mse
from icwm_mj.models import AWM, ICWM, ModelConfig, TrainConfig

CFG = TrainConfig(epochs=40, batch_size=256, progress=False, seed=0)


def _ood_errors(system, models):
    rng = np.random.default_rng(0)
    train, val, ood = system(3000, rng, "expert"), system(500, rng, "expert"), system(1000, rng, "random")
    out = {}
    for name, model, mask in models:
        model.fit(train, val, mask)
        out[name] = (mse(model.predict_dataset(val), val.next_states), mse(model.predict_dataset(ood), ood.next_states))
    return out


def test_input_gate_with_true_graph_beats_dense_ood(spurious_action) -> None:
    """The signal a2 copies a0 under the expert; AWM leans on it and fails once it is independent."""
    system, graph = spurious_action
    err = _ood_errors(system, [("awm", AWM(train=CFG), None), ("icwm", ICWM(train=CFG), graph),
                               ("matrix", ICWM(ModelConfig(gate="matrix"), CFG), graph)])
    for name in err:  # all fit the expert data (the noise floor is 2e-4)
        assert err[name][0] < 0.005, (name, err[name])
    assert err["icwm"][1] < 0.25 * err["awm"][1], err      # measured 0.0021 vs 0.0185
    assert err["matrix"][1] < 0.25 * err["awm"][1], err
    assert err["icwm"][1] < 2.0 * err["icwm"][0], err       # the gated model is policy-invariant


def test_matrix_gate_hides_a_parent_the_input_gate_must_keep(spurious_state) -> None:
    """g -> g keeps g's input gate open, so only the per-output (matrix) gate removes g from p'."""
    system, graph = spurious_state
    err = _ood_errors(system, [("awm", AWM(train=CFG), None), ("icwm", ICWM(train=CFG), graph),
                               ("matrix", ICWM(ModelConfig(gate="matrix"), CFG), graph)])
    assert err["matrix"][1] < 0.05 * err["awm"][1], err     # measured 0.0033 vs 1.08
    # the reduced input gate is all ones here: ICWM is AWM (same seed, same weights)
    np.testing.assert_allclose(err["icwm"], err["awm"], rtol=1e-6)
