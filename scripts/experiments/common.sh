# Sourced by the experiment scripts: strict mode, the repository root as working directory, the
# set-up, $PY, and side_by_side.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
./scripts/setup.sh
PY=.venv/bin/python

# side_by_side FN PREFIX A B: run `FN A` and `FN B` at once, logged to $OUT/PREFIX{A,B}.log; when
# both have finished, exit 1 if either failed.
side_by_side() {
  local fn=$1 prefix=$2 a=$3 b=$4 pa pb rc=0
  "$fn" "$a" > "$OUT/$prefix$a.log" 2>&1 &
  pa=$!
  "$fn" "$b" > "$OUT/$prefix$b.log" 2>&1 &
  pb=$!
  wait "$pa" || rc=1
  wait "$pb" || rc=1
  [ "$rc" = 0 ] || { echo "a run failed: see $OUT/$prefix$a.log and $OUT/$prefix$b.log" >&2; exit 1; }
}

# split_mode_args ARGS...: MODE_ARGS, the mode.* overrides among ARGS, and OTHER_ARGS, the rest. The
# mode's overrides go to demos, training and every evaluation alike: a checkpoint refuses an
# evaluation in another mode than it was trained in (n_rotations, the grid).
split_mode_args() {
  MODE_ARGS=(); OTHER_ARGS=()
  local a
  for a in "$@"; do
    case "$a" in mode.*|+mode.*|++mode.*) MODE_ARGS+=("$a") ;; *) OTHER_ARGS+=("$a") ;; esac
  done
}
