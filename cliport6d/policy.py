"""Policies: the learned model (heatmaps -> keypoints), and the random and oracle baselines.

Every policy is called as ``policy(topdown, instruction, env) -> KeypointSequence | None`` by
:func:`cliport6d.rollout.run_episode`, and its action runs through the same executor as the oracle's.
Only the oracle and options named ``privileged_*`` read simulator state; they are off by default.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, PUSH_HEIGHT, Keypoint, KeypointSequence, push
from cliport6d.data.labels import LabelSpec, decode, encode
from cliport6d.geometry import bin_to_yaw
from cliport6d.perception import TopDown


PRIMITIVES = ("pick_place", "push")


@dataclass(frozen=True)
class PlanarPrimitive:
    """How planar mode turns (cell, yaw) pairs into Panda keypoints, with z from the heightmap.

    kind: ``pick_place`` (CLIPort's) or ``push`` (the task's ``Task.primitive``; demo labels store
    only the cells, so decoding needs the task's word). pick: ``pick_depth`` metres below the
    highest point around the cell (fingers need depth to grasp; the window tolerates sparse cells);
    place: ``place_clearance`` above the surface there; push: ``push_height`` above the table (the
    grid's floor), whatever the map shows at the cells; approach: metres each keypoint is approached
    and left along z (None: the mode's ``approach``).
    """

    kind: str = "pick_place"
    pick_depth: float = 0.02
    place_clearance: float = 0.05
    min_z: float = 0.01
    window: int = 1
    push_height: float = PUSH_HEIGHT
    approach: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in PRIMITIVES:
            raise ValueError(f"unknown planar primitive '{self.kind}'; expected one of {PRIMITIVES}")

    @classmethod
    def from_mode(cls, mode: dict) -> "PlanarPrimitive":
        keys = ("pick_depth", "place_clearance", "min_z", "window", "push_height")
        return cls(**{k: float(mode[k]) if k != "window" else int(mode[k]) for k in keys if k in mode})

    def for_task(self, env: Any) -> "PlanarPrimitive":
        """This primitive as ``env``'s task uses it: its ``Task.primitive`` kind and the heights its
        objects need (``Task.primitive_heights``, e.g. a rope's 2 cm lift); unchanged without a task."""
        task = getattr(env, "unwrapped", None)
        if task is None:
            return self
        return replace(self, kind=getattr(task, "primitive", self.kind), **dict(getattr(task, "primitive_heights", {})))

    def surface(self, height: np.ndarray, rc: tuple[int, int]) -> float:
        r, c = rc
        w = self.window
        return float(height[max(0, r - w): r + w + 1, max(0, c - w): c + w + 1].max())

    def keypoints(self, cells: np.ndarray, yaws: np.ndarray, height: np.ndarray, spec: LabelSpec) -> KeypointSequence:
        """The primitive's action from two (cell, yaw) pairs: ``cells`` (2, 2) int rows / columns,
        ``yaws`` (2,) radians, ``height`` (H, W) the top-down height map the cells index.

        ``pick_place`` (CLIPort's): grasp at the first, release at the second. ``push``: sweep the
        closed fingers from the first cell to the second (:func:`cliport6d.actions.push`); the yaws
        are not used, the sweep direction sets the fingers' yaw (as CLIPort's push ignores its
        rotations). Every planar policy executes through this, so a label-perfect prediction
        executes exactly as the oracle's rounded labels do.
        """
        cells = np.asarray(cells)
        lift = spec.approach if self.approach is None else self.approach
        if self.kind == "push":
            # On the table (the grid's floor) at both ends: a sweep that rose over a block at the
            # end cell would slide over the pile instead of pushing it.
            pos = [spec.heightmap.pixel_to_world(rc, height=self.push_height) for rc in cells]
            if np.allclose(pos[0][:2], pos[1][:2]):  # both cells the same: a push of the cell's width
                pos[1] = pos[1] + [spec.heightmap.pixel_size, 0.0, 0.0]
            return push(pos[0], pos[1], approach=lift)
        out = []
        for k, (rc, yaw) in enumerate(zip(cells, np.asarray(yaws))):
            surface = self.surface(height, (int(rc[0]), int(rc[1])))
            z = surface - self.pick_depth if k == 0 else surface + self.place_clearance
            pos = spec.heightmap.pixel_to_world(np.asarray(rc), height=max(z, self.min_z))
            out.append(Keypoint.from_euler(pos, (0.0, 0.0, float(yaw)), gripper=GRIPPER_CLOSED if k == 0 else GRIPPER_OPEN,
                                           approach=lift, retreat=lift))
        return KeypointSequence(tuple(out))


def labels_to_action(rc: np.ndarray, yaw_bin: np.ndarray, z: np.ndarray, roll_bin: np.ndarray, pitch_bin: np.ndarray,
                     gripper: np.ndarray, height: np.ndarray, spec: LabelSpec, primitive: PlanarPrimitive) -> KeypointSequence:
    """The one way from per-keypoint labels to the executed action, for a model's prediction and
    for ``agent=oracle_labels`` alike: ``rc (K, 2)`` cells, ``yaw_bin``/``roll_bin``/``pitch_bin
    (K,)`` bins, ``z (K,)`` metres above z_min, ``gripper (K,)`` closed probability (or state),
    ``height (H, W)`` the top-down map the cells index. Planar: ``primitive`` (the task's,
    :meth:`PlanarPrimitive.for_task`: pick and place or push, z from the heightmap; z, roll, pitch
    and gripper are not used); 6-DoF: :func:`labels.decode`."""
    if not spec.sixdof:
        return primitive.keypoints(np.asarray(rc), bin_to_yaw(np.asarray(yaw_bin), spec.n_rotations), height, spec)
    return decode(rc, yaw_bin, z, roll_bin, pitch_bin, gripper, spec)


class ModelPolicy:
    """A trained :class:`~cliport6d.models.CLIPort6D` as a policy.

    Args:
        privileged_keypoint_count: VLMbench's protocol: cut the predicted sequence to the oracle's
            keypoint count instead of the learned stop (reads the oracle: privileged).
        privileged_gripper: take gripper states from the oracle's action (privileged).
    """

    def __init__(self, model, spec: LabelSpec, mode: dict, privileged_keypoint_count: bool = False,
                 privileged_gripper: bool = False):
        self.model = model.eval()
        self.spec = spec
        self.primitive = PlanarPrimitive.from_mode(mode)
        self.privileged_keypoint_count = privileged_keypoint_count
        self.privileged_gripper = privileged_gripper
        self.last_prediction = None

    @property
    def privileged(self) -> bool:
        return self.privileged_keypoint_count or self.privileged_gripper

    def __call__(self, topdown: TopDown, instruction: str, env: Any) -> KeypointSequence:
        pred = self.model.predict(torch.from_numpy(topdown.color[None]), torch.from_numpy(topdown.height[None]), [instruction])
        self.last_prediction = pred
        kps = pred.keypoints[0]
        oracle = env.unwrapped.oracle() if self.spec.sixdof and self.privileged else None
        if self.privileged_keypoint_count and oracle is not None:
            kps = kps[: len(oracle)]
        gripper = np.array([GRIPPER_OPEN if p.gripper is None else p.gripper for p in kps], np.float32)
        if self.privileged_gripper and oracle is not None:
            n = min(len(kps), len(oracle))
            gripper[:n] = [kp.gripper for kp in oracle[:n]]
        return labels_to_action(np.array([(p.row, p.col) for p in kps]), np.array([p.yaw_bin for p in kps]),
                                np.array([p.z for p in kps]), self.spec.roll_pitch_to_bin(np.array([p.roll for p in kps])),
                                self.spec.roll_pitch_to_bin(np.array([p.pitch for p in kps])), gripper, topdown.height,
                                self.spec, self.primitive.for_task(env))


class RandomPolicy:
    """Baseline: pick a random occupied cell (height > ``min_height``), place at a random cell,
    random yaws; 6-DoF adds random roll / pitch bins, z and gripper states, and a random length."""

    def __init__(self, spec: LabelSpec, mode: dict, seed: int = 0, min_height: float = 0.01):
        self.spec = spec
        self.primitive = PlanarPrimitive.from_mode(mode)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.min_height = min_height
        self.privileged = False
        self.last_prediction = None

    def reseed(self, episode_seed: int) -> None:
        """Draw the next episode's actions from (seed, episode seed) alone, so that an episode's
        outcome does not depend on which episodes ran before it (a resumed evaluation skips some)."""
        self.rng = np.random.default_rng([self.seed, episode_seed])

    def __call__(self, topdown: TopDown, instruction: str, env: Any) -> KeypointSequence:
        h, w = self.spec.heightmap.shape
        occupied = np.argwhere(topdown.height > self.min_height)
        n = 2 if not self.spec.sixdof else int(self.rng.integers(2, self.spec.max_keypoints + 1))
        cells, yaws, out = [], [], []
        for k in range(n):
            rc = occupied[self.rng.integers(len(occupied))] if (k == 0 and len(occupied)) else self.rng.integers([0, 0], [h, w])
            yaw = float(self.rng.uniform(-np.pi, np.pi))
            cells.append(rc)
            yaws.append(yaw)
            if self.spec.sixdof:
                z = float(self.rng.uniform(0.0, min(0.4, self.spec.heightmap.z_range)))
                rp = self.spec.bin_to_roll_pitch(self.rng.integers(0, self.spec.roll_pitch_bins, 2))
                surface = self.primitive.surface(topdown.height, tuple(rc))
                out.append(Keypoint.from_euler(self.spec.heightmap.pixel_to_world(rc, height=max(z, surface)),
                                               (rp[0], rp[1], yaw), gripper=float(self.rng.random() < 0.5)))
        if not self.spec.sixdof:
            return self.primitive.for_task(env).keypoints(np.array(cells), np.array(yaws), topdown.height, self.spec)
        return KeypointSequence(tuple(out))


class OraclePolicy:
    """The task's scripted expert (privileged by construction: the reference upper bound).

    With ``labels`` (``agent=oracle_labels``) each action is rounded to that mode's training labels
    (cell centres, yaw / roll / pitch bin centres, gripper; the action turned by its
    ``yaw_symmetry`` to the canonical yaw training labels it with) and executed the way
    :class:`ModelPolicy` executes a prediction of those labels, losing the oracle's execution
    options (straight, speed, hold; approach / retreat become the mode's) through
    :func:`labels_to_action`, as a prediction is (planar: z from the heightmap; a push task's
    sweep is rebuilt from its two cells by the task's ``primitive``).
    The score is that of a model that predicts every label exactly: the ceiling the mode's
    discretisation and primitive leave a learned policy.
    """

    privileged = True
    last_prediction = None

    def __init__(self, labels: LabelSpec | None = None, mode: dict | None = None):
        self.labels = labels
        self.primitive = PlanarPrimitive.from_mode(mode or {})

    def __call__(self, topdown: TopDown, instruction: str, env: Any) -> KeypointSequence | None:
        action = env.unwrapped.oracle()
        if action is None or self.labels is None:
            return action
        y = encode(action, self.labels)
        return labels_to_action(y["rc"], y["yaw_bin"], y["z"], y["roll_bin"], y["pitch_bin"], y["gripper"], topdown.height,
                                self.labels, self.primitive.for_task(env))
