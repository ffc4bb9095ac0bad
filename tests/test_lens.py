"""Lens distortion (OpenCV's model) on the true cameras: the camera model, the fold check, the
remapped renders (full frames and ROI windows alike), and G_q with and without the lens."""

from __future__ import annotations

import numpy as np
import pytest

import stereo_servo as ss
from stereo_servo.camera import StereoRig
from stereo_servo.cli import main
from stereo_servo.errors import SceneError
from stereo_servo.lens import Lens, distort_normalized, fold_reason, undistort_normalized

BARREL = [-0.2, 0.03, 0.001, -0.0015, 0.0]


def _lensed(name="circle", d=BARREL, **extra):
    return ss.load_scene(name, {"rig.camera.left.distortion": d, "rig.camera.right.distortion": [d[0], 0, 0, 0, 0],
                                **extra})


def test_undistort_inverts_distort_over_the_frame():
    cam = _lensed().rig.cameras[0]
    W, H = cam.resolution
    u, v = np.meshgrid(np.linspace(-0.5, W - 0.5, 41), np.linspace(-0.5, H - 0.5, 31))
    px = np.stack([u.ravel(), v.ravel()], axis=1)
    back = cam.project_pinhole_pixel(cam.undistort(px))
    assert np.max(np.abs(back - px)) < 1e-8
    x, y = undistort_normalized(*distort_normalized(np.array([0.3, -0.2]), np.array([0.1, 0.25]), BARREL), BARREL)
    np.testing.assert_allclose([x, y], [[0.3, -0.2], [0.1, 0.25]], atol=1e-12)


def test_projection_jacobian_with_a_lens_matches_finite_differences():
    scene = _lensed()
    cam = scene.rig.cameras[0]
    rng = np.random.default_rng(4)
    for p in scene.contour.dense(0.02)[::3] + rng.normal(0, 0.01, (1, 3)):
        J = cam.jacobian(p)
        h = 1e-6
        fd = np.column_stack([(cam.project(p + h * e) - cam.project(p - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-3)
    assert not np.allclose(J, cam.pinhole.jacobian(p), rtol=1e-3)  # the lens is in it


def test_triangulation_through_the_lens_recovers_the_point():
    rig = _lensed().rig
    for p in _lensed().contour.dense(0.05):
        np.testing.assert_allclose(rig.triangulate(rig.project(p)), p, atol=1e-9)
    assert isinstance(StereoRig(tuple(c.pinhole for c in rig.cameras)).cameras[0].distortion, tuple)


def test_a_folding_lens_is_refused_naming_the_camera_and_the_key(capsys, tmp_path):
    with pytest.raises(SceneError) as info:
        ss.load_scene("circle", {"rig.camera.left.distortion": [-1.5, 0, 0, 0, 0]})
    msg = str(info.value)
    assert "rig.camera[0].distortion" in msg and "camera 'left'" in msg and "fold" in msg
    rc = main(["run", "circle", "-o", str(tmp_path), "--set", "rig.camera.right.distortion=[0.0,-8.0,0,0,0]"])
    err = capsys.readouterr().err
    assert rc == 2 and "rig.camera[1].distortion" in err and "camera 'right'" in err
    assert not (tmp_path / "metrics.json").exists()
    cam = ss.load_scene("circle").rig.cameras[0]
    assert fold_reason((-0.2, 0, 0, 0, 0), cam.K, cam.resolution) is None  # the shipped lens is fine
    assert fold_reason((0.0, 0.0, 0.0, 0.0, 0.0), cam.K, cam.resolution) is None
    assert fold_reason((0.0, 0.0, 0.4, 0.0, 0.0), cam.K, cam.resolution) is not None  # a tangential fold


def test_distortion_must_be_five_numbers():
    with pytest.raises(SceneError, match=r"rig.camera\[0\].distortion.*5 numbers"):
        ss.load_scene("circle", {"rig.camera.left.distortion": [-0.2, 0.0]})


def test_overrides_reach_a_camera_by_name_and_say_which_names_exist():
    scene = ss.load_scene("circle", {"rig.camera.right.distortion": [0.05, 0, 0, 0, 0]})
    assert scene.rig.cameras[1].distortion[0] == 0.05 and scene.rig.cameras[0].distortion[0] == 0.0
    with pytest.raises(SceneError, match="no entry named 'centre'; allowed: left, right"):
        ss.load_scene("circle", {"rig.camera.centre.distortion": [0.05, 0, 0, 0, 0]})


def test_the_model_rig_keeps_the_lens_unless_it_is_a_pinhole():
    assert _lensed().model_rig.cameras[0].distortion == tuple(BARREL)
    pin = _lensed(**{"model_error.left.pinhole": True})
    assert pin.model_rig.cameras[0].distortion == (0.0,) * 5 and pin.rig.cameras[0].distortion == tuple(BARREL)


def test_source_windows_cover_the_distorted_window_and_come_in_few_sizes():
    cam = _lensed().rig.cameras[0]
    lens = Lens.of(cam)
    x0, y0, w, h = lens.source()
    assert x0 < 0 and y0 < 0 and w > cam.resolution[0] and h > cam.resolution[1]  # barrel: beyond the frame
    sizes = set()
    for cx in range(64, 1216, 97):
        for cy in range(64, 896, 83):
            win = (cx - 64, cy - 64, 128, 128)
            sx, sy, sw, sh = lens.source(win)
            mx, my = lens._maps(win)
            assert sx <= mx.min() - 2 and sy <= my.min() - 2 and sx + sw >= mx.max() + 3 and sy + sh >= my.max() + 3
            sizes.add((sw, sh))
    assert len(sizes) <= 6, sizes


@pytest.mark.parametrize("controller_knows_the_lens", [True, False])
def test_the_plant_follows_the_circle_through_the_lens(controller_knows_the_lens):
    from stereo_servo.plant import simulate_scene

    scene = _lensed(d=[-0.2, 0, 0, 0, 0], **{"model_error.left.pinhole": not controller_knows_the_lens,
                                            "model_error.right.pinhole": not controller_knows_the_lens})
    run = simulate_scene(scene)
    i = run.contact_index()
    assert run.final_status.value == "completed" and run.coverage() >= 0.99
    p95 = np.percentile(run.distance[i:], 95) * 1e3
    assert p95 <= (0.05 if controller_knows_the_lens else 0.1), p95  # measured 0.022 and 0.050 mm


@pytest.mark.slow
def test_a_lens_window_is_the_full_frames_pixels():
    """As a pinhole window (tests/test_roi.py): the full frame's crop, within one grey level on a
    few pixels (the moved frustum's float rounding in the source render)."""
    from stereo_servo.render import StereoRenderer, window_around
    from stereo_servo.world import build_world

    scene = _lensed()
    world = build_world(scene)
    with StereoRenderer(world) as r:
        full = r.render()
        rng = np.random.default_rng(1)
        for i, cam in enumerate(scene.rig.cameras):
            for centre in [cam.project(world.tip_position), *rng.uniform([0, 0], scene.resolution, (3, 2))]:
                x0, y0, w, h = win = window_around(centre, 128, scene.resolution)
                diff = np.abs(r.render_camera(cam.name, win).astype(int) - full[i][y0:y0 + h, x0:x0 + w])
                assert diff.max() <= 1 and diff.mean() < 0.01, (cam.name, win, diff.max(), diff.mean())


@pytest.mark.slow
@pytest.mark.parametrize("k1", [-0.2, 0.1])
def test_the_tip_measured_through_the_lens_lies_on_its_analytic_projection(k1):
    """Every shipped scene, both cameras: the tip centre in the remapped render against the
    distorted projection of the true tip. The goal is 0.05 px; measured (bicubic remap): median
    0.035 px, max 0.080 (k1 = -0.2) and 0.028 / 0.075 (k1 = +0.1), where the pinhole render
    itself has 0.025 / 0.057 px. Not the sphere's perspective: its image's centre lies ρ b²/f²
    outward of the centre's projection (0.01-0.05 px here), and subtracting that made the
    pinhole's worst case 0.061 px, so the residual is the render's shading and sampling of the
    ball. The bound defends the measured maximum."""
    from stereo_servo.render import StereoRenderer
    from stereo_servo.tip import TipTracker
    from stereo_servo.world import build_world

    worst = 0.0
    for name, _ in ss.list_scenes():
        scene = ss.load_scene(name, {"rig.camera.left.distortion": [k1, 0, 0, 0, 0],
                                     "rig.camera.right.distortion": [k1, 0.01, 0.0005, -0.0005, 0]})
        world = build_world(scene)
        with StereoRenderer(world) as r:
            for cam, img in zip(scene.rig.cameras, r.render()):
                obs = TipTracker(camera=cam.name).update(img)
                assert obs.visible, (name, cam.name)
                worst = max(worst, float(np.linalg.norm(obs.center_px - cam.project(world.tip_position))))
    assert worst <= 0.1, worst


@pytest.mark.slow
@pytest.mark.parametrize("pinhole, p95_mm", [(True, 0.65), (False, 0.5)])
def test_the_shipped_distorted_circle_follows_rendered(pinhole, p95_mm):
    """``circle_distorted`` (k1 = -0.2 on both cameras), rendered: with its pinhole G_q it
    completes at p95 0.55 mm (measured); a G_q that knows the lens brings it to 0.37 mm."""
    from stereo_servo import run_episode

    r = run_episode("circle_distorted", overrides=[f"model_error.left.pinhole={str(pinhole).lower()}",
                                                   f"model_error.right.pinhole={str(pinhole).lower()}"], video=False)
    m = r.metrics
    assert m["status"] == "completed" and m["false_completion"] is False, (m["status"], m.get("error"))
    assert m["following_error_mm"]["p95"] <= p95_mm, m["following_error_mm"]
    assert m["coverage"] >= 0.99 and m["mean_speed_mm_s"] >= 15.0
