"""One picture of several tasks: each task's fused top-down map with the oracle's first action drawn.

    .venv/bin/python scripts/gallery.py out=docs/images/sixdof-families.png [task=...] [seed=0] [cols=4]

``task`` is a name, a list (``task=[a,b]``) or a group of ``configs/task_groups.yaml``; by default
one task of each 6-DoF family (``configs/gallery.yaml``). Each cell is
the map the policy sees (``mode``'s heightmap, fused from ``camera``) with the oracle's keypoints
as numbered circles with a yaw tick, captioned with the task's name and instruction.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from cliport6d.sim.cameras import CONFIG_DIR


@hydra.main(config_path=str(CONFIG_DIR), config_name="gallery", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from cliport6d import viz
    from cliport6d.envs import make_env
    from cliport6d.geometry import HeightmapSpec
    from cliport6d.perception import fuse_views
    from cliport6d.task import episode_seed, expand_tasks

    spec = HeightmapSpec.from_config(cfg.mode.heightmap)
    camera = OmegaConf.to_container(cfg.camera, resolve=True)
    task = OmegaConf.to_container(cfg.task) if OmegaConf.is_list(cfg.task) else str(cfg.task)
    names = expand_tasks(task, cfg.task_dirs)
    images, captions = [], []
    for name in tqdm(names, desc="gallery", unit="task"):
        env = make_env(name, split=str(cfg.split), task_dirs=cfg.task_dirs, camera=camera)
        env.reset(seed=episode_seed(str(cfg.split), int(cfg.seed)))
        u = env.unwrapped
        td = fuse_views(u.capture().views.values(), spec, u.robot_segmentation_ids())
        action = u.oracle()
        images.append(viz.keypoint_map(td.color, spec, action or [], int(cfg.scale)))
        width = max(20, images[-1].shape[1] // 7)  # characters that fit under the picture
        captions.append([name, *textwrap.wrap(f'"{u.instruction()}"', width)])
        env.close()
    out = viz.save_png(Path(cfg.out), viz.tile(images, captions, int(cfg.cols)))
    print(f"{len(names)} tasks -> {out.resolve()}")


if __name__ == "__main__":
    main()
