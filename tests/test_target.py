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


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle", "circle_rotated", "line_rotated", "helix_rotated"])
@pytest.mark.parametrize("cam", [0, 1])
@pytest.mark.parametrize("frac", [0.1, 0.4, 0.7])
def test_target_is_reached_within_half_a_millimetre(name, cam, frac):
    sc, px = target_scene(name, cam, frac)
    run, err, _ = run_target(sc, cam, px)
    assert run.final_status is Status.REACHED
    assert err is not None and err <= 0.5, f"{name} cam {cam} at {frac}: {err:.3f} mm"
    assert np.all(run.u[-1] == 0)  # held: u = 0 once reached


@pytest.mark.slow
@pytest.mark.parametrize("dr", [(0.03, 0.0, 0.0), (-0.02, 0.03, 0.02), (0.0, -0.03, -0.03)])
def test_from_several_starts(dr):
    sc, px = target_scene("circle_rotated", 0, 0.25)
    r0 = load_pinocchio_arm().tip_position(sc.initial_q) + np.asarray(dr)
    run, err, _ = run_target(sc, 0, px, r0=r0)
    assert run.final_status is Status.REACHED and err <= 0.5


@pytest.mark.slow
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


@pytest.mark.slow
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


def test_a_target_far_from_the_contour_is_refused_at_load():
    """The README's old example, ~700 px off the circle's image: refused with the distance and
    the limit; a pixel just inside the limit loads."""
    with pytest.raises(SceneError, match=r"scenes/circle\.toml: controller\.target_px: \[200, 240\] is 712 px from the "
                                         r"contour's image in camera 'left'; allowed: at most 32 px \(2% of the image "
                                         r"diagonal\); the nearest contour pixel is \[883, 442\]"):
        load_scene("circle", ["controller.target_camera=left", "controller.target_px=[200, 240]"])
    base = load_scene("circle")
    cam = base.rig.cameras[1]
    p = cam.project(base.contour.point(0.3 * base.contour.length))
    centre = cam.project(base.contour.center)
    out = (p - centre) / np.linalg.norm(p - centre)  # away from the circle's image, outwards
    load_scene("circle", ["controller.target_camera=right", f"controller.target_px=[{p[0] + 25 * out[0]:.2f}, {p[1] + 25 * out[1]:.2f}]"])
    with pytest.raises(SceneError, match=r"controller\.target_px: .* px from the contour's image in camera 'right'"):
        load_scene("circle", ["controller.target_camera=right",
                              f"controller.target_px=[{p[0] + 40 * out[0]:.2f}, {p[1] + 40 * out[1]:.2f}]"])


def test_cli_exits_2_on_a_far_target(capsys):
    from stereo_servo.cli import main

    assert main(["run", "circle", "--no-video", "--set", "controller.target_camera=left",
                 "--set", "controller.target_px=[200,240]"]) == 2
    assert "controller.target_px: [200, 240] is 712 px" in capsys.readouterr().err


def _tangency_target(name: str, cam: int):
    """The circle's top in camera ``cam`` (its true image's smallest v: an epipolar tangency of the
    horizontal baseline), as a target pixel."""
    base = load_scene(name)
    P = base.contour.dense(1e-4)
    uv = base.rig.cameras[cam].project(P)
    return uv[int(np.argmin(uv[:, 1]))]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle", "circle_rotated"])
@pytest.mark.parametrize("cam", [0, 1])
def test_a_target_at_an_epipolar_tangency_is_never_reached_off_the_contour(name, cam):
    """At the top of the circle both images run along the epipolar lines: the other image cannot
    place the tip along the target's ray, so the plant ends `ambiguous` (with the reason) or
    `stuck`, never `reached` more than 0.5 mm off."""
    px = _tangency_target(name, cam)
    base = load_scene(name)
    sc = load_scene(name, [f"controller.target_camera={base.rig.cameras[cam].name}",
                           f"controller.target_px=[{px[0]:.3f}, {px[1]:.3f}]", "controller.after_target=hold"])
    run, err, _ = run_target(sc, cam, px)
    assert run.final_status in (Status.AMBIGUOUS, Status.STUCK), (run.final_status, err)
    if run.final_status is Status.AMBIGUOUS:
        assert "epipolar" in run.controller.ambiguous_reason
    assert np.all(run.u[-1] == 0) or run.final_status is Status.STUCK


@pytest.mark.slow
def test_the_evidence_at_a_steep_crossing_and_at_a_tangency():
    """The evidence the verdict weighs: a few hundredths of a mm where the other image's contour
    crosses the target's epipolar line steeply; millimetres (or none) at the tangency."""
    from stereo_servo.controllers.chang.approach import TARGET_EVIDENCE_M

    sc, px = target_scene("circle", 0, 0.25)  # the circle's side: a steep crossing
    run, err, _ = run_target(sc, 0, px)
    ev = run.controller.target_evidence
    assert run.final_status is Status.REACHED and ev.reason is None and ev.depth_m < 0.2 * TARGET_EVIDENCE_M
    ctrl = run.controller
    y = run.y[-1]
    # the same controller asked about a band 200× wider: the images no longer pin the tip
    ev_wide = ctrl.approach.target_evidence(y, ctrl.approach.target_pair(y), 1.0)
    assert ev_wide.depth_m > ev.depth_m * 50


@pytest.mark.slow
def test_a_target_between_two_strands_of_a_self_crossing_image_is_ambiguous():
    """A pixel about as near two strands of the knot's image names no one point."""
    base = load_scene("knot")
    cam = base.rig.cameras[0]
    P = base.contour.dense(2e-4)
    uv = cam.project(P)
    # the image's self-crossing: two far-apart contour points whose images nearly coincide
    from scipy.spatial import cKDTree

    tree = cKDTree(uv)
    best = None
    for i, j in tree.query_pairs(0.5):
        sep = abs(i - j) % len(P)
        if min(sep, len(P) - sep) > 500 and (best is None or np.linalg.norm(uv[i] - uv[j]) < best[0]):
            best = (np.linalg.norm(uv[i] - uv[j]), uv[i])
    assert best is not None
    px = best[1]
    sc = load_scene("knot", ["controller.target_camera=left", f"controller.target_px=[{px[0]:.3f}, {px[1]:.3f}]",
                             "controller.after_target=hold"])
    run, _, _ = run_target(sc, 0, px, duration_s=2.0)
    assert run.final_status is Status.AMBIGUOUS
    assert "two strands" in run.controller.ambiguous_reason
    assert np.all(run.u == 0)


def test_false_reached_definition():
    from stereo_servo.metrics import false_reached

    assert false_reached("reached", 0.51)
    assert false_reached("reached", None)
    assert not false_reached("reached", 0.5)
    assert not false_reached("ambiguous", 5.0)
    assert not false_reached("completed", 5.0)


@pytest.mark.slow
def test_the_target_family_has_no_false_reached():
    """The target family on the plant (exact and 20°, half the targets at an epipolar tangency):
    no `reached` off the target; every `reached` within 0.5 mm. (The recorded 2 × 200 are in
    docs/results/targets.json: scripts/target_family.py.)"""
    from stereo_servo.target_family import make_target_family, run_target_case, summarize_targets

    rigs = {m: (load_scene(s).rig, load_scene(s).model_rig) for m, s in (("exact", "circle"), ("rotated", "circle_rotated"))}
    cfg = controller_config(load_scene("circle"))
    rows = [run_target_case(c, rigs, cfg) for c in make_target_family(40, rigs, seed=0)]
    s = summarize_targets(rows)
    assert s["all"]["n"] == 80 and s["near_tangency"]["n"] == 40
    assert s["all"]["false_reached"] == 0, [r for r in rows if r["false_reached"]]
    assert s["all"]["reached_target_error_mm_max"] <= 0.5
    # the verdict is not a blanket refusal: most targets away from tangencies are reached
    assert s["uniform"]["reached"] >= 0.8 * s["uniform"]["n"]
    # and the family holds its trap: some targets at tangencies the images cannot confirm
    assert s["near_tangency"]["statuses"].get("ambiguous", 0) >= 5


@pytest.mark.slow  # a rendered episode
def test_rendered_episode_reports_target_error(tmp_path):
    """A target a click off the circle's image, held: metrics.json has target_error_mm and
    false_reached, and the CLI exits 0 on `reached`."""
    from stereo_servo.cli import main

    base = load_scene("circle")
    px = base.rig.cameras[0].project(base.contour.point(0.25 * base.contour.length)) + [2.0, -1.5]
    code = main(["run", "circle", "--no-video", "-o", str(tmp_path), "--set", "controller.target_camera=left",
                 "--set", f"controller.target_px=[{px[0]:.2f},{px[1]:.2f}]",
                 "--set", "controller.after_target=hold"])
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert code == 0 and m["status"] == "reached"
    assert m["target_error_mm"] is not None and m["target_error_mm"] <= 0.5
    assert m["false_reached"] is False
    assert json.loads(json.dumps(load_scene("circle").settings))["controller"]["target_camera"] == ""


@pytest.mark.slow  # a rendered episode
def test_rendered_target_at_the_tangency_is_ambiguous_not_reached(tmp_path):
    """The issue's case: the top of the circle in the left image, rendered. It was `reached`
    1.40 mm off; the images cannot confirm it, so it is `ambiguous` with the reason, exit 1."""
    from stereo_servo.cli import main

    code = main(["run", "circle", "--no-video", "-o", str(tmp_path), "--set", "controller.target_camera=left",
                 "--set", "controller.target_px=[999,359]", "--set", "controller.after_target=hold"])
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["status"] == "ambiguous" and code == 1, (m["status"], m.get("target_error_mm"))
    assert "epipolar" in m["ambiguous_reason"]
    assert m["false_reached"] is False
