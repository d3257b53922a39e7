"""Writing result files so a crash never leaves a half-written one under the final name, and the
names evaluation gives its result files and picture folders (the HTML browser reads them back)."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to a temporary file beside ``path``, then rename it over ``path``; returns ``path``.

    The temporary file is in the same folder (``os.replace`` is atomic only within one file system)
    and hidden, ending in ``.tmp`` (readers that glob ``*.json`` skip it). If writing raises, it is
    removed and ``path`` keeps its old contents; a killed process leaves at most that hidden file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_json_atomic(path: str | Path, obj: Any, indent: int = 1) -> Path:
    """``obj`` as indented JSON (key order kept) through :func:`write_text_atomic`."""
    return write_text_atomic(path, json.dumps(obj, indent=indent, sort_keys=False) + "\n")


def safe_name(text: str) -> str:
    """``text`` with every character outside ``[A-Za-z0-9_.+-]`` replaced by ``_`` (a file name or
    URL part that needs no quoting)."""
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", text)


def result_name(task: str, split: str, agent: str, n_demos: int | None, checkpoint: str) -> str:
    """The result JSON's file name for one (task, split, agent, n_demos, checkpoint file name)."""
    tag = f"n{n_demos}" if n_demos is not None else "n-"
    return safe_name(f"{task}-{split}-{agent}-{tag}-{checkpoint}") + ".json"


def episode_viz_dir(result_file: str | Path, episode: int) -> Path:
    """Where evaluation puts episode ``episode``'s pictures (``save_viz`` / ``save_video``):
    ``<results>/viz/<result file name without .json>/episodeNNN/``."""
    result_file = Path(result_file)
    return result_file.parent / "viz" / result_file.name.removesuffix(".json") / f"episode{episode:03d}"
