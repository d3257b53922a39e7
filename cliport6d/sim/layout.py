"""Free-space bookkeeping for laying objects out on the table (:class:`Layout`): discs and oriented
rectangles kept apart, inside the workspace and the Panda's reach, each object placed so that its
grasp's open fingers can come down; rectangles as finger obstacles (:func:`rect_outline`), and
packing boxes put down at a free spot (:func:`place_container`).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from cliport6d.colors import BROWN_BOX
from cliport6d.geometry import Pose
from cliport6d.sim.gripper import finger_clearance
from cliport6d.sim.objects import MAX_REACH, WORKSPACE_X, WORKSPACE_Y, yaw_quat
from cliport6d.sim.scene import ROBOT_BASE_POSITION
from cliport6d.sim.shapes import CONTAINER_WALL, Grasp, build_container, rot2


def rect_outline(c, yaw: float, half, spacing: float = 0.02) -> list[tuple[np.ndarray, float]]:
    """Discs of radius ``spacing`` / 2 along the edges of a rectangle: a rectangle (a container's
    walls) as obstacles for :func:`finger_clearance`."""
    half = np.asarray(half, dtype=np.float64)
    out = []
    for sx, sy, ax in ((1, 0, 1), (-1, 0, 1), (0, 1, 0), (0, -1, 0)):
        n = int(np.ceil(2 * half[ax] / spacing)) + 1
        for t in np.linspace(-half[ax], half[ax], n):
            p = np.array([sx * half[0], sy * half[1]], dtype=np.float64)
            p[ax] = t
            out.append((np.asarray(c, dtype=np.float64) + rot2(yaw) @ p, spacing / 2))
    return out


class Layout:
    """Free-space bookkeeping for laying objects out on the table: discs and oriented rectangles,
    kept inside the workspace constants of ``cliport6d.sim.objects`` and the Panda's reach. Every
    free position is drawn here (:meth:`place_disc`, :meth:`place_object`, :meth:`place_rect`)."""

    def __init__(self, x_range=WORKSPACE_X, y_range=WORKSPACE_Y, max_reach: float = MAX_REACH):
        self.x_range, self.y_range, self.max_reach = x_range, y_range, max_reach
        self.discs: list[tuple[np.ndarray, float]] = []
        self.rects: list[tuple[np.ndarray, float, np.ndarray]] = []
        self.grasps: list[tuple[np.ndarray, float]] = []  # (TCP xy, gripper yaw) of placed objects

    def _in_workspace(self, pts: np.ndarray, r: float = 0.0) -> bool:
        pts = np.atleast_2d(pts)
        base = np.array(ROBOT_BASE_POSITION[:2])
        return bool(np.all(pts[:, 0] - r >= self.x_range[0]) and np.all(pts[:, 0] + r <= self.x_range[1])
                    and np.all(pts[:, 1] - r >= self.y_range[0]) and np.all(pts[:, 1] + r <= self.y_range[1])
                    and np.all(np.linalg.norm(pts - base, axis=1) + r <= self.max_reach))

    @staticmethod
    def _corners(c, yaw, half):
        return c + (rot2(yaw) @ (np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half).T).T

    @staticmethod
    def _disc_rect_gap(p, c, yaw, half) -> float:
        q = rot2(-yaw) @ (p - c)
        d = np.maximum(np.abs(q) - half, 0.0)
        return float(np.linalg.norm(d)) if np.any(d > 0) else -float(np.min(half - np.abs(q)))

    @classmethod
    def _rects_overlap(cls, a, b, margin) -> bool:
        ca, cb = cls._corners(*a), cls._corners(*b)
        for yaw in (a[1], b[1]):
            for ax in rot2(yaw).T:
                pa, pb = ca @ ax, cb @ ax
                if pa.max() + margin <= pb.min() or pb.max() + margin <= pa.min():
                    return False
        return True

    def disc_fits(self, xy, r: float, margin: float) -> bool:
        xy = np.asarray(xy, dtype=np.float64)
        if not self._in_workspace(xy, r):
            return False
        if any(np.linalg.norm(xy - o) < r + ro + margin for o, ro in self.discs):
            return False
        return all(self._disc_rect_gap(xy, c, y, h) >= r + margin for c, y, h in self.rects)

    def rect_fits(self, c, yaw: float, half, margin: float) -> bool:
        c, half = np.asarray(c, dtype=np.float64), np.asarray(half, dtype=np.float64)
        if not self._in_workspace(self._corners(c, yaw, half)):
            return False
        if any(self._disc_rect_gap(o, c, yaw, half) < ro + margin for o, ro in self.discs):
            return False
        return not any(self._rects_overlap((c, yaw, half), r, margin) for r in self.rects)

    def _draw_centre(self, rng: np.random.RandomState, r: float) -> np.ndarray:
        """(2,) a uniform centre for a disc of radius ``r`` inside the x / y ranges (not yet checked)."""
        return np.array([rng.uniform(self.x_range[0] + r, self.x_range[1] - r),
                         rng.uniform(self.y_range[0] + r, self.y_range[1] - r)])

    def place_disc(self, rng: np.random.RandomState, r: float, margin: float = 0.01, tries: int = 2000) -> np.ndarray:
        """Sample a free (2,) centre for a disc of radius ``r`` (ValueError if none is found)."""
        for _ in range(tries):
            xy = self._draw_centre(rng, r)
            if self.disc_fits(xy, r, margin):
                self.discs.append((xy, r))
                return xy
        raise ValueError(f"no room for a disc of radius {r:.3f}")

    def place_rect(self, rng: np.random.RandomState, half, yaw_sampler: Callable[[np.random.RandomState], float],
                   margin: float = 0.01, tries: int = 2000) -> tuple[np.ndarray, float]:
        """Sample a free (centre, yaw) for a rectangle of half-sizes ``half``; ``yaw_sampler(rng)``."""
        half = np.asarray(half, dtype=np.float64)
        r = float(np.linalg.norm(half))
        for _ in range(tries):
            yaw = float(yaw_sampler(rng))
            c = np.array([rng.uniform(*self.x_range), rng.uniform(*self.y_range)])
            if self.rect_fits(c, yaw, half, margin):
                self.rects.append((c, yaw, half))
                return c, yaw
        raise ValueError(f"no room for a rectangle of half-sizes {half.tolist()} (radius {r:.3f})")

    def copy(self) -> "Layout":
        """A layout holding what this one holds, to try placements on without changing this one."""
        out = Layout(self.x_range, self.y_range, self.max_reach)
        out.discs, out.rects, out.grasps = list(self.discs), list(self.rects), list(self.grasps)
        return out

    def place_object(self, rng: np.random.RandomState, r: float, grasp: Grasp | None = None, margin: float = 0.02,
                     clear: float = 0.01, obstacles: Sequence[tuple[np.ndarray, float]] = (),
                     tries: int = 4000) -> tuple[np.ndarray, float]:
        """Sample ``(xy, yaw)`` for an object of footprint radius ``r`` that stays pickable.

        Besides fitting (as :meth:`place_disc`), the open fingers of the object's ``grasp`` (if
        given) must clear the objects already placed and the extra ``obstacles`` (e.g. where
        other objects will be put later) by ``clear``, and the new object must not stand where the
        fingers of an earlier object's grasp will descend.
        """
        for _ in range(tries):
            xy = self._draw_centre(rng, r)
            yaw = float(rng.uniform(-np.pi, np.pi))
            if not self.disc_fits(xy, r, margin):
                continue
            if any(finger_clearance(g, gy, [(xy, r)]) < clear for g, gy in self.grasps):
                continue
            if grasp is not None:
                g = xy + rot2(yaw) @ grasp.xy
                if finger_clearance(g, yaw + grasp.yaw, list(self.discs) + list(obstacles)) < clear:
                    continue
                self.grasps.append((g, yaw + grasp.yaw))
            self.discs.append((xy, r))
            return xy, yaw
        raise ValueError(f"no room for a pickable object of radius {r:.3f}")


def sample_positions(rng: np.random.RandomState, radii: Sequence[float], margin: float = 0.01,
                     x_range: tuple[float, float] = WORKSPACE_X, y_range: tuple[float, float] = WORKSPACE_Y,
                     max_reach: float = MAX_REACH, tries: int = 2000) -> np.ndarray:
    """(N, 2) non-overlapping xy for discs of ``radii``, placed in turn on an empty :class:`Layout`
    (ValueError when one does not fit)."""
    layout = Layout(x_range, y_range, max_reach)
    return np.array([layout.place_disc(rng, r, margin, tries) for r in radii])


def place_container(scene, rng: np.random.RandomState, layout: Layout, inner_half: np.ndarray, wall_height: float,
                    floor: float, wall: float = CONTAINER_WALL):
    """A brown open box of inner half-sizes ``inner_half`` at a free spot of ``layout`` with a random
    yaw (the spot is then taken); returns ``(actor, pose, yaw)``."""
    xy, yaw = layout.place_rect(rng, inner_half + wall + 0.01, lambda r: r.uniform(-np.pi, np.pi), margin=0.0)
    pose = Pose([xy[0], xy[1], 0.0], yaw_quat(yaw))
    actor = build_container(scene, inner_half, wall_height, BROWN_BOX, "container", pose, wall=wall, floor=floor)
    return actor, pose, float(yaw)

