#!/usr/bin/env bash
# What the `features` approximation costs in learning (README "The query-rotation experiment"):
# put-blocks-in-bowls-seen-colors, 10 demos, mode=planar_cpu, model=cliport_cpu, trained twice with
# the same seed and data -- transport.query_rotation=input (exact, CLIPort: every rotated crop
# through the query network) and =features (APPROXIMATION: the query network once, its features
# rotated) -- side by side, one CPU thread each, for STEPS steps on the constant learning rate of
# the planar experiment (steps=100000, stopped at STEPS). Every checkpoint is scored on 10 val
# episodes, the best on 50 test episodes; then report.md. Demos are made if DATA lacks them.
#   ./scripts/experiments/query_rotation.sh [OUT_DIR] [STEPS] [DATA]
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
OUT="${1:-outputs/experiment-query-rotation}"
STEPS="${2:-900}"
[ "$STEPS" -ge 3 ] || { echo "STEPS must be at least 3 (a checkpoint every STEPS / 3)" >&2; exit 2; }
DATA="${3:-$OUT/data}"
TASK=put-blocks-in-bowls-seen-colors
COMMON=(task=$TASK mode=planar_cpu threads=1)
$PY scripts/demos.py task=$TASK split=train n=10 data_dir="$DATA" mode=planar_cpu workers=2
$PY scripts/demos.py task=$TASK split=val n=5 data_dir="$DATA" mode=planar_cpu

one_run() {  # ROTATION: train, score every checkpoint on val, the best on test
  local R=$1 RUN="$OUT/run-n10-$1"
  $PY scripts/train.py "${COMMON[@]}" data_dir="$DATA" model=cliport_cpu model.name="cliport_cpu-$R" \
      model.transport.query_rotation="$R" n_demos=10 n_val_demos=5 steps=100000 stop_at="$STEPS" \
      save_every=$((STEPS / 3)) val_every=$((STEPS / 3)) run_dir="$RUN"
  $PY scripts/eval.py "${COMMON[@]}" split=val checkpoint=all n_episodes=10 run_dir="$RUN"
  $PY scripts/eval.py "${COMMON[@]}" split=test checkpoint=best n_episodes=50 run_dir="$RUN"
}
mkdir -p "$OUT"
side_by_side one_run run-n10- input features
$PY scripts/report.py "$OUT" "$OUT/run-n10-input/results" "$OUT/run-n10-features/results"
