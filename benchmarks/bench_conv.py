"""oneDNN's direct convolution against the matmul-over-windows path, on the full-size model's shapes.

    .venv/bin/python benchmarks/bench_conv.py [--threads 2] [--repeats 3] [--out benchmarks/results/conv.json]

Each row is one convolution of ``configs/model/cliport.yaml`` at planar full size (36 query crops
of 64 x 64 in the transport, one 320 x 160 map in attention and key), timed forward and backward
(input and weight gradients) both ways, in fp32 and in bf16, in one run. ``picked`` is the path
``cliport6d.models.blocks.Conv2d`` takes for that shape; the rule is right where it picks the
faster column. Best of ``--repeats``; GFLOP/s = the convolution's 2*MACs over the time.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from cpu_share import CpuShare

from cliport6d import cpu
from cliport6d.io import write_json_atomic
from cliport6d.models.blocks import Conv2d, conv2d_as_matmul

ROOT = Path(__file__).resolve().parents[1]
# (where, N, C_in, H, W, C_out, k, stride): the model's weight-heavy and its large-map convolutions
SHAPES = [
    ("query: semantic conv1 on the /32 CLIP map", 36, 2048, 2, 2, 1024, 3, 1),
    ("query: semantic up-block 1", 36, 2048, 4, 4, 1024, 3, 1),
    ("query: spatial level 4 (stride 2)", 36, 1024, 8, 8, 1024, 3, 2),
    ("query: semantic up-block 2", 36, 1024, 8, 8, 512, 3, 1),
    ("query: semantic up-block 3", 36, 512, 16, 16, 256, 3, 1),
    ("query: decoder stage at 32 x 32", 36, 128, 32, 32, 128, 3, 1),
    ("query: stream at 64 x 64", 36, 64, 64, 64, 64, 3, 1),
    ("query: 1x1 on the /32 CLIP map", 36, 2048, 2, 2, 1024, 1, 1),
    ("attention/key: semantic conv1", 1, 2048, 10, 5, 1024, 3, 1),
    ("attention/key: semantic up-block 1", 1, 2048, 20, 10, 1024, 3, 1),
    ("attention/key: spatial level 3 (stride 2)", 1, 512, 80, 40, 512, 3, 2),
    ("attention/key: stream at 320 x 160", 1, 64, 320, 160, 64, 3, 1),
    ("batch 8 query: semantic conv1", 288, 2048, 2, 2, 1024, 3, 1),
    ("batch 8 query: spatial level 4 (stride 2)", 288, 1024, 8, 8, 1024, 3, 2),
    ("batch 8 query: semantic up-block 2", 288, 1024, 8, 8, 512, 3, 1),
    ("batch 8 query: semantic up-block 3", 288, 512, 16, 16, 256, 3, 1),
    ("batch 8 attention/key: semantic up-block 1", 8, 2048, 20, 10, 1024, 3, 1),
]


def fwd_bwd(fn, x: torch.Tensor, w: torch.Tensor, repeats: int) -> tuple[float, float]:
    """Best forward and backward seconds of ``fn(x, w)`` (gradients for both)."""
    x, w = x.detach().requires_grad_(), w.detach().requires_grad_()
    best_f = best_b = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        y = fn(x, w)
        t_f = time.perf_counter() - t
        grad = torch.ones_like(y)
        t = time.perf_counter()
        y.backward(grad)
        t_b = time.perf_counter() - t
        best_f, best_b = min(best_f, t_f), min(best_b, t_b)
        x.grad = w.grad = None
    return best_f, best_b


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "conv.json"))
    args = ap.parse_args()
    cpu.configure(args.threads, keep_memory=False)  # subnormals flushed, as in training
    torch.manual_seed(0)
    print("| where | input | out, k, stride | GFLOP | dtype | native fwd / bwd ms | matmul fwd / bwd ms | "
          "native / matmul GFLOP/s (fwd+bwd) | picked | faster |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with CpuShare() as share:
        rows = run_rows(args.repeats)
    print("\n" + share.line())
    write_json_atomic(Path(args.out), {"threads": args.threads, "repeats": args.repeats, "rows": rows,
                                       "cpu": share.summary()})
    print(f"wrote {args.out}")


def run_rows(repeats: int) -> list[dict]:
    """Time every shape both ways in both dtypes, printing each table row as it is measured."""
    rows = []
    for where, n, c, h, w, o, k, s in SHAPES:
        conv = Conv2d(c, o, k, stride=s, padding=k // 2, bias=False).to(memory_format=torch.channels_last)
        x32 = torch.randn(n, c, h, w).contiguous(memory_format=torch.channels_last)
        picked = "matmul" if conv.matmul_path(x32) else "native"
        ho, wo = (h - 1) // s + 1, (w - 1) // s + 1
        gflop = 2 * n * ho * wo * c * o * k * k / 1e9
        for dtype in (torch.float32, torch.bfloat16):
            x, wt = x32.to(dtype), conv.weight.detach().to(dtype)
            native = fwd_bwd(lambda a, b: F.conv2d(a, b, stride=s, padding=k // 2), x, wt, repeats)
            matmul = fwd_bwd(lambda a, b: conv2d_as_matmul(a, b, None, s, k // 2), x, wt, repeats)
            rate = [3 * gflop / sum(t) for t in (native, matmul)]  # backward = 2x the forward's FLOPs
            faster = "native" if sum(native) < sum(matmul) else "matmul"
            row = {"where": where, "input": [n, c, h, w], "out_channels": o, "k": k, "stride": s, "gflop": gflop,
                   "dtype": str(dtype).removeprefix("torch."), "native_s": native, "matmul_s": matmul,
                   "native_gflops": rate[0], "matmul_gflops": rate[1], "picked": picked, "faster": faster}
            rows.append(row)
            print(f"| {where} | {n}x{c}x{h}x{w} | {o}, {k}, {s} | {gflop:.1f} | {row['dtype']} | "
                  f"{native[0] * 1e3:.0f} / {native[1] * 1e3:.0f} | {matmul[0] * 1e3:.0f} / {matmul[1] * 1e3:.0f} | "
                  f"{rate[0]:.0f} / {rate[1]:.0f} | {picked} | {faster} |", flush=True)
    return rows


if __name__ == "__main__":
    main()
