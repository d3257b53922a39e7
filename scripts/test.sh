#!/usr/bin/env bash
# Set up (idempotent), then run the test suite. Extra arguments go to pytest, e.g.
#   ./scripts/test.sh -m "not slow"      ./scripts/test.sh -k overfit
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
./scripts/setup.sh
set +e
.venv/bin/python -m pytest -p no:cacheprovider -q "$@"
rc=$?
set -e
if [ "$rc" = 5 ]; then
  echo "[test] pytest collected no tests: treating as a failure" >&2
  exit 1
fi
exit "$rc"
