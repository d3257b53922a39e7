"""Render a scene's cameras and fused top-down maps to PNGs.

    .venv/bin/python scripts/show_obs.py out_dir=DIR seed=0 [task=NAME] [mode=sixdof]

Writes DIR/<camera>_{rgb,depth,seg}.png for every camera, DIR/fused_color.png and DIR/fused_height.png,
DIR/cloud.ply (the cameras' points without the robot's, at most ``ply_points``, for open3d / MeshLab /
CloudCompare); for a task also DIR/fused_oracle.png (the oracle's keypoints drawn on the fused map:
numbered circles with a yaw tick), DIR/oracle_keypoints.ply (each keypoint's TCP frame, red x, green
y, blue z along the fingers, on a ball red where the gripper closes) and DIR/instruction.txt.
"""

from __future__ import annotations

import time
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from cliport6d.sim.cameras import CONFIG_DIR


@hydra.main(config_path=str(CONFIG_DIR), config_name="show_obs", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from cliport6d import ply, viz
    from cliport6d.envs import make_env
    from cliport6d.task import Task
    from cliport6d.geometry import HeightmapSpec
    from cliport6d.perception import fuse_views
    from cliport6d.scene3d import cloud_of

    out = Path(cfg.out_dir)
    spec = HeightmapSpec.from_config(cfg.mode.heightmap)
    env = make_env(cfg.task, camera=OmegaConf.to_container(cfg.camera, resolve=True))
    env.reset(seed=int(cfg.seed))
    u = env.unwrapped
    t = time.perf_counter()
    obs = u.capture()
    t_capture = time.perf_counter() - t
    for name, v in obs.views.items():
        viz.save_png(out / f"{name}_rgb.png", v.rgb)
        viz.save_png(out / f"{name}_depth.png", viz.depth_image(v.depth))
        viz.save_png(out / f"{name}_seg.png", viz.seg_image(v.seg))
    robot = u.robot_segmentation_ids()
    td = fuse_views(obs.views.values(), spec, robot)
    cloud = cloud_of(obs, robot)
    ply.write_cloud(out / "cloud.ply", cloud, max_points=None if cfg.ply_points is None else int(cfg.ply_points), seed=int(cfg.seed))
    scale = int(cfg.scale)
    viz.save_png(out / "fused_color.png", td.color, scale=scale)
    viz.save_png(out / "fused_height.png", viz.height_image(td.height, spec.z_range, td.valid), scale=scale)
    if isinstance(u, Task):
        action = u.oracle()
        (out / "instruction.txt").write_text(u.instruction() + "\n")
        if action is not None:
            viz.save_png(out / "fused_oracle.png", viz.keypoint_map(td.color, spec, action, scale))
            ply.write_keypoints(out / "oracle_keypoints.ply", action)
        print(f"instruction: {u.instruction()}; oracle: {0 if action is None else len(action)} keypoints")
    env.close()
    print(f"capture of {len(obs.views)} cameras: {t_capture * 1e3:.0f} ms; pictures in {out.resolve()}")


if __name__ == "__main__":
    main()
