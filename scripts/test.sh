#!/usr/bin/env bash
# The README's test command: set up .venv if needed, then run the whole test suite.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup.sh"
cd "$ROOT"
export STEREO_SERVO_NO_VIDEO="${STEREO_SERVO_NO_VIDEO:-1}"
exec "$ROOT/.venv/bin/python" -m pytest "$@"
