#!/usr/bin/env bash
# The README's main command: set up .venv if needed, then run the default episode
# (the circle scene) and write its video, figure, metrics and log into runs/circle/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup.sh"
cd "$ROOT"
exec "$ROOT/.venv/bin/stereo-servo" run "${@:-circle}"
