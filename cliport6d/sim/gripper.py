"""The Panda gripper as the planar oracles see it: finger, pad and opening sizes, where the open
fingers sweep as they come down (:func:`finger_clearance`), and the keypoint yaws the wrist reaches
with straight moves (:func:`choose_grasp`).

Finger sizes are ManiSkill's panda_v2 collision boxes, in the TCP frame. Gripper yaw 0 closes the
fingers along world +y (:func:`closing_direction`).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from cliport6d.geometry import wrap_angle

FINGER_PAD_HALF_WIDTH = 0.0088  # half-extent of a pad across the closing direction (its box: 17.5 mm)
FINGER_TIP_BELOW_TCP = 0.0095  # the pads reach this far below the TCP
FINGER_HALF_WIDTH = 0.011  # half-extent of a finger's widest part (its base) across the closing direction
FINGER_DEPTH = 0.026  # from a finger's inner face to its back, along the closing direction
GRIPPER_MAX_OPENING = 0.08
MAX_GRASP_WIDTH = 0.055  # widest grasp a shape may need (leaves room under the 8 cm opening)
MIN_GRASP_WIDTH = 0.012
# TCP height below an object's top for a top-down grasp: the pads cover [top - 12.5 mm, top + 6 mm],
# and the thicker upper part of the fingers (from 4.7 mm above the TCP, 7 mm behind the pads' faces)
# stays above the object, so it cannot catch a concave shape's rim (a V's arms) behind a pad.
GRASP_BELOW_TOP = 0.003

# Where the open fingers sweep when descending for a grasp, in the grasp frame (u: closing, v: across).
_FINGER_U = (GRIPPER_MAX_OPENING / 2, GRIPPER_MAX_OPENING / 2 + FINGER_DEPTH)
_FINGER_V = FINGER_HALF_WIDTH


def closing_direction(yaw: float) -> np.ndarray:
    """(2,) world xy direction the fingers close along for gripper yaw ``yaw`` (yaw 0 closes along +y)."""
    return np.array([-np.sin(yaw), np.cos(yaw)])


def finger_clearance(xy, yaw: float, obstacles: Sequence[tuple[np.ndarray, float]]) -> float:
    """Smallest gap (metres) between the open fingers descending at ``xy`` with ``yaw`` and any
    obstacle disc ``(centre, radius)``; +inf without obstacles."""
    u = closing_direction(yaw)
    v = np.array([-u[1], u[0]])
    gap = np.inf
    for p, r in obstacles:
        d = np.asarray(p, dtype=np.float64)[:2] - np.asarray(xy, dtype=np.float64)[:2]
        du = max(_FINGER_U[0] - abs(d @ u), abs(d @ u) - _FINGER_U[1], 0.0)
        dv = max(abs(d @ v) - _FINGER_V, 0.0)
        gap = min(gap, float(np.hypot(du, dv)) - r)
    return gap


# Keypoint yaws the wrist reaches with straight (screw) moves everywhere in the workspace, measured
# from HOME_QPOS (keypoint yaw pi): joint 7's limits and the arm allow about [106, 340] degrees, and
# a screw move takes the shorter way round. A yaw near 0 is the same grasp as one near pi but asks
# for a half turn of the wrist, which the executor can only do with its joint-space fall-back.
WRIST_YAW_RANGE = (np.deg2rad(110.0), np.deg2rad(335.0))
# How far (metres) the open fingers should clear other objects at a grasp (:func:`choose_grasp`).
GRASP_CLEARANCE = 0.015
HOME_YAW = np.pi


def in_wrist_range(yaw: float) -> bool:
    return bool(WRIST_YAW_RANGE[0] <= yaw <= WRIST_YAW_RANGE[1])


def wrist_pairs(pairs: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """Every ``(pick_yaw, place_yaw)`` pair written with the pick inside ``WRIST_YAW_RANGE``: the
    gripper is symmetric under half turns, so a pair may be shifted by any multiple of pi; the place
    follows its pick by the shorter turn (the one a screw move makes)."""
    out = []
    for p, q in pairs:
        d = float(wrap_angle(q - p))
        for m in range(-4, 5):
            p2 = float(p + m * np.pi)
            if in_wrist_range(p2):
                out.append((p2, p2 + d))
    return out


def choose_grasp(xy, pairs: Sequence[tuple[float, float]], obstacles: Sequence[tuple[np.ndarray, float]] = (),
                 want: float = GRASP_CLEARANCE,
                 place_clearance: Callable[[float, float], float] | None = None) -> tuple[float, float]:
    """Of candidate ``(pick_yaw, place_yaw)`` pairs (any yaw representation), one whose place stays
    in the wrist's range, whose open fingers clear ``obstacles`` at the pick by ``want`` metres (or
    by the most), and that turns the wrist least. ``place_clearance(pick_yaw, place_yaw)``, when
    given, scores the fingers' clearance at the place too.

    Keeping to straight (screw) moves matters: the executor's fall-back planner knows nothing of the
    table, so its joint-space detours may sweep the held object through the scene.
    """
    cands = wrist_pairs(pairs)
    if not cands:
        raise ValueError("no grasp candidates")

    def key(o):
        pick, place = o
        out_of_range = max(WRIST_YAW_RANGE[0] - place, place - WRIST_YAW_RANGE[1], 0.0)
        clear = finger_clearance(xy, pick, obstacles)
        if place_clearance is not None:
            clear = min(clear, place_clearance(pick, place))
        return (-out_of_range, min(clear, want),
                -(abs(place - pick) + 0.3 * (abs(pick - HOME_YAW) + abs(place - HOME_YAW))))
    return max(cands, key=key)
