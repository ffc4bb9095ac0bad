#!/usr/bin/env bash
# The README's test command: set up .venv if needed, then run the whole test suite.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup.sh"
cd "$ROOT"
export STEREO_SERVO_NO_VIDEO="${STEREO_SERVO_NO_VIDEO:-1}"
# The tests run in worker processes (pytest-xdist), one per core, at most 4 (more was not
# measured): most of the suite's time is single-threaded Python, and on 2 cores two workers
# took it from 16.2-17.5 minutes to 10.2-15.8 (three runs; the host's load moves both). STEREO_SERVO_TEST_WORKERS=N sets the count (0: all in
# this process); a -n given on the command line wins. Tests of a module marked xdist_group
# share a worker (their module-scoped fixtures run once).
workers="${STEREO_SERVO_TEST_WORKERS:-$(( $(nproc) < 4 ? $(nproc) : 4 ))}"
exec "$ROOT/.venv/bin/python" -m pytest -n "$workers" --dist loadgroup "$@"
