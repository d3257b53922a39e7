#!/usr/bin/env bash
# One learning experiment on a 2-core CPU (docs/experiments.md, "Policies trained on 2 CPU cores"): demos,
# one training run of recipe RECIPE (default cpu; configs/recipe/) for STEPS steps (stopped after
# TRAIN_MINUTES, default 60, minutes of training whatever happens, resumes included), every checkpoint
# on N_VAL (default 20) val episodes, the best on N_TEST (default 50) test episodes beside the random
# agent and the oracle, then report.md and the learning curves. Run it on an idle machine. The model
# is MODEL, by default transporter_lang_cpu for planar modes and transporter_lang_cpu_sixdof for
# 6-DoF ones; CHECKPOINTS (default 5) checkpoints are saved and validated; BEST_BY=success tests the
# checkpoint with the best val success rate instead of the best val score (eval.py best_by=).
# SIM_ARGS (e.g. "camera.width=64 camera.height=64") go to demos.py and eval.py.
# DEMO_DIR (default OUT/data) is where the demos are made and read (experiments may share one).
# Re-running the same command resumes: demos, training (resume=true) and evaluations
# (skip_done=true; a killed one from its journal) continue where they stopped.
#   ./scripts/experiments/policy.sh TASK MODE OUT [STEPS] [N_DEMOS] [train.py overrides ...]
# (mode.* overrides, e.g. mode.n_rotations=24, reach the demos and evaluations too)
#   e.g. ./scripts/experiments/policy.sh put-blocks-in-bowls-seen-colors planar_cpu OUT 4000 100
#        CHECKPOINTS=3 ./scripts/experiments/policy.sh open-drawer sixdof_cpu OUT 1500 100
#        RECIPE=cpu_b16 TRAIN_MINUTES=15 ./scripts/experiments/policy.sh put-blocks-in-bowls-seen-colors planar_cpu OUT 1300 100
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
TASK="$1"; MODE="$2"; OUT="$3"; STEPS="${4:-4000}"; N="${5:-100}"
shift $(( $# < 5 ? $# : 5 ))
case "$MODE" in sixdof*) DEFAULT_MODEL=transporter_lang_cpu_sixdof ;; *) DEFAULT_MODEL=transporter_lang_cpu ;; esac
MODEL="${MODEL:-$DEFAULT_MODEL}"
EVERY=$(( STEPS / ${CHECKPOINTS:-5} ))
N_VAL="${N_VAL:-20}"; N_TEST="${N_TEST:-50}"
read -r -a SIM <<< "${SIM_ARGS:-}"
RUN="$OUT/run-n$N"
DATA="${DEMO_DIR:-$OUT/data}"
split_mode_args "$@"
COMMON=(task="$TASK" mode="$MODE" "${MODE_ARGS[@]}")
mkdir -p "$OUT"
$PY scripts/demos.py "${COMMON[@]}" split=train n="$N" data_dir="$DATA" workers=2 "${SIM[@]}"
$PY scripts/demos.py "${COMMON[@]}" split=val n="$N_VAL" data_dir="$DATA" workers=2 "${SIM[@]}"
$PY scripts/train.py "${COMMON[@]}" data_dir="$DATA" n_demos="$N" n_val_demos="$N_VAL" run_dir="$RUN" resume=true \
    model="$MODEL" recipe="${RECIPE:-cpu}" steps="$STEPS" save_every="$EVERY" val_every="$EVERY" train_minutes="${TRAIN_MINUTES:-60}" threads=2 "${OTHER_ARGS[@]}"
EVAL=("${COMMON[@]}" split=test n_episodes="$N_TEST" skip_done=true "${SIM[@]}")
$PY scripts/eval.py "${COMMON[@]}" split=val checkpoint=all n_episodes="$N_VAL" run_dir="$RUN" threads=2 skip_done=true "${SIM[@]}"
$PY scripts/eval.py "${EVAL[@]}" checkpoint=best best_by="${BEST_BY:-score}" run_dir="$RUN" threads=2 \
    save_viz=true save_video=true viz_episodes=2
for AGENT in random oracle; do
  $PY scripts/eval.py "${EVAL[@]}" agent=$AGENT run_dir="$OUT/baselines"
done
$PY scripts/curves.py "$RUN"
$PY scripts/report.py "$OUT" "$RUN/results" "$OUT/baselines/results"
