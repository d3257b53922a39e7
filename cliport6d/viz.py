"""Pictures a person can read: depth, segmentation, height and heatmap images, keypoint overlays."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

# A fixed palette so the same segmentation id has the same colour in every picture.
_PALETTE = np.random.default_rng(12345).integers(40, 255, size=(4096, 3), dtype=np.uint8)
_PALETTE[0] = 0


def colormap(x: np.ndarray, lo: float | None = None, hi: float | None = None, valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) float -> (H, W, 3) uint8 with a perceptual ramp (dark blue -> yellow); invalid = black."""
    x = np.asarray(x, dtype=np.float64)
    ok = np.isfinite(x) if valid is None else (valid & np.isfinite(x))
    lo = float(np.min(x[ok])) if lo is None and ok.any() else (lo or 0.0)
    hi = float(np.max(x[ok])) if hi is None and ok.any() else (hi if hi is not None else 1.0)
    t = np.clip((np.nan_to_num(x) - lo) / max(hi - lo, 1e-9), 0, 1)
    stops = np.array([[48, 18, 59], [40, 120, 200], [30, 200, 120], [250, 230, 40]], np.float64)
    pos = t * (len(stops) - 1)
    i = np.minimum(pos.astype(int), len(stops) - 2)
    f = (pos - i)[..., None]
    out = (stops[i] * (1 - f) + stops[i + 1] * f).astype(np.uint8)
    out[~ok] = 0
    return out


def depth_image(depth: np.ndarray) -> np.ndarray:
    """(H, W) metres (0 = no return) -> (H, W, 3) uint8."""
    return colormap(depth, valid=depth > 0)


def seg_image(seg: np.ndarray) -> np.ndarray:
    """(H, W) int ids -> (H, W, 3) uint8, one fixed colour per id."""
    return _PALETTE[np.asarray(seg) % len(_PALETTE)]


def height_image(height: np.ndarray, z_range: float, valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) metres above z_min -> (H, W, 3) uint8 on the spec's full z range."""
    return colormap(height, 0.0, z_range, valid)


def overlay_heatmap(rgb: np.ndarray, heat: np.ndarray, alpha: float = 0.55) -> np.ndarray:
    """Blend a (H, W) heatmap over a (H, W, 3) uint8 image."""
    h = colormap(heat)
    return (rgb.astype(np.float64) * (1 - alpha) + h * alpha).astype(np.uint8)


def draw_keypoints(rgb: np.ndarray, rcs: Sequence[Sequence[int]], yaws: Sequence[float] | None = None,
                   colors: Sequence[Sequence[int]] | None = None, radius: int = 4) -> np.ndarray:
    """Draw (row, col) markers, with a yaw tick where given, on a copy of a (H, W, 3) uint8 image."""
    import cv2

    out = np.ascontiguousarray(rgb.copy())
    default = [(255, 60, 60), (60, 255, 60), (60, 160, 255), (255, 200, 0), (255, 0, 255), (0, 255, 255)]
    for k, (r, c) in enumerate(rcs):
        col = tuple(int(v) for v in (colors[k] if colors else default[k % len(default)]))
        cv2.circle(out, (int(c), int(r)), radius, col, 1, lineType=cv2.LINE_AA)
        if yaws is not None:
            # rows run along +y and columns along +x, so a yaw of 0 points along +col
            dr, dc = np.sin(yaws[k]) * radius * 2.5, np.cos(yaws[k]) * radius * 2.5
            cv2.line(out, (int(c), int(r)), (int(c + dc), int(r + dr)), col, 1, lineType=cv2.LINE_AA)
        cv2.putText(out, str(k), (int(c) + radius, int(r) - radius), cv2.FONT_HERSHEY_SIMPLEX, 0.3, col, 1)
    return out


def keypoint_map(color: np.ndarray, spec, action, scale: int = 2) -> np.ndarray:
    """A fused (H, W, 3) uint8 colour map on heightmap ``spec``, enlarged ``scale`` times, with the
    keypoints of ``action`` (a ``KeypointSequence``) drawn as numbered circles with a yaw tick."""
    big = np.repeat(np.repeat(color, scale, 0), scale, 1)
    rcs = [(spec.world_to_pixel(kp.position) + 0.5) * scale for kp in action]
    return draw_keypoints(big, rcs, [kp.euler[2] for kp in action], radius=3 * scale)


def tile(images: Sequence[np.ndarray], captions: Sequence[Sequence[str]], cols: int, pad: int = 8,
         line_height: int = 14) -> np.ndarray:
    """(H, W, 3) uint8 images on a white grid of ``cols`` columns, each with its caption lines below."""
    import cv2

    h = max(im.shape[0] for im in images)
    w = max(im.shape[1] for im in images)
    n_lines = max(len(c) for c in captions)
    cell_h = h + pad + n_lines * line_height
    rows = -(-len(images) // cols)
    out = np.full((rows * cell_h + pad, cols * (w + pad) + pad, 3), 255, dtype=np.uint8)
    for i, (im, cap) in enumerate(zip(images, captions)):
        y, x = pad + (i // cols) * cell_h, pad + (i % cols) * (w + pad)
        out[y:y + im.shape[0], x:x + im.shape[1]] = im
        for k, line in enumerate(cap):
            cv2.putText(out, line, (x, y + h + (k + 1) * line_height), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (20, 20, 20), 1,
                        lineType=cv2.LINE_AA)
    return out


def save_png(path: str | Path, img: np.ndarray, scale: int = 1) -> Path:
    """Write a uint8 image, optionally enlarged by an integer factor (nearest neighbour)."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if scale > 1:
        img = np.repeat(np.repeat(img, scale, 0), scale, 1)
    imageio.imwrite(path, img)
    return path
