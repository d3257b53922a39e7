"""Model checkpoints: the model config, the mode config and the weights in one file.

Frozen encoder weights are left out by default (they are 400 MB for CLIP RN50 and never change):
on load they are rebuilt from the config (``openai`` / a local path / ``random`` under
``init_seed``) and compared with a fingerprint stored in the file, so a checkpoint can never run
with different frozen weights than it was trained with. ``include_frozen=True`` stores them too.
Files are written to a temporary name and renamed, so a crash never leaves a half-written file.
A checkpoint holds only tensors and plain containers and loads with ``torch.load(weights_only=True)``,
which refuses to run pickled code: a file that needs more (someone else's, or crafted) is refused
unless the caller trusts it (``trust=True``; the scripts' ``trust_checkpoint=true``).
"""

from __future__ import annotations

import os
import pickle
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import torch

from cliport6d.io import atomic_path
from cliport6d.models.cliport import CLIPort6D, build_model
from cliport6d.models.config import MODE_KEYS, to_dict, with_later_keys
from cliport6d.models.errors import CheckpointError

FORMAT = "cliport6d.model/1"


@dataclass
class Checkpoint:
    model: CLIPort6D
    extra: dict
    model_cfg: dict
    mode_cfg: dict


def _fingerprint(module: torch.nn.Module) -> dict[str, tuple[float, float]]:
    """Per-tensor (sum, sum of squares) in float64: cheap, and any changed weight shows."""
    return {k: (float(v.double().sum()), float(v.double().square().sum())) for k, v in module.state_dict().items()}


def _same_fingerprint(a: Mapping[str, tuple[float, float]], b: Mapping[str, tuple[float, float]]) -> bool:
    """Equal up to summation order: a float64 sum over millions of elements differs in its last
    bits between thread counts (a run trained on 2 threads, evaluated on 1), a changed weight by far more."""
    return a.keys() == b.keys() and all(
        abs(x - y) <= 1e-9 * max(1.0, abs(x), abs(y)) for k in a for x, y in zip(a[k], b[k]))


def save_checkpoint(path: str | os.PathLike, model: CLIPort6D, extra: Mapping[str, Any] | None = None,
                    include_frozen: bool = False) -> Path:
    """Write ``model`` (+ ``extra``, e.g. step or optimiser state) to ``path`` atomically."""
    path = Path(path)
    frozen = model.frozen_modules()
    state = model.state_dict()
    if not include_frozen:
        state = {k: v for k, v in state.items() if not any(k.startswith(f"{name}.") for name in frozen)}
    payload = {
        "format": FORMAT,
        "model_cfg": model.settings.model,
        "mode_cfg": model.settings.mode,
        "state_dict": state,
        "frozen_fingerprint": {name: _fingerprint(m) for name, m in frozen.items()},
        "includes_frozen": include_frozen,
        "extra": dict(extra or {}),
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def _diff(a: Any, b: Any, where: str = "") -> list[str]:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return [d for k in sorted(set(a) | set(b)) for d in _diff(a.get(k, "<absent>"), b.get(k, "<absent>"), f"{where}.{k}" if where else k)]
    return [] if a == b else [f"{where}: checkpoint {a!r} vs expected {b!r}"]


def _read(path: Path, map_location: str | torch.device, trust: bool) -> Any:
    """``torch.load`` of ``path``: tensors and plain containers only unless ``trust``."""
    if trust:
        warnings.warn(f"trust_checkpoint: loading {path} with full unpickling, which runs any code the file holds; "
                      "do this only for a file from a source you trust", stacklevel=3)
        return torch.load(path, map_location=map_location, weights_only=False)
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        if "weights_only" not in str(e) and "Weights only" not in str(e):
            raise
        raise CheckpointError(
            f"checkpoint {path} holds objects other than tensors and plain containers, and loading them would run "
            f"code stored in the file; it was not loaded. If you trust its source, pass trust_checkpoint=true. "
            f"({str(e).splitlines()[0]})") from None


def load_checkpoint(path: str | os.PathLike, model_cfg: Any = None, mode_cfg: Any = None,
                    map_location: str | torch.device = "cpu", trust: bool = False) -> Checkpoint:
    """Rebuild the model stored at ``path``.

    ``model_cfg`` / ``mode_cfg``, when given, must match what the checkpoint was trained with
    (e.g. an eval run's config); any difference raises :class:`CheckpointError` listing the keys.
    ``trust``: unpickle whatever the file holds (runs code it carries; for files from a trusted source).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        payload = _read(path, map_location, trust)
    except CheckpointError:
        raise
    except Exception as e:
        raise CheckpointError(f"checkpoint {path} is unreadable (truncated, corrupt or not a torch file): {e}; "
                              f"use another checkpoint of the run or train again") from e
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a cliport6d model checkpoint (format {FORMAT!r})")
    for given, stored, what in ((model_cfg, payload["model_cfg"], "model"), (mode_cfg, payload["mode_cfg"], "mode")):
        if given is None:
            continue
        given = to_dict(given)
        if what == "mode":  # only the keys the model reads; the mode config holds others too
            given = {k: v for k, v in given.items() if k in MODE_KEYS}
        else:  # a checkpoint older than an option matches a config that leaves it at the old behaviour
            stored, given = with_later_keys(stored), with_later_keys(given)
        diffs = _diff(stored, given)
        if diffs:
            raise CheckpointError(f"checkpoint {path} was built for another {what} config: " + "; ".join(diffs[:8]))
    try:
        model = build_model(payload["model_cfg"], payload["mode_cfg"]).to(map_location)
    except Exception as e:
        raise CheckpointError(f"checkpoint {path}: cannot rebuild its model: {e}") from e
    frozen = model.frozen_modules()
    if not payload["includes_frozen"]:
        for name, fp in payload["frozen_fingerprint"].items():
            if name not in frozen or not _same_fingerprint(_fingerprint(frozen[name]), fp):
                raise CheckpointError(
                    f"checkpoint {path}: the frozen {name!r} weights rebuilt from its config differ from those it was "
                    f"trained with (changed weights file or library version); re-save with include_frozen=True"
                )
    try:
        missing, unexpected = model.load_state_dict(payload["state_dict"], strict=False)
    except RuntimeError as e:
        raise CheckpointError(f"checkpoint {path} does not fit its own config's model: {e}") from e
    missing = [k for k in missing if payload["includes_frozen"] or not any(k.startswith(f"{n}.") for n in frozen)]
    if missing or unexpected:
        raise CheckpointError(f"checkpoint {path}: weights missing {missing[:5]} / unexpected {unexpected[:5]}")
    return Checkpoint(model, payload["extra"], payload["model_cfg"], payload["mode_cfg"])
