"""Seconds per episode for the scripted oracle and the random agent, per task, through the one executor.

    .venv/bin/python benchmarks/bench_episode_time.py [--episodes 5] [--split test]
        [--tasks put-blocks-in-bowls-seen-colors:planar_cpu open-drawer:sixdof_cpu ...]
        [--agents oracle random] [--out benchmarks/results/episode_time.json]

A weak policy's keypoints are often out of reach or unplannable; this measures what such episodes
cost next to the oracle's (wall time of ``run_episode``: capture, fusion, planning, simulation), with
the time the executor spent in moves that failed, and prints one markdown table. Wall-clock and
CPU seconds (``time.process_time``: this process's threads only, so less distorted by other jobs on
a shared machine) are both reported. The renderer's warm-up (the first capture of the process) is
timed apart. Each task is
``NAME:MODE`` (``configs/mode/MODE.yaml``: the heightmap the agent sees and the random agent's labels).
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np
from cpu_share import CpuShare

DEFAULT_TASKS = ["put-blocks-in-bowls-seen-colors:planar_cpu", "open-drawer:sixdof_cpu", "pour-water-color-seen-colors:sixdof_cpu"]


def load_mode(name: str) -> dict:
    """``configs/mode/NAME.yaml`` with its ``defaults`` chain merged (as Hydra composes it)."""
    from omegaconf import OmegaConf

    from cliport6d.sim.cameras import CONFIG_DIR

    cfg = OmegaConf.load(CONFIG_DIR / "mode" / f"{name}.yaml")
    merged = OmegaConf.create()
    for parent in [d for d in cfg.get("defaults", []) if d != "_self_"]:
        merged = OmegaConf.merge(merged, OmegaConf.create(load_mode(str(parent))))
    cfg = OmegaConf.merge(merged, cfg)
    out = OmegaConf.to_container(cfg, resolve=True)
    out.pop("defaults", None)
    return out


class PlanTimer:
    """Wraps ``executor.move_to`` to add up the CPU seconds spent in moves that failed (planning
    only: a failed move executes nothing)."""

    def __init__(self, executor):
        self.failed_s = 0.0
        self.failed_moves = 0
        inner = executor.move_to

        def move_to(*a, **kw):
            t = time.process_time()
            r = inner(*a, **kw)
            if r is not None:
                self.failed_s += time.process_time() - t
                self.failed_moves += 1
            return r

        executor.move_to = move_to


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="*", default=DEFAULT_TASKS, help="NAME:MODE pairs")
    ap.add_argument("--agents", nargs="*", default=["oracle", "random"], choices=["oracle", "random"])
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--split", default="test")
    ap.add_argument("--camera", default="five")
    ap.add_argument("--seed", type=int, default=0, help="the random agent's seed")
    ap.add_argument("--out", default="benchmarks/results/episode_time.json")
    args = ap.parse_args()

    from cliport6d.data.labels import LabelSpec
    from cliport6d.io import write_json_atomic
    from cliport6d.policy import OraclePolicy, RandomPolicy
    from cliport6d.rollout import run_episode
    from cliport6d.sim.robot import Executor
    from cliport6d.envs import make_env
    from cliport6d.task import episode_seed

    rows = []
    for item in args.tasks:
        name, _, mode_name = item.partition(":")
        mode = load_mode(mode_name or "planar")
        spec = LabelSpec.from_config(mode)
        env = make_env(name, split=args.split, camera=args.camera)
        env.reset(seed=0)
        # The first capture of a process compiles the renderer's pipelines (seconds on lavapipe): an
        # evaluation pays it once, in its first episode; it is timed apart, not in the table.
        t = time.perf_counter()
        env.unwrapped.capture()
        warmup = time.perf_counter() - t
        ex = Executor(env)
        timer = PlanTimer(ex)
        for agent in args.agents:
            policy = OraclePolicy() if agent == "oracle" else RandomPolicy(spec, mode, seed=args.seed)
            secs, cpus, ok, steps, fails = [], [], 0, [], collections.Counter()
            timer.failed_s, timer.failed_moves = 0.0, 0
            cpu = CpuShare().__enter__()
            for i in range(args.episodes):
                t, c = time.perf_counter(), time.process_time()
                res = run_episode(env, ex, spec.heightmap, policy, seed=episode_seed(args.split, i))
                secs.append(time.perf_counter() - t)
                cpus.append(time.process_time() - c)
                ok += res.success
                steps.append(len(res.steps))
                fails.update(":".join(r.split(":")[:2]) for r in res.failures)
            cpu.__exit__()
            rows.append(dict(task=name, mode=mode_name, agent=agent, episodes=args.episodes, success=ok / args.episodes,
                             mean_s=float(np.mean(secs)), max_s=float(np.max(secs)), seconds=secs,
                             mean_cpu_s=float(np.mean(cpus)), max_cpu_s=float(np.max(cpus)), cpu_seconds=cpus,
                             mean_steps=float(np.mean(steps)), failed_move_s=timer.failed_s / args.episodes,
                             failed_moves=timer.failed_moves / args.episodes, failures=dict(fails), cpu=cpu.summary(),
                             first_capture_s=warmup))
            r = rows[-1]
            print(f"{name} {agent}: {r['mean_s']:.1f} s/episode (max {r['max_s']:.1f}; CPU {r['mean_cpu_s']:.1f}), "
                  f"success {r['success']:.2f}, failed moves {r['failed_move_s']:.2f} CPU s/episode", flush=True)
            write_json_atomic(args.out, rows)
        env.close()

    print(f"\nSeconds per episode, {args.episodes} {args.split} episodes per task and agent ({args.camera} cameras)\n")
    print("| task | mode | agent | success | s / episode (mean) | max | CPU s / episode (mean) | max | mean steps | "
          "CPU s / episode in failed moves | failed moves / episode | CPU stolen | CPUs busy | failures |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        fails = ", ".join(f"{k} x{v}" for k, v in sorted(r["failures"].items(), key=lambda kv: -kv[1])) or "-"
        print(f"| {r['task']} | {r['mode']} | {r['agent']} | {r['success'] * 100:.0f}% | {r['mean_s']:.1f} | {r['max_s']:.1f} | "
              f"{r['mean_cpu_s']:.1f} | {r['max_cpu_s']:.1f} | {r['mean_steps']:.1f} | {r['failed_move_s']:.2f} | "
              f"{r['failed_moves']:.1f} | {r['cpu']['steal_pct']}% | {r['cpu']['busy_pct']}% | {fails} |")
    print("\n(s: wall clock; CPU s: this process's CPU time, all its threads, which other jobs on the machine"
          " distort less.)")
    warm = ", ".join(f"{r['task']} {r['first_capture_s']:.1f} s" for r in rows if r["agent"] == args.agents[0])
    print(f"\nNot in the table: each task's first capture (the first of a process compiles the renderer's pipelines): {warm}.")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
