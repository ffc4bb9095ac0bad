"""Shared fixtures. MUJOCO_GL must be set before anything imports mujoco."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("STEREO_SERVO_NO_VIDEO", "")

from pathlib import Path

import pytest

from stereo_servo.robot import SCENES_DIR

SCENE_FILES = sorted(SCENES_DIR.glob("*.toml"))


@pytest.fixture(scope="session")
def scene_files() -> list[Path]:
    return SCENE_FILES
