"""Errors the model package raises, each meant to be read by a person running a config."""

from __future__ import annotations


class ModelConfigError(ValueError):
    """A model or mode config with a missing, unknown or inconsistent option."""


class WeightsUnavailableError(RuntimeError):
    """Pretrained weights named in the config cannot be found (e.g. offline with nothing cached)."""


class InputShapeError(ValueError):
    """An input or label tensor whose shape, dtype or range does not match the model's spec."""


class CheckpointError(RuntimeError):
    """A checkpoint file that is missing, corrupt, or built for another config."""
