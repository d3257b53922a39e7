"""A decision step in 3D: the cameras' fused point cloud and the keypoints acted on, for the episode
pages' 3D view (``cliport6d.browser``) and for 3D viewers (PLY, ``cliport6d.ply``).

A step's record, ``stepNN_scene3d.json`` in the episode's picture folder::

    {"points": [[x, y, z], ...] (N, 3) metres, world frame, in the heightmap's bounds (plus
                CROP_MARGIN), the robot's points left out,
     "colors": [[r, g, b], ...] (N, 3) 0-255,
     "keypoints": {"predicted": [KP, ...], "oracle": [KP, ...]}}     (a list may be empty)
    KP = {"position": [x, y, z], "quat": [w, x, y, z] of the TCP, "gripper": 0..1 (1 closes),
          "axes": [[x, y, z] end of the TCP's x axis, ... y, ... z], each FRAME_SIZE long}

The TCP's z axis points along the fingers: a top-down grasp's points down.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cliport6d.actions import KeypointSequence
from cliport6d.geometry import quat_to_matrix
from cliport6d.io import write_text_atomic
from cliport6d.perception import PointCloud, merge_views
from cliport6d.ply import FRAME_SIZE, write_cloud, write_keypoints

# Points kept per step for the page (a page embeds them; the PLY file beside it keeps more).
PAGE_POINTS = 4000
PLY_POINTS = 200_000
SCENE_FILE = "step{t:02d}_scene3d.json"
# Metres of room kept around the heightmap's bounds: a gripper above the grid, a tilted cup's rim.
CROP_MARGIN = 0.1


def keypoint_records(action: KeypointSequence | None) -> list[dict]:
    """Each keypoint's TCP pose, gripper state and axis ends (module docstring)."""
    out = []
    for kp in action or ():
        pose = kp.tcp_pose()
        axes = pose.position[None, :] + FRAME_SIZE * quat_to_matrix(pose.quat).T  # rows: x, y, z ends
        out.append({"position": np.round(pose.position, 5).tolist(), "quat": np.round(pose.quat, 6).tolist(),
                    "gripper": float(kp.gripper), "axes": np.round(axes, 5).tolist()})
    return out


def cloud_of(observation, exclude_ids) -> PointCloud:
    """Every camera view of ``observation`` (``TabletopEnv.capture()``) merged into one cloud,
    without the points of segmentation ids ``exclude_ids`` (the robot's)."""
    views = list(observation.views.values())
    return merge_views([v.xyz for v in views], [v.rgb for v in views], [v.seg for v in views], exclude_ids)


def scene_cloud(env) -> PointCloud:
    """Every camera of ``env`` rendered now, merged into one cloud without the robot's points."""
    u = env.unwrapped
    return cloud_of(u.capture(), u.robot_segmentation_ids())


def crop(cloud: PointCloud, bounds, margin: float = CROP_MARGIN) -> PointCloud:
    """The points of ``cloud`` inside ``bounds`` ((x0, x1), (y0, y1), (z0, z1)) grown by ``margin``."""
    lo = np.array([b[0] for b in bounds]) - margin
    hi = np.array([b[1] for b in bounds]) + margin
    return cloud.select(np.all((cloud.xyz >= lo) & (cloud.xyz <= hi), axis=1))


def write_step(folder: Path, t: int, env, predicted: KeypointSequence | None, oracle: KeypointSequence | None,
               bounds, seed: int = 0) -> Path:
    """Step ``t``'s record in ``folder`` (module docstring), the cloud cropped to the heightmap's
    ``bounds`` (the floor and walls far off would shrink the view), and beside it
    ``stepNN_cloud.ply`` and ``stepNN_keypoints.ply`` (the predicted keypoints' frames)."""
    cloud = crop(scene_cloud(env), bounds)
    page = cloud.subsample(PAGE_POINTS, seed)
    record = {"points": np.round(page.xyz.astype(np.float64), 4).tolist(), "colors": page.rgb.astype(int).tolist(),
              "keypoints": {"predicted": keypoint_records(predicted), "oracle": keypoint_records(oracle)}}
    write_cloud(folder / f"step{t:02d}_cloud.ply", cloud, max_points=PLY_POINTS, seed=seed)
    if predicted:
        write_keypoints(folder / f"step{t:02d}_keypoints.ply", predicted)
    return write_text_atomic(folder / SCENE_FILE.format(t=t), json.dumps(record, separators=(",", ":")))
