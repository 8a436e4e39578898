"""On give_way's own physics, a world model at the default settings beats the linear fit, and its
validation loss has flattened out by the end of the default budget.

The default suite runs a small version (4,000 expert-mixture transitions at σ = 0.5); the slow test
runs the full size (20,000 transitions, as in ``python -m experiments.world_models``).
"""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.collect import CollectSpec, collect
from icwm_mj.evaluation import mse
from icwm_mj.evaluation.baselines import Ridge, persistence
from icwm_mj.experts import load_expert
from icwm_mj.models import ModelConfig, TrainConfig, make_model


def give_way_split(n_train: int, n_val: int, sigma: float = 0.5):
    expert = load_expert("give_way")
    sets = [collect(CollectSpec("give_way", "train", sigma=sigma, transitions=n, seed=seed, batch=16), expert,
                    progress=False).transitions() for n, seed in ((n_train, 0), (n_val, 1))]
    return sets[0], sets[1]


def check_awm_beats_linear(train, val) -> np.ndarray:
    model = make_model("awm", ModelConfig(n_agents=2), TrainConfig(progress=False, device="cpu")).fit(train, val)
    awm = mse(model.predict_dataset(val), val.next_states)
    linear = mse(Ridge().fit(train).predict_dataset(val), val.next_states)
    assert awm <= linear, f"AWM {awm:.3g} > linear {linear:.3g}"
    assert awm <= 0.1 * mse(persistence(val.states), val.next_states)
    return np.asarray(model.record.val_score)[:, 0]


def test_awm_beats_linear_on_give_way_and_its_validation_loss_plateaus() -> None:
    curve = check_awm_beats_linear(*give_way_split(4_000, 1_000))
    # plateau at the default budget: the last 10 epochs improve the best validation loss by < 3%
    assert len(curve) <= 50
    if len(curve) == 50:
        assert curve[40:].min() > 0.97 * curve[:40].min()


@pytest.mark.slow
def test_awm_beats_linear_on_give_way_at_the_issue_size() -> None:
    check_awm_beats_linear(*give_way_split(20_000, 5_000))
