"""The flat public API resolves, and the pure modules stay free of MuJoCo and OpenCV."""

from __future__ import annotations

import subprocess
import sys

import pytest

import stereo_servo


def test_every_public_name_resolves():
    for name in stereo_servo.__all__:
        assert getattr(stereo_servo, name) is not None, name


@pytest.mark.slow
def test_controller_camera_contour_polyline_import_numpy_only():
    code = (
        "import sys; import stereo_servo.controllers.chang.controller, stereo_servo.camera, stereo_servo.contour, "
        "stereo_servo.polyline, stereo_servo.plant; "
        "bad = [m for m in ('mujoco', 'cv2', 'pinocchio') if m in sys.modules]; print(bad); sys.exit(bool(bad))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
