"""Wiping: a graspable sponge, flat coloured patches on the table, dirt markers on them, and the
swept-footprint test that rubs markers off where the sponge slides over them on the table.

A patch is a visual-only convex prism 1 mm tall (nothing for the sponge to catch on: it slides on
the table top itself). Each dirt marker is a visual-only kinematic disc on a patch; wiping one off
moves it to ``REMOVED_Z`` under the table top, so the cameras see the patch get clean and whether a
marker is still there is read back from the simulator (its pose).

The sponge rubs while its whole bottom face rests on the table (every bottom corner within
``CONTACT_TOL`` of z = 0, so it is flat and down, whether held and pressed or lying there) and it
moves between two consecutive observations. Every marker whose centre the sponge's footprint
covers anywhere on the straight path between the two poses (interpolated in ``SWEEP_STEP`` steps:
a swept-area test, so a fast stroke misses nothing) comes off. A sponge that stays put wipes
nothing (setting it down on the dirt does not clean it), nor does a jump of more than
``MAX_SLIDE`` between two observations (a teleport is not a stroke).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import sapien
import trimesh

from cliport6d.geometry import Pose, wrap_angle
from cliport6d.sim.objects import actor_pose, material

# Sponge: a 9 x 5 x 3 cm box (grasped across its 5 cm width); its frame is the box centre.
SPONGE_HALF = np.array([0.045, 0.025, 0.015])
SPONGE_COLOR = (0.98, 0.92, 0.72, 1.0)   # pale cream foam (seen from above), none of the palette's colours
SCRUB_COLOR = (0.12, 0.36, 0.2, 1.0)     # the dark green scouring layer underneath, the side that wipes
SCRUB_THICKNESS = 0.006
SPONGE_DENSITY = 100.0                   # kg / m^3: foam (13.5 g)
SPONGE_FRICTION = 0.5
PATCH_THICKNESS = 0.001
MARKER_RADIUS = 0.006
MARKER_THICKNESS = 0.001
DIRT_COLOR = (0.2, 0.15, 0.1, 1.0)
REMOVED_Z = -0.5        # where wiped markers go (under the table top, out of every camera's view)
CONTACT_TOL = 0.004     # metres: every bottom corner of the sponge this close to the table top
MIN_RUB = 0.001         # metres the sponge's corners must move between observations to rub
MAX_SLIDE = 0.05        # metres: a longer jump between observations is a teleport, not a stroke
SWEEP_STEP = 0.005      # metres between the interpolated footprints of one observed move

_UPRIGHT = [0.7071068, 0.0, 0.7071068, 0.0]  # SAPIEN cylinders run along x; turn them to z
ROUGHNESS = 0.9  # render roughness of the sponge, the patches and the dirt (all matte)


def build_sponge(scene, name: str, pose: Pose):
    """A dynamic sponge (``SPONGE_HALF`` box, one collision box) of pale foam on a green scouring
    layer, frame at its centre."""
    b = scene.create_actor_builder()
    phys = sapien.physx.PhysxMaterial(static_friction=SPONGE_FRICTION, dynamic_friction=SPONGE_FRICTION,
                                      restitution=0.0)
    b.add_box_collision(half_size=SPONGE_HALF.tolist(), density=SPONGE_DENSITY, material=phys)
    hx, hy, hz = SPONGE_HALF
    foam = hz - SCRUB_THICKNESS / 2
    b.add_box_visual(sapien.Pose(p=[0, 0, SCRUB_THICKNESS / 2]), half_size=[hx, hy, foam],
                     material=material(SPONGE_COLOR, roughness=ROUGHNESS))
    b.add_box_visual(sapien.Pose(p=[0, 0, SCRUB_THICKNESS / 2 - hz]), half_size=[hx, hy, SCRUB_THICKNESS / 2],
                     material=material(SCRUB_COLOR, roughness=ROUGHNESS))
    b.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
    return b.build(name=name)


def build_patch(scene, polygon: np.ndarray, color: Sequence[float], name: str, pose: Pose):
    """A visual-only flat patch: the convex ``polygon`` (K, 2) (patch frame, metres) extruded
    ``PATCH_THICKNESS`` up from the table; frame on the table top."""
    pts = np.vstack([np.c_[polygon, np.zeros(len(polygon))], np.c_[polygon, np.full(len(polygon), PATCH_THICKNESS)]])
    b = scene.create_actor_builder()
    with tempfile.TemporaryDirectory() as d:
        f = f"{d}/patch.obj"
        trimesh.convex.convex_hull(pts).export(f)
        b.add_visual_from_file(f, material=material(color, roughness=ROUGHNESS))
        b.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
        return b.build_kinematic(name=name)


def build_markers(scene, xy: np.ndarray, prefix: str) -> list:
    """Visual-only dirt discs at the world ``xy`` (N, 2), lying on a patch, named ``{prefix}{i}``."""
    out = []
    z = PATCH_THICKNESS + MARKER_THICKNESS / 2
    for i, p in enumerate(np.asarray(xy, dtype=np.float64)):
        b = scene.create_actor_builder()
        b.add_cylinder_visual(sapien.Pose(q=_UPRIGHT), radius=MARKER_RADIUS, half_length=MARKER_THICKNESS / 2,
                              material=material(DIRT_COLOR, roughness=ROUGHNESS))
        b.initial_pose = sapien.Pose(p=[float(p[0]), float(p[1]), z])
        out.append(b.build_kinematic(name=f"{prefix}{i}"))
    return out


def marker_positions(markers: Sequence) -> np.ndarray:
    """(N, 3) world centres of ``markers``, read from the SAPIEN entities."""
    if not markers:
        return np.zeros((0, 3))
    return np.array([m._objs[0].pose.p for m in markers], dtype=np.float64)


def on_table(markers: Sequence) -> np.ndarray:
    """(N,) bool: the marker is still there (not wiped off)."""
    return marker_positions(markers)[:, 2] > REMOVED_Z / 2


def wipe_off(markers: Sequence) -> None:
    """Move ``markers`` under the table (keeping their xy)."""
    for m in markers:
        p = m._objs[0].pose.p
        m._objs[0].pose = sapien.Pose(p=[float(p[0]), float(p[1]), REMOVED_Z])


def grid_in_polygon(polygon: np.ndarray, pitch: float, margin: float, jitter: float,
                    rng: np.random.RandomState) -> np.ndarray:
    """(N, 2) points of a square grid of ``pitch`` centred on the convex CCW ``polygon``'s (K, 2)
    bounding box shrunk by ``margin`` (as many points per axis as fit in it), kept where at least
    ``margin`` inside the polygon, then each moved by up to ``jitter`` per axis."""
    lo, hi = polygon.min(0) + margin, polygon.max(0) - margin
    axes = []
    for a, b in zip(lo, hi):
        n = int(np.floor((b - a) / pitch + 1e-6)) + 1
        axes.append((a + b) / 2 + (np.arange(n) - (n - 1) / 2) * pitch)
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 2)
    pts = pts[inset_distance(polygon, pts) >= margin - 1e-6]
    return pts + rng.uniform(-jitter, jitter, pts.shape)


def inset_distance(polygon: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(N,) distance of each point inside the convex CCW ``polygon`` to its nearest edge line
    (negative outside)."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    e = b - a
    normal = np.stack([-e[:, 1], e[:, 0]], -1) / np.linalg.norm(e, axis=1, keepdims=True)  # inward (CCW)
    return ((pts[:, None, :] - a[None]) * normal[None]).sum(-1).min(1)


@dataclass(frozen=True)
class SpongeState:
    """Where the sponge is: centre ``xy`` (2,), ``yaw`` (radians, of its long side), and whether
    its bottom face lies on the table (``down``)."""

    xy: np.ndarray
    yaw: float
    down: bool


def sponge_state(sponge) -> SpongeState:
    pose = actor_pose(sponge)
    R = pose.rotation
    corners = np.array([[sx, sy, -1.0] for sx in (-1, 1) for sy in (-1, 1)]) * SPONGE_HALF
    z = pose.position[2] + corners @ R[2]
    return SpongeState(pose.position[:2].copy(), float(np.arctan2(R[1, 0], R[0, 0])), bool(z.max() < CONTACT_TOL))


def rubbed(before: SpongeState | None, after: SpongeState, pts: np.ndarray) -> np.ndarray:
    """(N,) bool: the points ``pts`` (N, 2) the sponge's footprint swept over between two
    observations (see the module notes: both down, moved at least ``MIN_RUB``, at most ``MAX_SLIDE``)."""
    none = np.zeros(len(pts), dtype=bool)
    if before is None or not (before.down and after.down) or not len(pts):
        return none
    dyaw = float(wrap_angle(after.yaw - before.yaw))
    moved = float(np.linalg.norm(after.xy - before.xy)) + abs(dyaw) * float(np.hypot(*SPONGE_HALF[:2]))
    if not MIN_RUB <= moved <= MAX_SLIDE:
        return none
    hit = none.copy()
    for t in np.linspace(0.0, 1.0, int(np.ceil(moved / SWEEP_STEP)) + 1):
        c = before.xy + t * (after.xy - before.xy)
        yaw = before.yaw + t * dyaw
        d = pts - c
        u = d @ np.array([np.cos(yaw), np.sin(yaw)])
        v = d @ np.array([-np.sin(yaw), np.cos(yaw)])
        hit |= (np.abs(u) <= SPONGE_HALF[0]) & (np.abs(v) <= SPONGE_HALF[1])
    return hit
