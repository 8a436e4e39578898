"""World models (torch): AWM, FOCUS, BC-WM, ICWM, R-ICWM, C-VAE; gates; ensembles; spine and cloud.

Quick use::

    from icwm_mj.models import ICWM, ModelConfig, TrainConfig, Transitions, load_model
    model = ICWM(ModelConfig(n_agents=2), TrainConfig(seed=0)).fit(train, val, mask=gamma)
    s_next = model.predict(states, actions)      # s_t + Δ̂, derived outputs rebuilt from positions
    model.save("runs/icwm"); same = load_model("runs/icwm")
"""

from icwm_mj.data import Transitions
from icwm_mj.models.base import ModelConfig, WorldModel, capacity_matched_width, load_model, mlp_params
from icwm_mj.models.cvae import CVAE
from icwm_mj.models.derived import DerivedOutputs
from icwm_mj.models.errors import CheckpointError, ConfigError, DatasetError, MaskError, NotFittedError
from icwm_mj.models.flow import (
    FlowConfig,
    SpineCloud,
    UncertaintySummary,
    cloud_widths,
    summarize_uncertainty,
    width_unit,
)
from icwm_mj.models.gates import GATE_KINDS, prepare_mask
from icwm_mj.models.mlp import AWM, BCWM, FOCUS, ICWM
from icwm_mj.models.recurrent import RICWM
from icwm_mj.models.train import TrainConfig, TrainRecord

MODEL_KINDS: dict[str, type[WorldModel]] = {c.kind: c for c in (AWM, FOCUS, BCWM, ICWM, RICWM, CVAE)}


def make_model(kind: str, config: ModelConfig = ModelConfig(), train: TrainConfig = TrainConfig()) -> WorldModel:
    """A fresh model of ``kind`` (one of ``MODEL_KINDS``: awm, focus, bcwm, icwm, ricwm, cvae; the
    paper's spellings AWM, FOCUS, BC-WM, ICWM, R-ICWM, C-VAE are accepted too)."""
    key = kind.lower().replace("-", "").replace("_", "") if isinstance(kind, str) else kind
    if key not in MODEL_KINDS:
        raise ConfigError(f"kind: must be one of {sorted(MODEL_KINDS)} (or AWM, FOCUS, BC-WM, ICWM, R-ICWM, "
                          f"C-VAE), got {kind!r}")
    return MODEL_KINDS[key](config, train)


__all__ = [
    "AWM", "BCWM", "CVAE", "DerivedOutputs", "FOCUS", "GATE_KINDS", "ICWM", "MODEL_KINDS", "RICWM", "CheckpointError",
    "ConfigError", "DatasetError", "FlowConfig", "MaskError", "ModelConfig", "NotFittedError", "SpineCloud",
    "TrainConfig", "TrainRecord", "Transitions", "UncertaintySummary", "WorldModel", "capacity_matched_width",
    "cloud_widths", "load_model", "mlp_params", "make_model", "prepare_mask", "summarize_uncertainty", "width_unit",
]
