"""Speed and memory of the model at CLIPort's full size, against CLIPort-style transports.

    .venv/bin/python benchmarks/bench_model.py [--out benchmarks/results/model.json] [--batch 1 8]
        [--variants loop conv unfold fft fft_bf16 ... features_bf16_int8] [--steps 1] [--threads N]

Full size: configs/model/cliport.yaml (two streams, CLIP RN50 with random frozen weights, ResNet
widths 64..1024) on configs/mode/planar.yaml (320 x 160 cells of 3.125 mm, 36 rotations, crop 64).
Each variant runs in its own subprocess so its peak resident memory is its own:

* ``loop``: the straightforward transport -- one rotation at a time through the query network and
  one ``F.conv2d`` correlation each (the baseline the gain is a ratio to);
* ``conv``: all rotations batched, correlation as one ``F.conv2d`` with a 36 x 3 x 64 x 64 kernel
  (CLIPort's implementation);
* ``unfold`` / ``fft``: batched, correlation by unfolded-window matmul / FFT (``fft`` is the default);
* ``*_bf16``: ``precision: bf16`` (bfloat16 autocast of the conv streams);
* ``fft_bf16_grads``: ``fft_bf16`` with ``optim.step_in_backward: false`` (the memory gradients take);
* ``*_int8``: ``optim.moments: int8``, the named approximation of AdamW (8-bit block-wise moments);
* ``*_mb12``: ``transport.query_microbatch: 12`` (exact: the query network's activations
  recomputed in backward, 12 crops at a time);
* ``features*``: ``query_rotation: features``, the named approximation (query network once, its
  features rotated). The cost of each approximation (``features``, ``bf16``) is measured against
  the exact fp32 model with the same weights: relative error of the transport volume and the rank
  of the exact pick / place argmax among the approximation's scores.

The CLIPort-style transports (``loop``, ``conv``) and ``unfold`` run at batch 1 only (``BATCH_1_ONLY``).

Timings: a training step (forward + backward + optimiser step) split into encoding (frozen CLIP +
text), attention (fwd + bwd) and transport (fwd + bwd), per sample; the optimiser is the trainer's
(``cliport6d.train.make_optimizer`` on configs/train.yaml: AdamW stepped inside backward, so its time
is in the backward columns; ``fft_bf16_grads`` keeps the gradients for a separate step).
Inference = ``model.act`` at batch 1, the model in eval mode as a policy holds it.
FLOPs per sample: ``torch.utils.flop_counter`` over an untimed step after the warm-up; with the machine's
matmul peak (fp32 and bf16, same threads) they give the floor no implementation of that
computation can beat here. Peak memory is the process's maximum resident set (``VmHWM``, model
build included), read after inference (inference peak) and after each batch size's training steps
(training peak at that batch; batch sizes run in ascending order): the warm-up and timed steps
count, the FLOP-counting step does not (its dispatch mode runs the int8 update eagerly). Prints one markdown
table and writes all figures as JSON.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode
from cpu_share import CpuShare

from cliport6d import cpu

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {
    "loop": {"transport__correlation": "conv"},
    "conv": {"transport__correlation": "conv"},
    "unfold": {"transport__correlation": "unfold"},
    "fft": {},
    "fft_bf16": {"precision": "bf16"},
    "features": {"transport__query_rotation": "features"},
    "features_bf16": {"transport__query_rotation": "features", "precision": "bf16"},
    # fft_bf16 with the optimiser holding every gradient until its step (the training default
    # steps each parameter inside backward; same update)
    "fft_bf16_grads": {"precision": "bf16", "optim.step_in_backward": False},
    # APPROXIMATION of AdamW: 8-bit block-wise moments
    "fft_bf16_int8": {"precision": "bf16", "optim.moments": "int8"},
    # ... with the query network in activation-checkpointed micro-batches of 12 crops (exact)
    "fft_bf16_int8_mb12": {"precision": "bf16", "optim.moments": "int8", "transport__query_microbatch": 12},
    "features_bf16_int8": {"transport__query_rotation": "features", "precision": "bf16", "optim.moments": "int8"},
}
# The CLIPort-style transports take minutes per sample and unfold's window matrix grows by 2.5 GB
# per sample: they run at batch 1 only (the table shows "-" for larger batches).
BATCH_1_ONLY = ("loop", "conv", "unfold")
CLIPORT_REFERENCE = {"train_s": 125.0, "attention_s": 5.0, "transport_s": 120.0, "infer_s": 5.7, "peak_gb": 8.8}
TARGETS = {"train_speedup": 20.0, "infer_s": 1.0, "peak_gb": 4.0}


def load_configs() -> tuple[dict, dict, dict]:
    """(model, mode, optim) configs: CLIPort's full size and configs/train.yaml's optimiser."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base=None):
        model = OmegaConf.to_container(compose(config_name="model/cliport").model, resolve=True)
        mode = OmegaConf.to_container(compose(config_name="mode/planar").mode, resolve=True)
        optim = OmegaConf.to_container(compose(config_name="train").optim, resolve=True)
    # Nothing can be downloaded here; random frozen weights cost the same as OpenAI's.
    model["semantic"]["weights"] = model["language"]["weights"] = "random"
    return model, mode, optim


def with_changes(cfg: dict, changes: dict) -> dict:
    """A copy of the nested ``cfg`` with ``changes`` applied; keys address nested entries with
    ``__`` (``{"transport__correlation": "conv"}``), as in keyword arguments."""
    out = copy.deepcopy(dict(cfg))
    for key, value in changes.items():
        *path, last = key.split("__")
        target = out
        for part in path:
            target = target[part]
        target[last] = value
    return out


def peak_rss_gb() -> float:
    """The process's peak resident set since start or since :func:`reset_peak_rss`."""
    try:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:")) / 2**20  # kB
    except (OSError, StopIteration):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB on Linux


def reset_peak_rss() -> None:
    """Restart the peak at the current resident set (Linux ``clear_refs``; elsewhere a no-op, so
    the peak stays the lifetime maximum, which only overstates)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def synthetic_batch(model, b: int, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    h, w = model.spec.shape
    m = min(h, w) // 4  # keep labels off the border
    rc = torch.stack([torch.randint(m, h - m, (b, 2), generator=g), torch.randint(m, w - m, (b, 2), generator=g)], -1)
    return {"color": torch.randint(0, 256, (b, h, w, 3), dtype=torch.uint8, generator=g),
            "height": torch.rand(b, h, w, generator=g) * 0.1,
            "instruction": [f"put the red block in the green bowl {i}" for i in range(b)],
            "kp_rc": rc, "kp_yaw_bin": torch.randint(0, model.n_rotations, (b, 2), generator=g)}


def loop_transport_logits(model, scene, index, pivots, pivot_yaws) -> torch.Tensor:
    """Baseline transport: each rotation separately through the query net and its own conv2d;
    ``pivot_yaws (N,)`` bins turn the crops into the fingers' frame where the model's transport does."""
    from cliport6d.models.transport import rotated_crops

    tr = model.decoder.transport
    key = tr.key(scene.rgbd, scene.clip, scene.lang).float().contiguous()  # as correlate(): dense NCHW
    kd, h = tr.kernel_dim, tr.crop_size
    src = scene.rgbd[index]
    out = []
    for r in range(tr.n_rotations):
        crop = rotated_crops(src, pivots, tr.angles[r:r + 1] + tr.frame(pivot_yaws), h)[:, 0]
        q = tr.query_net(crop, scene.clip_fn(crop[:, :3]), scene.lang[index])[:, :kd].float().contiguous()
        logits = [F.conv2d(F.pad(key[i:i + 1, :kd], (h // 2, h - 1 - h // 2, h // 2, h - 1 - h // 2)), q[n:n + 1])
                  for n, i in enumerate(index.tolist())]
        out.append(torch.cat(logits))
    return torch.cat(out, dim=1) * (kd * h * h) ** -0.5, key


def timed_step(model, batch: dict, opt: torch.optim.Optimizer, loop: bool) -> dict:
    """One training step on planar labels, timed in parts (mirrors KeypointDecoder.teacher_forced)."""
    dec = model.decoder
    h, w = model.spec.shape
    rc, yaw = batch["kp_rc"], batch["kp_yaw_bin"]
    b = rc.shape[0]
    idx = torch.arange(b)
    t0 = time.perf_counter()
    opt.zero_grad(set_to_none=True)
    scene = model.encode(batch["color"], batch["height"], batch["instruction"])
    t1 = time.perf_counter()
    with model._autocast():
        att, att_yaw, _ = dec.attention(scene.rgbd, scene.clip, scene.lang)
    loss_a = F.cross_entropy(att.flatten(1), rc[:, 0, 0] * w + rc[:, 0, 1]) + \
        F.cross_entropy(att_yaw[idx, :, rc[:, 0, 0], rc[:, 0, 1]], yaw[:, 0])
    loss_a.backward()
    t2 = time.perf_counter()
    rot = dec.rotation_index(yaw[:, 1], yaw[:, 0])
    with model._autocast():
        if loop:
            logits, _ = loop_transport_logits(model, scene, idx, rc[:, 0], yaw[:, 0])
        else:
            key = dec.transport.key(scene.rgbd, scene.clip, scene.lang).float()
            _, logits = dec._transport(scene, key, idx, rc[:, 0], yaw[:, 0], torch.ones_like(idx))
    loss_t = F.cross_entropy(logits.flatten(1), (rot * h + rc[:, 1, 0]) * w + rc[:, 1, 1])
    loss_t.backward()
    t3 = time.perf_counter()
    opt.step()
    t4 = time.perf_counter()
    return {"encode_s": t1 - t0, "attention_s": t2 - t1, "transport_s": t3 - t2, "optimizer_s": t4 - t3, "train_s": t4 - t0}


def approximation_cost(model_cfg: dict, mode_cfg: dict, changes: dict) -> dict:
    """How far a variant's outputs are from the exact fp32 model's with the same weights, on three
    random scenes: relative error of the transport volume, and agreement of the pick and place
    argmax (random weights, so the volumes are flatter than a trained model's: a pessimistic view)."""
    from cliport6d.models import build_model

    exact = build_model(model_cfg, mode_cfg)
    approx = build_model(with_changes(model_cfg, changes), mode_cfg)
    approx.load_state_dict(exact.state_dict())
    errors, pick, place = [], [], []
    for seed in range(3):
        batch = synthetic_batch(exact, 1, seed)
        out = []
        for m in (exact, approx):
            m.eval()
            with torch.no_grad(), m._autocast():
                scene = m.encode(batch["color"], batch["height"], batch["instruction"])
                att = m.decoder.attention(scene.rgbd, scene.clip, scene.lang)[0].float()
                key = m.decoder.transport.key(scene.rgbd, scene.clip, scene.lang).float()
                index = torch.zeros(1, dtype=torch.long)
                _, vol = m.decoder._transport(scene, key, index, batch["kp_rc"][:, 0], batch["kp_yaw_bin"][:, 0],
                                              torch.ones_like(index))
            out.append((att, vol))
        (ae, ve), (aa, va) = out
        errors.append(float((va - ve).norm() / ve.norm()))
        pick.append(_percentile_of_exact_argmax(ae, aa))
        place.append(_percentile_of_exact_argmax(ve, va))
    return {"transport_rel_error": sum(errors) / 3, "pick_argmax_percentile": sum(pick) / 3,
            "place_argmax_percentile": sum(place) / 3}


def _percentile_of_exact_argmax(exact: torch.Tensor, approx: torch.Tensor) -> float:
    """Where the exact model's best cell ranks in the approximation's scores: 1.0 = also its best;
    meaningful even for the near-flat maps of random weights, where argmax agreement is a coin toss."""
    e, a = exact.flatten(), approx.flatten()
    return float((a < a[e.argmax()]).float().mean())


def worker(variant: str, batch_sizes: list[int], steps: int) -> dict:
    """Build, infer (peak RSS so far = inference peak), train (peak RSS = training peak)."""
    from omegaconf import OmegaConf

    from cliport6d.models import build_model
    from cliport6d.train import make_optimizer

    model_cfg, mode_cfg, optim_cfg = load_configs()
    changes = dict(VARIANTS[variant])
    for key in [k for k in changes if k.startswith("optim.")]:
        optim_cfg[key[len("optim."):]] = changes.pop(key)
    model = build_model(with_changes(model_cfg, changes), mode_cfg)
    result = {"variant": variant, "params_M": sum(p.numel() for p in model.parameters()) / 1e6,
              "trainable_M": sum(p.numel() for p in model.trainable_parameters()) / 1e6, "train": {}}
    batch = synthetic_batch(model, 1)
    # as a policy runs it (ModelPolicy holds the model in eval mode): inference then keeps the
    # weights' bf16 copies from call to call, which entering training mode drops
    model.eval()
    infer = []
    for _ in range(3):  # first: warm-up
        t = time.perf_counter()
        model.act(batch["color"], batch["height"], batch["instruction"])
        infer.append(time.perf_counter() - t)
    result["infer_s"] = min(infer[1:])
    result["infer_peak_gb"] = peak_rss_gb()
    opt = make_optimizer(list(model.trainable_parameters()), OmegaConf.create({"optim": optim_cfg}), world=1)
    result["optimizer"] = type(opt).__name__
    model.train()
    for b in batch_sizes:
        if b > 1 and variant in BATCH_1_ONLY:
            continue
        batch = synthetic_batch(model, b)
        # Untimed: a warm-up step (the first allocates the optimiser state and compiles what it
        # compiles), whose peak counts; then one under the FLOP counter, whose peak does not (a
        # dispatch mode sends the int8 update down its eager path, with full-size temporaries).
        timed_step(model, batch, opt, loop=variant == "loop")
        first_peak = peak_rss_gb()
        flops = FlopCounterMode(display=False)
        with flops:
            timed_step(model, batch, opt, loop=variant == "loop")
        result.setdefault("gflop_per_sample", {})[str(b)] = flops.get_total_flops() / 1e9 / b
        reset_peak_rss()
        runs = [timed_step(model, batch, opt, loop=variant == "loop") for _ in range(steps)]
        result["train"][str(b)] = {k: min(r[k] for r in runs) / b for k in runs[0]}  # per sample, best of steps
        # batch sizes ascend: this one's peak (model build and inference included, FLOP step not)
        result.setdefault("train_peak_gb", {})[str(b)] = max(first_peak, peak_rss_gb())
    del model, opt
    if variant in ("fft_bf16", "features"):  # each approximation alone, against exact fp32
        result["approximation"] = approximation_cost(model_cfg, mode_cfg, changes)
    return result


def correlation_only() -> dict:
    """The correlation alone (forward + backward) at full size: key (1, 3, 320, 160), 36 kernels of
    3 x 64 x 64; one timed run per method after a small warm-up (``conv`` takes tens of seconds)."""
    from cliport6d.models.transport import correlate

    out = {}
    for method in ("conv", "unfold", "fft"):
        for shape in ((1, 3, 40, 20), (1, 3, 320, 160)):  # warm-up, then timed
            key = torch.randn(*shape, requires_grad=True)
            kernel = torch.randn(1, 36, 3, 64, 64, requires_grad=True)
            t = time.perf_counter()
            correlate(key, kernel, torch.zeros(1, dtype=torch.long), method).square().mean().backward()
            out[method] = time.perf_counter() - t
    return out


def matmul_peak(threads: int, n: int = 2048, repeats: int = 5) -> dict:
    """This machine's dense throughput in GFLOP/s: an n x n matmul in fp32 and in bf16 (AMX / AVX-512
    where the CPU has them) at ``threads`` threads; FLOPs / this = the fastest a step could be."""
    torch.set_num_threads(threads)
    out = {}
    for name, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16)):
        a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
        a @ b
        t = time.perf_counter()
        for _ in range(repeats):
            a @ b
        out[name] = 2 * n**3 * repeats / (time.perf_counter() - t) / 1e9
    return out


def table(results: list[dict], corr: dict, batch_sizes: list[int], peak: dict) -> str:
    ref = CLIPORT_REFERENCE
    base = next((r for r in results if r["variant"] == "loop"), None)
    head = ["variant", "params M (trainable)"]
    for b in batch_sizes:
        head += [f"train s/sample @B={b}", f"attn / transport s @B={b}"]
    per_batch = " / ".join(f"B={b}" for b in batch_sizes)
    head += ["vs loop", f"vs CLIPort 125 s ({per_batch})", "GFLOP/sample", "infer s",
             f"peak GB infer / train ({per_batch})", "CPU stolen"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        row = [r["variant"], f"{r['params_M']:.1f} ({r['trainable_M']:.1f})"]
        for b in batch_sizes:
            t = r["train"].get(str(b))
            row += [f"{t['train_s']:.2f}", f"{t['attention_s']:.2f} / {t['transport_s']:.2f}"] if t else ["-", "-"]
        t1 = r["train"][str(batch_sizes[0])]["train_s"]
        speedup = " / ".join(f"{ref['train_s'] / r['train'][str(b)]['train_s']:.1f}x" if str(b) in r["train"] else "-"
                             for b in batch_sizes)
        peaks = " / ".join(f"{r['train_peak_gb'][str(b)]:.2f}" if str(b) in r["train_peak_gb"] else "-" for b in batch_sizes)
        row += [f"{base['train'][str(batch_sizes[0])]['train_s'] / t1:.1f}x" if base else "-", speedup,
                f"{r['gflop_per_sample'][str(batch_sizes[0])]:.0f}", f"{r['infer_s']:.2f}",
                f"{r['infer_peak_gb']:.2f} / {peaks}", f"{r['cpu']['steal_pct']}%"]
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    exact = next((r for r in results if r["variant"] == "fft"), None)
    floor = ""
    if exact:
        gflop = exact["gflop_per_sample"][str(batch_sizes[0])]
        floor = (f"; the exact model's {gflop:.0f} GFLOP per training sample (B={batch_sizes[0]}) take at least "
                 f"{gflop / peak['fp32']:.1f} s in fp32 and {gflop / peak['bf16']:.1f} s in bf16 at that peak "
                 f"(CLIPort's 125 s / 20 = {ref['train_s'] / TARGETS['train_speedup']:.2f} s)")
    lines.append(f"Matmul peak at these threads: fp32 {peak['fp32']:.0f} GFLOP/s, bf16 {peak['bf16']:.0f} GFLOP/s" + floor)
    lines.append("Correlation alone (fwd+bwd, 36 x 3 x 64 x 64 over 320 x 160): " +
                 ", ".join(f"{k} {v:.2f} s" for k, v in corr.items()))
    for r in results:
        if "approximation" in r:
            a = r["approximation"]
            lines.append(f"Approximation `{r['variant']}` vs exact fp32, same (random) weights, 3 scenes: transport volume "
                         f"relative error {a['transport_rel_error']:.3f}; the exact argmax ranks at percentile "
                         f"{a['pick_argmax_percentile']:.4f} (pick) / {a['place_argmax_percentile']:.4f} (place) of the approximation's scores")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "model.json"))
    ap.add_argument("--batch", type=int, nargs="+", default=[1])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--steps", type=int, default=1, help="timed training steps per batch size (after one warm-up)")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    ap.add_argument("--worker", choices=list(VARIANTS), help=argparse.SUPPRESS)
    args = ap.parse_args()
    # Subnormals flushed as in training; the allocator left alone, as the recorded peaks were measured.
    cpu.configure(args.threads or None, keep_memory=False)
    if args.worker:
        print(json.dumps(worker(args.worker, args.batch, args.steps)))
        return
    results = []
    share = CpuShare().__enter__()
    for variant in args.variants:
        cmd = [sys.executable, __file__, "--worker", variant, "--steps", str(args.steps), "--batch", *map(str, args.batch),
               "--threads", str(torch.get_num_threads())]
        with CpuShare() as usage:
            proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if proc.returncode:
            sys.exit(f"variant {variant} failed:\n{proc.stderr[-3000:]}")
        results.append({**json.loads(proc.stdout.strip().splitlines()[-1]), "cpu": usage.summary()})
        print(f"[bench] {variant}: {results[-1]['train']}", file=sys.stderr)
    corr = correlation_only()
    peak = matmul_peak(torch.get_num_threads())
    share.__exit__()
    md = table(results, corr, args.batch, peak) + "\n" + share.line()
    print(md)
    from cliport6d.io import write_json_atomic

    out = write_json_atomic(args.out, {
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(), "torch": torch.__version__,
                    "threads": torch.get_num_threads(), "cpu_share": share.summary()},
        "cliport_reference": CLIPORT_REFERENCE, "targets": TARGETS, "variants": results, "correlation_only_s": corr,
        "matmul_peak_gflops": peak,
        "table": md,
    })
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
