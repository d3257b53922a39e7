"""Oracle success rate, steps, keypoints and speed per task variant.

    .venv/bin/python benchmarks/bench_oracles.py [--tasks a b ...] [--seeds 50] [--split train]
        [--out benchmarks/results/oracles.json]

Runs the scripted oracle through the same executor the policies use, on seeds of the chosen split,
and prints one markdown table (failure reasons counted per task).
"""

from __future__ import annotations

import argparse
import collections
import time

from cpu_share import CpuShare
from tqdm import tqdm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="*", default=None, help="task names (default: all registered)")
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--split", default="train")
    ap.add_argument("--mode", default="planar", help="configs/mode/<mode>.yaml heightmap to fuse on")
    ap.add_argument("--camera", default="five")
    ap.add_argument("--out", default="benchmarks/results/oracles.json")
    args = ap.parse_args()

    from omegaconf import OmegaConf

    from cliport6d.geometry import HeightmapSpec
    from cliport6d.io import write_json_atomic
    from cliport6d.rollout import oracle_act, run_episode
    from cliport6d.sim.cameras import CONFIG_DIR
    from cliport6d.sim.robot import Executor
    from cliport6d.envs import make_env
    from cliport6d.task import episode_seed, task_names

    spec = HeightmapSpec.from_config(OmegaConf.load(CONFIG_DIR / "mode" / f"{args.mode}.yaml").heightmap)
    names = args.tasks or task_names()
    rows = []
    for name in names:
        env = make_env(name, split=args.split, camera=args.camera)
        env.reset(seed=0)
        ex = Executor(env)
        ok, steps, kps, reasons = 0, [], [], collections.Counter()
        t0 = time.perf_counter()
        cpu = CpuShare().__enter__()
        for i in tqdm(range(args.seeds), desc=name, leave=False):
            res = run_episode(env, ex, spec, oracle_act, seed=episode_seed(args.split, i))
            ok += res.success
            steps.append(len(res.steps))
            kps.append(sum(len(s.action) for s in res.steps))
            reasons.update(r.split(":")[0] + ":" + r.split(":")[-1] for r in res.failures)
            if not res.success and not res.failures:
                reasons["reward<1:" + res.stopped] += 1
        dt = time.perf_counter() - t0
        cpu.__exit__()
        env.close()
        rows.append(dict(task=name, seeds=args.seeds, success=ok / args.seeds, mean_steps=sum(steps) / len(steps),
                         mean_keypoints=sum(kps) / len(kps), episodes_per_min=args.seeds / dt * 60, failures=dict(reasons),
                         cpu=cpu.summary()))
        write_json_atomic(args.out, rows)  # after every task: an interrupted run keeps what it measured
        r = rows[-1]
        print(f"{name}: success {r['success']:.2f}, {r['episodes_per_min']:.1f} episodes/min, failures {r['failures']}", flush=True)

    print(f"\nOracle on {args.seeds} {args.split} seeds per task\n")
    print("| task | success | mean steps | mean keypoints | episodes / min | CPU stolen | failure reasons |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        fails = ", ".join(f"{k} x{v}" for k, v in r["failures"].items()) or "-"
        print(f"| {r['task']} | {r['success'] * 100:.0f}% | {r['mean_steps']:.2f} | {r['mean_keypoints']:.2f} | {r['episodes_per_min']:.1f} | {r['cpu']['steal_pct']}% | {fails} |")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
