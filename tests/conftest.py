"""Shared fixtures. MUJOCO_GL must be set before anything imports mujoco."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("STEREO_SERVO_NO_VIDEO", "")

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Property-based tests (hypothesis): few examples each, so all of them together take seconds;
# under CI (CI=true) derandomized, so a run is reproducible. HYPOTHESIS_PROFILE=thorough for
# a longer search by hand.
_HYP = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True)
settings.register_profile("dev", max_examples=40, **_HYP)
settings.register_profile("ci", max_examples=40, derandomize=True, database=None, **_HYP)
settings.register_profile("thorough", max_examples=2000, **_HYP)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev"))

from stereo_servo.robot import SCENES_DIR

SCENE_FILES = sorted(SCENES_DIR.glob("*.toml"))


@pytest.fixture(scope="session")
def scene_files() -> list[Path]:
    return SCENE_FILES


def tip_poses_across_view(scene, world):
    """Move the arm (teleport) so the tip visits a 2×3×2 grid of points spread over the
    shipped scenes' workspace, in both cameras' views; yields after each pose is set."""
    import numpy as np

    from stereo_servo.ik import solve_tip_ik
    from stereo_servo.robot import load_pinocchio_arm

    arm = load_pinocchio_arm(robot=scene.robot)
    q = scene.initial_q
    for x in (0.45, 0.55):
        for y in (-0.08, 0.0, 0.08):
            for z in (0.30, 0.45):
                q = solve_tip_ik(arm, np.array([x, y, z]), tool_axis=scene.tool_axis, q0=q)
                world.set_q(q)
                yield


def verged(name: str, deg: float, **controller):
    """The shipped ``*_rotated`` scene with both true cameras verged ``deg`` inwards (G_q still
    parallel, so the model's error is ``deg`` per camera) instead of 20°, for 40 s; ``controller``:
    keys of its ``[controller]`` table to set."""
    from stereo_servo.scene import _read_toml, load_scene, scene_from_dict

    path = load_scene(name).path
    raw = _read_toml(path)
    for cam, sign in zip(raw["rig"]["camera"], (1.0, -1.0)):
        cam["rotate_deg"] = [0.0, sign * deg, 0.0]
    raw["model_error"] = {"left": {"rotation_deg": -deg, "rotation_axis": [0.0, 1.0, 0.0]},
                          "right": {"rotation_deg": deg, "rotation_axis": [0.0, 1.0, 0.0]}}
    raw["episode"] = {**raw.get("episode", {}), "duration_s": 40.0}
    raw["controller"] = {**raw.get("controller", {}), **controller}
    return scene_from_dict(raw, str(path))

