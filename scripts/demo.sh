#!/usr/bin/env bash
# The main job: set up the environment if needed, then run the closed-loop demo on the nominal
# scenario (recorded to a bag, with a report).   scripts/demo.sh [par4 demo options...]
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$ROOT/scripts/setup.sh"
cd "$ROOT"
exec "${PAR4_VENV:-$ROOT/.venv}/bin/par4" demo "$@"
