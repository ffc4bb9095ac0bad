"""A set-point chosen in one image (controller.target_camera / target_px): the tip goes to the
contour point whose image in that camera is nearest the pixel, on the true branch (not the
ghost), within 0.5 mm with the exact and the 20°-rotated model, then holds or follows."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stereo_servo.controllers.chang.law import model_left_inverse
from stereo_servo.episode import controller_config
from stereo_servo.errors import SceneError
from stereo_servo.metrics import target_error_mm, true_target_point
from stereo_servo.plant import simulate
from stereo_servo.robot import load_pinocchio_arm
from stereo_servo.scene import load_scene
from stereo_servo.status import Status


def target_scene(name: str, cam: int, frac: float, after: str = "hold", offset=(3.0, -2.0), extra=()):
    """The scene with a target pixel near the true image of the contour point at ``frac`` of
    its length in camera ``cam`` (offset a few pixels off the curve)."""
    base = load_scene(name)
    px = base.rig.cameras[cam].project(base.contour.point(frac * base.contour.length)) + np.asarray(offset)
    cam_name = base.rig.cameras[cam].name
    sc = load_scene(name, [f"controller.target_camera={cam_name}", f"controller.target_px=[{px[0]:.3f}, {px[1]:.3f}]",
                           f"controller.after_target={after}", *extra])
    return sc, px


def run_target(sc, cam: int, px, r0=None, duration_s: float = 12.0):
    r0 = load_pinocchio_arm(robot=sc.robot).tip_position(sc.initial_q) if r0 is None else np.asarray(r0)
    run = simulate(sc.rig, sc.model_rig, sc.contour, r0, config=controller_config(sc), duration_s=duration_s)
    target = true_target_point(sc.contour, sc.rig.cameras[cam], px)
    return run, target_error_mm(target, run.r, run.status == "approaching"), target


@pytest.mark.parametrize("name", ["circle", "circle_rotated", "line_rotated", "helix_rotated"])
@pytest.mark.parametrize("cam", [0, 1])
@pytest.mark.parametrize("frac", [0.1, 0.4, 0.7])
def test_target_is_reached_within_half_a_millimetre(name, cam, frac):
    sc, px = target_scene(name, cam, frac)
    run, err, _ = run_target(sc, cam, px)
    assert run.final_status is Status.REACHED
    assert err is not None and err <= 0.5, f"{name} cam {cam} at {frac}: {err:.3f} mm"
    assert np.all(run.u[-1] == 0)  # held: u = 0 once reached


@pytest.mark.parametrize("dr", [(0.03, 0.0, 0.0), (-0.02, 0.03, 0.02), (0.0, -0.03, -0.03)])
def test_from_several_starts(dr):
    sc, px = target_scene("circle_rotated", 0, 0.25)
    r0 = load_pinocchio_arm().tip_position(sc.initial_q) + np.asarray(dr)
    run, err, _ = run_target(sc, 0, px, r0=r0)
    assert run.final_status is Status.REACHED and err <= 0.5


def test_the_ghost_crossing_is_not_taken():
    """Start the tip at the ghost: the point where the target's viewing ray meets the other
    crossing of its epipolar line with the other image's contour. Both images already show the
    tip on the contours there (e = 0 under eq. 4's nearest points); the controller still goes
    to the true target."""
    sc, px = target_scene("circle", 0, 0.3, offset=(0.0, 0.0))
    ctrl_cfg = controller_config(sc)
    from stereo_servo.plant import image_contours

    contours = image_contours(sc.rig, sc.contour.dense(5e-4), True)
    p1 = contours[0].nearest(px).point
    # the two crossings of p1's epipolar line with image 2's contour, under the (exact) model
    from stereo_servo.pairing import EpipolarCoordinate

    ec = EpipolarCoordinate(sc.model_rig, contours)
    theta = float(ec.theta(0, contours[0].nearest(px).s))
    roots = [r for r, _ in ec.roots(1, theta, 0.0, contours[1].length)]
    assert len(roots) == 2
    target = true_target_point(sc.contour, sc.rig.cameras[0], px)
    pts = [model_left_inverse(sc.model_rig, np.concatenate([p1, contours[1].point_at(r)])) for r in roots]
    ghost = max(pts, key=lambda p: np.linalg.norm(p - target))
    assert np.linalg.norm(ghost - target) > 0.02  # a real ghost, centimetres away
    run = simulate(sc.rig, sc.model_rig, sc.contour, ghost + [0.0, 0.0, 0.002], config=ctrl_cfg, duration_s=12,
                   contours=contours)
    err = target_error_mm(target, run.r, run.status == "approaching")
    assert run.final_status is Status.REACHED and err <= 0.5


def test_follow_after_the_target_completes_an_open_contour_from_its_middle():
    sc, px = target_scene("helix_rotated", 0, 0.4, after="follow")
    run, err, _ = run_target(sc, 0, px, duration_s=60)
    assert err <= 0.5
    assert run.final_status is Status.COMPLETED
    assert run.coverage() > 0.95
    # first pass, from the target to the nearer end (s = 0 here), on the contour; the way back
    # to the other frontier crosses the visited part off the contour (open_approach "nearest")
    k0 = int(np.flatnonzero(run.status != "approaching")[0])
    k1 = k0 + int(np.argmin(run.s_contour[k0:]))
    assert run.s_contour[k1] < 2e-3 and k1 > k0 + 30
    assert np.percentile(run.distance[k0:k1], 95) < 1e-3


def test_target_keys_are_checked():
    with pytest.raises(SceneError, match=r"controller\.target_camera: unknown camera 'middle'; allowed: left, right"):
        load_scene("circle", ["controller.target_camera=middle", "controller.target_px=[200, 240]"])
    W, _ = load_scene("circle").resolution
    with pytest.raises(SceneError, match=rf"controller\.target_px: \[{W + 260}, 240\] is outside camera 'left'"):
        load_scene("circle", ["controller.target_camera=left", f"controller.target_px=[{W + 260}, 240]"])
    with pytest.raises(SceneError, match=r"controller\.target_px: target_camera and target_px go together"):
        load_scene("circle", ["controller.target_camera=left"])
    with pytest.raises(SceneError, match=r"controller\.after_target: must be 'follow' or 'hold'"):
        load_scene("circle", ["controller.after_target=stay"])


def test_rendered_episode_reports_target_error(tmp_path):
    """The issue's command, held at the target: metrics.json has target_error_mm."""
    from stereo_servo.cli import main

    W, H = load_scene("circle").resolution  # the pixel (200, 240) of a 640×480 image
    code = main(["run", "circle", "--no-video", "-o", str(tmp_path), "--set", "controller.target_camera=left",
                 "--set", f"controller.target_px=[{200 * W / 640:g},{240 * H / 480:g}]",
                 "--set", "controller.after_target=hold"])
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert code == 0 and m["status"] == "reached"
    assert m["target_error_mm"] is not None and m["target_error_mm"] <= 0.5
    assert json.loads(json.dumps(load_scene("circle").settings))["controller"]["target_camera"] == ""
