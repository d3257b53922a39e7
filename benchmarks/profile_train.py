"""Where a training step's time goes: torch's profiler over the trainer's step, by operator family.

    .venv/bin/python benchmarks/profile_train.py [--model transporter_lang_cpu] [--mode planar_cpu]
        [--batch 8] [--set precision=fp32 transport__query_rotation=input ...] [--steps 3]
        [--threads 2] [--data_dir DATA [--task TASK]] [--code CHECKOUT] [--out results/benchmarks/profile.json]

The step is ``bench_train.py``'s (augmentation, collation, loss, backward, in-backward AdamW, the
process set up by ``cpu.configure``), on synthetic samples or on demos (``--data_dir``). Two warm-up
steps, then ``--steps`` profiled ones. Prints the step time without the profiler (median of the
same number of steps, timed before profiling), then two tables of self CPU time per step: operator
families (convolutions forward / backward, elementwise, FFT, rotated crops and resampling, matmuls,
softmax and losses, the optimiser, the rest) and the 15 costliest operators. The profiler's own
overhead makes its per-step total larger than the unprofiled step; read the shares, not the sum.
``--set`` overrides model config keys (``a__b`` for nested keys, as bench_train's variants do);
``--code`` profiles another checkout's ``cliport6d`` with its configs (e.g. a worktree of an older
revision: ``git worktree add /tmp/old REV``, with ``.deps`` linked into it for the renderer).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
from pathlib import Path

import bench_train
from bench_train import ROOT, make_step

# (family, predicate on the operator name), first match wins
FAMILIES = [
    ("convolution backward", lambda n: n == "aten::convolution_backward"),
    ("convolution forward", lambda n: "convolution" in n and "backward" not in n),
    ("FFT (transport correlation)", lambda n: "_fft_" in n),
    ("rotated crops, upsampling", lambda n: "grid_sampler" in n or "upsample" in n),
    ("matmul (bmm, mm, linear)", lambda n: n in ("aten::bmm", "aten::mm", "aten::addmm", "aten::linear")),
    ("softmax and losses", lambda n: "softmax" in n or "nll" in n or "huber" in n or "cross_entropy" in n
                                      or "binary_cross" in n),
    ("optimiser (AdamW, gradient accumulation)", lambda n: "adamw" in n or "AccumulateGrad" in n),
    ("ReLU forward / backward", lambda n: "threshold_backward" in n or "clamp_min" in n or "relu" in n),
    ("copies, casts, fills", lambda n: n in ("aten::copy_", "aten::fill_", "aten::zero_", "aten::_to_copy", "aten::cat",
                                             "aten::index", "aten::index_add_", "aten::_index_put_impl_")),
    ("other elementwise (add, mul, ...)", lambda n: n.startswith("aten::") and any(
        k in n for k in ("add", "mul", "sub", "div", "sum", "mean", "where", "exp", "neg", "conj"))),
]


def family(name: str) -> str:
    return next((f for f, match in FAMILIES if match(name)), "other")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="transporter_lang_cpu")
    ap.add_argument("--mode", default="planar_cpu")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--set", nargs="*", default=[], help="model config overrides KEY=VALUE (a__b for nested keys)")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--data_dir", default=None)
    ap.add_argument("--task", default=None, help="with --data_dir; default: bench_train's task for the mode")
    ap.add_argument("--code", default=None, help="the checkout whose cliport6d and configs are profiled")
    ap.add_argument("--out", default=str(ROOT / "results" / "benchmarks" / "profile.json"))
    args = ap.parse_args()
    if args.code:
        bench_train.CODE = Path(args.code).resolve()
        sys.path.insert(0, str(bench_train.CODE))
    from cliport6d import cpu

    cpu.configure(args.threads)
    from torch.profiler import ProfilerActivity, profile
    import yaml
    from bench_train import DEFAULT_TASKS

    overrides = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in args.set)}  # typed as in YAML
    data = (str(Path(args.data_dir).resolve()), args.task or DEFAULT_TASKS[args.mode]) if args.data_dir else None
    step, _, _ = make_step(args.model, args.mode, args.batch, overrides, data)
    for _ in range(2):
        step()
    plain = statistics.median(step()[1] for _ in range(args.steps))
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(args.steps):
            step()
    ops = [(e.key, e.self_cpu_time_total / 1e3 / args.steps, e.count // args.steps) for e in prof.key_averages()]
    total = sum(ms for _, ms, _ in ops)
    families: dict[str, float] = {}
    for name, ms, _ in ops:
        kind = family(name)
        families[kind] = families.get(kind, 0.0) + ms
    what = (f"{args.model} on {args.mode}, batch {args.batch}{', ' + ' '.join(args.set) if args.set else ''}, "
            f"{'demos of ' + data[1] if data else 'synthetic samples'}, {args.threads} threads "
            f"({platform.processor() or platform.machine()})")
    lines = [f"Profile of the training step: {what}", "",
             f"Step without the profiler: {plain:.3f} s (median of {args.steps}); self CPU time per profiled step "
             f"{total:.0f} ms (two threads' work can exceed the wall-clock step)", "",
             "| operator family | ms / step | share |", "|---|---|---|"]
    for name, ms in sorted(families.items(), key=lambda kv: -kv[1]):
        lines.append(f"| {name} | {ms:.0f} | {100 * ms / total:.0f}% |")
    lines += ["", "| operator | calls / step | ms / step | share |", "|---|---|---|---|"]
    for name, ms, calls in sorted(ops, key=lambda o: -o[1])[:15]:
        lines.append(f"| `{name}` | {calls} | {ms:.1f} | {100 * ms / total:.1f}% |")
    print("\n".join(lines))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    from cliport6d.io import write_text_atomic

    write_text_atomic(out, json.dumps({"what": what, "step_s": plain, "families_ms": families,
                                       "ops": [{"name": n, "ms": ms, "calls": c} for n, ms, c in ops]}, indent=1))


if __name__ == "__main__":
    main()
