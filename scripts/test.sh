#!/usr/bin/env bash
# Set up (idempotent), then run the test suite. Extra arguments go to pytest, e.g.
#   ./scripts/test.sh -m "not slow"      ./scripts/test.sh -k overfit
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
./scripts/setup.sh
# The suite writes ~4 GB under the temp dir (checkpoints of the full RN50 model); say so up front
# rather than fail half-way with "No space left on device".
tmp="${TMPDIR:-/tmp}"
free_gb=$(df -Pk "$tmp" 2>/dev/null | awk 'NR==2 {print int($4 / 1048576)}') || free_gb=
if [ -n "$free_gb" ]; then
  echo "[test] $free_gb GB free under $tmp"
  if [ "$free_gb" -lt 6 ]; then
    echo "[test] warning: the suite needs ~6 GB free under $tmp; set TMPDIR to a larger disk" >&2
  fi
fi
set +e
.venv/bin/python -m pytest -p no:cacheprovider -q "$@"
rc=$?
set -e
if [ "$rc" = 5 ]; then
  echo "[test] pytest collected no tests: treating as a failure" >&2
  exit 1
fi
exit "$rc"
