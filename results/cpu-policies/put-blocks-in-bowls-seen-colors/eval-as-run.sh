#!/bin/bash
# The put-blocks-in-bowls experiment's evaluation half (policy.sh after training), as run.
set -euo pipefail
cd /work/main
PY=.venv/bin/python
OUT=/work/exp/pb100; RUN=$OUT/run-n100
COMMON=(task=put-blocks-in-bowls-seen-colors mode=planar_cpu)
$PY scripts/eval.py "${COMMON[@]}" split=val checkpoint=all n_episodes=20 run_dir="$RUN" threads=1
$PY scripts/eval.py "${COMMON[@]}" split=test checkpoint=best n_episodes=50 run_dir="$RUN" threads=1 save_viz=true save_video=true viz_episodes=2
for AGENT in random oracle; do
  $PY scripts/eval.py "${COMMON[@]}" split=test agent=$AGENT n_episodes=50 run_dir="$OUT/baselines" threads=1
done
# the 10-demo run (the fit check's put-blocks run): best of its val-scored checkpoints on the same 50 test seeds
$PY scripts/eval.py "${COMMON[@]}" split=test checkpoint=best n_episodes=50 run_dir=/work/exp/fit-pb threads=1
$PY scripts/curves.py "$RUN" /work/exp/fit-pb
$PY scripts/report.py "$OUT" "$RUN/results" "$OUT/baselines/results" /work/exp/fit-pb/results
