"""A shape sorter built from convex prisms: a hollow box whose top plate has shaped through-holes,
one chamber under each hole (nothing downloaded).

The sorter is a ``rows x cols`` grid of square cells. Each cell's piece of the top plate is the
cell's square minus its hole: the hole's outline (a convex shape's footprint grown outwards by the
clearance) is cut out exactly, by splitting the square into one convex piece per outline edge (the
part of the square inside the wedge from the hole's centre through that edge, beyond the edge's
line: the intersection of three half-planes and the square, hence convex); a 45 degree bevel round
the rim is the same piece with its top face stopping at the edge moved outwards. Outer walls and
dividers under the cells' borders run from the table to the plate, so whatever falls through a hole
lands on the table in that hole's chamber and stays there, and "which hole did it go through" is
"which chamber is it in", read from the object's pose.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import trimesh

from cliport6d.geometry import Pose
from cliport6d.sim.objects import build_mesh
from cliport6d.sim.shapes import ShapeSpec, rot2


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def grow_convex(poly: np.ndarray, d: float) -> np.ndarray:
    """The convex CCW polygon ``poly`` (K, 2) with every edge moved ``d`` metres outwards (mitred
    corners): the outline of a hole ``d`` wider than the shape on every side."""
    poly = np.asarray(poly, dtype=np.float64)
    e = np.roll(poly, -1, axis=0) - poly
    n = np.stack([e[:, 1], -e[:, 0]], -1) / np.linalg.norm(e, axis=1, keepdims=True)  # outward (CCW)
    p = poly + d * n  # a point on each moved edge line
    out = []
    for i in range(len(poly)):  # corner i joins moved edges i-1 and i
        j = i - 1
        t = _cross(p[i] - p[j], e[i]) / _cross(e[j], e[i])
        out.append(p[j] + t * e[j])
    return np.array(out)


def _clip(poly: np.ndarray, keep) -> np.ndarray:
    """Sutherland-Hodgman: the part of convex ``poly`` where ``keep(x) >= 0`` (an affine function)."""
    out = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        fa, fb = keep(a), keep(b)
        if fa >= 0:
            out.append(a)
        if fa * fb < 0:
            out.append(a + fa / (fa - fb) * (b - a))
    return np.array(out)


def plate_pieces(hole: np.ndarray, half: float, grow: float = 0.0) -> list[np.ndarray]:
    """Convex CCW polygons that tile the square ``[-half, half]^2`` minus the convex ``hole`` (K, 2;
    CCW, containing the origin, inside the square), one per hole edge (empty pieces left out as
    ``None``, so index k is edge k's). With ``grow`` > 0 each piece stops at its edge moved that far
    outwards, within the same wedge: the plate's top face beside a chamfered rim."""
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]], dtype=np.float64)
    pieces = []
    for a, b in zip(hole, np.roll(hole, -1, axis=0)):
        e = b - a
        shift = grow * np.array([e[1], -e[0]]) / np.linalg.norm(e)  # outwards (CCW)
        p = _clip(square, lambda x, a=a: float(_cross(a, x)))  # left of the ray through a
        if len(p):
            p = _clip(p, lambda x, b=b: float(-_cross(b, x)))  # right of the ray through b
        if len(p):
            p = _clip(p, lambda x, a=a + shift: float(-_cross(e, x - a)))  # beyond the (moved) edge
        area = 0.5 * float(_cross(p, np.roll(p, -1, axis=0)).sum()) if len(p) >= 3 else 0.0
        pieces.append(p if area > 1e-10 else None)
    return pieces


def _hull(*layers: tuple[np.ndarray, float]) -> trimesh.Trimesh:
    """The convex hull of polygons (K, 2) at heights z: ``(polygon, z), ...``."""
    return trimesh.convex.convex_hull(np.vstack([np.c_[p, np.full(len(p), z)] for p, z in layers]))


def _box(centre: Sequence[float], half: Sequence[float]) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=2 * np.asarray(half, dtype=np.float64),
                                transform=trimesh.transformations.translation_matrix(centre))


@dataclass(frozen=True)
class SorterGeometry:
    """The sorter's dimensions (metres, in its frame: origin at the bottom centre on the table).

    ``cell_half``: half the side of a cell (one hole, one chamber); ``rows`` x ``cols`` cells;
    ``height``: the plate's top above the table; ``plate``: the plate's thickness; ``wall``: the
    outer walls' and the dividers' thickness; ``clearance``: how much wider than its shape each
    hole is on every side.
    """

    cell_half: float = 0.047
    rows: int = 2
    cols: int = 2
    height: float = 0.055
    plate: float = 0.008
    wall: float = 0.006
    clearance: float = 0.003
    chamfer: float = 0.003

    @property
    def half(self) -> np.ndarray:
        """(2,) half-sizes of the footprint, walls included."""
        return np.array([self.rows, self.cols]) * self.cell_half + self.wall

    def cell_centres(self) -> np.ndarray:
        """(rows * cols, 2) cell centres in the sorter frame, row-major."""
        s = 2 * self.cell_half
        xs = (np.arange(self.rows) - (self.rows - 1) / 2) * s
        ys = (np.arange(self.cols) - (self.cols - 1) / 2) * s
        return np.array([[x, y] for x in xs for y in ys])

    def max_hole_radius(self) -> float:
        """Largest hole (circumradius, clearance included) a cell holds clear of its dividers."""
        return self.cell_half - self.wall / 2 - 0.003


def sorter_meshes(geom: SorterGeometry, holes: Sequence[tuple[ShapeSpec, float]]) -> list[trimesh.Trimesh]:
    """Convex pieces of a sorter with one hole per cell (row-major): ``(shape, yaw in the sorter
    frame)``; the hole is the shape's footprint grown by ``geom.clearance``."""
    if len(holes) != geom.rows * geom.cols:
        raise ValueError(f"{len(holes)} holes for {geom.rows} x {geom.cols} cells")
    top, bottom = geom.height, geom.height - geom.plate
    parts = []
    for (spec, yaw), c in zip(holes, geom.cell_centres()):
        if len(spec.parts) != 1:
            raise ValueError(f"shape '{spec.name}' is not convex: no sorter hole for it")
        hole = grow_convex(spec.parts[0], geom.clearance) @ rot2(yaw).T
        if np.linalg.norm(hole, axis=1).max() + geom.chamfer > geom.max_hole_radius():
            raise ValueError(f"hole for '{spec.name}' does not fit a cell of half-side {geom.cell_half}")
        rim = top - geom.chamfer
        for p, q in zip(plate_pieces(hole, geom.cell_half), plate_pieces(hole, geom.cell_half, geom.chamfer)):
            if p is not None:  # q is None where the bevel takes the whole piece's top
                parts.append(_hull((p + c, bottom), (p + c, rim), *([(q + c, top)] if q is not None else [])))
    hx, hy = geom.half
    w = geom.wall
    hz = bottom / 2
    parts += [_box((s * (hx - w / 2), 0, hz), (w / 2, hy, hz)) for s in (-1, 1)]
    parts += [_box((0, s * (hy - w / 2), hz), (hx - w, w / 2, hz)) for s in (-1, 1)]
    inner = geom.half - w
    for x in geom.cell_centres()[:, 0][:: geom.cols][:-1] + geom.cell_half:  # dividers between rows
        parts.append(_box((x, 0, hz), (w / 2, inner[1], hz)))
    for y in geom.cell_centres()[: geom.cols, 1][:-1] + geom.cell_half:  # ... and between columns
        parts.append(_box((0, y, hz), (inner[0], w / 2, hz)))
    return parts


def build_sorter(scene, geom: SorterGeometry, holes: Sequence[tuple[ShapeSpec, float]], color: Sequence[float],
                 name: str, pose: Pose):
    """A static shape sorter (see :func:`sorter_meshes`) at ``pose`` (bottom centre on the table)."""
    parts = sorter_meshes(geom, holes)
    return build_mesh(scene, trimesh.util.concatenate(parts), color, name, pose, kinematic=True, convex_parts=parts)


def chamber_of(geom: SorterGeometry, sorter_pose: Pose, point: np.ndarray) -> int | None:
    """The cell (row-major) whose chamber holds the world ``point`` (3,): under the plate, inside the
    walls, within the cell's own dividers; None when the point is not inside the sorter."""
    local = sorter_pose.inv().transform_points(np.asarray(point, dtype=np.float64)[None])[0]
    if not 0.0 <= local[2] < geom.height - geom.plate:
        return None
    inner = geom.cell_half - geom.wall / 2
    for k, c in enumerate(geom.cell_centres()):
        if np.all(np.abs(local[:2] - c) < inner):
            return k
    return None
