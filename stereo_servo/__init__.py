"""stereo_servo: correspondence-free stereo visual servoing of a robot tool tip (W.-C. Chang).

The public API is flat: ``import stereo_servo as ss; ss.run_episode(ss.load_scene("circle"))``.
Names are imported on first use, so ``import stereo_servo.controllers.chang.controller`` (numpy only) does not
pull in MuJoCo, Pinocchio or OpenCV.
"""

from __future__ import annotations

import importlib
from typing import Any

from . import _gl  # noqa: F401  (MUJOCO_GL=egl unless the user chose, before mujoco loads)
from .errors import (
    ControllerError,
    IKError,
    CalibrationError,
    ModelError,
    SceneError,
    StereoServoError,
    VisionError,
)

def _installed_version() -> str:
    """The installed distribution's version (pyproject.toml's, one source of truth)."""
    from importlib import metadata

    try:
        return metadata.version("stereo_servo")
    except metadata.PackageNotFoundError:  # a source tree on sys.path, not installed
        return "0+unknown"


__version__ = _installed_version()

_LAZY = {
    # camera model and curves
    "CameraSpec": "camera", "StereoRig": "camera", "look_at_rotation": "camera", "rotation_about": "camera",
    "Contour": "contour", "Line": "contour", "Circle": "contour", "Ellipse": "contour", "Helix": "contour",
    "Spline": "contour", "Polyline": "polyline", "NearestPoint": "polyline",
    # controller and kinematic plant
    "ControllerConfig": "controllers.chang.config", "StereoServoController": "controllers.chang.controller",
    "ControlStep": "controllers.chang.controller", "ChangPaperController": "controllers.chang.paper",
    "Status": "status", "simulate": "plant", "image_contours": "plant",
    # scenes, world, rendering, vision
    "Scene": "scene", "load_scene": "scene", "list_scenes": "scene",
    "World": "world", "build_world": "world", "export_xml": "world", "StereoRenderer": "render",
    "VisionConfig": "vision", "segment_tip": "vision", "extract_contour": "vision", "capture_contours": "vision",
    "TipTracker": "vision",
    # arm
    "load_pinocchio_arm": "robot", "DifferentialIK": "ik", "solve_tip_ik": "ik",
    # episodes
    "run_episode": "episode", "EpisodeResult": "episode", "EPISODE_STATUSES": "episode",
    "episode_metrics": "metrics", "paper_figure": "figures", "read_video": "records",
    # an episode's stages, and the loop that runs them
    "build_stages": "stages", "Stages": "stages", "run": "episode", "StepLoop": "loop",
    # watching and driving (the viewer extra: rerun-sdk, gymnasium)
    "view_episode": "viewer", "RerunRecording": "rerun_recording", "StereoServoEnv": "gym_env",
    "ControllerPolicy": "policies", "ChangPolicy": "policies",
    # calibration: a camera model from a board on the arm
    "calibrate": "calibration", "CalibrationOptions": "calibration", "Calibration": "calibration",
    "Board": "calibration", "write_model": "calibration", "read_model": "camera_model",
    # sweeps on Dask
    "sweep": "sweeps", "SweepSpec": "sweeps", "load_sweep_spec": "sweeps", "plot_sweep": "sweep_figures",
}

__all__ = sorted(
    [*_LAZY, "StereoServoError", "SceneError", "ModelError", "VisionError", "ControllerError", "IKError", "CalibrationError"]
)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'stereo_servo' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
