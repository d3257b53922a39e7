"""Demonstrations as a LeRobot dataset (format v3.0), written with ``lerobot`` itself.

One LeRobot episode per episode file and one frame per decision step. LeRobot's statistics treat
every feature but images as a vector, so the maps and the keypoints are stored flattened (row-major;
``reshape`` restores them):

    observation.images.color  (H, W, 3) uint8 image    the fused top-down colour map (PNG, lossless)
    observation.height        (H*W,) float32           height above the table per cell (metres)
    observation.valid         (H*W,) bool              cells some camera saw
    action                    (K*10,) float32          K rows of :data:`ACTION_FIELDS`, one per keypoint
    action.mask               (K,) bool                rows that hold a keypoint (the action's length)
    action.cells              (K*2,) int64             each keypoint's (row, col) cell in the maps
    next.reward               (1,) float32             the task's reward after the step
    next.done                 (1,) bool                the episode's last step
    task                      the step's instruction

K is the mode's ``max_keypoints`` (2 in planar mode); rows past an action's length are zero with
``mask`` false. Positions are world metres of the tool centre point; the quaternion (wxyz) is
relative to the top-down grasp (:mod:`cliport6d.actions`). The vector features name their
components (``kp0.x`` ...). Decision steps have no clock, so ``fps`` is 1 and ``timestamp`` counts
steps. ``meta/info.json`` also holds the layout and the map shape under ``cliport6d``.

``lerobot`` is optional (``./scripts/setup.sh`` installs it): only :func:`export` imports it.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from cliport6d.data.episodes import Episode, EpisodeFileError, list_episodes, read_episode
from cliport6d.data.labels import LabelSpec

ACTION_FIELDS = ("x", "y", "z", "qw", "qx", "qy", "qz", "gripper", "approach", "retreat")
FPS = 1
INSTALL_HINT = ("the LeRobot export needs the `lerobot` package: run ./scripts/setup.sh, which installs it "
                "(lerobot 0.4.4 without its torch pins, and the `lerobot` extra of pyproject.toml)")


class ExportError(ValueError):
    """Nothing to export, an output that would overwrite a dataset, or a missing ``lerobot``."""


def features(height: int, width: int, max_keypoints: int) -> dict[str, dict[str, Any]]:
    """LeRobot feature specs of one frame for ``(height, width)`` maps and ``max_keypoints`` rows."""
    cells = height * width
    return {
        "observation.images.color": {"dtype": "image", "shape": (height, width, 3), "names": ["height", "width", "channel"]},
        "observation.height": {"dtype": "float32", "shape": (cells,), "names": None},
        "observation.valid": {"dtype": "bool", "shape": (cells,), "names": None},
        "action": {"dtype": "float32", "shape": (max_keypoints * len(ACTION_FIELDS),),
                   "names": [f"kp{k}.{f}" for k in range(max_keypoints) for f in ACTION_FIELDS]},
        "action.mask": {"dtype": "bool", "shape": (max_keypoints,), "names": [f"kp{k}" for k in range(max_keypoints)]},
        "action.cells": {"dtype": "int64", "shape": (max_keypoints * 2,),
                         "names": [f"kp{k}.{a}" for k in range(max_keypoints) for a in ("row", "col")]},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
        "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    }


def frames(episode: Episode, max_keypoints: int) -> list[dict[str, Any]]:
    """The LeRobot frames of one episode (arrays as :func:`features` describes, plus ``task``)."""
    out = []
    for t, step in enumerate(episode.steps):
        kp = step.keypoints
        n = len(kp["position"])
        if n > max_keypoints:
            raise EpisodeFileError(f"{episode.path}: step {t} has {n} keypoints, more than its spec's max_keypoints {max_keypoints}")
        rows = np.concatenate([kp["position"], kp["quat"], kp["gripper"][:, None], kp["approach"][:, None],
                               kp["retreat"][:, None]], axis=1).astype(np.float32)
        action = np.zeros((max_keypoints, len(ACTION_FIELDS)), np.float32)
        action[:n] = rows
        cells = np.zeros((max_keypoints, 2), np.int64)
        cells[:n] = kp["rc"]
        out.append({
            "observation.images.color": step.color,
            "observation.height": step.height.astype(np.float32).ravel(),
            "observation.valid": step.valid.astype(bool).ravel(),
            "action": action.ravel(),
            "action.mask": np.arange(max_keypoints) < n,
            "action.cells": cells.ravel(),
            "next.reward": np.array([step.reward], np.float32),
            "next.done": np.array([t == len(episode.steps) - 1]),
            "task": step.instruction,
        })
    return out


def export(data_dir: str | Path, task: str, split: str, out: str | Path, repo_id: str | None = None,
           overwrite: bool = False) -> Path:
    """Write ``data_dir/<task>-<split>/*.h5`` as a LeRobot dataset at ``out``; returns ``out``.

    The dataset is built beside ``out`` and renamed into place when complete, so an interrupted
    export leaves no half dataset under ``out`` (and never touches an existing one unless ``overwrite``).
    """
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ImportError as e:
        raise ExportError(f"{INSTALL_HINT} ({e})") from e
    paths = list_episodes(data_dir, task, split)
    if not paths:
        raise ExportError(f"no episodes in {Path(data_dir) / f'{task}-{split}'}: generate them with "
                          f"scripts/demos.py task={task} split={split} data_dir={data_dir}")
    out = Path(out)
    if out.exists() and not overwrite:
        raise ExportError(f"{out} exists: choose another out= or pass overwrite=true")
    first = read_episode(paths[0])
    spec = first.label_spec
    height, width = first.steps[0].color.shape[:2]
    k = int(spec["max_keypoints"])
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    root = staging / "dataset"
    try:
        ds = LeRobotDataset.create(repo_id=repo_id or f"cliport6d/{task}-{split}", fps=FPS, root=root,
                                   features=features(height, width, k), robot_type="panda", use_videos=False)
        seeds = []
        for path in tqdm(paths, desc=f"export {task}-{split}", unit="episode"):
            # another mode's file is refused by read_episode; more keypoints than k by frames()
            episode = first if path == paths[0] else read_episode(path, expect_spec=LabelSpec.from_config(spec))
            seeds.append(episode.seed)
            for frame in frames(episode, k):
                ds.add_frame(frame)
            ds.save_episode()
        ds.finalize()
        _describe(root, task, split, spec, seeds, (height, width))
        if out.exists():  # overwrite: the old dataset is set aside, and deleted only once the new one is in place
            os.replace(out, staging / "replaced")
        os.replace(root, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out


def _describe(root: Path, task: str, split: str, spec: dict, seeds: list[int], map_shape: tuple[int, int]) -> None:
    """Add the layouts and the source of each episode to ``meta/info.json``."""
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["cliport6d"] = {
        "task": task, "split": split, "label_spec": spec, "episode_seeds": seeds,
        "map_shape": list(map_shape), "max_keypoints": int(spec["max_keypoints"]), "action_fields": list(ACTION_FIELDS),
        "observation": "observation.height and observation.valid are the (H, W) maps of map_shape, flattened row-major",
        "action": "action is (max_keypoints, len(action_fields)) flattened row-major, one row per keypoint in order; "
                  "x y z: TCP position (world metres); qw qx qy qz: rotation relative to the top-down grasp; gripper: "
                  "1 closes, 0 opens at the keypoint; approach / retreat: metres above the pose to reach first / rise "
                  "after. action.mask marks the rows that hold a keypoint; action.cells is (max_keypoints, 2) (row, "
                  "col) cells, flattened.",
    }
    info_path.write_text(json.dumps(info, indent=4))
