"""Typed errors of the world-model stage; each message names the offending field."""

from __future__ import annotations


class DatasetError(ValueError):
    """A transition dataset has the wrong shape, dtype or episode layout."""


class MaskError(ValueError):
    """A causal mask has the wrong shape, range or kind for the model."""


class ConfigError(ValueError):
    """A model or training configuration field is out of range."""


class CheckpointError(ValueError):
    """A checkpoint directory is missing, corrupt, or does not match its manifest."""


class NotFittedError(RuntimeError):
    """A model was used (predict/save/spine) before `fit` or `load`."""
