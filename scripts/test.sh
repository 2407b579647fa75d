#!/usr/bin/env bash
# The test command: set up the environment if needed, lint, then run every test.
#   scripts/test.sh [pytest args...]
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$ROOT/scripts/setup.sh"
VENV=${PAR4_VENV:-$ROOT/.venv}
cd "$ROOT"
echo "[test] ruff check"
"$VENV/bin/ruff" check --quiet .
echo "[test] pytest"
set +e
"$VENV/bin/python" -m pytest "$@"
rc=$?
set -e
# pytest exits 5 when it collected no test: that is a failure for this project.
if [[ $rc -eq 5 ]]; then echo "[test] error: no test collected"; exit 1; fi
exit $rc
