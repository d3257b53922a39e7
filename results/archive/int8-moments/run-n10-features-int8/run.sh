#!/usr/bin/env bash
set -euo pipefail
cd /work/exp6
export PYTHONPATH=/work/exp6
PY=.venv/bin/python
OUT=/work/exp6-out/features-int8
RUN=$OUT/run-n10-features-int8
COMMON=(task=put-blocks-in-bowls-seen-colors mode=planar_cpu threads=1)
$PY scripts/train.py "${COMMON[@]}" data_dir=/work/data model=cliport_cpu model.name=cliport_cpu-features-int8 \
    model.transport.query_rotation=features optim.moments=int8 n_demos=10 n_val_demos=5 steps=100000 stop_at=900 \
    save_every=300 val_every=300 run_dir="$RUN"
$PY scripts/eval.py "${COMMON[@]}" split=val checkpoint=all n_episodes=10 run_dir="$RUN"
$PY scripts/eval.py "${COMMON[@]}" split=test checkpoint=best n_episodes=50 run_dir="$RUN"
