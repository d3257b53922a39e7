#!/usr/bin/env bash
# The fit check (README and docs/experiments.md, "Fit check"): can the learning chain succeed at
# all? For each task, train the CPU model (transporter_lang_cpu; transporter_lang_cpu_sixdof in
# 6-DoF) on 10 demos and evaluate the last checkpoint on THOSE SAME 10 training seeds (eval
# demo_seeds=: the seeds the demo files were made from), then diagnose it on the demo files
# (per-keypoint label errors and which keypoint's execution fails). Run it on an idle machine.
# TASKS (default: the three above) picks the tasks: any planar task trains in planar_cpu, any other
# (a 6-DoF task) in sixdof_cpu.
# Arguments after the third go to train.py.
#   ./scripts/experiments/fit_check.sh [OUT] [PLANAR_STEPS] [SIXDOF_STEPS] [train.py overrides ...]
#   e.g. TASKS="open-drawer pour-water-color-seen-colors" ./scripts/experiments/fit_check.sh OUT 600 1000 train_minutes=40
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
OUT="${1:-outputs/fit-check}"
PLANAR_STEPS="${2:-600}"
SIXDOF_STEPS="${3:-600}"
shift $(( $# < 3 ? $# : 3 ))
mkdir -p "$OUT"

fit() {  # TASK MODE MODEL STEPS [train.py overrides ...]
  local task=$1 mode=$2 model=$3 steps=$4 run="$OUT/$1"
  shift 4
  $PY scripts/demos.py task="$task" split=train n=10 data_dir="$OUT/data" mode="$mode" workers=2
  $PY scripts/demos.py task="$task" split=val n=5 data_dir="$OUT/data" mode="$mode" workers=2
  $PY scripts/train.py task="$task" mode="$mode" model="$model" data_dir="$OUT/data" n_demos=10 n_val_demos=5 \
      recipe=cpu steps="$steps" save_every="$steps" \
      val_every=$(( steps / 2 )) threads=2 run_dir="$run" "$@"
  $PY scripts/eval.py task="$task" mode="$mode" split=train demo_seeds="$OUT/data" checkpoint=last n_episodes=10 \
      run_dir="$run" threads=2
  $PY scripts/diagnose.py task="$task" checkpoint="$run/checkpoints/last.pt" data_dir="$OUT/data" split=train n_demos=10 \
      out_dir="$run/diagnose" threads=2
}
for TASK in ${TASKS:-put-blocks-in-bowls-seen-colors open-drawer pour-water-color-seen-colors}; do
  case "$TASK" in
    put-blocks-in-bowls-* | stack-block-pyramid-* | towers-of-hanoi-* | packing-* | assembling-kits-* | separating-piles-* | align-rope)
      fit "$TASK" planar_cpu transporter_lang_cpu "$PLANAR_STEPS" "$@" ;;
    *) fit "$TASK" sixdof_cpu transporter_lang_cpu_sixdof "$SIXDOF_STEPS" "$@" ;;  # the 6-DoF tasks (task=vlmbench)
  esac
done
$PY scripts/report.py "$OUT" "$OUT"/*/results --split train
