"""stereo_servo: correspondence-free stereo visual servoing of a robot tool tip (W.-C. Chang).

The public API is re-exported flat here.
"""

from __future__ import annotations

from .camera import CameraSpec, StereoRig, look_at_rotation, rotation_about
from .errors import (
    ControllerError,
    IKError,
    ModelError,
    SceneError,
    StereoServoError,
    VisionError,
)

__version__ = "0.1.0"

__all__ = [
    "CameraSpec",
    "StereoRig",
    "look_at_rotation",
    "rotation_about",
    "StereoServoError",
    "SceneError",
    "ModelError",
    "VisionError",
    "ControllerError",
    "IKError",
]
