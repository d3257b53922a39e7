"""Diagnose a checkpoint on demonstration files: per keypoint index, how far its predictions are
from the labels (offline, no simulator), and with ``execute=true`` which keypoint's execution fails
in the simulator and why.

    .venv/bin/python scripts/diagnose.py checkpoint=RUN/checkpoints/last.pt data_dir=DIR task=NAME split=train \
        n_demos=10 out_dir=OUT [execute=true] [camera=five camera.width=640 camera.height=480] [teacher_forced=false]

Writes OUT/diagnose.json (every step and keypoint, the aggregates) and OUT/diagnose.md (tables).
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from cliport6d.sim.cameras import CONFIG_DIR


@hydra.main(config_path=str(CONFIG_DIR), config_name="diagnose", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from cliport6d.diagnose import diagnose, summary_lines

    result = diagnose(cfg)
    for line in summary_lines(result):
        print(line)
    print(result["files"]["markdown"])
    print(result["files"]["json"])


if __name__ == "__main__":
    main()
