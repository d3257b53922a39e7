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
    hold: seconds to stay at the pose before the gripper acts (e.g. while a tilted cup drains);
    push: part of a sweep with the closed fingers (:func:`push`, which also makes its moves
    ``straight`` and slow): the gripper acts away from the objects, at the approach point before the
    descent (or, without an approach, after the retreat), so the fingers close above the table and
    open once the sweep has left it; a closed gripper is expected to hold nothing (no
    ``grasp:empty``); and the executor may turn a whole push by a half turn about z when the wrist
    cannot follow it at one yaw (the closed fingers are symmetric). Planar decoding rebuilds a push
    from its two cells when the task's ``primitive`` is ``push``, so push tasks get these options
    back from labels.
    """

    position: np.ndarray
    quat: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    gripper: float = GRIPPER_OPEN
    approach: float = 0.0
    retreat: float = 0.0
    straight: bool = False
    speed: float = 1.0
    hold: float = 0.0
    push: bool = False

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
    """An action: keypoints executed in order.

    ``yaw_symmetry`` (a label, stored in demos, not read by the executor): how many turns in a full
    turn about the vertical make the same outcome when *every* keypoint's yaw turns by it together.
    Any action of top-down keypoints has 2 at least: the parallel fingers are the same turned by a
    half turn about the tool axis, so whatever they hold is held and moved the same way (the
    executor's own half turn rests on it, :mod:`cliport6d.sim.robot`); a cube grasped and put into
    a round bowl has 4; 1 (the default) is none, as for a tilted keypoint, where a turn about the
    vertical is no turn about the tool axis. Training labels the action turned so that its first
    keypoint's yaw is one representative (:func:`cliport6d.data.labels.canonical_yaw_bin`), so one
    picture carries one label instead of whichever turn the oracle happened to choose; the
    relative turns between keypoints, which the transport predicts, stay the oracle's.
    """

    keypoints: tuple[Keypoint, ...]
    yaw_symmetry: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "keypoints", tuple(self.keypoints))
        if not self.keypoints:
            raise ValueError("a KeypointSequence needs at least one keypoint")
        s = self.yaw_symmetry
        if isinstance(s, bool) or int(s) != s or s < 1:
            raise ValueError(f"yaw_symmetry must be an integer >= 1 (1: none), got {s!r}")
        object.__setattr__(self, "yaw_symmetry", int(s))

    def __len__(self) -> int:
        return len(self.keypoints)

    def __iter__(self) -> Iterator[Keypoint]:
        return iter(self.keypoints)

    def __getitem__(self, i: int) -> Keypoint:
        return self.keypoints[i]


def pick_place(pick: Pose | Sequence[float], place: Pose | Sequence[float], pick_yaw: float = 0.0,
               place_yaw: float = 0.0, approach: float = 0.1, yaw_symmetry: int = 2) -> KeypointSequence:
    """CLIPort's primitive as two keypoints: grasp at ``pick``, release at ``place``, each approached
    and left straight along z by ``approach`` metres. Positions are (3,) world TCP targets;
    ``yaw_symmetry``: the action's (:class:`KeypointSequence`; 2, the fingers', unless the task
    knows more)."""
    p0 = pick.position if isinstance(pick, Pose) else np.asarray(pick, dtype=np.float64)
    p1 = place.position if isinstance(place, Pose) else np.asarray(place, dtype=np.float64)
    return KeypointSequence((
        Keypoint.from_euler(p0, (0.0, 0.0, pick_yaw), gripper=GRIPPER_CLOSED, approach=approach, retreat=approach),
        Keypoint.from_euler(p1, (0.0, 0.0, place_yaw), gripper=GRIPPER_OPEN, approach=approach, retreat=approach),
    ), yaw_symmetry)


# Push primitive (CLIPort's ``primitives.push``, for the Panda's closed fingers instead of a spatula).
# TCP height of the sweep above the table: the Panda's fingertips reach 9.6 mm below its TCP, so
# they pass 5.4 mm above the table (at 2.4 mm, a posture that sagged a few mm dragged the fingers on
# the table and stalled the sweep) and meet a small block below its middle, where it slides
# instead of tipping over.
PUSH_HEIGHT = 0.015
# Fraction of the executor's joint speed for the sweep: slow enough that the blocks slide with the
# fingers instead of being kicked ahead (CLIPort sweeps at 3 mm per step).
PUSH_SPEED = 0.25


def push(start: Sequence[float], end: Sequence[float], approach: float = 0.1, speed: float = PUSH_SPEED) -> KeypointSequence:
    """A sweep of the closed fingers along the table from ``start`` to ``end`` ((3,) world TCP
    positions), as two keypoints: close the fingers ``approach`` metres above ``start``, descend,
    slide straight to ``end`` at ``speed``, rise ``approach`` metres and open.

    The yaw follows the sweep direction (as CLIPort aligns its spatula against the push), so the
    fingers' closing axis lies across it; where to start behind the objects and where to stop is
    the caller's (an oracle's) choice, so the two keypoints are exactly what planar labels store.
    """
    p0, p1 = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    d = p1[:2] - p0[:2]
    if np.linalg.norm(d) < 1e-6:
        raise ValueError(f"a push needs distinct start and end points, got {p0.tolist()} twice")
    yaw = push_yaw(d)
    return KeypointSequence((
        Keypoint.from_euler(p0, (0.0, 0.0, yaw), gripper=GRIPPER_CLOSED, approach=approach, straight=True, push=True),
        Keypoint.from_euler(p1, (0.0, 0.0, yaw), gripper=GRIPPER_OPEN, retreat=approach, straight=True, speed=speed,
                            push=True),
    ), yaw_symmetry=2)  # the closed fingers sweep the same turned by a half turn


def push_yaw(direction: Sequence[float]) -> float:
    """Yaw of a push along the (2,) world ``direction``: the top-down grasp's closing axis (world +y at
    yaw 0) across the sweep; in [-pi/2, pi/2), since the closed fingers are symmetric under a half turn."""
    a = float(np.arctan2(direction[1], direction[0]))
    return float((a + np.pi / 2) % np.pi - np.pi / 2)
