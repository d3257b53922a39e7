#!/usr/bin/env bash
# Set up (idempotent), then the main job end to end on a small default:
# demos -> train -> val (every checkpoint) -> test (best val checkpoint) + random and oracle
# baselines -> report.md with pictures. About 15-25 minutes on 2 CPU cores.
#   ./scripts/quickstart.sh [OUT_DIR]        (default outputs/quickstart)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
./scripts/setup.sh
OUT="${1:-outputs/quickstart}"
PY=.venv/bin/python
TASK=put-blocks-in-bowls-seen-colors
SMALL=(mode=planar_tiny camera.width=96 camera.height=96)

$PY scripts/show_obs.py task=$TASK out_dir="$OUT/scene" seed=0 camera.width=320 camera.height=240
$PY scripts/demos.py task=$TASK split=train n=10 data_dir="$OUT/data" "${SMALL[@]}"
$PY scripts/demos.py task=$TASK split=val n=3 data_dir="$OUT/data" "${SMALL[@]}"
$PY scripts/train.py task=$TASK model=tiny n_demos=10 n_val_demos=3 steps=300 save_every=100 val_every=100 \
    data_dir="$OUT/data" run_dir="$OUT/run" mode=planar_tiny
EVAL=(task=$TASK run_dir="$OUT/run" "${SMALL[@]}")
$PY scripts/eval.py split=val checkpoint=all n_episodes=5 "${EVAL[@]}"
$PY scripts/eval.py split=test checkpoint=best n_episodes=10 save_viz=true save_video=true viz_episodes=2 "${EVAL[@]}"
$PY scripts/eval.py split=test agent=random n_episodes=10 "${EVAL[@]}"
$PY scripts/eval.py split=test agent=oracle n_episodes=10 "${EVAL[@]}"
$PY scripts/report.py "$OUT" "$OUT/run/results" > /dev/null
echo "[quickstart] scene pictures: $OUT/scene; heatmaps and rollout GIFs: $OUT/run/results/viz"
echo "[quickstart] report: $(cd "$OUT" && pwd)/report.md"
