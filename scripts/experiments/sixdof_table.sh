#!/usr/bin/env bash
# VLMbench's categories on a 2-core CPU, one model per task (docs/experiments.md, "The 6-DoF table"):
# for each task of TASKS, policy.sh's experiment into OUT/TASK (N_DEMOS demos, training of STEPS
# steps stopped after TRAIN_MINUTES, default 60; every checkpoint on val, the checkpoint with the
# best val success rate on the test split beside the random agent and the oracle), then
# OUT/report.md and OUT/index.html: a column per task, a row per agent, and each row's mean over
# the eight categories' tasks (MEAN_OVER). Re-running the same command skips what is done and resumes
# a killed stage (policy.sh). Run it on an idle machine; the tasks run one after another.
#   ./scripts/experiments/sixdof_table.sh OUT [STEPS] [N_DEMOS] [train.py overrides ...]
# Environment: TASKS (default below), MODE (sixdof_cpu), BEST_BY (success), and policy.sh's
# RECIPE, TRAIN_MINUTES, CHECKPOINTS, MODEL, N_VAL, N_TEST, SIM_ARGS.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
[ $# -ge 1 ] || { sed -n 2,11p "$0" >&2; exit 2; }
OUT="$(realpath -m "$1")"; STEPS="${2:-2800}"; N="${3:-100}"
shift $(( $# < 3 ? $# : 3 ))
# The first variant of each VLMbench category (pick, stack, shape sorter, drop pen, wipe, pour,
# drawer, door), with open-drawer beside close-drawer.
CATEGORIES="pick-cube-color-seen-colors stack-cubes-color-seen-colors place-into-shape-sorter-shape drop-pen-color
  wipe-table-color pour-water-color-seen-colors close-drawer open-door"
TASKS="${TASKS:-$CATEGORIES open-drawer}"
MEAN_OVER="${MEAN_OVER:-$CATEGORIES}"
export BEST_BY="${BEST_BY:-success}"
for TASK in $TASKS; do
  echo "[sixdof_table] $TASK"
  "$HERE/policy.sh" "$TASK" "${MODE:-sixdof_cpu}" "$OUT/$TASK" "$STEPS" "$N" "$@"
done
FOLDERS=()
for TASK in $TASKS; do FOLDERS+=("$OUT/$TASK/run-n$N/results" "$OUT/$TASK/baselines/results"); done
cd "$HERE/../.."
# shellcheck disable=SC2086  # MEAN_OVER is a list of task names
.venv/bin/python scripts/report.py "$OUT" "${FOLDERS[@]}" --mean-over $MEAN_OVER
