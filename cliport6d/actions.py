"""The action type shared by oracles and learned policies: a sequence of gripper keypoints.

A :class:`Keypoint` is a target pose of the Panda's tool centre point (TCP) in the world frame,
written relative to a *top-down grasp*: ``rotation = identity`` means the fingers point straight
down with the closing direction along world +y; a yaw turns that grasp about world z, roll and
pitch tilt it (package Euler convention, ``cliport6d.geometry``). So a planar CLIPort action is two
keypoints with pure yaw, and a 6-DoF action may tilt (pouring) or pull sideways (drawers).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Iterator, Sequence

import numpy as np

from cliport6d.geometry import Pose, euler_to_quat, quat_multiply, quat_to_euler

# TCP orientation of the top-down grasp (tool z down, closing axis along world y): a half turn about y.
TOP_DOWN_QUAT = np.array([0.0, 0.0, 1.0, 0.0])

GRIPPER_OPEN = 0.0
GRIPPER_CLOSED = 1.0


@dataclass(frozen=True)
class Keypoint:
    """One gripper target.

    position: (3,) world metres of the TCP; quat: (4,) wxyz rotation relative to the top-down grasp;
    gripper: state to reach at this keypoint (``GRIPPER_CLOSED`` = 1 grasps, ``GRIPPER_OPEN`` = 0 releases);
    approach: metres above the pose (along world z) to reach first, then descend straight; 0 = go direct;
    retreat: metres to rise straight up after the gripper acts; 0 = stay.

    Execution options (defaults reproduce the plain behaviour; demo labels do not store them, so an
    oracle must not *need* them to succeed):
    straight: reach this pose by a straight SE(3) (screw) motion only, never an RRT detour; for moves
    while the gripper holds a handle or a cup (a detour would tear the drawer or spill);
    speed: fraction in (0, 1] of the executor's joint speed for the move to this pose;
    hold: seconds to stay at the pose before the gripper acts (e.g. while a tilted cup drains).
    """

    position: np.ndarray
    quat: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    gripper: float = GRIPPER_OPEN
    approach: float = 0.0
    retreat: float = 0.0
    straight: bool = False
    speed: float = 1.0
    hold: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", np.asarray(self.position, dtype=np.float64).reshape(3))
        object.__setattr__(self, "quat", Pose(np.zeros(3), self.quat).quat)

    @classmethod
    def from_euler(cls, position: Sequence[float], euler: Sequence[float], **kw) -> "Keypoint":
        return cls(np.asarray(position), euler_to_quat(np.asarray(euler, dtype=np.float64)), **kw)

    @property
    def euler(self) -> np.ndarray:
        """(roll, pitch, yaw) of the keypoint relative to the top-down grasp."""
        return quat_to_euler(self.quat)

    def tcp_pose(self) -> Pose:
        """The world pose the Panda's TCP must reach."""
        return Pose(self.position, quat_multiply(self.quat, TOP_DOWN_QUAT))

    def with_(self, **changes) -> "Keypoint":
        return replace(self, **changes)


@dataclass(frozen=True)
class KeypointSequence:
    """An action: keypoints executed in order."""

    keypoints: tuple[Keypoint, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "keypoints", tuple(self.keypoints))
        if not self.keypoints:
            raise ValueError("a KeypointSequence needs at least one keypoint")

    def __len__(self) -> int:
        return len(self.keypoints)

    def __iter__(self) -> Iterator[Keypoint]:
        return iter(self.keypoints)

    def __getitem__(self, i: int) -> Keypoint:
        return self.keypoints[i]


def pick_place(pick: Pose | Sequence[float], place: Pose | Sequence[float], pick_yaw: float = 0.0,
               place_yaw: float = 0.0, approach: float = 0.1) -> KeypointSequence:
    """CLIPort's primitive as two keypoints: grasp at ``pick``, release at ``place``, each approached
    and left straight along z by ``approach`` metres. Positions are (3,) world TCP targets."""
    p0 = pick.position if isinstance(pick, Pose) else np.asarray(pick, dtype=np.float64)
    p1 = place.position if isinstance(place, Pose) else np.asarray(place, dtype=np.float64)
    return KeypointSequence((
        Keypoint.from_euler(p0, (0.0, 0.0, pick_yaw), gripper=GRIPPER_CLOSED, approach=approach, retreat=approach),
        Keypoint.from_euler(p1, (0.0, 0.0, place_yaw), gripper=GRIPPER_OPEN, approach=approach, retreat=approach),
    ))
