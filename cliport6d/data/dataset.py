"""Training samples from episode files: one sample per decision step, batched for the model.

Batch layout (what ``cliport6d.models`` consumes)::

    color (B, H, W, 3) uint8     height (B, H, W) float32 metres above z_min     instruction list[str]
    kp_rc (B, K, 2) int64        kp_yaw_bin (B, K) int64    kp_z (B, K) float32
    kp_roll_bin, kp_pitch_bin (B, K) int64                  kp_gripper (B, K) float32 (1 = closed)
    kp_yaw_symmetry (B, K) int64 n_keypoints (B,) int64       (K = the batch's longest sequence; padding beyond n_keypoints)

Discrete rotation bins are computed here from the stored angles with the training mode's
:class:`~cliport6d.data.labels.LabelSpec`, after augmentation has turned the yaw; yaw bins are
canonical (:func:`~cliport6d.data.labels.canonical_yaw_bin`), so the turned picture of a cube
gets one label whichever quarter turn the oracle grasped it at.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Iterator, Mapping, Sequence

import numpy as np
import torch

from cliport6d.data.augment import augment_sample
from cliport6d.data.episodes import list_episodes, read_episode
from cliport6d.data.labels import LabelSpec, canonical_yaw_bin
from cliport6d.geometry import yaw_to_bin


BALANCES = ("tasks", "steps")
# The labels of an episode step (:func:`cliport6d.data.labels.encode`) a training sample carries.
SAMPLE_LABELS = ("rc", "yaw", "z", "roll", "pitch", "gripper", "position", "yaw_symmetry")


class DatasetError(ValueError):
    """Missing or insufficient demonstrations."""


class DemoDataset:
    """The first ``n_demos`` episodes of each task's ``split``, held in memory.

    Args:
        data_dir: folder with ``<task>-<split>/`` episode folders (``scripts/demos.py``).
        tasks: task names; :meth:`batches` draws over them as its ``balance`` says.
        n_demos: episodes per task (an error if fewer exist).
        task_sources: each task's :func:`cliport6d.task.task_source`; an episode made by other code
            of its task is refused (:class:`~cliport6d.data.episodes.StaleEpisodeError`). None: not checked.
    """

    def __init__(self, data_dir: str | Path, tasks: Sequence[str], split: str, n_demos: int, spec: LabelSpec,
                 task_sources: Mapping[str, str] | None = None):
        self.spec = spec
        self.samples: list[dict] = []
        self.episodes: dict[str, list[Path]] = {}
        for task in tasks:
            files = list_episodes(data_dir, task, split)[:n_demos]
            if len(files) < n_demos:
                raise DatasetError(
                    f"{Path(data_dir) / f'{task}-{split}'}: {len(files)} episodes, {n_demos} requested; make them with "
                    f".venv/bin/python scripts/demos.py task={task} split={split} n={n_demos} data_dir={data_dir} mode=<same mode>")
            self.episodes[task] = files
            for f in files:
                ep = read_episode(f, expect_spec=spec, expect_source=(task_sources or {}).get(task))
                for t, s in enumerate(ep.steps):
                    self.samples.append({
                        "task": task, "episode": f.name, "t": t, "color": s.color, "height": s.height, "valid": s.valid,
                        "instruction": s.instruction, **{name: s.keypoints[name] for name in SAMPLE_LABELS},
                    })
        if not self.samples:
            raise DatasetError(f"no training steps found for tasks {list(tasks)} in {data_dir}")

    @functools.cached_property
    def task_samples(self) -> list[np.ndarray]:
        """The sample indices of each task, in the order the tasks were given."""
        tasks = list(dict.fromkeys(x["task"] for x in self.samples))
        return [np.array([i for i, x in enumerate(self.samples) if x["task"] == t]) for t in tasks]

    def __len__(self) -> int:
        return len(self.samples)

    def sample(self, i: int, rng: np.random.Generator | None = None, max_rotation: float = np.pi) -> dict:
        """Sample ``i``, SE(2)-augmented (turned by at most ``max_rotation`` radians) when ``rng`` is given."""
        s = self.samples[i]
        return augment_sample(s, self.spec.heightmap, rng, max_rotation) if rng is not None else s

    def batches(self, batch_size: int, rng: np.random.Generator, augment: bool = True, max_rotation: float = np.pi,
                order_rng: np.random.Generator | None = None, shard: tuple[int, int] = (0, 1),
                balance: str = "tasks") -> Iterator[dict]:
        """An endless stream of shuffled batches (deterministic for given generator states);
        ``augment``: each sample SE(2)-augmented with ``rng``, turned by at most ``max_rotation``
        radians. ``order_rng`` (default ``rng``) draws the order; with ``shard=(rank, world)`` the
        order is cut into global batches of ``world * batch_size`` and this stream yields the
        ``rank``-th slice of each: processes whose ``order_rng`` share a seed get disjoint slices of
        one draw (disjoint samples while the dataset holds at least one global batch and draws
        without replacement; below that, and under task balance, draws may repeat).

        ``balance`` (with several tasks): ``"tasks"`` draws each sample's task uniformly, then one
        of its steps (with replacement), so a task of six steps per episode is seen as often as one
        of a single step; ``"steps"`` shuffles all steps of all tasks together, so tasks count by
        their number of steps. With one task both are the same shuffle."""
        if balance not in BALANCES:
            raise ValueError(f"unknown task balance {balance!r}; expected one of {BALANCES}")
        n = len(self.samples)
        order_rng = rng if order_rng is None else order_rng
        rank, world = shard
        size = batch_size * world
        while True:
            if balance == "tasks" and len(self.task_samples) > 1:
                t = order_rng.integers(0, len(self.task_samples), size)
                chunks = [np.array([self.task_samples[j][order_rng.integers(0, len(self.task_samples[j]))] for j in t])]
            elif n < size:  # fewer samples than one global batch: draw with replacement
                chunks = [order_rng.integers(0, n, size)]
            else:  # an epoch of full global batches, the remainder dropped
                order = order_rng.permutation(n)
                chunks = [order[i:i + size] for i in range(0, n - size + 1, size)]
            for idx in chunks:
                mine = idx[rank * batch_size:(rank + 1) * batch_size]
                yield collate([self.sample(int(i), rng if augment else None, max_rotation) for i in mine], self.spec)


def collate(samples: Sequence[dict], spec: LabelSpec) -> dict:
    """Stack samples into the batch layout of the module docstring."""
    lengths = np.array([len(s["rc"]) for s in samples])
    k_max = int(lengths.max())
    b = len(samples)

    def padded(key: str, dtype, width: int | None = None, missing: int | None = None) -> np.ndarray:
        """``key`` of every sample, zero-padded; with ``missing``, samples without ``key`` (and the
        padding) hold that value."""
        out = np.full((b, k_max) + ((width,) if width else ()), 0 if missing is None else missing, dtype)
        for i, s in enumerate(samples):
            if missing is None or key in s:
                out[i, : len(s[key])] = s[key]
        return out

    rp = spec.roll_pitch_to_bin
    symmetry = padded("yaw_symmetry", np.int64, missing=1)  # samples made without the field: no symmetry
    valid = np.arange(k_max)[None] < lengths[:, None]
    yaw_bin = canonical_yaw_bin(yaw_to_bin(padded("yaw", np.float64), spec.n_rotations), symmetry, spec.n_rotations, valid)
    return {
        "color": torch.from_numpy(np.stack([s["color"] for s in samples])),
        "height": torch.from_numpy(np.stack([s["height"] for s in samples]).astype(np.float32)),
        "instruction": [s["instruction"] for s in samples],
        "kp_rc": torch.from_numpy(padded("rc", np.int64, 2)),
        "kp_yaw_bin": torch.from_numpy(yaw_bin),
        "kp_yaw_symmetry": torch.from_numpy(symmetry),
        "kp_z": torch.from_numpy(padded("z", np.float32)),
        "kp_roll_bin": torch.from_numpy(rp(padded("roll", np.float64))),
        "kp_pitch_bin": torch.from_numpy(rp(padded("pitch", np.float64))),
        "kp_gripper": torch.from_numpy(padded("gripper", np.float32)),
        "n_keypoints": torch.from_numpy(lengths.astype(np.int64)),
    }
