#!/usr/bin/env bash
# What one config choice costs in learning: put-blocks-in-bowls-seen-colors, 10 demos,
# mode=planar_cpu, model=cliport_cpu, trained twice with the same seed and data -- KEY=A and KEY=B --
# side by side, one CPU thread each, for STEPS steps on the constant learning rate of the planar
# experiment (steps=100000, stopped at STEPS). Every checkpoint is scored on 10 val episodes, the
# best on 50 test episodes; then report.md. Demos are made if DATA lacks them.
#   ./scripts/experiments/compare.sh KEY A B [OUT_DIR] [STEPS] [DATA]
#   ./scripts/experiments/compare.sh model.transport.query_rotation input features   # docs/experiments.md: query rotation
#   ./scripts/experiments/compare.sh optim.moments fp32 int8                         # docs/experiments.md: 8-bit moments
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
[ $# -ge 3 ] || { sed -n 2,9p "$0" >&2; exit 2; }
KEY=$1 A=$2 B=$3
OUT="${4:-outputs/experiment-${KEY##*.}}"
STEPS="${5:-900}"
[ "$STEPS" -ge 3 ] || { echo "STEPS must be at least 3 (a checkpoint every STEPS / 3)" >&2; exit 2; }
DATA="${6:-$OUT/data}"
TASK=put-blocks-in-bowls-seen-colors
COMMON=(task=$TASK mode=planar_cpu threads=1)
$PY scripts/demos.py task=$TASK split=train n=10 data_dir="$DATA" mode=planar_cpu workers=2
$PY scripts/demos.py task=$TASK split=val n=5 data_dir="$DATA" mode=planar_cpu

one_run() {  # VALUE: train with KEY=VALUE, score every checkpoint on val, the best on test
  local V=$1 RUN="$OUT/run-n10-$1"
  $PY scripts/train.py "${COMMON[@]}" data_dir="$DATA" model=cliport_cpu model.name="cliport_cpu-$V" \
      "$KEY=$V" n_demos=10 n_val_demos=5 steps=100000 stop_at="$STEPS" \
      save_every=$((STEPS / 3)) val_every=$((STEPS / 3)) run_dir="$RUN"
  $PY scripts/eval.py "${COMMON[@]}" split=val checkpoint=all n_episodes=10 run_dir="$RUN"
  $PY scripts/eval.py "${COMMON[@]}" split=test checkpoint=best n_episodes=50 run_dir="$RUN"
}
mkdir -p "$OUT"
side_by_side one_run run-n10- "$A" "$B"
$PY scripts/report.py "$OUT" "$OUT/run-n10-$A/results" "$OUT/run-n10-$B/results"
