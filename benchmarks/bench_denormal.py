"""Training-step time of a trained checkpoint with and without flushing denormal floats to zero.

    .venv/bin/python benchmarks/bench_denormal.py RUN/checkpoints/last.pt DATA_DIR --task TASK \
        [--n-demos 10] [--batch 8] [--steps 6] [--rounds 2] [--threads 2] [--out FILE.json]

Why: a CPU computes with subnormal floats (|x| < 1.2e-38) through a slow microcode path, and
training makes them: AdamW's first moment of a weight whose gradient stays zero decays by 0.9 a
step into that range (the table's count), and a sharpened heatmap's softmax can underflow into it.
A freshly built model (benchmarks/bench_train.py) has none, so only a trained checkpoint shows
the cost. The checkpoint (its weights and, in last.pt, the optimiser's moments)
and the demo batches are the same for both settings; each setting runs in a fresh process (the
flag must be set before torch starts its threads), alternating for ``--rounds`` rounds so that a
change in the machine's speed hits both. Prints one markdown table: median step
seconds per setting, their ratio, and how many subnormal values the optimiser's moments hold.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from cliport6d import cpu


def subnormal_count(tensors) -> tuple[int, int]:
    """(subnormal values, all values) over the floating-point ``tensors``."""
    tiny = torch.finfo(torch.float32).tiny
    sub = total = 0
    for t in tensors:
        if torch.is_tensor(t) and t.is_floating_point():
            total += t.numel()
            sub += int(((t.abs() < tiny) & (t != 0)).sum())
    return sub, total


def worker(args: argparse.Namespace) -> dict:
    """One setting in this fresh process: step times from the checkpoint's weights and moments."""
    from omegaconf import OmegaConf

    from cliport6d.data.dataset import DemoDataset, collate
    from cliport6d.data.labels import LabelSpec
    from cliport6d.models import load_checkpoint
    from cliport6d.train import make_optimizer, optimizer_step

    # First, before torch's OpenMP workers exist: they inherit the flag when they are created.
    cpu.configure(args.threads, flush_denormal=args.worker == "flush")
    ck = load_checkpoint(args.checkpoint)
    spec = LabelSpec.from_config(ck.model.settings.mode)
    data = DemoDataset(args.data_dir, [args.task], "train", args.n_demos, spec)
    rng = np.random.default_rng(0)
    model = ck.model
    model.train()
    opt = make_optimizer(list(model.trainable_parameters()), OmegaConf.create(ck.extra["config"]), 1)
    # Counted before any step (the optimiser updates the checkpoint's tensors in place) and only
    # meaningful without flushing (which reads subnormals as zero).
    moments = {k: subnormal_count(s[k] for s in ck.extra.get("optimizer", {}).get("state", {}).values() if k in s)
               for k in ("exp_avg", "exp_avg_sq")}
    if "optimizer" in ck.extra:
        opt.load_state_dict(ck.extra["optimizer"])
    times = []
    for i in range(args.steps + 1):
        b = collate([data.sample(int(j)) for j in rng.integers(0, len(data), args.batch)], spec)
        t0 = time.perf_counter()
        total, _ = model.loss(b)
        optimizer_step(total, opt)
        if i > 0:  # the first step warms up oneDNN's kernels
            times.append(time.perf_counter() - t0)
    return {"times": times, "moments": moments, "step": ck.extra.get("step")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("data_dir")
    ap.add_argument("--task", required=True)
    ap.add_argument("--n-demos", type=int, default=10)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=6, help="timed steps per setting and round (after 1 untimed)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=None)
    ap.add_argument("--worker", choices=("keep", "flush"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args)))
        return

    runs: dict[str, list[dict]] = {"keep": [], "flush": []}
    for _ in tqdm(range(args.rounds), desc="rounds"):
        for setting in runs:
            p = subprocess.run([sys.executable, __file__, *sys.argv[1:], "--worker", setting], capture_output=True, text=True)
            if p.returncode != 0:
                raise SystemExit(f"the {setting} worker failed:\n{p.stderr[-3000:]}")
            runs[setting].append(json.loads(p.stdout.splitlines()[-1]))
    rows = [{"flush_denormal": setting == "flush", "step_s": statistics.median(t for r in rs for t in r["times"]),
             "steps_timed": sum(len(r["times"]) for r in rs)}
            for setting, rs in runs.items()]
    ratio = rows[0]["step_s"] / rows[1]["step_s"]
    moments = runs["keep"][0]["moments"]
    print(f"checkpoint {args.checkpoint} (step {runs['keep'][0]['step']}), task {args.task}, batch {args.batch}, "
          f"{args.threads} threads, {platform.processor() or platform.machine()}")
    print("AdamW moments, subnormal / all: " + ", ".join(f"{k} {s} / {n}" for k, (s, n) in moments.items()))
    print()
    print("| flush_denormal | step s (median) | steps timed |")
    print("|---|---|---|")
    for r in rows:
        print(f"| {r['flush_denormal']} | {r['step_s']:.3f} | {r['steps_timed']} |")
    print(f"\nwithout / with flushing: {ratio:.2f}x")
    if args.out:
        from cliport6d.io import write_json_atomic

        write_json_atomic(args.out, {"checkpoint": args.checkpoint, "task": args.task, "batch": args.batch,
                                     "threads": args.threads, "moments": moments, "rows": rows, "ratio": ratio,
                                     "runs": runs})
        print(f"wrote {Path(args.out).resolve()}")


if __name__ == "__main__":
    main()
