"""Export demonstrations as a LeRobot dataset (v3.0): one frame per decision step.

    .venv/bin/python scripts/export_lerobot.py data_dir=DATA task=NAME split=train out=DIR [overwrite=true]

The features and the keypoint action's layout: cliport6d/data/lerobot_export.py and docs/usage.md.
Load it back with ``LeRobotDataset(repo_id, root=DIR)``.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from cliport6d.sim.cameras import CONFIG_DIR


@hydra.main(config_path=str(CONFIG_DIR), config_name="export_lerobot", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from cliport6d.data.lerobot_export import export

    out = export(cfg.data_dir, cfg.task, cfg.split, cfg.out, repo_id=cfg.repo_id, overwrite=bool(cfg.overwrite))
    print(out)


if __name__ == "__main__":
    main()
