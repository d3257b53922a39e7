"""Where pretrained encoder weights come from: open_clip tags, local checkpoint files and folders,
and Hugging Face hub ids, resolved without ever waiting on an unreachable hub.

Nothing here downloads when the machine is offline: a missing source raises
:class:`~cliport6d.models.errors.WeightsUnavailableError` naming it and the alternatives at once,
and :func:`check_weights` raises it before training touches data or simulators.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import Any, Mapping

import torch.nn as nn

from cliport6d.models.errors import WeightsUnavailableError

OPENCLIP_ARCH = {"clip_rn50": "RN50"}
RANDOM = "random"

# What trains with no downloaded weights at all (configs/model/transporter_lang_cpu*.yaml: the
# Transporter streams with the offline MiniLM sentence encoder).
OFFLINE_MODELS = "model=transporter_lang_cpu mode=planar_cpu (6-DoF: model=transporter_lang_cpu_sixdof mode=sixdof_cpu)"


def _hint(key: str, kind: str) -> str:
    return f"set {key} to a local {kind} or to '{RANDOM}', or train a model that needs no download: {OFFLINE_MODELS}"


def hub_offline() -> bool:
    """True when the Hugging Face hub cannot be reached: offline mode set, or its host unresolvable.

    Checked before any download so an offline machine fails at once instead of after a minute of
    retries.
    """
    from huggingface_hub import constants

    if constants.HF_HUB_OFFLINE:
        return True
    host = constants.ENDPOINT.split("://", 1)[-1].split("/", 1)[0]
    try:
        socket.getaddrinfo(host, 443)
    except OSError:
        return True
    return False


def resolve_openclip_weights(arch: str, weights: str, key: str) -> str | None:
    """``weights`` (an open_clip tag, a file path, or ``random``) -> a local file, or None for random."""
    import open_clip

    if weights == RANDOM:
        return None
    tags = open_clip.list_pretrained_tags_by_model(arch)
    if weights not in tags:
        path = Path(weights).expanduser()
        if not path.is_file():
            raise WeightsUnavailableError(
                f"CLIP {arch} weights {weights!r} ({key}): no such file, and not an open_clip tag "
                f"(known tags: {tags}); {_hint(key, 'checkpoint path')}"
            )
        return str(path)
    cfg = open_clip.get_pretrained_cfg(arch, weights)
    repo, filename = os.path.split(cfg.get("hf_hub", "").rstrip("/") + "/")
    repo = repo.rstrip("/")
    if repo:
        from huggingface_hub import try_to_load_from_cache

        for name in filter(None, (filename, "open_clip_model.safetensors", "open_clip_pytorch_model.bin")):
            cached = try_to_load_from_cache(repo, name)
            if isinstance(cached, str):
                return cached
    if hub_offline():
        raise WeightsUnavailableError(
            f"CLIP {arch} weights {weights!r} ({key}) are not cached and this machine is offline; "
            f"{_hint(key, 'checkpoint path (e.g. an open_clip RN50 .pt/.safetensors)')}"
        )
    try:
        return open_clip.download_pretrained(cfg)
    except Exception as e:  # open_clip raises RuntimeError/FileNotFoundError/URLError variously
        raise WeightsUnavailableError(f"could not download CLIP {arch} weights {weights!r} ({key}): {e}; {_hint(key, 'checkpoint path')}") from e


def load_openclip(arch: str, weights: str, key: str) -> nn.Module:
    """An open_clip CLIP model with QuickGELU (OpenAI's activation, whatever the weight source)."""
    import open_clip

    path = resolve_openclip_weights(arch, weights, key)
    try:
        return open_clip.create_model(arch, pretrained=path, force_quick_gelu=True)
    except Exception as e:
        raise WeightsUnavailableError(f"could not load CLIP {arch} weights from {path} ({key}): {e}") from e


def load_hf(cls: Any, source: str, key: str) -> Any:
    """``cls.from_pretrained(source)`` for a hub id or folder, never waiting on an unreachable hub."""
    local = Path(source).expanduser()
    if local.is_dir():
        source = str(local)
    elif source.startswith((".", "/", "~")):
        _check_hf_source(source, key)
    try:
        return cls.from_pretrained(source, local_files_only=local.is_dir() or hub_offline())
    except (OSError, ValueError) as e:
        raise WeightsUnavailableError(
            f"{key}: cannot load {cls.__name__} weights {source!r} (not a local folder, not cached, or "
            f"offline): {str(e).splitlines()[0]}; {_hint(key, 'folder')}"
        ) from e


def check_weights(model_cfg: Mapping[str, Any]) -> None:
    """Raise :class:`WeightsUnavailableError` now, before data or simulators are touched, when a
    pretrained encoder that ``model_cfg`` (a ``configs/model/*.yaml``) names cannot be found: an
    open_clip tag neither cached nor downloadable, a missing checkpoint file or folder, a hub id
    while offline and not cached. Nothing is loaded; building the model loads the weights."""
    streams = model_cfg.get("streams", ())
    semantic = model_cfg.get("semantic") or {}
    language = model_cfg.get("language") or {}
    sources = []  # (open_clip arch, or None for a transformers source; weights; key)
    if "semantic" in streams:
        sources.append((OPENCLIP_ARCH.get(semantic.get("backbone")), str(semantic.get("weights")), "model.semantic.weights"))
    if language.get("encoder") in ("clip", "hf_clip", "transformers"):
        arch = OPENCLIP_ARCH["clip_rn50"] if language["encoder"] == "clip" else None  # as build_language
        sources.append((arch, str(language.get("weights")), "model.language.weights"))
    for arch, weights, key in sources:
        if weights == RANDOM:
            continue
        if arch is not None:
            resolve_openclip_weights(arch, weights, key)
        elif not Path(weights).expanduser().is_dir():
            _check_hf_source(weights, key)


def _check_hf_source(source: str, key: str) -> None:
    """A hub id usable without waiting: cached, or the hub reachable (a folder was checked before)."""
    if source.startswith((".", "/", "~")):
        raise WeightsUnavailableError(f"{key}: folder {source!r} does not exist; {_hint(key, 'folder')}")
    if not hub_offline():
        return
    from huggingface_hub import try_to_load_from_cache

    if not isinstance(try_to_load_from_cache(source, "config.json"), str):
        raise WeightsUnavailableError(f"{key}: {source!r} is not cached and this machine is offline; {_hint(key, 'folder')}")


