"""Typed errors of the world-model stage; each message names the offending field."""

from __future__ import annotations

from icwm_mj.data import DatasetError as DatasetError  # the data contract's error (icwm_mj.data)
from icwm_mj.io import CheckpointError as CheckpointError  # every checkpoint's error (icwm_mj.io)


class MaskError(ValueError):
    """A causal mask has the wrong shape, range or kind for the model."""


class ConfigError(ValueError):
    """A model or training configuration field is out of range."""


class NotFittedError(RuntimeError):
    """A model was used (predict/save/spine) before `fit` or `load`."""
