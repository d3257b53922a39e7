"""SE(2) augmentation applied consistently to top-down maps and keypoint labels (as in CLIPort).

A sample is rotated by ``theta`` about the vertical axis through the map centre and shifted by
whole cells. Because rows run along +y and columns along +x, (col, row) is a right-handed (x, y)
frame, so the same rotation matrix acts on pixels and on world xy. With the package's extrinsic
Euler convention ``R = Rz(yaw) Ry(pitch) Rx(roll)``, turning the world about z changes only the
yaw: roll and pitch are unchanged and ``yaw += theta``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cliport6d.geometry import HeightmapSpec, wrap_angle


@dataclass(frozen=True)
class SE2:
    """A map transform: rotation ``theta`` (rad) about the map centre, then ``shift`` (cols, rows)."""

    theta: float
    shift: tuple[float, float]

    def matrix(self, shape: tuple[int, int]) -> np.ndarray:
        """(2, 3) affine map of pixel (col, row) indices (cv2.warpAffine's convention: a cell's
        centre sits at its integer index, so the map centre is ((W - 1) / 2, (H - 1) / 2))."""
        h, w = shape
        c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
        rot = np.array([[np.cos(self.theta), -np.sin(self.theta)], [np.sin(self.theta), np.cos(self.theta)]])
        t = c + np.asarray(self.shift) - rot @ c
        return np.hstack([rot, t[:, None]])

    def apply_rc(self, rc: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """(K, 2) (row, col) cell indices -> transformed (row, col): the cell whose centre is nearest."""
        m = self.matrix(shape)
        xy = np.stack([rc[:, 1], rc[:, 0]], -1).astype(np.float64) @ m[:, :2].T + m[:, 2]
        return np.round(xy[:, ::-1]).astype(np.int64)

    def apply_maps(self, color: np.ndarray, height: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Warp (H, W, 3) uint8, (H, W) float32 and (H, W) bool maps; uncovered cells become empty."""
        h, w = height.shape
        m = self.matrix((h, w))
        kw = dict(dsize=(w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return (cv2.warpAffine(color, m, **kw), cv2.warpAffine(height, m, **kw),
                cv2.warpAffine(valid.astype(np.uint8), m, **kw).astype(bool))

    def apply_world(self, position: np.ndarray, spec: HeightmapSpec) -> np.ndarray:
        """(K, 3) world positions moved with the map (z unchanged)."""
        (x0, x1), (y0, y1), _ = spec.bounds
        c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        rot = np.array([[np.cos(self.theta), -np.sin(self.theta)], [np.sin(self.theta), np.cos(self.theta)]])
        out = np.array(position, dtype=np.float64)
        out[:, :2] = (out[:, :2] - c) @ rot.T + c + np.asarray(self.shift) * spec.pixel_size
        return out


def sample_se2(rng: np.random.Generator, rc: np.ndarray, shape: tuple[int, int], max_shift: float = 0.1,
               tries: int = 50, max_rotation: float = np.pi) -> SE2:
    """A random rotation in [-max_rotation, max_rotation] (radians; pi: any angle, CLIPort's) and a
    shift up to ``max_shift`` of the map size that keeps all labelled cells ``rc`` (K, 2) inside
    the map (CLIPort's rejection sampling); identity if none does."""
    h, w = shape
    for _ in range(tries):
        # any angle drawn as before the limit existed, so that earlier runs resume identically
        theta = rng.uniform(0, 2 * np.pi) if max_rotation >= np.pi else rng.uniform(-max_rotation, max_rotation)
        t = SE2(float(theta), (float(rng.integers(-int(w * max_shift), int(w * max_shift) + 1)),
                                                   float(rng.integers(-int(h * max_shift), int(h * max_shift) + 1))))
        new = t.apply_rc(rc, shape)
        if np.all((new[:, 0] >= 0) & (new[:, 0] < h) & (new[:, 1] >= 0) & (new[:, 1] < w)):
            return t
    return SE2(0.0, (0.0, 0.0))


def augment_sample(sample: dict, spec: HeightmapSpec, rng: np.random.Generator, max_rotation: float = np.pi) -> dict:
    """Apply one random SE(2) transform (turned by at most ``max_rotation`` radians) to a sample's
    maps and labels (see :mod:`cliport6d.data.dataset`)."""
    t = sample_se2(rng, sample["rc"], spec.shape, max_rotation=max_rotation)
    out = dict(sample)
    out["color"], out["height"], out["valid"] = t.apply_maps(sample["color"], sample["height"], sample["valid"])
    out["rc"] = t.apply_rc(sample["rc"], spec.shape)
    out["yaw"] = wrap_angle(sample["yaw"] + t.theta).astype(np.float32)
    out["position"] = t.apply_world(sample["position"], spec).astype(np.float32)
    out["se2"] = (t.theta, *t.shift)
    return out
