#!/usr/bin/env bash
# The README's learning experiment: put-blocks-in-bowls-seen-colors with 10 and 100 demos at the
# CPU-sized config (mode=planar_cpu: 160 x 80 cells of 6.25 mm, 12 rotations; model=cliport_cpu:
# random frozen CLIP RN50, MiniLM sentences, 1/4 trainable width), each trained for at most
# TRAIN_MIN minutes, every checkpoint scored on 10 val episodes, the best on 50 test episodes,
# beside the random and oracle baselines; then report.md. Run it on an otherwise idle machine.
#   ./scripts/experiments/put_blocks_in_bowls.sh [OUT_DIR] [TRAIN_MIN]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
./scripts/setup.sh
OUT="${1:-outputs/experiment-put-blocks}"
TRAIN_MIN="${2:-60}"
PY=.venv/bin/python
TASK=put-blocks-in-bowls-seen-colors
MODE=(mode=planar_cpu)
$PY scripts/demos.py task=$TASK split=train n=100 data_dir="$OUT/data" "${MODE[@]}"
$PY scripts/demos.py task=$TASK split=val n=5 data_dir="$OUT/data" "${MODE[@]}"
for N in 10 100; do
  $PY scripts/train.py task=$TASK model=cliport_cpu n_demos=$N n_val_demos=5 steps=100000 time_limit_min="$TRAIN_MIN" \
      save_every=250 val_every=250 data_dir="$OUT/data" run_dir="$OUT/run-n$N" "${MODE[@]}"
  $PY scripts/eval.py task=$TASK split=val checkpoint=all n_episodes=10 run_dir="$OUT/run-n$N" "${MODE[@]}"
  $PY scripts/eval.py task=$TASK split=test checkpoint=best n_episodes=50 save_viz=true save_video=true \
      run_dir="$OUT/run-n$N" "${MODE[@]}"
done
for AGENT in random oracle; do
  $PY scripts/eval.py task=$TASK split=test agent=$AGENT n_episodes=50 run_dir="$OUT/baselines" "${MODE[@]}"
done
$PY scripts/report.py "$OUT" "$OUT/run-n10/results" "$OUT/run-n100/results" "$OUT/baselines/results"
