"""Writing files so a crash never leaves a half-written one under the final name (results,
checkpoints, episodes, pictures), turning numpy values into ones JSON can hold, and the names
evaluation gives its result files and picture folders (the HTML browser reads them back)."""

from __future__ import annotations

import contextlib
import json
import os
import re
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path to write ``path``'s new contents to; renamed over ``path`` when the block
    ends normally, removed when it raises (``path`` keeps its old contents).

    The temporary file is in the same folder (``os.replace`` is atomic only within one file system)
    and hidden, ending in ``.tmp`` (readers that glob ``*.json`` or ``*.h5`` skip it); a killed
    process leaves at most that hidden file. Writers that choose a format by the file name
    (matplotlib) must be told the format.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through :func:`atomic_path`; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json_atomic(path: str | Path, obj: Any, indent: int = 1) -> Path:
    """``obj`` as indented JSON (key order kept) through :func:`write_text_atomic`."""
    return write_text_atomic(path, json.dumps(obj, indent=indent, sort_keys=False) + "\n")


def json_safe(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays turned into Python values, tuples into lists and every
    mapping key into a string, at any depth (``json.dumps`` rejects numpy values and tuple keys)."""
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    return obj


def safe_name(text: str) -> str:
    """``text`` with every character outside ``[A-Za-z0-9_.+-]`` replaced by ``_`` (a file name or
    URL part that needs no quoting)."""
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", text)


def result_name(task: str, split: str, agent: str, n_demos: int | None, checkpoint: str) -> str:
    """The result JSON's file name for one (task, split, agent, n_demos, checkpoint file name)."""
    tag = f"n{n_demos}" if n_demos is not None else "n-"
    return safe_name(f"{task}-{split}-{agent}-{tag}-{checkpoint}") + ".json"


def timing_file(result_file: str | Path) -> Path:
    """Where evaluation puts the wall-clock seconds of each episode of ``result_file``:
    ``<results>/timing/<result file name>``. Timings differ from run to run, so they stay out of
    the result JSON (which a re-run writes again byte for byte)."""
    result_file = Path(result_file)
    return result_file.parent / "timing" / result_file.name


def episode_viz_dir(result_file: str | Path, episode: int) -> Path:
    """Where evaluation puts episode ``episode``'s pictures (``save_viz`` / ``save_video``):
    ``<results>/viz/<result file name without .json>/episodeNNN/``."""
    result_file = Path(result_file)
    return result_file.parent / "viz" / result_file.name.removesuffix(".json") / f"episode{episode:03d}"
