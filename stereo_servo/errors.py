"""Typed errors, all rooted at :class:`StereoServoError`.

Messages say what was wrong, where (file, key, camera) and what is allowed, so a user can fix
the input without reading a traceback from deep inside MuJoCo or OpenCV.
"""

from __future__ import annotations

__all__ = [
    "StereoServoError",
    "SceneError",
    "ModelError",
    "VisionError",
    "ControllerError",
    "IKError",
    "OutputError",
    "PhysicsError",
    "MissingExtraError",
    "CalibrationError",
]


class StereoServoError(Exception):
    """Base class of every error this package raises on purpose."""


class SceneError(StereoServoError):
    """A scene file is malformed: unknown key, wrong type, bad value, unreachable contour.

    Attributes:
        path: the scene file (or ``"<overrides>"`` for ``--set`` values).
        key: the dotted key that is wrong, e.g. ``"contour.kind"`` (``None`` if file-level).
    """

    def __init__(self, path: str, key: str | None, message: str) -> None:
        self.path = str(path)
        self.key = key
        where = f"{self.path}: {key}" if key else self.path
        super().__init__(f"{where}: {message}")


class ModelError(StereoServoError):
    """A geometric model cannot be evaluated: degenerate camera, point behind a camera,
    singular Jacobian or triangulation."""


class VisionError(StereoServoError):
    """An image cannot be segmented as required (wrong shape or dtype, no contour at t = 0)."""


class ControllerError(StereoServoError):
    """Invalid controller parameters or inputs (ε, v_max, k ≤ 0, empty contour, singular J_q)."""


class IKError(StereoServoError):
    """Differential IK could not produce a joint velocity that respects the limits."""


class OutputError(StereoServoError):
    """The output directory cannot be created or written (checked before an episode starts)."""


class MissingExtraError(StereoServoError):
    """An optional dependency group (a pip extra) is not installed; the message says what to
    install."""


class PhysicsError(StereoServoError):
    """The physics became invalid during an episode (MuJoCo raised a warning: an unstable
    simulation, contact buffers overflowed, bad values); the episode ends ``error``."""


class CalibrationError(StereoServoError):
    """A calibration could not give a trustworthy camera model (too few boards seen, a
    degenerate pose set, a solve that did not converge); nothing is written."""
