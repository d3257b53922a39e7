"""Evaluate a policy in the simulator.

    .venv/bin/python scripts/eval.py task=put-blocks-in-bowls-seen-colors split=val checkpoint=all n_episodes=100 run_dir=RUN
    .venv/bin/python scripts/eval.py task=... split=test checkpoint=best n_episodes=100 run_dir=RUN [save_viz=true save_video=true]
    .venv/bin/python scripts/eval.py task=... split=test agent=random|oracle run_dir=RUN     # baselines

Writes one JSON per (task, split, agent, n_demos, checkpoint) to RUN/results/, and its episodes'
wall-clock seconds to RUN/results/timing/.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from cliport6d.sim.cameras import CONFIG_DIR


@hydra.main(config_path=str(CONFIG_DIR), config_name="eval", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from cliport6d.eval import evaluate

    evaluate(cfg)  # prints each result's summary and path


if __name__ == "__main__":
    main()
