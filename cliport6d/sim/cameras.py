"""The camera rig: config -> ManiSkill ``CameraConfig`` s, and a capture that returns world-frame data.

Frame conventions of a :class:`CameraView`:

* ``intrinsic`` is the OpenCV pinhole matrix (pixel ``(u, v)`` = column, row; x right, y down,
  z forward).
* ``cam_to_world`` (4, 4) is the pose of that OpenCV camera frame in the world, so
  ``world = cam_to_world @ [z * K^-1 (u, v, 1), 1]`` with ``z = depth``.
* ``xyz`` is the per-pixel world point computed by the renderer (exact for the rasterised surface);
  :func:`cliport6d.perception.backproject` reproduces it from ``depth`` + the two matrices.
* ``depth`` is metres along the optical axis, 0 where the ray hit nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
import sapien

from cliport6d.geometry import Pose, euler_to_quat
from cliport6d.paths import CONFIG_DIR


# SAPIEN's OpenGL camera frame (x right, y up, z backward) -> OpenCV (x right, y down, z forward).
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class CameraView:
    """One camera's capture. rgb (H, W, 3) uint8; depth (H, W) float32 m; xyz (H, W, 3) float32 world m;
    seg (H, W) int32 per-object ids (see ``TabletopEnv.segmentation_ids``); intrinsic (3, 3);
    cam_to_world (4, 4) (module docstring)."""

    name: str
    rgb: np.ndarray
    depth: np.ndarray
    xyz: np.ndarray
    seg: np.ndarray
    intrinsic: np.ndarray
    cam_to_world: np.ndarray


@dataclass(frozen=True)
class Observation:
    """All cameras at one decision point, in rig order."""

    views: dict[str, CameraView] = field(default_factory=dict)

    def __getitem__(self, name: str) -> CameraView:
        return self.views[name]

    @property
    def names(self) -> list[str]:
        return list(self.views)


def load_rig_config(name: str) -> dict:
    """Read ``configs/camera/<name>.yaml`` as a plain dict (for use outside Hydra)."""
    from omegaconf import OmegaConf

    path = CONFIG_DIR / "camera" / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in (CONFIG_DIR / "camera").glob("*.yaml"))
        raise FileNotFoundError(f"camera rig '{name}' not found at {path}; known rigs: {known}")
    return OmegaConf.to_container(OmegaConf.load(path), resolve=True)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> Pose:
    """SAPIEN camera pose (x forward, y left, z up) at ``eye`` looking at ``target``."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    fwd = target - eye
    fwd /= np.linalg.norm(fwd)
    left = np.cross(up, fwd)
    if np.linalg.norm(left) < 1e-6:
        raise ValueError(f"camera at {eye.tolist()} looks along its up vector {up.tolist()}; give another 'up'")
    left /= np.linalg.norm(left)
    true_up = np.cross(fwd, left)
    m = np.eye(4)
    m[:3, :3] = np.stack([fwd, left, true_up], 1)
    m[:3, 3] = eye
    return Pose.from_matrix(m)


def camera_configs(rig: Mapping[str, Any], links: Mapping[str, Any]) -> list:
    """ManiSkill ``CameraConfig`` s for a rig config (``configs/camera/*.yaml``).

    ``links`` maps link names to ManiSkill links, for cameras with a ``mount``.
    """
    from mani_skill.sensors.camera import CameraConfig

    out = []
    for name, cam in rig["cameras"].items():
        w, h = int(cam.get("width", rig["width"])), int(cam.get("height", rig["height"]))
        fov = np.deg2rad(float(cam["fov_deg"]))
        common = dict(uid=name, width=w, height=h, fov=fov, near=float(rig["near"]), far=float(rig["far"]))
        if "mount" in cam:
            if cam["mount"] not in links:
                raise KeyError(f"camera '{name}' is mounted on '{cam['mount']}', which the robot lacks; links: {sorted(links)}")
            q = euler_to_quat(np.asarray(cam.get("local_euler", [0, 0, 0]), dtype=np.float64))
            pose = sapien.Pose(p=list(cam.get("local_position", [0, 0, 0])), q=q.tolist())
            out.append(CameraConfig(pose=pose, mount=links[cam["mount"]], **common))
        else:
            p = look_at(cam["eye"], cam["target"], cam.get("up", (0.0, 0.0, 1.0)))
            out.append(CameraConfig(pose=sapien.Pose(p=p.position.tolist(), q=p.quat.tolist()), **common))
    return out


def read_camera(name: str, sensor) -> CameraView:
    """Read an already-captured ManiSkill camera into a :class:`CameraView`."""
    color, pos_seg = sensor.camera.get_picture(["Color", "PositionSegmentation"])
    rgb = color[0, ..., :3].cpu().numpy()
    if rgb.dtype != np.uint8:  # shaders that return float colour
        rgb = (np.clip(rgb, 0, 1) * 255).astype(np.uint8)
    ps = pos_seg[0].cpu().numpy()
    # The minimal shader stores camera-frame (OpenGL) positions in millimetres as int16.
    scale = 1e-3 if ps.dtype == np.int16 else 1.0
    p_gl = ps[..., :3].astype(np.float32) * scale
    seg = ps[..., 3].astype(np.int32)
    depth = -p_gl[..., 2]
    params = sensor.get_params()
    gl_to_world = params["cam2world_gl"][0].cpu().numpy().astype(np.float64)
    xyz = (p_gl @ gl_to_world[:3, :3].T.astype(np.float32) + gl_to_world[:3, 3].astype(np.float32)).astype(np.float32)
    hit = depth > 0
    xyz[~hit] = np.nan
    depth = np.where(hit, depth, 0).astype(np.float32)
    return CameraView(
        name=name,
        rgb=np.ascontiguousarray(rgb),
        depth=depth,
        xyz=xyz,
        seg=seg,
        intrinsic=params["intrinsic_cv"][0].cpu().numpy().astype(np.float64),
        cam_to_world=gl_to_world @ GL_TO_CV,
    )
