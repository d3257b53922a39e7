"""Capture and fusion timings, the vectorised fusion beside the per-camera reference, in one run.

    .venv/bin/python benchmarks/bench_fusion.py [--repeats 20] [--out benchmarks/results/fusion.json]

Fusion (camera views -> top-down maps, robot pixels excluded) is timed on real captures of the cliport6d-boxes scene (five cameras at 128 x 128, three
cliport3 cameras at 640 x 480) onto CLIPort's 320 x 160 grid. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from cpu_share import CpuShare


def timed(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` in milliseconds (after one warm-up call)."""
    fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts) * 1e3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--out", default="benchmarks/results/fusion.json")
    args = ap.parse_args()

    from omegaconf import OmegaConf

    from cliport6d.envs import make_env
    from cliport6d.geometry import HeightmapSpec
    from cliport6d.perception import fuse_reference, fuse_views, merge_views
    from cliport6d.sim.cameras import CONFIG_DIR, load_rig_config

    spec = HeightmapSpec.from_config(OmegaConf.load(CONFIG_DIR / "mode" / "planar.yaml").heightmap)
    rows = []
    share = CpuShare().__enter__()
    for rig_name, (w, h) in [("five", (128, 128)), ("five", (640, 480)), ("cliport3", (640, 480))]:
        rig = load_rig_config(rig_name)
        rig["width"], rig["height"] = w, h
        env = make_env("cliport6d-boxes", camera=rig)
        env.reset(seed=0)
        u = env.unwrapped
        t_cap = timed(u.capture, max(3, args.repeats // 4))
        obs = u.capture()
        exclude = u.robot_segmentation_ids()
        views = list(obs.views.values())
        env.close()

        def reference():
            return fuse_reference([merge_views([v.xyz], [v.rgb], [v.seg], exclude) for v in views], spec)

        t_fast = timed(lambda: fuse_views(views, spec, exclude), args.repeats)
        t_ref = timed(reference, args.repeats)
        a, b = fuse_views(views, spec, exclude), reference()
        agree = float(np.mean(np.isclose(a.height, b.height, atol=2e-5) & (a.valid == b.valid)))
        n_points = int(sum((v.depth > 0).sum() for v in views))
        rows.append(dict(rig=rig_name, cameras=len(views), resolution=f"{w}x{h}", points=n_points,
                         capture_ms=t_cap, fuse_ms=t_fast,
                         reference_ms=t_ref, speedup=t_ref / t_fast, height_agreement=agree))

    share.__exit__()
    print(f"\nFusion onto {spec.shape[0]}x{spec.shape[1]} cells ({spec.pixel_size * 1e3:.3f} mm), median of {args.repeats} runs\n")
    print("| rig | cameras | resolution | points | capture ms | fuse ms (fuse_views) | per-camera reference ms | speed-up | cells equal |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['rig']} | {r['cameras']} | {r['resolution']} | {r['points']} | {r['capture_ms']:.0f} | "
              f"{r['fuse_ms']:.1f} | {r['reference_ms']:.1f} | {r['speedup']:.1f}x | {r['height_agreement']:.4f} |")
    print(share.line())
    from cliport6d.io import write_json_atomic

    print(f"\nwrote {write_json_atomic(args.out, {'cpu_share': share.summary(), 'rows': rows})}")


if __name__ == "__main__":
    main()
