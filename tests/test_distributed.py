"""Training under torchrun in two CPU processes (gloo): both ranks hold the same weights after every
update, each step's samples are split between them, only rank 0 writes, and resume is exact.
(The worker, tests/ddp_worker.py, records each rank's samples and weights after every update.)"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cliport6d.models import load_checkpoint
from ddp_worker import digest
from test_train import TASK, data_dir  # noqa: F401  (the fixture: 2 tiny put-blocks demos)

ROOT = Path(__file__).resolve().parents[1]


def torchrun(log: Path, data: Path, run: Path, *overrides: str) -> list[list[dict]]:
    """Two processes of ``tests/ddp_worker.py`` on the tiny config; each rank's records."""
    log.mkdir(parents=True)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           str(ROOT / "tests" / "ddp_worker.py"), str(log),
           f"task={TASK}", "model=tiny", "mode=planar_tiny", "n_demos=2", "n_val_demos=0", "val_every=0",
           "batch_size=1", "save_every=2", "log_every=1", "threads=1", f"data_dir={data}", f"run_dir={run}", *overrides]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT / "tests")})
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return [[json.loads(line) for line in (log / f"rank{r}.jsonl").read_text().splitlines()] for r in (0, 1)]


def checkpoint_digest(path: Path) -> str:
    return digest(load_checkpoint(path).model.trainable_parameters())


@pytest.mark.slow
def test_two_processes_train_one_model(data_dir, tmp_path):  # noqa: F811
    steps = 4
    run = tmp_path / "run"
    rank0, rank1 = torchrun(tmp_path / "log", data_dir, run, f"steps={steps}")
    assert len(rank0) == len(rank1) == steps
    for a, b in zip(rank0, rank1):
        assert a["weights"] == b["weights"]  # gradients all-reduced: one model
        assert len(a["samples"]) == len(b["samples"]) == 1 and not set(a["samples"]) & set(b["samples"])
    assert len({r["weights"] for r in rank0}) == steps  # every update moved the weights
    # only rank 0 writes: one metrics row and one TensorBoard file per step and run, its weights saved
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == list(range(1, steps + 1))
    assert len(list((run / "tb").glob("events.*"))) == 1
    assert checkpoint_digest(run / "checkpoints" / "last.pt") == rank0[-1]["weights"]
    assert checkpoint_digest(run / "checkpoints" / "step0000002.pt") == rank0[1]["weights"]

    # stopped after 2 steps and resumed: the same updates, the same samples, the same weights
    split = tmp_path / "split"
    first = torchrun(tmp_path / "log-first", data_dir, split, f"steps={steps}", "stop_at=2")
    second = torchrun(tmp_path / "log-second", data_dir, split, f"steps={steps}", "resume=true")
    for r, straight in enumerate((rank0, rank1)):
        assert first[r] + second[r] == straight
    assert checkpoint_digest(split / "checkpoints" / "last.pt") == rank0[-1]["weights"]
