"""Headless rendering: choose EGL unless the user picked a GL backend.

MuJoCo reads ``MUJOCO_GL`` when it is first imported, so every module of this package that
imports mujoco imports this one first.
"""

from __future__ import annotations

import os
import sys

if "mujoco" not in sys.modules:
    os.environ.setdefault("MUJOCO_GL", "egl")
