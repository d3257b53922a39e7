#!/usr/bin/env bash
# The cliport_cpu 6-DoF learning experiment (docs/experiments.md): one model per task on pour-water-color-seen-colors and
# open-drawer, 100 demos each, at the CPU-sized config (mode=sixdof_cpu: 160 x 128 cells of
# 5.625 mm, 12 yaw and 24 roll / pitch bins, up to 8 keypoints; model=cliport_cpu). The two tasks
# train side by side, one CPU thread each, for STEPS steps at batch 1 (a step budget rather than a
# time limit, so the result does not depend on how busy the machine is); every checkpoint is scored on 5
# val episodes, the best on 50 test episodes, beside the random agent and the oracle (50 episodes)
# and the oracle rounded to the mode's labels (20; the ceiling of a model that predicts every label exactly); then
# report.md. Run it on an otherwise idle machine.
#   ./scripts/experiments/sixdof.sh [OUT_DIR] [STEPS]
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
OUT="${1:-outputs/experiment-sixdof}"
STEPS="${2:-600}"
[ "$STEPS" -ge 4 ] || { echo "STEPS must be at least 4 (a checkpoint every STEPS / 4)" >&2; exit 2; }
COMMON=(mode=sixdof_cpu threads=1)

one_task() {  # TASK: demos, train, score every checkpoint on val, the best on test, baselines
  local T=$1 RUN="$OUT/run-$1"
  $PY scripts/demos.py task="$T" split=train n=100 data_dir="$OUT/data" mode=sixdof_cpu
  $PY scripts/demos.py task="$T" split=val n=5 data_dir="$OUT/data" mode=sixdof_cpu
  $PY scripts/train.py "${COMMON[@]}" task="$T" data_dir="$OUT/data" model=cliport_cpu n_demos=100 n_val_demos=5 \
      steps="$STEPS" save_every=$((STEPS / 4)) val_every=$((STEPS / 4)) run_dir="$RUN"
  $PY scripts/eval.py "${COMMON[@]}" task="$T" split=val checkpoint=all n_episodes=5 run_dir="$RUN"
  $PY scripts/eval.py "${COMMON[@]}" task="$T" split=test checkpoint=best n_episodes=50 save_viz=true save_video=true run_dir="$RUN"
  for AGENT in random oracle; do
    $PY scripts/eval.py "${COMMON[@]}" task="$T" split=test agent=$AGENT n_episodes=50 run_dir="$OUT/baselines"
  done
  $PY scripts/eval.py "${COMMON[@]}" task="$T" split=test agent=oracle_labels n_episodes=20 run_dir="$OUT/baselines"
}
mkdir -p "$OUT"
side_by_side one_task "" pour-water-color-seen-colors open-drawer
$PY scripts/report.py "$OUT" "$OUT/run-pour-water-color-seen-colors/results" "$OUT/run-open-drawer/results" "$OUT/baselines/results"
