#!/usr/bin/env bash
# Set up (idempotent), then run the main job on a small default and print where the results are.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
./scripts/setup.sh
OUT="${1:-outputs/quickstart}"
.venv/bin/python scripts/show_obs.py out_dir="$OUT/scene" seed=0 camera.width=320 camera.height=240
echo "[quickstart] pictures: $OUT/scene"
