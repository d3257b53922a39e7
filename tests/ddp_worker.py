"""Run under torchrun by tests/test_distributed.py: ``cliport6d.train.train`` on the config given as
Hydra overrides, recording after every update this rank's samples and a digest of its weights.

    torchrun --nproc_per_node=2 tests/ddp_worker.py OUT key=value ...   -> OUT/rank<R>.jsonl
"""

import hashlib
import json
import os
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir

from cliport6d import train as train_mod
from cliport6d.data.dataset import DemoDataset
from cliport6d.sim.cameras import CONFIG_DIR


def digest(params) -> str:
    """SHA-256 of the parameters' bytes, in order (the trainer passes the model's trainable ones)."""
    return hashlib.sha256(b"".join(p.detach().cpu().numpy().tobytes() for p in params)).hexdigest()


def main() -> None:
    out, overrides = Path(sys.argv[1]), sys.argv[2:]
    rank = int(os.environ["RANK"])
    drawn: list[int] = []
    log = out / f"rank{rank}.jsonl"

    original_sample = DemoDataset.sample

    def sample(self, i, rng=None, max_rotation=None):
        drawn.append(int(i))
        return original_sample(self, i, rng) if max_rotation is None else original_sample(self, i, rng, max_rotation)

    original_step = train_mod.optimizer_step

    def optimizer_step(total, opt, params=(), grad_clip=None):
        original_step(total, opt, params, grad_clip)
        with log.open("a") as f:
            f.write(json.dumps({"samples": drawn[:], "weights": digest(params)}) + "\n")
        drawn.clear()

    DemoDataset.sample = sample
    train_mod.optimizer_step = optimizer_step
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    train_mod.train(cfg)


if __name__ == "__main__":
    main()
