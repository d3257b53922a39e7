"""Training throughput of the CPU configurations: samples per second of the trainer's whole step.

    .venv/bin/python benchmarks/bench_train.py [--variants cliport_cpu transporter_lang_cpu ...]
        [--modes planar_cpu sixdof_cpu] [--steps 6] [--threads 2] [--allocator tuned|default]
        [--data_dir DATA [--tasks MODE=TASK ...]] [--compare REF [--rounds 3]]
        [--out results/benchmarks/train.json]

A step is what ``cliport6d.train`` does per batch, in a process set up as its (``cpu.configure``):
SE(2) augmentation within the mode's ``augment_rotation_deg`` and collation (``augment_sample`` +
``collate``), the model's loss, backward and the trainer's optimiser (``make_optimizer`` on
configs/train.yaml). Samples are synthetic maps with labels shaped like the mode's demos (planar:
pick + place; 6-DoF: ``max_keypoints`` keypoints at distinct cells) unless ``--data_dir`` names
demos (``scripts/demos.py``): then the train split of each mode's task (``--tasks``; by default
put-blocks-in-bowls-seen-colors and pour-water-color-seen-colors), whose keypoints revisit cells
as the tasks do. Each variant is one (model config, batch size, precision); every variant of a mode
runs in this one process, one after the other, and the table gives each one's speed relative to the
first variant of its mode (``cliport_cpu`` at batch 1 by default). Timed: the median of ``--steps``
steps after two warm-up steps.

``--compare REF`` measures the same variants on the same samples with the code of git revision
``REF`` (a temporary worktree; its own configs) and with this checkout, alternating the two for
``--rounds`` rounds in fresh processes (on these machines the same step varies by 10-40 % between
processes), and prints both side by side with the speed-up of the medians. Variants whose
overrides ``REF`` does not know are skipped there.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CODE = ROOT  # the checkout whose cliport6d and configs are measured (--code)
DEFAULT_TASKS = {"planar_cpu": "put-blocks-in-bowls-seen-colors", "sixdof_cpu": "pour-water-color-seen-colors"}
N_DEMOS = 10  # episodes per task read with --data_dir
# The CPU models' defaults train with rotated query features, in bf16 where the CPU has native bf16
# (precision: auto; configs/model/transporter_lang_cpu.yaml); the "exact" rows are the fp32 model
# with every rotated crop through the query network (the defaults before 2026-12-17; the 6-DoF model
# rotates features in both); the "bf16" rows force bf16 whatever the CPU.
EXACT = {"precision": "fp32", "transport__query_rotation": "input"}
# (label, model config, batch size, overrides of the model config, modes it runs in: None = all)
DEFAULT_VARIANTS = [
    ("cliport_cpu B=1", "cliport_cpu", 1, {}, None),
    ("cliport_cpu B=8", "cliport_cpu", 8, {}, None),
    ("transporter_lang_cpu B=8", "transporter_lang_cpu", 8, {}, None),
    ("transporter_lang_cpu B=8 exact", "transporter_lang_cpu", 8, EXACT, ("planar_cpu",)),
    ("transporter_lang_cpu B=8 bf16", "transporter_lang_cpu", 8, {"precision": "bf16"}, ("planar_cpu",)),
    ("transporter_lang_cpu B=16", "transporter_lang_cpu", 16, {}, ("planar_cpu",)),
    ("transporter_lang_cpu B=16 gripper frame", "transporter_lang_cpu", 16, {"transport__query_frame": "gripper"},
     ("planar_cpu",)),
    ("transporter_lang_cpu_sixdof B=8", "transporter_lang_cpu_sixdof", 8, {}, ("sixdof_cpu",)),
    ("transporter_lang_cpu_sixdof B=8 fp32", "transporter_lang_cpu_sixdof", 8, {"precision": "fp32"}, ("sixdof_cpu",)),
    ("transporter_lang_cpu_sixdof B=8 bf16", "transporter_lang_cpu_sixdof", 8, {"precision": "bf16"}, ("sixdof_cpu",)),
]


def load(model_name: str, mode_name: str) -> tuple[dict, dict, dict]:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CODE / "configs"), version_base=None):
        cfg = compose(config_name="train", overrides=[f"model={model_name}", f"mode={mode_name}"])
    return (OmegaConf.to_container(cfg.model, resolve=True), OmegaConf.to_container(cfg.mode, resolve=True), cfg)


def synthetic_samples(spec, n: int, rng: np.random.Generator) -> list[dict]:
    """``n`` in-memory samples in :class:`~cliport6d.data.dataset.DemoDataset`'s layout."""
    h, w = spec.heightmap.shape
    k = spec.max_keypoints
    out = []
    for _ in range(n):
        rc = np.stack([rng.integers(h // 4, 3 * h // 4, k), rng.integers(w // 4, 3 * w // 4, k)], -1)
        pos = np.concatenate([spec.heightmap.pixel_to_world(rc), rng.uniform(0.0, 0.2, (k, 1))], -1)
        out.append({
            "color": rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
            "height": rng.uniform(0, 0.1, (h, w)).astype(np.float32), "valid": np.ones((h, w), bool),
            "instruction": "put the red blocks in a green bowl", "rc": rc.astype(np.int64),
            "yaw": rng.uniform(-np.pi, np.pi, k).astype(np.float32), "z": pos[:, 2].astype(np.float32),
            "roll": np.zeros(k, np.float32), "pitch": rng.choice([0.0, -np.pi / 2], k).astype(np.float32),
            "gripper": rng.integers(0, 2, k).astype(np.float32), "position": pos.astype(np.float32),
        })
    return out


def demo_samples(data_dir: str, task: str, spec) -> list[dict]:
    """The first ``N_DEMOS`` train episodes of ``task`` in ``data_dir``, as the trainer holds them."""
    from cliport6d.data.dataset import DemoDataset

    return DemoDataset(data_dir, [task], "train", N_DEMOS, spec).samples


def make_step(model_name: str, mode_name: str, batch: int, overrides: dict,
              data: tuple[str, str] | None = None) -> tuple[Callable[[], tuple[float, float]], float, str]:
    """One variant set up as the trainer sets it up: returns ``step() -> (data seconds, step
    seconds)``, one whole training step per call, the trainable parameters in millions and the
    precision it runs in here (``auto`` resolved). ``data`` (data_dir, task) reads demos instead of
    making synthetic samples."""
    from bench_model import with_changes

    from cliport6d.data.augment import augment_sample
    from cliport6d.data.dataset import collate
    from cliport6d.data.labels import LabelSpec
    from cliport6d.models import build_model
    from cliport6d.models.config import uses_bf16
    from cliport6d.train import make_optimizer, optimizer_step

    model_cfg, mode_cfg, cfg = load(model_name, mode_name)
    model_cfg = with_changes(model_cfg, overrides)
    spec = LabelSpec.from_config(mode_cfg)
    model = build_model(model_cfg, mode_cfg)
    opt = make_optimizer(list(model.trainable_parameters()), cfg, 1)
    rng = np.random.default_rng(0)
    samples = synthetic_samples(spec, 32, rng) if data is None else demo_samples(*data, spec)
    max_rotation = np.deg2rad(float(mode_cfg["augment_rotation_deg"]))  # as train.py reads the mode

    def step() -> tuple[float, float]:
        t0 = time.perf_counter()
        idx = rng.integers(0, len(samples), batch)
        b = collate([augment_sample(samples[j], spec.heightmap, rng, max_rotation) for j in idx], spec)
        t1 = time.perf_counter()
        total, _ = model.loss(b)
        optimizer_step(total, opt)
        return t1 - t0, time.perf_counter() - t0

    precision = "bf16" if uses_bf16(model_cfg["precision"], "cpu") else "fp32"
    return step, sum(p.numel() for p in model.trainable_parameters()) / 1e6, precision


def run_variant(model_name: str, mode_name: str, batch: int, overrides: dict, steps: int,
                data: tuple[str, str] | None = None) -> dict:
    """Time ``steps`` training steps of one variant after two warm-up steps."""
    step, n_train, precision = make_step(model_name, mode_name, batch, overrides, data)
    times, data_times = [], []
    for i in range(steps + 2):
        data_s, step_s = step()
        if i >= 2:
            times.append(step_s)
            data_times.append(data_s)
    step_s = statistics.median(times)
    return {"model": model_name, "mode": mode_name, "batch": batch, "overrides": overrides, "step_s": step_s,
            "data_s": statistics.median(data_times), "samples_per_s": batch / step_s, "trainable_M": n_train,
            "steps_timed": len(times), "task": None if data is None else data[1], "precision": precision}


def measure(args: argparse.Namespace) -> list[dict]:
    """Every selected variant of every mode, in this process (the code of ``CODE``)."""
    from cliport6d import cpu

    kept = cpu.configure(args.threads, keep_memory=args.allocator == "tuned")  # as the trainer's, first
    if args.allocator == "tuned" and not kept:
        sys.exit("--allocator tuned needs glibc's mallopt; use --allocator default")
    tasks = DEFAULT_TASKS | dict(t.split("=", 1) for t in args.tasks)
    rows = []
    for mode in args.modes:
        base = None
        data = (args.data_dir, tasks[mode]) if args.data_dir else None
        for label, model_name, batch, overrides, modes in selected(args):
            if modes is not None and mode not in modes:
                continue
            try:
                r = run_variant(model_name, mode, batch, overrides, args.steps, data)
            except KeyError as e:  # an override this code's configs do not have (--compare with older code)
                print(f"{mode} {label}: skipped, this code has no {e}", flush=True)
                continue
            base = base or r["samples_per_s"]
            r |= {"label": label, "vs_first": r["samples_per_s"] / base}
            rows.append(r)
            print(f"{mode} {label}: {r['samples_per_s']:.2f} samples/s ({r['step_s']:.2f} s/step)", flush=True)
    return rows


def cpu_features() -> str:
    """The instruction set torch dispatches to, and whether ``precision: auto`` means bf16 here."""
    import torch

    from cliport6d.models.config import native_bf16

    return f"{torch.backends.cpu.get_cpu_capability()}, native bf16: {'yes' if native_bf16('cpu') else 'no'}"


def selected(args: argparse.Namespace) -> list[tuple]:
    variants = [v for v in DEFAULT_VARIANTS if args.variants is None or v[0] in args.variants]
    if not variants:
        sys.exit(f"no variants match {args.variants}; known: {[v[0] for v in DEFAULT_VARIANTS]}")
    return variants


def compare(args: argparse.Namespace) -> tuple[list[dict], dict]:
    """``--rounds`` alternating runs of this script on revision ``args.compare`` and on this
    checkout, each a fresh process; returns one row per variant with both medians."""
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", args.compare], check=True,
                         capture_output=True, text=True).stdout.strip()
    passed = ["--modes", *args.modes, "--steps", str(args.steps), "--threads", str(args.threads),
              "--allocator", args.allocator, *(["--variants", *args.variants] if args.variants is not None else []),
              *(["--data_dir", args.data_dir, "--tasks", *args.tasks] if args.data_dir else [])]
    runs: dict[str, list[list[dict]]] = {"ref": [], "here": []}
    with tempfile.TemporaryDirectory(prefix="bench-train-") as tmp:
        tree = Path(tmp) / "ref"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), args.compare], check=True,
                       capture_output=True)
        if (ROOT / ".deps").exists():  # the renderer scripts/setup.sh unpacked (git ignores it)
            (tree / ".deps").symlink_to(ROOT / ".deps")
        try:
            for k in range(args.rounds):
                for side, code in (("ref", tree), ("here", ROOT)):
                    out = Path(tmp) / f"{side}-{k}.json"
                    print(f"round {k + 1}/{args.rounds}: {'revision ' + sha if side == 'ref' else 'this checkout'}", flush=True)
                    subprocess.run([sys.executable, __file__, *passed, "--code", str(code), "--out", str(out)], check=True)
                    runs[side].append(json.loads(out.read_text())["rows"])
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    rows = []
    for r in runs["here"][0]:
        key = (r["mode"], r["label"])

        def times(side: str) -> list[float]:
            return [x["step_s"] for run in runs[side] for x in run if (x["mode"], x["label"]) == key]

        ref, here = times("ref"), times("here")
        row = {"mode": r["mode"], "label": r["label"], "task": r["task"], "batch": r["batch"], "here_s": here,
               "ref_s": ref, "here_median_s": statistics.median(here)}
        if ref:
            row |= {"ref_median_s": statistics.median(ref), "speedup": statistics.median(ref) / statistics.median(here)}
        rows.append(row)
    return rows, {"ref": args.compare, "ref_sha": sha}


def main() -> None:
    global CODE
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="*", default=None,
                    help="labels from DEFAULT_VARIANTS (default: all)")
    ap.add_argument("--modes", nargs="+", default=["planar_cpu", "sixdof_cpu"])
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--allocator", choices=["tuned", "default"], default="tuned",
                    help="tuned: the entry points' glibc settings (cliport6d.cpu); default: glibc's own")
    ap.add_argument("--data_dir", default=None, help="demos to train on instead of synthetic samples")
    ap.add_argument("--tasks", nargs="*", default=[], help="MODE=TASK: the task read from --data_dir in MODE")
    ap.add_argument("--compare", default=None, help="a git revision to measure side by side with this checkout")
    ap.add_argument("--rounds", type=int, default=3, help="--compare: alternating runs of each side")
    ap.add_argument("--code", default=None, help=argparse.SUPPRESS)  # --compare's worker: the checkout to import
    ap.add_argument("--out", default=str(ROOT / "results" / "benchmarks" / "train.json"))
    args = ap.parse_args()
    if args.data_dir:
        args.data_dir = str(Path(args.data_dir).resolve())
    if args.code:
        CODE = Path(args.code).resolve()
        sys.path.insert(0, str(CODE))
    from cpu_share import CpuShare

    with CpuShare() as share:
        if args.compare:
            rows, ref = compare(args)
        else:
            rows, ref = measure(args), None
    share_summary = share.summary()
    head = (f"Training throughput, {args.threads} threads, {args.allocator} allocator, median of {args.steps} steps, "
            f"{'demos of ' + args.data_dir if args.data_dir else 'synthetic samples'} "
            f"({platform.processor() or platform.machine()}, {cpu_features()})")
    if ref:
        lines = [head + f"; revision {ref['ref_sha']} and this checkout alternated {args.rounds} times", "",
                 f"| mode | task | variant | s / step, {ref['ref_sha']} | s / step, this checkout | speed-up | "
                 f"samples / s, {ref['ref_sha']} | samples / s, this checkout |",
                 "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            old = f"{r['ref_median_s']:.3f}" if "ref_median_s" in r else "n/a"
            gain = f"**{r['speedup']:.2f}x**" if "speedup" in r else "n/a"
            old_rate = f"{r['batch'] / r['ref_median_s']:.2f}" if "ref_median_s" in r else "n/a"
            lines.append(f"| {r['mode']} | {r['task'] or 'synthetic'} | {r['label']} | {old} | {r['here_median_s']:.3f} | {gain} | "
                         f"{old_rate} | {r['batch'] / r['here_median_s']:.2f} |")
    else:
        lines = [head, "",
                 "| mode | variant | runs in | trainable M | s / step | data s / step | samples / s | vs first row of its mode |",
                 "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r['mode']} | {r['label']} | {r['precision']} | {r['trainable_M']:.1f} | {r['step_s']:.3f} | {r['data_s']:.3f} | "
                         f"{r['samples_per_s']:.2f} | {r['vs_first']:.1f}x |")
    lines += ["", f"CPU share during the run: {share_summary}"]
    print("\n".join(lines))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    record = {"rows": rows, "cpu": share_summary, "threads": args.threads, "allocator": args.allocator,
              "steps": args.steps, "data_dir": args.data_dir, "compare": ref, "rounds": args.rounds if ref else None}
    from cliport6d.io import write_text_atomic

    write_text_atomic(out, json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
