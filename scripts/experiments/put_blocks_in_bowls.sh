#!/usr/bin/env bash
# The cliport_cpu learning experiment (docs/experiments.md): put-blocks-in-bowls-seen-colors with 10 and 100 demos at the
# CPU-sized config (mode=planar_cpu: 160 x 80 cells of 6.25 mm, 12 rotations; model=cliport_cpu:
# random frozen CLIP RN50, MiniLM sentences, 1/4 trainable width). The two demo counts run side by
# side, one CPU thread each (on 2 cores that is more samples per second in total than running them
# in turn with 2 threads), each trained for TRAIN_MIN minutes; every checkpoint is scored on 10 val
# episodes, the best on 50 test episodes, beside the random and oracle baselines; then report.md.
# Run it on an otherwise idle machine.
#   ./scripts/experiments/put_blocks_in_bowls.sh [OUT_DIR] [TRAIN_MIN]
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
OUT="${1:-outputs/experiment-put-blocks}"
TRAIN_MIN="${2:-60}"
TASK=put-blocks-in-bowls-seen-colors
COMMON=(task=$TASK mode=planar_cpu threads=1)
$PY scripts/demos.py task=$TASK split=train n=100 data_dir="$OUT/data" mode=planar_cpu workers=2
$PY scripts/demos.py task=$TASK split=val n=5 data_dir="$OUT/data" mode=planar_cpu

one_run() {  # N: train, score every checkpoint on val, the best on test
  local N=$1 RUN="$OUT/run-n$1"
  $PY scripts/train.py "${COMMON[@]}" data_dir="$OUT/data" model=cliport_cpu n_demos="$N" n_val_demos=5 steps=100000 \
      time_limit_min="$TRAIN_MIN" save_every=300 val_every=300 run_dir="$RUN"
  $PY scripts/eval.py "${COMMON[@]}" split=val checkpoint=all n_episodes=10 run_dir="$RUN"
  $PY scripts/eval.py "${COMMON[@]}" split=test checkpoint=best n_episodes=50 save_viz=true save_video=true run_dir="$RUN"
}
mkdir -p "$OUT"
side_by_side one_run run-n 10 100
for AGENT in random oracle; do
  $PY scripts/eval.py "${COMMON[@]}" split=test agent=$AGENT n_episodes=50 run_dir="$OUT/baselines"
done
$PY scripts/report.py "$OUT" "$OUT/run-n10/results" "$OUT/run-n100/results" "$OUT/baselines/results"
