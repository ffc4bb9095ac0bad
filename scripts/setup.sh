#!/usr/bin/env bash
# Create .venv and install stereo_servo (editable, with the test, docs, sweep and viewer extras) into it.
# Safe to run again: reinstalls only when pyproject.toml changed. Sourced by demo.sh/test.sh.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PYTHON:-python3}"
if [ ! -x "$ROOT/.venv/bin/python" ]; then
  "$PY" -m venv "$ROOT/.venv"
fi
STAMP="$ROOT/.venv/.stereo_servo_installed"
if [ ! -f "$STAMP" ] || [ "$ROOT/pyproject.toml" -nt "$STAMP" ]; then
  "$ROOT/.venv/bin/python" -m pip install --quiet --upgrade pip
  "$ROOT/.venv/bin/python" -m pip install --quiet -e "$ROOT[test,docs,sweep,viewer]"
  touch "$STAMP"
fi
# Headless EGL rendering needs Mesa's EGL and DRI (llvmpipe) drivers, Debian packages.
if ! ldconfig -p 2>/dev/null | grep -q "libEGL.so.1" || ! ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libgl1-mesa-dri >/dev/null
  else
    echo "warning: install libegl1 and libgl1-mesa-dri (Debian) for headless rendering" >&2
  fi
fi
# The viewer's test opens MuJoCo's window on a virtual X display: Debian's xvfb (Mesa's GLX is
# libglx-mesa0, which libgl1-mesa-dri brings).
if ! command -v Xvfb >/dev/null; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq xvfb >/dev/null
  else
    echo "warning: install xvfb (Debian) for the viewer's windowed test" >&2
  fi
fi
export MUJOCO_GL="${MUJOCO_GL:-egl}"
