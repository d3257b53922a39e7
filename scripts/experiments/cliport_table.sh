#!/usr/bin/env bash
# CLIPort's planar table on a 2-core CPU (docs/experiments.md, "The planar table"), one command:
#   1. single-task models: for each task of SINGLE and each demo count of DEMO_COUNTS, policy.sh's
#      experiment into OUT/single/TASK (STEPS steps stopped after TRAIN_MINUTES, every checkpoint on
#      val, the best on the test split beside the random agent and the oracle);
#   2. one multi-task model over the MULTI group (default cliport-planar-seen; empty: none), N_DEMOS
#      demos per task, MULTI_STEPS steps stopped after MULTI_MINUTES (default 180), each sample's task
#      drawn uniformly (train.py task_balance=tasks); every checkpoint on N_VAL val episodes of every
#      task of the group, the best (mean val score over the group) on N_TEST test episodes of each of
#      its tasks and of each task of the UNSEEN group (default cliport-planar-unseen);
#   3. the random agent and the oracle on every task of the table;
#   4. OUT/report.md and OUT/index.html: a column per task and demo count, rows for the single-task
#      model, the multi-task model, oracle and random, CLIPort's published single- and multi-task
#      scores beside them (configs/published/cliport.yaml, marked as theirs), each row's mean over
#      the MULTI group's tasks.
# All demos go to OUT/data (shared by every stage). Re-running the same command skips what is done
# (demos, checkpoints, results) and resumes a killed stage. Run it on an idle machine.
#   ./scripts/experiments/cliport_table.sh OUT [STEPS] [N_DEMOS] [train.py overrides ...]
# Environment: SINGLE (default: the MULTI group's tasks), DEMO_COUNTS (default N_DEMOS), MULTI,
# UNSEEN, MULTI_STEPS (default 3 x STEPS), MULTI_MINUTES, MODE (planar_cpu), MODEL, and policy.sh's
# RECIPE, TRAIN_MINUTES, CHECKPOINTS, BEST_BY, N_VAL, N_TEST, SIM_ARGS.
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
[ $# -ge 1 ] || { sed -n 2,21p "$0" >&2; exit 2; }
OUT="$(realpath -m "$1")"; STEPS="${2:-3000}"; N="${3:-100}"
shift $(( $# < 3 ? $# : 3 ))
source "$HERE/common.sh"
MODE="${MODE:-planar_cpu}"
MULTI="${MULTI-cliport-planar-seen}"; UNSEEN="${UNSEEN-cliport-planar-unseen}"
N_VAL="${N_VAL:-20}"; N_TEST="${N_TEST:-50}"
export DEMO_DIR="$OUT/data" N_VAL N_TEST
DATA="$DEMO_DIR"
# the task names of a name, a group or a Hydra list ([a,b])
group() { $PY -c "import sys; from cliport6d.task import expand_tasks; print(' '.join(expand_tasks([t.strip() for t in sys.argv[1].strip('[]').split(',')])))" "$1"; }
MULTI_TASKS=""; UNSEEN_TASKS=""
if [ -n "$MULTI" ]; then MULTI_TASKS="$(group "$MULTI")"; fi
# the unseen columns are the multi-task model's: without it, none
if [ -n "$UNSEEN" ] && [ -n "$MULTI_TASKS" ]; then UNSEEN_TASKS="$(group "$UNSEEN")"; fi
SINGLE="${SINGLE-$MULTI_TASKS}"
read -r -a SIM <<< "${SIM_ARGS:-}"
split_mode_args "$@"
SIM+=("${MODE_ARGS[@]}")  # demos and evaluations in the mode the models train in

for TASK in $SINGLE; do
  for COUNT in ${DEMO_COUNTS:-$N}; do
    echo "[cliport_table] single-task $TASK, $COUNT demos"
    "$HERE/policy.sh" "$TASK" "$MODE" "$OUT/single/$TASK" "$STEPS" "$COUNT" "$@"
  done
done

FOLDERS=()
for TASK in $SINGLE; do
  for COUNT in ${DEMO_COUNTS:-$N}; do FOLDERS+=("$OUT/single/$TASK/run-n$COUNT/results"); done
done
if [ -n "$MULTI_TASKS" ]; then
  echo "[cliport_table] multi-task model over $MULTI"
  RUN="$OUT/multi/run-n$N"
  MULTI_STEPS="${MULTI_STEPS:-$(( 3 * STEPS ))}"
  EVERY=$(( MULTI_STEPS / ${CHECKPOINTS:-5} ))
  for TASK in $MULTI_TASKS; do
    $PY scripts/demos.py task="$TASK" mode="$MODE" split=train n="$N" data_dir="$DATA" workers=2 "${SIM[@]}"
    $PY scripts/demos.py task="$TASK" mode="$MODE" split=val n="$N_VAL" data_dir="$DATA" workers=2 "${SIM[@]}"
  done
  MODEL_ARGS=(); [ -n "${MODEL:-}" ] && MODEL_ARGS=(model="$MODEL")
  $PY scripts/train.py task="$MULTI" mode="$MODE" data_dir="$DATA" n_demos="$N" n_val_demos="$N_VAL" run_dir="$RUN" \
      resume=true "${MODEL_ARGS[@]}" recipe="${RECIPE:-cpu}" steps="$MULTI_STEPS" save_every="$EVERY" val_every="$EVERY" \
      train_minutes="${MULTI_MINUTES:-180}" task_balance=tasks threads=2 "$@"
  $PY scripts/eval.py task="$MULTI" mode="$MODE" split=val checkpoint=all n_episodes="$N_VAL" run_dir="$RUN" threads=2 \
      skip_done=true "${SIM[@]}"
  for GROUP in "$MULTI" ${UNSEEN:+"$UNSEEN"}; do
    $PY scripts/eval.py task="$GROUP" mode="$MODE" split=test checkpoint=best best_over="$MULTI" best_by="${BEST_BY:-score}" \
        n_episodes="$N_TEST" \
        run_dir="$RUN" threads=2 skip_done=true save_viz=true viz_episodes=1 "${SIM[@]}"
  done
  $PY scripts/curves.py "$RUN"
  FOLDERS+=("$RUN/results")
fi

# Baselines on every task of the table: policy.sh has run them for the single-task ones.
for TASK in $SINGLE; do FOLDERS+=("$OUT/single/$TASK/baselines/results"); done
# shellcheck disable=SC2086  # lists of task names
for TASK in $(printf '%s\n' $MULTI_TASKS $UNSEEN_TASKS | awk '!seen[$0]++'); do
  case " $SINGLE " in *" $TASK "*) continue ;; esac
  for AGENT in random oracle; do
    $PY scripts/eval.py task="$TASK" mode="$MODE" split=test agent=$AGENT n_episodes="$N_TEST" run_dir="$OUT/baselines" \
        skip_done=true "${SIM[@]}"
  done
done
[ -d "$OUT/baselines/results" ] && FOLDERS+=("$OUT/baselines/results")
# shellcheck disable=SC2086  # MULTI_TASKS is a list of task names
$PY scripts/report.py "$OUT" "${FOLDERS[@]}" --published configs/published/cliport.yaml ${MULTI_TASKS:+--mean-over $MULTI_TASKS}
