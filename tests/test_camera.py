"""Camera model: J vs finite differences, G⁻¹ inverts G, zero-error model, in_view, look_at."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.camera import CameraSpec, StereoRig, look_at_rotation, rotation_about


def rig(rot_deg: float = 0.0) -> StereoRig:
    cams = []
    for name, yy in (("left", -0.2), ("right", 0.2)):
        pos = np.array([1.45, yy, 0.35])
        R = look_at_rotation(pos, pos + np.array([-1.0, 0, 0]))
        cams.append(CameraSpec(name, pos, R, 12e-3, (8.8e-3, 6.6e-3), (640, 480)))
    r = StereoRig(tuple(cams))
    return r.with_errors(({"rotation_deg": rot_deg}, {"rotation_deg": -rot_deg})) if rot_deg else r


POINTS = np.array([[0.5, 0.0, 0.35], [0.45, 0.1, 0.45], [0.6, -0.12, 0.25], [0.8, 0.05, 0.3]])


@pytest.mark.parametrize("rot", [0.0, 20.0])
def test_jacobian_matches_finite_differences(rot):
    R = rig(rot)
    for p in POINTS:
        J = R.jacobian(p)
        h = 1e-6
        Jfd = np.column_stack([(R.project(p + h * ei) - R.project(p - h * ei)) / (2 * h) for ei in np.eye(3)])
        np.testing.assert_allclose(J, Jfd, rtol=1e-6, atol=1e-3)


@pytest.mark.parametrize("rot", [0.0, 20.0])
def test_triangulation_inverts_projection(rot):
    R = rig(rot)
    for p in POINTS:
        np.testing.assert_allclose(R.triangulate(R.project(p)), p, atol=1e-9)


def test_zero_error_model_equals_true_rig():
    R = rig()
    M = R.with_errors(({}, {}))
    for c, m in zip(R.cameras, M.cameras):
        np.testing.assert_allclose(c.rotation, m.rotation)
        np.testing.assert_allclose(c.position, m.position)
        assert c.focal_length == m.focal_length and c.principal_offset == m.principal_offset
    for p in POINTS:
        np.testing.assert_allclose(R.project(p), M.project(p))


def test_pixel_scale_and_in_view():
    c = rig().cameras[0]
    assert c.fx == pytest.approx(12e-3 / (8.8e-3 / 640))
    assert c.in_view(np.array([0.5, -0.2, 0.35]))  # straight ahead
    assert not c.in_view(np.array([2.0, -0.2, 0.35]))  # behind
    assert not c.in_view(np.array([0.5, 1.0, 0.35]))  # far to the side
    np.testing.assert_allclose(c.project(np.array([0.5, -0.2, 0.35])), [c.cx, c.cy])


def test_look_at_and_rotation_about():
    R = look_at_rotation([0, 0, 0], [1, 0, 0], up=(0, 0, 1))
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-12)  # k forward
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-12)  # j down
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    Rz = rotation_about([0, 0, 1], np.pi / 2)
    np.testing.assert_allclose(Rz @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_rotated_inwards_moves_the_centre_towards_the_image_centre():
    p = np.array([0.5, 0.0, 0.35])
    y0, y20 = rig().project(p), rig(20.0).project(p)
    assert abs(y20[0] - 319.5) < abs(y0[0] - 319.5)
    assert abs(y20[2] - 319.5) < abs(y0[2] - 319.5)
