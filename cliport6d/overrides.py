"""Overrides of the wrong type, caught where they are given.

Hydra checks that an override names a key (``nosuchkey=1`` stops with Hydra's "not in struct"
error) but not its type: the configs are plain YAML, so ``steps=abc`` would reach ``int("abc")``
somewhere inside training. :func:`check_types` compares each top-level scalar of a composed config
with the default in its YAML file (the one source of the key's type) before any work starts.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf


def _kind(value: Any) -> type | None:
    if isinstance(value, bool):
        return bool
    if isinstance(value, int):
        return int
    if isinstance(value, float):
        return float
    return None


def check_types(cfg: DictConfig, defaults_file: str | Path) -> None:
    """Raise ``ValueError`` naming the key, its default's type and the value given when a
    top-level boolean, integer or float of ``defaults_file`` holds a value of another type in
    ``cfg`` (an integer where a float is expected is accepted; ``null`` defaults are not checked)."""
    defaults = OmegaConf.to_container(OmegaConf.load(defaults_file), resolve=False)
    for key, default in defaults.items():
        want = _kind(default)
        if want is None or key not in cfg or OmegaConf.is_missing(cfg, key):
            continue
        got = cfg[key]
        if not (_kind(got) is want or (want is float and _kind(got) is int)):
            what = {bool: "a boolean (true / false)", int: "an integer", float: "a number"}[want]
            raise ValueError(f"{key}={got!r}: expected {what}, like its default in {Path(defaults_file).name} ({default!r})")


def check_removed(cfg: DictConfig, removed: dict[str, str]) -> None:
    """Raise ``ValueError`` naming the replacement when ``cfg`` sets a key of ``removed`` (key ->
    what to use instead); such keys stay in the YAML as ``null`` only so that an old command or
    config reaches this message instead of Hydra's "not in struct"."""
    for key, use in removed.items():
        if key in cfg and cfg[key] is not None:
            raise ValueError(f"{key}={cfg[key]!r}: this option was removed; use {use}")
