#!/usr/bin/env bash
# One learning experiment on a 2-core CPU (docs/experiments.md, "Policies trained on 2 CPU cores"): demos,
# one training run of recipe RECIPE (default cpu; configs/recipe/) for STEPS steps (stopped after
# TRAIN_MINUTES, default 60, minutes of training whatever happens, resumes included), every checkpoint
# on 20 val episodes, the best on 50 test episodes beside the random agent and the oracle, then
# report.md and the learning curves. Run it on an idle machine. The model is MODEL, by default
# transporter_lang_cpu for planar modes and transporter_lang_cpu_sixdof for 6-DoF ones;
# CHECKPOINTS (default 5) checkpoints are saved and validated; BEST_BY=success tests the checkpoint
# with the best val success rate instead of the best val score (eval.py best_by=).
#   ./scripts/experiments/policy.sh TASK MODE OUT [STEPS] [N_DEMOS] [train.py overrides ...]
#   e.g. ./scripts/experiments/policy.sh put-blocks-in-bowls-seen-colors planar_cpu OUT 4000 100
#        CHECKPOINTS=3 ./scripts/experiments/policy.sh open-drawer sixdof_cpu OUT 1500 100
#        RECIPE=cpu_b16 TRAIN_MINUTES=15 ./scripts/experiments/policy.sh put-blocks-in-bowls-seen-colors planar_cpu OUT 1300 100
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
TASK="$1"; MODE="$2"; OUT="$3"; STEPS="${4:-4000}"; N="${5:-100}"
shift $(( $# < 5 ? $# : 5 ))
case "$MODE" in sixdof*) DEFAULT_MODEL=transporter_lang_cpu_sixdof ;; *) DEFAULT_MODEL=transporter_lang_cpu ;; esac
MODEL="${MODEL:-$DEFAULT_MODEL}"
EVERY=$(( STEPS / ${CHECKPOINTS:-5} ))
RUN="$OUT/run-n$N"
COMMON=(task="$TASK" mode="$MODE")
mkdir -p "$OUT"
$PY scripts/demos.py "${COMMON[@]}" split=train n="$N" data_dir="$OUT/data" workers=2
$PY scripts/demos.py "${COMMON[@]}" split=val n=20 data_dir="$OUT/data" workers=2
$PY scripts/train.py "${COMMON[@]}" data_dir="$OUT/data" n_demos="$N" n_val_demos=20 run_dir="$RUN" \
    model="$MODEL" recipe="${RECIPE:-cpu}" steps="$STEPS" save_every="$EVERY" val_every="$EVERY" train_minutes="${TRAIN_MINUTES:-60}" threads=2 "$@"
$PY scripts/eval.py "${COMMON[@]}" split=val checkpoint=all n_episodes=20 run_dir="$RUN" threads=2
$PY scripts/eval.py "${COMMON[@]}" split=test checkpoint=best best_by="${BEST_BY:-score}" n_episodes=50 run_dir="$RUN" threads=2 \
    save_viz=true save_video=true viz_episodes=2
for AGENT in random oracle; do
  $PY scripts/eval.py "${COMMON[@]}" split=test agent=$AGENT n_episodes=50 run_dir="$OUT/baselines"
done
$PY scripts/curves.py "$RUN"
$PY scripts/report.py "$OUT" "$RUN/results" "$OUT/baselines/results"
