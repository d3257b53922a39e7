"""Episode files: one compressed HDF5 file per successful demonstration.

Layout of ``<data_dir>/<task>-<split>/<seed:09d>.h5``::

    attrs: format, format_version, task, split, seed, package_version, label_spec (JSON),
           config (JSON: mode, camera), episode_info (JSON), n_steps, reward, success,
           task_source (cliport6d.task.task_source of the code that made it; absent in older files)
    steps/<t>/  (t = 0 .. n_steps-1)
        color  (H, W, 3) uint8     height (H, W) float32     valid (H, W) bool
        attrs: instruction (str), reward (float, after the step)
        keypoints/<field>  arrays with leading axis K (see cliport6d.data.labels.encode)
        views/<camera>/{rgb, depth, seg}   only when raw images are kept

Files are written to a temporary name and renamed, so a crash never leaves a half-written
episode under the final name. :func:`read_episode` validates and names the file in every error.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import h5py
import numpy as np

import cliport6d
from cliport6d.data.labels import LabelSpec
from cliport6d.io import atomic_path
from cliport6d.perception import TopDown

FORMAT = "cliport6d-episode"
FORMAT_VERSION = 1
KEYPOINT_FIELDS = ("position", "quat", "rc", "yaw", "yaw_bin", "z", "roll", "pitch", "roll_bin", "pitch_bin",
                   "gripper", "approach", "retreat", "yaw_symmetry")
# Fields that files written before them lack, read as this value per keypoint (no symmetry).
DEFAULT_KEYPOINT_FIELDS = {"yaw_symmetry": 1}


class EpisodeFileError(ValueError):
    """An episode file that is missing, truncated, foreign, or made for another spec."""


class StaleEpisodeError(EpisodeFileError):
    """An episode made by another version of its task's code (:func:`cliport6d.task.task_source`)."""


@dataclass
class Step:
    color: np.ndarray
    height: np.ndarray
    valid: np.ndarray
    instruction: str
    reward: float
    keypoints: dict[str, np.ndarray]
    views: dict[str, dict[str, np.ndarray]] | None = None


@dataclass
class Episode:
    path: Path
    task: str
    task_source: str  # '' in files written before it was recorded
    split: str
    seed: int
    label_spec: dict
    info: dict
    config: dict
    steps: list[Step]
    reward: float


def episode_path(data_dir: str | Path, task: str, split: str, seed: int) -> Path:
    return Path(data_dir) / f"{task}-{split}" / f"{seed:09d}.h5"


def write_episode(path: str | Path, *, task: str, split: str, seed: int, label_spec: LabelSpec,
                  config: Mapping[str, Any], info: Mapping[str, Any], steps: list[dict[str, Any]], reward: float,
                  task_source: str = "") -> Path:
    """Write one episode atomically. Each step dict holds ``topdown`` (TopDown), ``instruction``,
    ``reward``, ``keypoints`` (labels.encode output) and optionally ``views`` {camera: {rgb, depth, seg}};
    ``task_source`` is the digest of the task's code (:func:`cliport6d.task.task_source`)."""
    path = Path(path)
    comp = dict(compression="gzip", compression_opts=4)
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs.update(format=FORMAT, format_version=FORMAT_VERSION, task=task, split=split, seed=int(seed),
                       package_version=cliport6d.__version__, label_spec=json.dumps(label_spec.to_dict()),
                       config=json.dumps(config, default=str), episode_info=json.dumps(info, default=str),
                       n_steps=len(steps), reward=float(reward), success=bool(reward >= 1 - 1e-6), task_source=task_source)
        for t, s in enumerate(steps):
            g = f.create_group(f"steps/{t}")
            td: TopDown = s["topdown"]
            g.create_dataset("color", data=td.color, **comp)
            g.create_dataset("height", data=td.height, **comp)
            g.create_dataset("valid", data=td.valid, **comp)
            g.attrs["instruction"] = s["instruction"]
            g.attrs["reward"] = float(s["reward"])
            for k in KEYPOINT_FIELDS:
                g.create_dataset(f"keypoints/{k}", data=np.asarray(s["keypoints"][k]))
            for cam, imgs in (s.get("views") or {}).items():
                for k, v in imgs.items():
                    g.create_dataset(f"views/{cam}/{k}", data=v, **comp)
    return path


def _open(path: Path, expect_spec: LabelSpec | None, expect_source: str | None = None) -> tuple[h5py.File, dict]:
    if not path.is_file():
        raise EpisodeFileError(f"{path}: no such episode file (generate demos with scripts/demos.py)")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise EpisodeFileError(f"{path}: not a readable HDF5 file ({e}); it may be truncated: delete it and re-run scripts/demos.py, which resumes") from e
    fmt = f.attrs.get("format")
    if fmt != FORMAT:
        f.close()
        raise EpisodeFileError(f"{path}: not a cliport6d episode file (format attribute {fmt!r})")
    if int(f.attrs["format_version"]) != FORMAT_VERSION:
        version = f.attrs["format_version"]
        f.close()
        raise EpisodeFileError(f"{path}: episode format version {version} but this code reads {FORMAT_VERSION}")
    spec = json.loads(f.attrs["label_spec"])
    # Only the map grid must match: discrete rotation labels are recomputed from the stored angles.
    if expect_spec is not None and spec["heightmap"] != expect_spec.heightmap.to_dict():
        f.close()
        raise EpisodeFileError(
            f"{path}: made for another mode/spec (heightmap {spec['heightmap']}) than requested "
            f"({expect_spec.heightmap.to_dict()}); regenerate demos with the same mode config or train "
            "with the mode the demos were made for")
    source = str(f.attrs.get("task_source", ""))
    # A file from before the digest was recorded cannot be checked, and is read as it is.
    if expect_source and source and source != expect_source:
        task = f.attrs["task"]
        f.close()
        raise StaleEpisodeError(
            f"{path}: made by another version of task {task}'s code (task_source {source}, now {expect_source}): "
            f"its scene or oracle changed since. Remake the demos (scripts/demos.py ... stale=replace), "
            "or use them as they are (train.py allow_stale_demos=true)")
    return f, spec


def check_episode(path: str | Path, expect_spec: LabelSpec | None = None, expect_source: str | None = None) -> None:
    """Validate an episode file's header (format, version, spec, task source, step groups) without
    reading arrays; ``expect_source`` rejects files made by other task code (:class:`StaleEpisodeError`)."""
    path = Path(path)
    f, _ = _open(path, expect_spec, expect_source)
    with f:
        missing = [t for t in range(int(f.attrs["n_steps"])) if f"steps/{t}/keypoints/rc" not in f]
        if missing:
            raise EpisodeFileError(f"{path}: incomplete episode (steps {missing} missing); delete it and re-run scripts/demos.py")


def read_episode(path: str | Path, expect_spec: LabelSpec | None = None, load_views: bool = False,
                 expect_source: str | None = None) -> Episode:
    """Read and validate an episode file; ``expect_spec`` rejects files made for another spec,
    ``expect_source`` those made by other task code (:class:`StaleEpisodeError`)."""
    path = Path(path)
    f, spec = _open(path, expect_spec, expect_source)
    with f:
        try:
            steps = []
            for t in range(int(f.attrs["n_steps"])):
                g = f[f"steps/{t}"]
                views = None
                if load_views and "views" in g:
                    views = {cam: {k: g[f"views/{cam}/{k}"][()] for k in g[f"views/{cam}"]} for cam in g["views"]}
                steps.append(Step(
                    color=g["color"][()], height=g["height"][()], valid=g["valid"][()],
                    instruction=str(g.attrs["instruction"]), reward=float(g.attrs["reward"]),
                    keypoints=_keypoints(g["keypoints"]), views=views,
                ))
        except (KeyError, OSError, ValueError) as e:
            raise EpisodeFileError(f"{path}: corrupt or incomplete episode ({e}); delete it and re-run scripts/demos.py") from e
        return Episode(path=path, task=str(f.attrs["task"]), task_source=str(f.attrs.get("task_source", "")),
                       split=str(f.attrs["split"]), seed=int(f.attrs["seed"]), label_spec=spec,
                       info=json.loads(f.attrs["episode_info"]), config=json.loads(f.attrs["config"]),
                       steps=steps, reward=float(f.attrs["reward"]))


def _keypoints(g: h5py.Group) -> dict[str, np.ndarray]:
    out = {k: g[k][()] for k in KEYPOINT_FIELDS if k not in DEFAULT_KEYPOINT_FIELDS or k in g}
    k = len(out["rc"])
    for name, value in DEFAULT_KEYPOINT_FIELDS.items():
        out.setdefault(name, np.full(k, value, np.int64))
    return out


def list_episodes(data_dir: str | Path, task: str, split: str) -> list[Path]:
    """Episode files of ``task``/``split`` in seed order (temporary files excluded)."""
    d = Path(data_dir) / f"{task}-{split}"
    return sorted(p for p in d.glob("*.h5") if not p.name.startswith(".")) if d.is_dir() else []
