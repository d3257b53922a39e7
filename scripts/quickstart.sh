#!/usr/bin/env bash
# Set up (idempotent), then the main job end to end on a small default:
# demos -> train -> val (every checkpoint) -> test (best val checkpoint) + random and oracle
# baselines -> report.md, learning curves and pictures, and index.html to browse them. About 13-15
# minutes on 2 CPU cores, set-up included; the time of each stage is printed at the end and kept in
# OUT/stage_times.md.
#   ./scripts/quickstart.sh [OUT_DIR]        (default outputs/quickstart)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
OUT="${1:-outputs/quickstart}"
STAGES=()
# stage NAME CMD...: run CMD and note its wall-clock seconds under NAME
stage() {
  local name=$1 t0=$SECONDS
  shift
  "$@"
  STAGES+=("$name|$((SECONDS - t0))")
}
stage set-up ./scripts/setup.sh
PY=.venv/bin/python
TASK=put-blocks-in-bowls-seen-colors
MODE=(mode=planar_cpu)

stage scene $PY scripts/show_obs.py task=$TASK out_dir="$OUT/scene" seed=0 camera.width=320 camera.height=240
stage demos $PY scripts/demos.py task=$TASK split=train n=100 data_dir="$OUT/data" workers=2 "${MODE[@]}"
stage demos $PY scripts/demos.py task=$TASK split=val n=10 data_dir="$OUT/data" workers=2 "${MODE[@]}"
# The CPU model at batch 16 (docs/models.md) on 100 demos: 800 steps take 5 minutes where a step
# takes 0.36 s (bench_train's reference row near 0.3 s) and 7 where it takes 0.54 s (0.39 s);
# train_minutes stops a slower machine's run earlier, near the schedule's end.
stage training $PY scripts/train.py task=$TASK model=transporter_lang_cpu recipe=cpu_b16 n_demos=100 n_val_demos=10 \
    steps=800 save_every=400 val_every=400 train_minutes=7 threads=2 \
    data_dir="$OUT/data" run_dir="$OUT/run" "${MODE[@]}"
EVAL=(task=$TASK run_dir="$OUT/run" threads=2 "${MODE[@]}")
stage validation $PY scripts/eval.py split=val checkpoint=all n_episodes=10 "${EVAL[@]}"
stage test $PY scripts/eval.py split=test checkpoint=best n_episodes=20 save_viz=true save_video=true viz_episodes=2 "${EVAL[@]}"
stage baselines $PY scripts/eval.py split=test agent=random n_episodes=20 "${EVAL[@]}"
stage baselines $PY scripts/eval.py split=test agent=oracle n_episodes=20 "${EVAL[@]}"
stage report $PY scripts/curves.py "$OUT/run" > /dev/null
stage report $PY scripts/report.py "$OUT" "$OUT/run/results" > /dev/null

{
  echo "| stage | seconds |"
  echo "|---|---|"
  total=0
  for name in set-up scene demos training validation test baselines report; do
    s=0
    for entry in "${STAGES[@]}"; do [ "${entry%%|*}" = "$name" ] && s=$((s + ${entry##*|})); done
    total=$((total + s))
    echo "| $name | $s |"
  done
  echo "| **total** | **$total** ($((total / 60)) min $((total % 60)) s) |"
} > "$OUT/stage_times.md"
echo "[quickstart] time per stage:"
cat "$OUT/stage_times.md"
echo "[quickstart] scene pictures: $OUT/scene; heatmaps and rollout GIFs: $OUT/run/results/viz"
echo "[quickstart] learning curves: $OUT/run/learning_curves.png"
echo "[quickstart] report: $(cd "$OUT" && pwd)/report.md"
echo "[quickstart] browser (open from file://): $(cd "$OUT" && pwd)/index.html"
