"""Keypoint actions <-> the discrete labels the model is trained on, for one mode's spec.

Per keypoint k of a step: ``rc`` (row, col) cell of the TCP position on the heightmap spec;
``yaw`` (radians) and ``yaw_bin`` of ``n_rotations``; ``z`` metres above the spec's z_min;
``roll`` / ``pitch`` (radians) and their bins; ``gripper`` (1 closed, 0 open); ``yaw_symmetry``
(the action's, :class:`~cliport6d.actions.KeypointSequence`, repeated per keypoint). All rotations
are the keypoint's, relative to the top-down grasp, in the package Euler convention. ``yaw_bin``
is canonical: the action turned by the multiple of its symmetry's turn that
:func:`canonical_yaw_bin` picks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from cliport6d.actions import Keypoint, KeypointSequence
from cliport6d.geometry import HeightmapSpec, bin_to_yaw, yaw_to_bin
from cliport6d.sim.gripper import WRIST_YAW_RANGE


@dataclass(frozen=True)
class LabelSpec:
    """How a mode discretises actions (from ``configs/mode/*.yaml``)."""

    heightmap: HeightmapSpec
    n_rotations: int
    roll_pitch_bins: int
    max_keypoints: int
    sixdof: bool
    approach: float = 0.1

    @classmethod
    def from_config(cls, mode: Mapping[str, Any]) -> "LabelSpec":
        return cls(HeightmapSpec.from_config(mode["heightmap"]), int(mode["n_rotations"]), int(mode["roll_pitch_bins"]),
                   int(mode["max_keypoints"]), bool(mode["sixdof"]), float(mode.get("approach", 0.1)))

    def to_dict(self) -> dict:
        return {"heightmap": self.heightmap.to_dict(), "n_rotations": self.n_rotations, "roll_pitch_bins": self.roll_pitch_bins,
                "max_keypoints": self.max_keypoints, "sixdof": self.sixdof,
                "approach": self.approach}

    # Roll and pitch bins are circular like yaw's (bin k centred on 2 pi k / n), so 0 and +-90 deg,
    # the angles grasps use most, are bin centres.
    def roll_pitch_to_bin(self, a: np.ndarray) -> np.ndarray:
        return yaw_to_bin(a, max(self.roll_pitch_bins, 1))

    def bin_to_roll_pitch(self, k: np.ndarray) -> np.ndarray:
        return bin_to_yaw(k, max(self.roll_pitch_bins, 1))


def canonical_yaw_bin(yaw_bin: np.ndarray, symmetry: np.ndarray, n_rotations: int,
                      valid: np.ndarray | None = None) -> np.ndarray:
    """Yaw bins ``(..., K)`` of actions of K keypoints, each action turned as a whole to one
    representative of its equivalent turns: ``symmetry (..., K)`` int, the action's
    ``yaw_symmetry`` (read from keypoint 0); ``valid (..., K)`` bool, the labelled keypoints
    (default all; padding is turned along but not looked at) -> ``(..., K)`` int64 bins.

    With symmetry s the equivalent turns are the multiples of ``p = n / g`` bins, g = gcd(s, n) (a
    turn of 2 pi / s that is no whole number of bins is no equivalence: a pentagon in 12 bins keeps
    its label). Of the g turned actions, the label is the first, counting from the one whose
    keypoint 0 lies in ``[b0, b0 + p)`` (b0 the first bin centred inside the wrist's range,
    ``WRIST_YAW_RANGE``) in steps of p, whose every labelled keypoint lies inside that range, so the
    label is one the wrist reaches with straight moves where any turn of it is; if none is, the
    first. The turns between keypoints stay as they were. The choice depends only on the set of
    turned actions, so every member of it gets the same label.
    """
    b = np.asarray(yaw_bin, dtype=np.int64)
    s = np.broadcast_to(np.asarray(symmetry, dtype=np.int64), b.shape)
    ok = np.ones(b.shape, bool) if valid is None else np.broadcast_to(np.asarray(valid, bool), b.shape)
    if b.shape[-1] == 0:
        return b
    width = 2 * np.pi / n_rotations
    b0 = int(np.ceil(WRIST_YAW_RANGE[0] / width - 1e-9))
    b1 = int(np.floor(WRIST_YAW_RANGE[1] / width + 1e-9))
    g = np.gcd(np.maximum(s[..., :1], 1), n_rotations)
    period = n_rotations // g
    first = b[..., :1]
    base = np.where(g > 1, b0 + (first - b0) % period - first, 0)
    chosen = base  # where no turn keeps every keypoint in range
    found = g <= 1
    for j in range(int(g.max())):
        shift = base + j * period
        turned = (b + shift) % n_rotations
        fits = np.all(((turned >= b0) & (turned <= b1)) | ~ok, axis=-1, keepdims=True) & (j < g)
        chosen = np.where(~found & fits, shift, chosen)
        found |= fits
    return ((b + chosen) % n_rotations).astype(np.int64)


def encode(action: KeypointSequence, spec: LabelSpec) -> dict[str, np.ndarray]:
    """Labels of one action: arrays with a leading keypoint axis K (see the module docstring)."""
    pos = np.stack([kp.position for kp in action])
    euler = np.stack([kp.euler for kp in action])
    symmetry = np.full(len(action), action.yaw_symmetry, np.int64)
    z0 = spec.heightmap.bounds[2][0]
    return {
        "position": pos.astype(np.float32),
        "quat": np.stack([kp.quat for kp in action]).astype(np.float32),
        "rc": spec.heightmap.world_to_pixel(pos).astype(np.int64),
        "yaw": euler[:, 2].astype(np.float32),
        "yaw_bin": canonical_yaw_bin(yaw_to_bin(euler[:, 2], spec.n_rotations), symmetry, spec.n_rotations),
        "z": (pos[:, 2] - z0).astype(np.float32),
        "roll": euler[:, 0].astype(np.float32),
        "pitch": euler[:, 1].astype(np.float32),
        "roll_bin": spec.roll_pitch_to_bin(euler[:, 0]),
        "pitch_bin": spec.roll_pitch_to_bin(euler[:, 1]),
        "gripper": np.array([kp.gripper for kp in action], np.float32),
        "approach": np.array([kp.approach for kp in action], np.float32),
        "retreat": np.array([kp.retreat for kp in action], np.float32),
        "yaw_symmetry": symmetry,
    }


def decode(rc: np.ndarray, yaw_bin: np.ndarray, z: np.ndarray, roll_bin: np.ndarray, pitch_bin: np.ndarray,
           gripper: np.ndarray, spec: LabelSpec) -> KeypointSequence:
    """Discrete predictions (K,) / (K, 2) -> an executable action.

    Planar mode uses CLIPort's primitive: roll = pitch = 0 and each keypoint approached and left
    ``spec.approach`` metres along z; 6-DoF keypoints are reached directly.
    """
    pos = spec.heightmap.pixel_to_world(np.asarray(rc), height=np.asarray(z, dtype=np.float64))
    yaw = bin_to_yaw(np.asarray(yaw_bin), spec.n_rotations)
    roll = spec.bin_to_roll_pitch(np.asarray(roll_bin)) if spec.sixdof else np.zeros(len(pos))
    pitch = spec.bin_to_roll_pitch(np.asarray(pitch_bin)) if spec.sixdof else np.zeros(len(pos))
    lift = 0.0 if spec.sixdof else spec.approach
    return KeypointSequence(tuple(
        Keypoint.from_euler(pos[k], (roll[k], pitch[k], yaw[k]), gripper=float(gripper[k] >= 0.5), approach=lift, retreat=lift)
        for k in range(len(pos))
    ))
