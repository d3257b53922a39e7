"""Multi-camera RGB-D -> coloured world point cloud -> top-down colour and height maps.

The top-down map on a :class:`~cliport6d.geometry.HeightmapSpec` is defined as:

* ``height[r, c]`` = max over the points falling in cell ``(r, c)`` of ``z - z_min`` (metres), for
  points inside all three bounds (points at or above ``z_max`` are cropped, not clipped), except
  that points up to ``Z_MIN_TOLERANCE`` below ``z_min`` count as lying on it (height 0, valid): the
  renderer's table top reads a fraction of a millimetre low (see the constant);
* ``color[r, c]`` = the colour of that highest point (the visible top surface);
* an *empty* cell (no point from any camera) has ``height = 0``, ``color = 0`` and ``valid = False``.
  Reading 0 as "table level" is what CLIPort does; the ``valid`` mask tells the two apart.

Fusion is one vectorised scatter-max over all cameras' points (``torch.scatter_reduce``), linear in
the number of points, with no Python loop over points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
import torch

from cliport6d.geometry import HeightmapSpec


@dataclass(frozen=True)
class TopDown:
    """A fused top-down view.

    color: (H, W, 3) uint8; height: (H, W) float32 metres above z_min; valid: (H, W) bool.
    """

    color: np.ndarray
    height: np.ndarray
    valid: np.ndarray


@dataclass(frozen=True)
class PointCloud:
    """Points in the world frame. xyz: (N, 3) float32; rgb: (N, 3) uint8; seg: (N,) int32."""

    xyz: np.ndarray
    rgb: np.ndarray
    seg: np.ndarray

    def select(self, keep: np.ndarray) -> "PointCloud":
        """The points ``keep`` picks: a (N,) bool mask or an index array."""
        return PointCloud(self.xyz[keep], self.rgb[keep], self.seg[keep])

    def subsample(self, n: int, seed: int = 0) -> "PointCloud":
        """At most ``n`` of the points, drawn without replacement with ``seed``, in their order."""
        if len(self.xyz) <= n:
            return self
        return self.select(np.sort(np.random.default_rng(seed).choice(len(self.xyz), n, replace=False)))

    def to_open3d(self):
        """As an ``open3d.geometry.PointCloud`` (colours in [0, 1])."""
        import open3d as o3d

        pc = o3d.geometry.PointCloud()
        pc.points = o3d.utility.Vector3dVector(self.xyz.astype(np.float64))
        pc.colors = o3d.utility.Vector3dVector(self.rgb.astype(np.float64) / 255.0)
        return pc


def backproject(depth: np.ndarray, intrinsic: np.ndarray, cam_to_world: np.ndarray) -> np.ndarray:
    """Depth image -> world points.

    depth: (H, W) float metres along the optical axis (0 = no return);
    intrinsic: (3, 3) pinhole K in OpenCV convention (x right, y down, z forward);
    cam_to_world: (4, 4) pose of that OpenCV camera frame in the world.
    Returns (H, W, 3) float32 world xyz (NaN where depth <= 0).
    """
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32) + 0.5, np.arange(h, dtype=np.float32) + 0.5)
    z = depth.astype(np.float32)
    x = (u - intrinsic[0, 2]) * z / intrinsic[0, 0]
    y = (v - intrinsic[1, 2]) * z / intrinsic[1, 1]
    pts = np.stack([x, y, z], -1) @ cam_to_world[:3, :3].T.astype(np.float32) + cam_to_world[:3, 3].astype(np.float32)
    pts[z <= 0] = np.nan
    return pts


def merge_views(
    xyz: Sequence[np.ndarray],
    rgb: Sequence[np.ndarray],
    seg: Sequence[np.ndarray] | None = None,
    exclude_ids: Iterable[int] = (),
) -> PointCloud:
    """Concatenate per-camera ``(H, W, 3)`` world xyz, ``(H, W, 3)`` uint8 rgb and ``(H, W)`` seg.

    Points with NaN coordinates or a segmentation id in ``exclude_ids`` are dropped.
    """
    pts = np.concatenate([p.reshape(-1, 3) for p in xyz]).astype(np.float32, copy=False)
    col = np.concatenate([c.reshape(-1, 3) for c in rgb])
    ids = np.concatenate([s.reshape(-1) for s in seg]).astype(np.int32) if seg is not None else np.zeros(len(pts), np.int32)
    keep = ~np.isnan(pts[:, 0])
    exclude = np.fromiter(exclude_ids, dtype=np.int32)
    if exclude.size:
        keep &= ~np.isin(ids, exclude)
    return PointCloud(pts[keep], col[keep], ids[keep])


# Points this far (metres) below z_min are kept, at height 0, instead of cropped. The renderer stores
# camera-frame positions as int16 millimetres, so a point on the table top (z = 0 = z_min) comes back
# up to ~1.7 mm (sqrt(3) x 1 mm, world z mixing three rounded camera axes) below it: at 640 x 480 about
# 13 % of table-top points fell in (-1 mm, 0), and cropping them left ~2 % of the planar grid's cells
# empty (speckle at lower resolutions). 2 mm covers that error; nothing real lies that little below
# the table (the planner's table slab itself sits 5 mm below it).
Z_MIN_TOLERANCE = 0.002

# Heights are packed with the colour into one int64 key so a single scatter-max yields both the
# top height and the colour of the point that reached it (ties broken by the larger colour code).
_HEIGHT_QUANTUM = 1e-5  # metres; far below the renderer's 1 mm depth resolution
_COLOR_BITS = 24


def _cell_keys(xyz: np.ndarray, rgb: np.ndarray, seg: np.ndarray | None, spec: HeightmapSpec,
               excluded: np.ndarray | None, z_tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell index and (height, colour) key of every point that lands inside ``spec``.

    xyz: (N, 3) float32 world (NaN = no point); rgb: (N, 3) uint8; seg: (N,) int or None;
    excluded: bool lookup table over segmentation ids, or None; z_tolerance: metres below z_min
    still kept. Returns (M,) int64 each. The key's height is measured from ``z_min - z_tolerance``
    (so it is never negative and points below z_min still order by their true z);
    :func:`_reduce` subtracts the tolerance again and clamps at 0.
    """
    h, w = spec.shape
    (x0, _), (y0, _), (z0, z1) = spec.bounds
    px = np.float32(spec.pixel_size)
    col = np.floor((xyz[:, 0] - np.float32(x0)) / px)
    row = np.floor((xyz[:, 1] - np.float32(y0)) / px)
    lo = np.float32(z0 - z_tolerance)
    # NaN compares false everywhere, so points with no depth drop out here too.
    keep = (col >= 0) & (col < w) & (row >= 0) & (row < h) & (xyz[:, 2] >= lo) & (xyz[:, 2] < np.float32(z1))
    idx = np.flatnonzero(keep)
    if excluded is not None and seg is not None:
        idx = idx[~excluded[seg[idx]]]
    z = xyz[idx, 2] - lo
    lin = row[idx].astype(np.int64) * w + col[idx].astype(np.int64)
    c = rgb[idx].astype(np.int64)
    key = ((z / _HEIGHT_QUANTUM).astype(np.int64) << _COLOR_BITS) | (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
    return lin, key


def _reduce(lins: Sequence[np.ndarray], keys: Sequence[np.ndarray], spec: HeightmapSpec,
            z_tolerance: float) -> TopDown:
    h, w = spec.shape
    lin = torch.from_numpy(np.concatenate(lins))
    key = torch.from_numpy(np.concatenate(keys))
    top = torch.full((h * w,), -1, dtype=torch.int64).scatter_reduce_(0, lin, key, reduce="amax").numpy()
    valid = top >= 0
    top = np.where(valid, top, 0)
    height = np.where(valid, np.maximum((top >> _COLOR_BITS) * _HEIGHT_QUANTUM - z_tolerance, 0.0), 0.0).astype(np.float32)
    code = top & ((1 << _COLOR_BITS) - 1)
    color = np.stack([(code >> 16) & 255, (code >> 8) & 255, code & 255], -1).astype(np.uint8)
    return TopDown(color.reshape(h, w, 3), height.reshape(h, w), valid.reshape(h, w))


def _exclusion_table(exclude_ids: Iterable[int]) -> np.ndarray | None:
    ids = np.fromiter(exclude_ids, dtype=np.int64)
    if ids.size == 0:
        return None
    # The renderer's segmentation ids are 16-bit, so a 64 Ki lookup table covers every id.
    table = np.zeros(1 << 16, dtype=bool)
    table[ids] = True
    return table


def fuse(cloud: PointCloud, spec: HeightmapSpec, z_tolerance: float = Z_MIN_TOLERANCE) -> TopDown:
    """Project a world point cloud onto ``spec`` (see the module docstring for the definition).

    Heights are exact to ``_HEIGHT_QUANTUM`` (10 um). Points up to ``z_tolerance`` metres below
    z_min are kept at height 0 (``Z_MIN_TOLERANCE``; 0 crops strictly at z_min).
    """
    lin, key = _cell_keys(np.asarray(cloud.xyz, np.float32), cloud.rgb, None, spec, None, z_tolerance)
    return _reduce([lin], [key], spec, z_tolerance)


def fuse_views(views: Iterable, spec: HeightmapSpec, exclude_ids: Iterable[int] = (),
               z_tolerance: float = Z_MIN_TOLERANCE) -> TopDown:
    """Fuse :class:`~cliport6d.sim.cameras.CameraView` s straight onto ``spec``.

    Same result as ``fuse(merge_views(...))`` without building the merged cloud: each camera's
    pixels are filtered in place and only the surviving points are gathered.
    """
    excluded = _exclusion_table(exclude_ids)
    lins, keys = [], []
    for v in views:
        lin, key = _cell_keys(v.xyz.reshape(-1, 3), v.rgb.reshape(-1, 3), v.seg.reshape(-1), spec, excluded, z_tolerance)
        lins.append(lin)
        keys.append(key)
    return _reduce(lins, keys, spec, z_tolerance)


def fuse_reference(clouds: Sequence[PointCloud], spec: HeightmapSpec, z_tolerance: float = Z_MIN_TOLERANCE) -> TopDown:
    """The straightforward per-camera fusion of CLIPort/Ravens, kept as the yardstick for
    :func:`fuse` in tests and benchmarks.

    Each camera gets its own map (sort by z; numpy's fancy assignment keeps the last, highest point
    per cell), then cameras are merged cell by cell keeping the highest. Same definition as
    :func:`fuse`, the same ``z_tolerance`` included: points that little below z_min order by their
    true z and read height 0 at the end.
    """
    h, w = spec.shape
    (x0, _), (y0, _), (z0, z1) = spec.bounds
    height = np.full((h, w), -np.inf, np.float32)
    color = np.zeros((h, w, 3), np.uint8)
    for cloud in clouds:
        p = cloud.xyz
        ix = np.floor((p[:, 0] - np.float32(x0)) / np.float32(spec.pixel_size)).astype(np.int64)
        iy = np.floor((p[:, 1] - np.float32(y0)) / np.float32(spec.pixel_size)).astype(np.int64)
        keep = (iy >= 0) & (iy < h) & (ix >= 0) & (ix < w) & (p[:, 2] >= z0 - z_tolerance) & (p[:, 2] < z1)
        ix, iy, z, rgb = ix[keep], iy[keep], p[keep, 2] - z0, cloud.rgb[keep]
        order = np.argsort(z, kind="stable")
        cam_h = np.full((h, w), -np.inf, np.float32)
        cam_c = np.zeros((h, w, 3), np.uint8)
        cam_h[iy[order], ix[order]] = z[order]
        cam_c[iy[order], ix[order]] = rgb[order]
        higher = cam_h > height
        height[higher] = cam_h[higher]
        color[higher] = cam_c[higher]
    valid = np.isfinite(height)
    return TopDown(color, np.where(valid, np.maximum(height, 0), 0).astype(np.float32), valid)

