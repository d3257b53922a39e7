"""Generate oracle demonstrations: one compressed HDF5 file per successful episode.

    .venv/bin/python scripts/demos.py task=put-blocks-in-bowls-seen-colors split=train n=100 data_dir=DIR [workers=2]
    .venv/bin/python scripts/demos.py ... backend=ray [ray.address=auto|HOST:PORT]   # one Ray task per seed

Resumes after an interruption (existing episodes kept, failed seeds not retried) and prints how many
seeds failed and why. Episodes made by an older version of the task's code are refused
(``stale=replace``: deleted and made again).
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig, OmegaConf

from cliport6d.sim.cameras import CONFIG_DIR


@hydra.main(config_path=str(CONFIG_DIR), config_name="demos", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from cliport6d.data.generate import DemoJob, generate

    job = DemoJob(task=cfg.task, split=cfg.split, data_dir=str(cfg.data_dir),
                  mode=OmegaConf.to_container(cfg.mode, resolve=True), camera=OmegaConf.to_container(cfg.camera, resolve=True),
                  save_views=bool(cfg.save_views), task_dirs=tuple(cfg.task_dirs))
    report = generate(job, int(cfg.n), workers=int(cfg.workers), backend=str(cfg.backend),
                      ray_address=cfg.ray.address, ray_cpus=cfg.ray.num_cpus, stale=str(cfg.stale))
    replaced = f" ({report.replaced} stale ones deleted)" if report.replaced else ""
    print(f"{cfg.task}-{cfg.split}: {report.existing} episodes already there{replaced}, {report.written} written, "
          f"{len(report.failed)} seeds failed")
    for why, count in report.reasons().most_common():
        print(f"  {count} x {why}")


if __name__ == "__main__":
    main()
