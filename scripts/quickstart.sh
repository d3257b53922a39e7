#!/usr/bin/env bash
# Set up (idempotent), then the main job end to end on a small default:
# demos -> train -> val (every checkpoint) -> test (best val checkpoint) + random and oracle
# baselines -> report.md, learning curves and pictures, and index.html to browse them. About 12-15
# minutes on 2 CPU cores.
#   ./scripts/quickstart.sh [OUT_DIR]        (default outputs/quickstart)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
./scripts/setup.sh
OUT="${1:-outputs/quickstart}"
PY=.venv/bin/python
TASK=put-blocks-in-bowls-seen-colors
MODE=(mode=planar_cpu)

$PY scripts/show_obs.py task=$TASK out_dir="$OUT/scene" seed=0 camera.width=320 camera.height=240
$PY scripts/demos.py task=$TASK split=train n=10 data_dir="$OUT/data" workers=2 "${MODE[@]}"
$PY scripts/demos.py task=$TASK split=val n=5 data_dir="$OUT/data" workers=2 "${MODE[@]}"
# The CPU model (docs/models.md) at batch 8 on the 10 demos.
$PY scripts/train.py task=$TASK model=transporter_lang_cpu n_demos=10 n_val_demos=5 steps=500 recipe=cpu \
    save_every=250 val_every=250 threads=2 \
    data_dir="$OUT/data" run_dir="$OUT/run" "${MODE[@]}"
EVAL=(task=$TASK run_dir="$OUT/run" threads=2 "${MODE[@]}")
$PY scripts/eval.py split=val checkpoint=all n_episodes=5 "${EVAL[@]}"
$PY scripts/eval.py split=test checkpoint=best n_episodes=10 save_viz=true save_video=true viz_episodes=2 "${EVAL[@]}"
$PY scripts/eval.py split=test agent=random n_episodes=10 "${EVAL[@]}"
$PY scripts/eval.py split=test agent=oracle n_episodes=10 "${EVAL[@]}"
$PY scripts/curves.py "$OUT/run" > /dev/null
$PY scripts/report.py "$OUT" "$OUT/run/results" > /dev/null
echo "[quickstart] scene pictures: $OUT/scene; heatmaps and rollout GIFs: $OUT/run/results/viz"
echo "[quickstart] learning curves: $OUT/run/learning_curves.png"
echo "[quickstart] report: $(cd "$OUT" && pwd)/report.md"
echo "[quickstart] browser (open from file://): $(cd "$OUT" && pwd)/index.html"
