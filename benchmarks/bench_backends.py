"""Demo generation throughput: the process pool (``workers=N``) against the Ray backend with N CPUs.

    .venv/bin/python benchmarks/bench_backends.py [--task put-blocks-in-bowls-seen-colors] [--mode planar_cpu]
        [--n 100] [--cpus 2] [--rounds 1] [--out results/benchmarks/backends.json]

Each round makes ``--n`` train demos from scratch with each backend, one after the other in this
sitting (each into its own temporary folder, through ``cliport6d.data.generate.generate`` as
scripts/demos.py calls it), and checks that both wrote the same episodes. Wall time includes each
backend's start: the pool's spawned processes and their simulators; Ray's local instance, its
workers and their simulators. Prints one markdown table (episodes per minute, Ray's overhead).
Run it alone: the two backends share the same cores.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
from bench_episode_time import load_mode
from cpu_share import CpuShare


def _arrays(path: Path) -> dict:
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, np.asarray(obj[()])) if isinstance(obj, h5py.Dataset) else None)
    return out


def _same(a_dir: Path, b_dir: Path, task: str, n: int) -> bool:
    """Whether the first ``n`` episodes match (the pool may write one or two more: a worker can
    finish an episode between the n-th result and the pool's termination)."""
    from cliport6d.data.episodes import list_episodes

    a, b = list_episodes(a_dir, task, "train")[:n], list_episodes(b_dir, task, "train")[:n]
    if [p.name for p in a] != [p.name for p in b]:
        return False
    for p, q in zip(a, b):
        x, y = _arrays(p), _arrays(q)
        if x.keys() != y.keys() or not all(np.array_equal(x[k], y[k]) for k in x):
            return False
    return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="put-blocks-in-bowls-seen-colors")
    ap.add_argument("--mode", default="planar_cpu")
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--cpus", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--out", default="results/benchmarks/backends.json")
    args = ap.parse_args()

    import ray

    from cliport6d.data.generate import DemoJob, generate
    from cliport6d.io import write_json_atomic
    from cliport6d.sim.cameras import load_rig_config

    mode, camera = load_mode(args.mode), load_rig_config("five")
    rows = []
    with CpuShare() as share, tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            dirs = {}
            for backend in ("local", "ray"):
                data = Path(tmp) / f"{backend}-{r}"
                job = DemoJob(args.task, "train", str(data), mode, camera)
                start = time.perf_counter()
                report = generate(job, args.n, workers=args.cpus, backend=backend, ray_cpus=args.cpus)
                seconds = time.perf_counter() - start
                dirs[backend] = data
                rows.append({"round": r, "backend": backend, "cpus": args.cpus, "episodes": report.written,
                             "failed_seeds": len(report.failed), "seconds": round(seconds, 1),
                             "episodes_per_min": round(60 * report.written / seconds, 1)})
                print(rows[-1], flush=True)
            rows[-1]["same_episodes_as_local"] = _same(dirs["local"], dirs["ray"], args.task, args.n)
    record = {"task": args.task, "mode": args.mode, "n": args.n, "cpus": args.cpus, "ray": ray.__version__,
              "machine": f"{platform.processor() or platform.machine()}, {share.summary()['cpus']} CPUs",
              "cpu_share": share.summary(), "rows": rows}
    write_json_atomic(args.out, record)

    print(f"\n{args.n} {args.task} demos at {args.mode}, {args.cpus} CPUs ({share.line()})\n")
    print("| round | backend | seconds | episodes per minute | Ray's overhead | same episodes |")
    print("|---|---|---|---|---|---|")
    for r in range(args.rounds):
        local, on_ray = (next(x for x in rows if x["round"] == r and x["backend"] == b) for b in ("local", "ray"))
        over = 100 * (on_ray["seconds"] / local["seconds"] - 1)
        print(f"| {r} | workers={args.cpus} | {local['seconds']} | {local['episodes_per_min']} | | |")
        print(f"| {r} | backend=ray, {args.cpus} CPUs | {on_ray['seconds']} | {on_ray['episodes_per_min']} | "
              f"{over:+.0f}% wall time | {'yes' if on_ray['same_episodes_as_local'] else 'NO'} |")
    print(f"\nrecord: {args.out}")


if __name__ == "__main__":
    main()
