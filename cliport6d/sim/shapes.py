"""Procedural shapes, rings, containers and boards (trimesh prisms and primitives, nothing
downloaded): shape specs, their top-down grasps, and the builders that make them actors.

A *shape* (``ShapeSpec``) is a union of convex 2-D parts in its own frame (metres, centred near the
origin) extruded to a height: the visual is the union of the part prisms and the collision is the
parts themselves (an exact convex decomposition, so a letter is not filled in by its hull). Its
``grasp`` is found once per shape from the Panda's finger geometry (:func:`find_grasp`): a closing
line across flat faces (or bumps, or a face and a vertex) no wider than ``MAX_GRASP_WIDTH``,
centred on the material the pads touch, so closing the gripper does not push the shape sideways.

Twenty shape names follow CLIPort's kitting set; ``TRAIN_SHAPES`` (the first 14) are used in the
train split and ``HELD_OUT_SHAPES`` (the last 6) in val / test, as in CLIPort.
"""

from __future__ import annotations

import functools
import tempfile
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import sapien
import trimesh

from cliport6d.geometry import Pose, wrap_angle
from cliport6d.sim.gripper import FINGER_PAD_HALF_WIDTH, GRIPPER_MAX_OPENING, MAX_GRASP_WIDTH, MIN_GRASP_WIDTH
from cliport6d.sim.objects import build_mesh, material


# ---- yaw helpers ------------------------------------------------------------------------------------------
def yaw_error(yaw: float, goal: float, symmetry: float) -> float:
    """|yaw - goal| modulo the object's yaw period ``symmetry`` (0 = any yaw is the same)."""
    if symmetry <= 0:
        return 0.0
    return float(abs(wrap_angle((yaw - goal) * 2 * np.pi / symmetry)) * symmetry / (2 * np.pi))


def rot2(yaw: float) -> np.ndarray:
    """(2, 2) rotation by ``yaw`` in the plane."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


# ---- 2-D parts ---------------------------------------------------------------------------------------------
def _rect(x0, x1, y0, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def _ngon(n, r, c=(0.0, 0.0), rot=0.0):
    a = rot + 2 * np.pi * np.arange(n) / n
    return np.stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)], -1)


def _ccw(poly) -> np.ndarray:
    """Convex polygon in counter-clockwise order (the hull of the given corners)."""
    from scipy.spatial import ConvexHull

    poly = np.asarray(poly, dtype=np.float64)
    return poly[ConvexHull(poly).vertices]


def _annulus(r_out, r_in, n=20):
    parts = []
    for k in range(n):
        a0, a1 = 2 * np.pi * k / n, 2 * np.pi * (k + 1) / n
        parts.append([[r_in * np.cos(a0), r_in * np.sin(a0)], [r_out * np.cos(a0), r_out * np.sin(a0)],
                      [r_out * np.cos(a1), r_out * np.sin(a1)], [r_in * np.cos(a1), r_in * np.sin(a1)]])
    return parts


def _star(r_out, r_in, n=6, tip=np.deg2rad(14)):
    """An ``n``-pointed star with flat tips (half-angle ``tip``): opposite tips give a flat grasp."""
    notches = _ngon(n, r_in, rot=np.pi / n)
    parts = [notches]
    for i in range(n):
        a = 2 * np.pi * i / n
        parts.append([notches[i - 1], [r_out * np.cos(a - tip), r_out * np.sin(a - tip)],
                      [r_out * np.cos(a + tip), r_out * np.sin(a + tip)], notches[i]])
    return parts


# Shapes in units of SHAPE_SCALE (the unit square [-0.5, 0.5]^2 is 5 cm); +x right, +y up as drawn.
SHAPE_SCALE = 0.05
_SHAPES = {
    "letter R shape": (2 * np.pi, lambda: [
        _rect(-0.5, -0.2, -0.5, 0.5), _rect(-0.2, 0.42, 0.24, 0.5), _rect(0.14, 0.42, -0.06, 0.5),
        _rect(-0.2, 0.42, -0.06, 0.12), [(-0.06, -0.06), (0.24, -0.06), (0.5, -0.5), (0.2, -0.5)]]),
    "letter A shape": (2 * np.pi, lambda: [
        _rect(-0.5, -0.22, -0.5, 0.2), _rect(0.22, 0.5, -0.5, 0.2), [(-0.5, 0.2), (0.5, 0.2), (0.14, 0.5), (-0.14, 0.5)],
        _rect(-0.22, 0.22, -0.22, -0.02)]),
    "triangle": (2 * np.pi / 3, lambda: [_ngon(3, 0.577, rot=np.pi / 2)]),
    "square": (np.pi / 2, lambda: [_rect(-0.45, 0.45, -0.45, 0.45)]),
    "plus": (np.pi / 2, lambda: [_rect(-0.5, 0.5, -0.16, 0.16), _rect(-0.16, 0.16, -0.5, 0.5)]),
    "letter T shape": (2 * np.pi, lambda: [_rect(-0.5, 0.5, 0.2, 0.5), _rect(-0.15, 0.15, -0.5, 0.2)]),
    "diamond": (np.pi, lambda: [[(-0.55, 0.0), (0.0, -0.34), (0.55, 0.0), (0.0, 0.34)]]),
    "pentagon": (2 * np.pi / 5, lambda: [_ngon(5, 0.52, rot=np.pi / 2)]),
    "rectangle": (np.pi, lambda: [_rect(-0.55, 0.55, -0.3, 0.3)]),
    "flower": (np.pi / 2, lambda: [_ngon(16, 0.25)] + [
        _ngon(16, 0.2, c=(0.3 * np.cos(a), 0.3 * np.sin(a))) for a in np.pi / 4 + np.pi / 2 * np.arange(4)]),
    "star": (np.pi / 3, lambda: _star(0.54, 0.26, tip=np.deg2rad(12))),
    "circle": (0.0, lambda: [_ngon(24, 0.5)]),
    "letter G shape": (2 * np.pi, lambda: [
        _rect(-0.5, 0.45, 0.22, 0.5), _rect(-0.5, -0.2, -0.5, 0.22), _rect(-0.2, 0.45, -0.5, -0.22),
        _rect(0.17, 0.45, -0.22, 0.06), _rect(-0.04, 0.17, -0.1, 0.06)]),
    "letter V shape": (2 * np.pi, lambda: [  # upright outer sides on top: a flat grasp across the arms
        [(-0.5, 0.5), (-0.24, 0.5), (0.12, -0.5), (-0.12, -0.5), (-0.5, 0.05)],
        [(0.5, 0.5), (0.24, 0.5), (-0.12, -0.5), (0.12, -0.5), (0.5, 0.05)]]),
    "letter E shape": (2 * np.pi, lambda: [
        _rect(-0.45, -0.17, -0.5, 0.5), _rect(-0.17, 0.45, 0.24, 0.5), _rect(-0.17, 0.32, -0.12, 0.12),
        _rect(-0.17, 0.45, -0.5, -0.24)]),
    "letter L shape": (2 * np.pi, lambda: [_rect(-0.42, -0.12, -0.5, 0.5), _rect(-0.12, 0.42, -0.5, -0.2)]),
    "ring": (0.0, lambda: _annulus(0.5, 0.27)),
    "hexagon": (np.pi / 3, lambda: [_ngon(6, 0.52)]),
    "heart": (2 * np.pi, lambda: [_ngon(16, 0.27, c=(-0.23, 0.16)), _ngon(16, 0.27, c=(0.23, 0.16)),
                                   [(-0.49, 0.08), (0.49, 0.08), (0.0, -0.5)]]),
    "letter M shape": (2 * np.pi, lambda: [
        _rect(-0.5, -0.24, -0.5, 0.5), _rect(0.24, 0.5, -0.5, 0.5),
        [(-0.24, 0.5), (-0.24, 0.16), (0.0, -0.22), (0.0, 0.12)], [(0.0, 0.12), (0.0, -0.22), (0.24, 0.16), (0.24, 0.5)]]),
}
SHAPE_NAMES = tuple(_SHAPES)
TRAIN_SHAPES = SHAPE_NAMES[:14]  # CLIPort's train_set = 0..13
HELD_OUT_SHAPES = SHAPE_NAMES[14:]  # CLIPort's test_set = 14..19: E, L, ring, hexagon, heart, M


def shape_set(split: str) -> tuple[str, ...]:
    """Shapes a split draws from: seen shapes in train, the held-out ones in val and test."""
    return TRAIN_SHAPES if split == "train" else HELD_OUT_SHAPES


@dataclass(frozen=True)
class Grasp:
    """A top-down grasp in an object's frame: TCP above ``xy`` with gripper yaw ``yaw`` (relative to
    the object's yaw), closing over ``width`` metres of material; ``contacts`` says what each pad
    meets (flat / pair / point, see :func:`find_grasp`)."""

    xy: np.ndarray
    yaw: float
    width: float
    contacts: tuple[str, str] = ("flat", "flat")


@dataclass(frozen=True)
class ShapeSpec:
    name: str
    parts: tuple[np.ndarray, ...]  # convex (K, 2) CCW polygons, metres
    symmetry: float  # yaw period (2 pi = none, 0 = any yaw)
    height: float
    grasp: Grasp

    @property
    def radius(self) -> float:
        """Radius of the disc about the origin that holds the footprint."""
        return float(max(np.linalg.norm(p, axis=1).max() for p in self.parts))

    def mesh(self, scale: float = 1.0, height: float | None = None, z0: float = 0.0) -> trimesh.Trimesh:
        """Visual mesh: the union of the part prisms (optionally scaled in the plane)."""
        return trimesh.util.concatenate(self.part_meshes(scale, height, z0))

    def part_meshes(self, scale: float = 1.0, height: float | None = None, z0: float = 0.0) -> list[trimesh.Trimesh]:
        h = self.height if height is None else height
        out = []
        for p in self.parts:
            p = p * scale
            pts = np.vstack([np.c_[p, np.full(len(p), z0)], np.c_[p, np.full(len(p), z0 + h)]])
            out.append(trimesh.convex.convex_hull(pts))
        return out


def _boundary_points(parts, step=0.0004) -> np.ndarray:
    pts = []
    for p in parts:
        for a, b in zip(p, np.roll(p, -1, axis=0)):
            n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)))
            t = np.linspace(0, 1, n, endpoint=False)[:, None]
            pts.append(a + t * (b - a))
    return np.vstack(pts)


def _centroid(parts) -> np.ndarray:
    areas, cents = [], []
    for p in parts:
        x, y = p[:, 0], p[:, 1]
        x1, y1 = np.roll(x, -1), np.roll(y, -1)
        cr = x * y1 - x1 * y
        a = cr.sum() / 2
        areas.append(a)
        cents.append([((x + x1) * cr).sum() / (6 * a), ((y + y1) * cr).sum() / (6 * a)])
    return np.average(np.array(cents), axis=0, weights=np.array(areas))


def find_grasp(parts, half_band: float = FINGER_PAD_HALF_WIDTH, tol: float = 0.0008, clearance: float = 0.0015) -> Grasp:
    """The most central stable top-down grasp of a flat shape made of convex ``parts``.

    Candidate closing directions are the parts' edge normals and a 7.5 degree grid; for each, pads
    of half-width ``half_band`` are slid across the shape. Where a pad meets the shape first (the
    material within ``tol`` of the extreme) a side is *flat* when that material covers most of the
    pad, a *pair* when it is two bumps, one under each half of the pad, and a *point* when it lies
    near the pad's centre line (a vertex, a rounded bump). One side must be flat or a pair. A pad
    widened by ``clearance`` must meet the shape at the same place: a pad pressed into a notch is
    no grasp (a V's arms wedge onto the finger and stay on it; a star turns between a tip and a
    notch), nor is one beside a step it could catch. The
    open fingers (8 cm apart) must clear the shape on the way down, and the width must lie within
    [MIN_GRASP_WIDTH, MAX_GRASP_WIDTH]. Ties go to the grasp nearest the shape's centroid.
    """
    pts = _boundary_points(parts)
    cen = _centroid(parts)
    # edge normals (e_y, -e_x) of every part, then a 7.5 degree grid
    angles = [np.arctan2(a[0] - b[0], b[1] - a[1]) for p in parts for a, b in zip(p, np.roll(p, -1, axis=0))]
    angles = np.unique(np.round(np.mod(np.r_[angles, np.arange(0, np.pi, np.pi / 24)], np.pi), 6))
    penalty = {"flat": 0.0, "pair": 0.002, "point": 0.003}
    cs = np.arange(-0.018, 0.0181, 0.0005)  # pad centre lines; grasps far off the centre are never wanted
    cands = []  # (lower bound of the score, phi, pad line index)
    for phi in angles:
        u = np.array([np.cos(phi), np.sin(phi)])  # closing direction
        v = np.array([-u[1], u[0]])
        a, b = pts @ u, pts @ v
        d = np.abs(b[None, :] - cs[:, None])
        band, wide = d <= half_band, d <= half_band + clearance
        lo, hi = np.where(band, a, np.inf).min(1), np.where(band, a, -np.inf).max(1)
        ok = (band.sum(1) >= 4) & (hi - lo >= MIN_GRASP_WIDTH) & (hi - lo <= MAX_GRASP_WIDTH)
        ok &= (cs >= b.min() + 0.002) & (cs <= b.max() - 0.002)
        mid = (lo + hi) / 2
        ok &= np.where(wide, np.abs(a - mid[:, None]), 0).max(1) <= GRIPPER_MAX_OPENING / 2 - 0.002
        for k in np.flatnonzero(ok):
            centre = u * mid[k] + v * cs[k]
            cands.append((np.linalg.norm(centre - cen) + 0.05 * abs(hi[k] - lo[k] - 0.035), float(phi), int(k)))
    best = None
    for bound, phi, k in sorted(cands):
        if best is not None and bound >= best[0]:
            break
        u = np.array([np.cos(phi), np.sin(phi)])
        v = np.array([-u[1], u[0]])
        a, b = pts @ u, pts @ v
        c = cs[k]
        m, mw = np.abs(b - c) <= half_band, np.abs(b - c) <= half_band + clearance
        aa, bb = a[m], b[m]
        lo, hi = aa.min(), aa.max()
        kinds = []
        for near, deep, step in zip((bb[aa <= lo + tol], bb[aa >= hi - tol]),
                                    (bb[aa <= lo + 3 * tol], bb[aa >= hi - 3 * tol]),
                                    (lo - a[mw].min(), a[mw].max() - hi)):
            rel, rel_deep = (near - c) / half_band, (deep - c) / half_band
            cover = len(np.unique(np.floor((rel + 1) * 10))) / 20
            if step > tol / 2:
                kinds.append(None)  # the shape reaches further just beside the pad (a notch, a step)
            elif cover >= 0.6:
                kinds.append("flat")
            elif rel_deep.min() < -0.4 and rel_deep.max() > 0.4 and abs(rel_deep.mean()) < 0.25:
                kinds.append("pair")  # two bumps, one under each half of the pad
            elif rel.max() - rel.min() < 1.2 and abs(rel.mean()) < 0.3:
                kinds.append("point")  # a vertex or a rounded bump near the pad's centre line
            else:
                kinds.append(None)
        if None in kinds or not {"flat", "pair"} & set(kinds):
            continue
        score = bound + sum(penalty[q] for q in kinds)
        if best is None or score < best[0]:
            best = (score, u * (lo + hi) / 2 + v * c, phi, float(hi - lo), kinds)
    if best is None:
        raise ValueError("no stable top-down grasp for this shape")
    # Gripper yaw 0 closes along +y (angle pi/2), so a closing direction at angle phi is yaw phi - pi/2.
    return Grasp(best[1], float(wrap_angle(best[2] - np.pi / 2)), best[3], tuple(best[4]))


@functools.lru_cache(maxsize=None)
def make_shape(name: str, height: float = 0.02, scale: float = SHAPE_SCALE) -> ShapeSpec:
    """The named procedural shape (see ``SHAPE_NAMES``), ``height`` metres tall."""
    if name not in _SHAPES:
        raise KeyError(f"unknown shape '{name}'; known: {SHAPE_NAMES}")
    sym, fn = _SHAPES[name]
    parts = tuple(_ccw(np.asarray(p, dtype=np.float64) * scale) for p in fn())
    return ShapeSpec(name, parts, sym, height, find_grasp(parts))


# ---- builders ------------------------------------------------------------------------------------------------
def build_shape(scene, spec: ShapeSpec, color: Sequence[float], name: str, pose: Pose, density: float = 500.0,
                kinematic: bool = False):
    """A shape actor whose frame is the shape's frame at its bottom face (z = 0 on the table)."""
    return build_mesh(scene, spec.mesh(), color, name, pose, density=density, kinematic=kinematic,
                      convex_parts=spec.part_meshes())


def build_ring(scene, r_out: float, r_in: float, height: float, color: Sequence[float], name: str, pose: Pose,
               segments: int = 24, density: float = 500.0):
    """A dynamic ring: an annulus visual over a solid disc collision (frame at the bottom centre).

    Stacked rings of many thin convex segments make PhysX's convex contacts jitter and even explode
    at rest (measured: 5 of 6 three-ring stacks of 20 segments jumped within 200 steps), so the
    collision is the ring's convex hull; pegs threading the rings are then visual only.
    """
    parts = tuple(_ccw(np.asarray(p)) for p in _annulus(r_out, r_in, segments))
    spec = ShapeSpec("ring", parts, 0.0, height, Grasp(np.zeros(2), 0.0, 2 * r_out))
    mesh = spec.mesh()
    return build_mesh(scene, mesh, color, name, pose, density=density, convex_parts=[mesh.convex_hull])


CONTAINER_WALL = 0.008  # packing boxes' wall thickness


def build_container(scene, inner_half: Sequence[float], wall_height: float, color: Sequence[float], name: str,
                    pose: Pose, wall: float = CONTAINER_WALL, floor: float = 0.004):
    """A static open box: a floor ``floor`` thick and four walls reaching ``wall_height`` above the
    table, around an inner area of half-sizes ``inner_half``; frame at the bottom centre."""
    hx, hy = inner_half
    b = scene.create_actor_builder()
    mat = material(color)
    boxes = [((0, 0, floor / 2), (hx + wall, hy + wall, floor / 2))]
    hz = wall_height / 2
    boxes += [((s * (hx + wall / 2), 0, hz), (wall / 2, hy + wall, hz)) for s in (-1, 1)]
    boxes += [((0, s * (hy + wall / 2), hz), (hx, wall / 2, hz)) for s in (-1, 1)]
    for p, h in boxes:
        b.add_box_collision(sapien.Pose(p=list(p)), half_size=list(h))
        b.add_box_visual(sapien.Pose(p=list(p)), half_size=list(h), material=mat)
    b.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
    return b.build_kinematic(name=name)


def build_board(scene, boxes: Sequence[tuple[Sequence[float], Sequence[float], Sequence[float]]], name: str, pose: Pose,
                footprints: Sequence[tuple[trimesh.Trimesh, Sequence[float]]] = (), cylinders=(), cylinder_collision=True):
    """A static board from ``boxes`` (local centre, half-size, RGBA), visual-only ``footprints``
    (mesh in the board frame, RGBA) and upright ``cylinders`` (local centre, radius, half-length,
    RGBA; with collision unless ``cylinder_collision`` is False)."""
    b = scene.create_actor_builder()
    for p, h, c in boxes:
        b.add_box_collision(sapien.Pose(p=list(p)), half_size=list(h))
        b.add_box_visual(sapien.Pose(p=list(p)), half_size=list(h), material=material(c))
    upright = [0.7071068, 0, 0.7071068, 0]  # SAPIEN cylinders run along x; turn them to z
    for p, r, hl, c in cylinders:
        if cylinder_collision:
            b.add_cylinder_collision(sapien.Pose(p=list(p), q=upright), radius=r, half_length=hl)
        b.add_cylinder_visual(sapien.Pose(p=list(p), q=upright), radius=r, half_length=hl, material=material(c))
    with tempfile.TemporaryDirectory() as d:
        for i, (mesh, c) in enumerate(footprints):
            f = f"{d}/footprint{i}.obj"
            mesh.export(f)
            b.add_visual_from_file(f, material=material(c))
        b.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
        return b.build_kinematic(name=name)

