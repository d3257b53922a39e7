"""PLY files a 3D viewer opens (open3d, MeshLab, CloudCompare): a fused point cloud, and the gripper
frames of a keypoint sequence.

Written with open3d (``open3d-cpu``), each to a temporary file beside the target and renamed, so a
killed writer never leaves half a file under the final name.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, KeypointSequence
from cliport6d.perception import PointCloud

# A frame's axes (metres; red x, green y, blue z of the TCP: z points along the fingers) and the
# ball at its origin: red where the gripper closes at the keypoint, green where it opens.
FRAME_SIZE = 0.04
BALL_RADIUS = 0.006
CLOSED_RGB, OPEN_RGB = (0.85, 0.1, 0.1), (0.1, 0.75, 0.2)


def _atomic(path: Path, write) -> Path:
    """``write(tmp_name) -> bool`` (open3d's writers) to a temporary .ply beside ``path``, then renamed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.ply")
    try:
        if not write(str(tmp)):
            raise OSError(f"open3d could not write {path}")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_cloud(path: str | Path, cloud: PointCloud, max_points: int | None = None, seed: int = 0) -> Path:
    """``cloud`` as a coloured binary PLY at ``path``; at most ``max_points`` points, drawn without
    replacement with ``seed`` (None: all)."""
    import open3d as o3d

    pc = (cloud if max_points is None else cloud.subsample(max_points, seed)).to_open3d()
    return _atomic(path, lambda name: o3d.io.write_point_cloud(name, pc, write_ascii=False))


def keypoint_frames(action: KeypointSequence, size: float = FRAME_SIZE):
    """One ``open3d.geometry.TriangleMesh``: for each keypoint, the TCP's axes at the pose the
    Panda's TCP must reach and a ball at its origin coloured by the gripper state it ends in."""
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh()
    for kp in action:
        pose = kp.tcp_pose()
        transform = np.eye(4)
        transform[:3, :3] = o3d.geometry.get_rotation_matrix_from_quaternion(pose.quat)  # (w, x, y, z)
        transform[:3, 3] = pose.position
        frame = o3d.geometry.TriangleMesh.create_coordinate_frame(size=size)
        ball = o3d.geometry.TriangleMesh.create_sphere(radius=BALL_RADIUS, resolution=8)
        ball.paint_uniform_color(CLOSED_RGB if kp.gripper >= (GRIPPER_OPEN + GRIPPER_CLOSED) / 2 else OPEN_RGB)
        mesh += frame.transform(transform) + ball.transform(transform)
    return mesh


def write_keypoints(path: str | Path, action: KeypointSequence, size: float = FRAME_SIZE) -> Path:
    """:func:`keypoint_frames` of ``action`` as a PLY mesh at ``path``."""
    import open3d as o3d

    mesh = keypoint_frames(action, size)
    return _atomic(path, lambda name: o3d.io.write_triangle_mesh(name, mesh, write_ascii=False))
