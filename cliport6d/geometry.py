"""Poses, rotations and the heightmap grid: the one place cliport6d's geometry is defined.

Conventions (used by every module; nothing else re-types them):

* World frame: ManiSkill's table scene. +z up, the table top at z = 0, the Panda's base at
  ``x = -0.615`` looking along +x.
* Quaternions are ``(w, x, y, z)`` (SAPIEN's order), unit norm, with ``w >= 0`` after
  :func:`quat_canonical`.
* Euler angles are ``(roll, pitch, yaw)`` about the *fixed* world axes x, then y, then z, so
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (``EULER_CONVENTION``). Planar actions are pure yaw.
* A :class:`HeightmapSpec` is a top-down grid: row ``r`` runs along world +y and column ``c`` along
  world +x (CLIPort's layout: a 320 x 160 map is 1.0 m of y by 0.5 m of x). Cell ``(r, c)`` covers
  ``[x0 + c*p, x0 + (c+1)*p) x [y0 + r*p, y0 + (r+1)*p)``; its centre is the cell's world point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

EULER_CONVENTION = "xyz-extrinsic (R = Rz(yaw) Ry(pitch) Rx(roll))"


# ------------------------------------------------------------------------------------------------
# Rotations (all vectorised over leading dimensions)
# ------------------------------------------------------------------------------------------------
def quat_canonical(q: np.ndarray) -> np.ndarray:
    """Normalise ``(..., 4)`` wxyz quaternions and flip them to ``w >= 0``."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """``(..., 4)`` wxyz quaternions -> ``(..., 3, 3)`` rotation matrices."""
    w, x, y, z = np.moveaxis(quat_canonical(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices -> ``(..., 4)`` canonical wxyz quaternions.

    Uses the largest of the four diagonal combinations for numerical stability.
    """
    m = np.asarray(m, dtype=np.float64)
    t = np.stack(
        [
            1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2],
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
        ],
        -1,
    )
    k = np.argmax(t, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(t, k[..., None], -1)[..., 0], 1e-12)) * 2
    q0 = np.stack([s / 4, (m[..., 2, 1] - m[..., 1, 2]) / s, (m[..., 0, 2] - m[..., 2, 0]) / s, (m[..., 1, 0] - m[..., 0, 1]) / s], -1)
    q1 = np.stack([(m[..., 2, 1] - m[..., 1, 2]) / s, s / 4, (m[..., 0, 1] + m[..., 1, 0]) / s, (m[..., 0, 2] + m[..., 2, 0]) / s], -1)
    q2 = np.stack([(m[..., 0, 2] - m[..., 2, 0]) / s, (m[..., 0, 1] + m[..., 1, 0]) / s, s / 4, (m[..., 1, 2] + m[..., 2, 1]) / s], -1)
    q3 = np.stack([(m[..., 1, 0] - m[..., 0, 1]) / s, (m[..., 0, 2] + m[..., 2, 0]) / s, (m[..., 1, 2] + m[..., 2, 1]) / s, s / 4], -1)
    q = np.choose(k[..., None], [q0, q1, q2, q3])
    return quat_canonical(q)


def euler_to_matrix(euler: np.ndarray) -> np.ndarray:
    """``(..., 3)`` (roll, pitch, yaw) radians -> ``(..., 3, 3)``, see ``EULER_CONVENTION``."""
    r, p, y = np.moveaxis(np.asarray(euler, dtype=np.float64), -1, 0)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )


def matrix_to_euler(m: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` -> ``(..., 3)`` (roll, pitch, yaw) with pitch in [-pi/2, pi/2].

    At gimbal lock (``|pitch| = pi/2``) roll is set to 0 and the rotation goes into yaw.
    """
    m = np.asarray(m, dtype=np.float64)
    sp = np.clip(-m[..., 2, 0], -1.0, 1.0)
    pitch = np.arcsin(sp)
    locked = np.abs(sp) > 1 - 1e-9
    roll = np.where(locked, 0.0, np.arctan2(m[..., 2, 1], m[..., 2, 2]))
    yaw = np.where(locked, np.arctan2(-m[..., 0, 1], m[..., 1, 1]), np.arctan2(m[..., 1, 0], m[..., 0, 0]))
    return np.stack([roll, pitch, yaw], -1)


def euler_to_quat(euler: np.ndarray) -> np.ndarray:
    """``(..., 3)`` (roll, pitch, yaw) -> ``(..., 4)`` wxyz."""
    return matrix_to_quat(euler_to_matrix(euler))


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """``(..., 4)`` wxyz -> ``(..., 3)`` (roll, pitch, yaw)."""
    return matrix_to_euler(quat_to_matrix(q))


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of ``(..., 4)`` wxyz quaternions (apply ``b`` first)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)``."""
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi


# ------------------------------------------------------------------------------------------------
# Poses
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Pose:
    """A rigid transform: ``position`` (3,) metres and ``quat`` (4,) wxyz, mapping local -> world."""

    position: np.ndarray
    quat: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", np.asarray(self.position, dtype=np.float64).reshape(3))
        object.__setattr__(self, "quat", quat_canonical(np.asarray(self.quat, dtype=np.float64).reshape(4)))

    @classmethod
    def identity(cls) -> "Pose":
        return cls(np.zeros(3), np.array([1.0, 0, 0, 0]))

    @classmethod
    def from_euler(cls, position: Sequence[float], euler: Sequence[float]) -> "Pose":
        return cls(np.asarray(position), euler_to_quat(np.asarray(euler)))

    @classmethod
    def from_matrix(cls, m: np.ndarray) -> "Pose":
        """From a ``(4, 4)`` homogeneous matrix."""
        m = np.asarray(m, dtype=np.float64)
        return cls(m[:3, 3], matrix_to_quat(m[:3, :3]))

    @property
    def euler(self) -> np.ndarray:
        """(roll, pitch, yaw) in the package's one convention."""
        return quat_to_euler(self.quat)

    @property
    def rotation(self) -> np.ndarray:
        return quat_to_matrix(self.quat)

    def matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.position
        return m

    def __mul__(self, other: "Pose") -> "Pose":
        return Pose(self.position + self.rotation @ other.position, quat_multiply(self.quat, other.quat))

    def inv(self) -> "Pose":
        r = self.rotation.T
        return Pose(-r @ self.position, matrix_to_quat(r))

    def transform_points(self, pts: np.ndarray) -> np.ndarray:
        """``(..., 3)`` local points -> world points."""
        return np.asarray(pts) @ self.rotation.T + self.position


def se2_to_se3(x: float, y: float, yaw: float, z: float = 0.0) -> Pose:
    """Planar pose ``(x, y, yaw)`` at height ``z`` -> :class:`Pose` with roll = pitch = 0."""
    return Pose.from_euler([x, y, z], [0.0, 0.0, yaw])


def se3_to_se2(pose: Pose) -> tuple[float, float, float]:
    """Project a pose onto the table plane: ``(x, y, yaw)``; roll and pitch are dropped."""
    return float(pose.position[0]), float(pose.position[1]), float(pose.euler[2])


# ------------------------------------------------------------------------------------------------
# The heightmap grid
# ------------------------------------------------------------------------------------------------
class SpecError(ValueError):
    """A heightmap spec whose bounds or pixel size make no grid."""


@dataclass(frozen=True)
class HeightmapSpec:
    """An axis-aligned top-down grid over the workspace.

    ``bounds`` is ``((x_min, x_max), (y_min, y_max), (z_min, z_max))`` in world metres and
    ``pixel_size`` the cell edge in metres. Shape is ``(H, W) = (n_y, n_x)``: rows along +y,
    columns along +x (module docstring). Heights in a map are metres above ``z_min``.
    """

    bounds: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    pixel_size: float

    def __post_init__(self) -> None:
        try:
            b = np.asarray(self.bounds, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise SpecError(f"HeightmapSpec.bounds must be [[x0,x1],[y0,y1],[z0,z1]]; got {self.bounds!r}") from e
        if b.shape != (3, 2):
            raise SpecError(f"HeightmapSpec.bounds must be [[x0,x1],[y0,y1],[z0,z1]]; got shape {b.shape}")
        for axis, (lo, hi) in zip("xyz", b):
            if not hi > lo:
                raise SpecError(f"HeightmapSpec.bounds: {axis} range [{lo}, {hi}] is empty or inverted (need min < max)")
        if not (np.isfinite(self.pixel_size) and self.pixel_size > 0):
            raise SpecError(f"HeightmapSpec.pixel_size must be > 0 metres; got {self.pixel_size}")
        for axis, (lo, hi) in zip("xy", b[:2]):
            n = (hi - lo) / self.pixel_size
            if abs(n - round(n)) > 1e-6 or round(n) < 1:
                raise SpecError(
                    f"HeightmapSpec: {axis} extent {hi - lo:.6f} m is not a whole number of "
                    f"{self.pixel_size} m pixels ({n:.4f}); adjust bounds or pixel_size"
                )
        object.__setattr__(self, "bounds", tuple(tuple(float(v) for v in r) for r in b))
        object.__setattr__(self, "pixel_size", float(self.pixel_size))

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "HeightmapSpec":
        """From a mapping with ``bounds`` and ``pixel_size`` (e.g. ``cfg.mode.heightmap``)."""
        missing = [k for k in ("bounds", "pixel_size") if k not in cfg]
        if missing:
            raise SpecError(f"heightmap config lacks {missing}; expected keys 'bounds' and 'pixel_size'")
        return cls(bounds=tuple(tuple(r) for r in cfg["bounds"]), pixel_size=float(cfg["pixel_size"]))

    def to_dict(self) -> dict:
        return {"bounds": [list(r) for r in self.bounds], "pixel_size": self.pixel_size}

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``: rows along y, columns along x."""
        (x0, x1), (y0, y1), _ = self.bounds
        return int(round((y1 - y0) / self.pixel_size)), int(round((x1 - x0) / self.pixel_size))

    @property
    def z_range(self) -> float:
        return self.bounds[2][1] - self.bounds[2][0]

    def world_to_pixel(self, xyz: np.ndarray) -> np.ndarray:
        """``(..., 2+)`` world x, y (z ignored) -> ``(..., 2)`` int ``(row, col)`` of the cell holding it.

        Points outside the bounds get indices outside ``[0, H) x [0, W)``; see :meth:`in_bounds`.
        """
        xyz = np.asarray(xyz, dtype=np.float64)
        (x0, _), (y0, _), _ = self.bounds
        col = np.floor((xyz[..., 0] - x0) / self.pixel_size)
        row = np.floor((xyz[..., 1] - y0) / self.pixel_size)
        return np.stack([row, col], -1).astype(np.int64)

    def pixel_to_world(self, rc: np.ndarray, height: np.ndarray | float | None = None) -> np.ndarray:
        """``(..., 2)`` (row, col) -> ``(..., 3)`` world point at the cell centre.

        ``height`` (metres above ``z_min``, e.g. the heightmap value) sets z; default ``z_min``.
        """
        rc = np.asarray(rc, dtype=np.float64)
        (x0, _), (y0, _), (z0, _) = self.bounds
        x = x0 + (rc[..., 1] + 0.5) * self.pixel_size
        y = y0 + (rc[..., 0] + 0.5) * self.pixel_size
        z = z0 + (np.zeros_like(x) if height is None else np.broadcast_to(np.asarray(height, dtype=np.float64), x.shape))
        return np.stack([x, y, z], -1)

    def in_bounds(self, rc: np.ndarray) -> np.ndarray:
        """``(..., 2)`` (row, col) -> ``(...)`` bool: inside the grid."""
        rc = np.asarray(rc)
        h, w = self.shape
        return (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)

    def contains(self, xyz: np.ndarray) -> np.ndarray:
        """``(..., 3)`` world points -> ``(...)`` bool: inside all three bound intervals."""
        xyz = np.asarray(xyz)
        b = np.asarray(self.bounds)
        return np.all((xyz >= b[:, 0]) & (xyz < b[:, 1]), axis=-1)


def yaw_to_bin(yaw: np.ndarray | float, n_rotations: int) -> np.ndarray:
    """Yaw radians -> nearest of ``n_rotations`` bins spanning ``[0, 2 pi)`` (bin k = ``2 pi k / n``)."""
    return np.round(np.mod(np.asarray(yaw, dtype=np.float64), 2 * np.pi) / (2 * np.pi / n_rotations)).astype(np.int64) % n_rotations


def bin_to_yaw(k: np.ndarray | int, n_rotations: int) -> np.ndarray:
    """Bin index -> yaw in ``[-pi, pi)``."""
    return wrap_angle(np.asarray(k, dtype=np.float64) * 2 * np.pi / n_rotations)
