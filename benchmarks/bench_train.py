"""Training throughput of the CPU configurations: samples per second of the trainer's whole step.

    .venv/bin/python benchmarks/bench_train.py [--variants cliport_cpu transporter_lang_cpu ...]
        [--modes planar_cpu sixdof_cpu] [--steps 6] [--threads 2] [--allocator tuned|default]
        [--out results/benchmarks/train.json]

A step is what ``cliport6d.train`` does per batch, in a process set up as its (``cpu.configure``):
SE(2) augmentation within the mode's ``augment_rotation_deg`` and collation of in-memory samples
(``augment_sample`` + ``collate``), the model's loss, backward and the trainer's optimiser
(``make_optimizer`` on configs/train.yaml). Samples are synthetic maps with labels shaped like the
mode's demos (planar: pick + place; 6-DoF: ``max_keypoints`` keypoints), so no demo files are needed.
Each variant is one (model config, batch size, precision); every variant of a mode runs in this one
process, one after the other, and the table gives each one's speed relative to the first variant of
its mode (``cliport_cpu`` at batch 1 by default: the configuration the earlier experiments used).
Timed: the median of ``--steps`` steps after two warm-up steps.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
from cpu_share import CpuShare

from cliport6d import cpu

ROOT = Path(__file__).resolve().parents[1]
# (label, model config, batch size, overrides of the model config, modes it runs in: None = all)
DEFAULT_VARIANTS = [
    ("cliport_cpu B=1", "cliport_cpu", 1, {}, None),
    ("cliport_cpu B=8", "cliport_cpu", 8, {}, None),
    ("transporter_lang_cpu B=8", "transporter_lang_cpu", 8, {}, None),
    ("transporter_lang_cpu B=8 bf16", "transporter_lang_cpu", 8, {"precision": "bf16"}, None),
    ("transporter_lang_cpu B=16", "transporter_lang_cpu", 16, {}, None),
    ("transporter_lang_cpu_sixdof B=8", "transporter_lang_cpu_sixdof", 8, {}, ("sixdof_cpu",)),
    ("transporter_lang_cpu_sixdof B=8 bf16", "transporter_lang_cpu_sixdof", 8, {"precision": "bf16"}, ("sixdof_cpu",)),
]


def load(model_name: str, mode_name: str) -> tuple[dict, dict, dict]:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base=None):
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


def run_variant(model_name: str, mode_name: str, batch: int, overrides: dict, steps: int) -> dict:
    from bench_model import with_changes

    from cliport6d.data.augment import augment_sample
    from cliport6d.data.dataset import collate
    from cliport6d.data.labels import LabelSpec
    from cliport6d.models import build_model
    from cliport6d.train import make_optimizer, optimizer_step

    model_cfg, mode_cfg, cfg = load(model_name, mode_name)
    model_cfg = with_changes(model_cfg, overrides)
    spec = LabelSpec.from_config(mode_cfg)
    model = build_model(model_cfg, mode_cfg)
    opt = make_optimizer(list(model.trainable_parameters()), cfg, 1)
    rng = np.random.default_rng(0)
    samples = synthetic_samples(spec, 32, rng)
    max_rotation = np.deg2rad(float(mode_cfg["augment_rotation_deg"]))  # as train.py reads the mode
    times, data_times = [], []
    for i in range(steps + 2):
        t0 = time.perf_counter()
        idx = rng.integers(0, len(samples), batch)
        b = collate([augment_sample(samples[j], spec.heightmap, rng, max_rotation) for j in idx], spec)
        t1 = time.perf_counter()
        total, _ = model.loss(b)
        optimizer_step(total, opt)
        t2 = time.perf_counter()
        if i >= 2:
            times.append(t2 - t0)
            data_times.append(t1 - t0)
    step_s = statistics.median(times)
    n_train = sum(p.numel() for p in model.trainable_parameters())
    return {"model": model_name, "mode": mode_name, "batch": batch, "overrides": overrides, "step_s": step_s,
            "data_s": statistics.median(data_times), "samples_per_s": batch / step_s, "trainable_M": n_train / 1e6,
            "steps_timed": len(times)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="*", default=None,
                    help="labels from DEFAULT_VARIANTS (default: all)")
    ap.add_argument("--modes", nargs="+", default=["planar_cpu", "sixdof_cpu"])
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--allocator", choices=["tuned", "default"], default="tuned",
                    help="tuned: the entry points' glibc settings (cliport6d.cpu); default: glibc's own")
    ap.add_argument("--out", default=str(ROOT / "results" / "benchmarks" / "train.json"))
    args = ap.parse_args()
    kept = cpu.configure(args.threads, keep_memory=args.allocator == "tuned")  # as the trainer's, first
    if args.allocator == "tuned" and not kept:
        sys.exit("--allocator tuned needs glibc's mallopt; use --allocator default")
    variants = [v for v in DEFAULT_VARIANTS if args.variants is None or v[0] in args.variants]
    if not variants:
        sys.exit(f"no variants match {args.variants}; known: {[v[0] for v in DEFAULT_VARIANTS]}")
    rows = []
    with CpuShare() as share:
        for mode in args.modes:
            base = None
            for label, model_name, batch, overrides, modes in variants:
                if modes is not None and mode not in modes:
                    continue
                r = run_variant(model_name, mode, batch, overrides, args.steps)
                base = base or r["samples_per_s"]
                r |= {"label": label, "vs_first": r["samples_per_s"] / base}
                rows.append(r)
                print(f"{mode} {label}: {r['samples_per_s']:.2f} samples/s ({r['step_s']:.2f} s/step)", flush=True)
    share_summary = share.summary()
    lines = [f"Training throughput, {args.threads} threads, {args.allocator} allocator, median of {args.steps} steps "
             f"({platform.processor() or platform.machine()})", "",
             "| mode | variant | trainable M | s / step | data s / step | samples / s | vs first row of its mode |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['mode']} | {r['label']} | {r['trainable_M']:.1f} | {r['step_s']:.3f} | {r['data_s']:.3f} | "
                     f"{r['samples_per_s']:.2f} | {r['vs_first']:.1f}x |")
    lines += ["", f"CPU share during the run: {share_summary}"]
    print("\n".join(lines))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "cpu": share_summary, "threads": args.threads, "allocator": args.allocator, "steps": args.steps}, indent=1))


if __name__ == "__main__":
    main()
