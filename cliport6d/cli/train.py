"""Train a policy on demonstrations.

    .venv/bin/python scripts/train.py task=put-blocks-in-bowls-seen-colors model=cliport mode=planar \
        n_demos=10 steps=1000 data_dir=DIR run_dir=RUN [resume=true]
    torchrun --nproc_per_node=N scripts/train.py ...     # multi-GPU (DDP); one process on a CPU

The run folder gets config.yaml (resolved), checkpoints/ (every save_every steps and last.pt),
metrics.jsonl and TensorBoard logs in tb/. SIGTERM (a scheduler's warning before it kills a job) or
Ctrl-C ends training after the current step with last.pt written, and exits with 128 + the signal's
number; resume=true continues from there. A second signal stops at once.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from cliport6d.sim.cameras import CONFIG_DIR


@hydra.main(config_path=str(CONFIG_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from cliport6d.train import TrainingStopped, train

    try:
        run = train(cfg)
    except TrainingStopped as e:
        print(e)
        raise SystemExit(128 + e.signum) from None
    print(f"run folder: {run.resolve()}")


if __name__ == "__main__":
    main()
