"""The correspondence-based baselines of issue 12 (``pbvs``, ``ibvs_stereo``) next to Chang's law:
they follow the shipped scenes under an exact model, degrade with a camera rotation error
where Chang's law does not, and take bad input the way every controller kind must."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.controllers.chang.config import ControllerConfig
from stereo_servo.status import Status
from stereo_servo.controllers import COMMON_KEYS, default_settings, get_controller_kind
from stereo_servo.errors import ControllerError, SceneError
from stereo_servo.metrics import following_stats
from stereo_servo.plant import image_contours, simulate
from stereo_servo.polyline import Polyline
from stereo_servo.scene import load_scene

BASELINES = ("pbvs", "ibvs_stereo")
KINDS = ("chang",) + BASELINES


def _r0(scene):
    from stereo_servo.robot import load_pinocchio_arm

    return load_pinocchio_arm(robot=scene.robot).tip_position(scene.initial_q)


def plant_run(kind: str, name: str, overrides=(), duration_factor: float = 2.0):
    """(scene, PlantRun, following_stats) of ``kind`` on a shipped scene's geometry."""
    scene = load_scene(name, list(overrides))
    c = scene.settings["controller"]
    own = get_controller_kind(kind).scene_keys if c["kind"] == kind else {}
    layers = get_controller_kind(kind).layers if c["kind"] == kind else {}
    settings = {k: v for k, v in c.items() if k != "kind" and (k in COMMON_KEYS or k in own or k in layers)}
    run = simulate(scene.rig, scene.model_rig, scene.contour, _r0(scene), controller=kind, settings=settings,
                   config=ControllerConfig(epsilon_px=scene.epsilon_px),
                   duration_s=scene.settings["episode"]["duration_s"] * duration_factor)
    assert np.all(np.isfinite(run.u)), f"{kind} on {name}: a NaN command"
    return scene, run, following_stats(scene.contour, run.t, run.r, run.distance, run.s_contour)


def build(kind: str, scene):
    return get_controller_kind(kind).build(scene.model_rig, default_settings(kind, epsilon_mm=0.01), scene.epsilon_px)


# --- exact model: both baselines follow the shipped line and circle -------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name", ["line", "circle"])
@pytest.mark.parametrize("kind", BASELINES)
def test_baseline_completes_the_shipped_scene_with_the_exact_model(kind, name):
    scene, run, st = plant_run(kind, name)
    assert run.final_status is Status.COMPLETED, run.final_status
    assert st["p95_mm"] < 1.0, st
    assert st["coverage"] >= 0.97, st
    assert 12.0 <= st["speed_mm_s"] <= 30.0, st  # the same order as Chang's ~15 mm/s


def test_pbvs_follows_at_its_follow_speed_key():
    _, run, st = plant_run("pbvs", "line", ["controller.kind=pbvs", "controller.follow_speed_mm_s=25"])
    assert run.final_status is Status.COMPLETED and abs(st["speed_mm_s"] - 25.0) < 1.0, st


# --- rendered closed loop --------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("kind", BASELINES)
def test_baseline_rendered_episode_on_the_circle(kind):
    from stereo_servo.episode import run_episode

    # pbvs follows at exactly 15 mm/s: one lap of the 440 mm circle takes 29 s after contact;
    # the scene's own duration ("auto": 56 s) leaves it the time, with no override
    res = run_episode("circle", overrides=[f"controller.kind={kind}"], video=False, figure=False)
    assert res.metrics["settings"]["episode"]["duration_s"] == load_scene("circle").config.episode.duration_s
    assert res.status == "completed", res.metrics.get("error")
    fe = res.metrics["following_error_mm"]
    assert fe["p95"] < 1.5 and fe["max"] < 3.0, fe
    assert res.metrics["coverage"] >= 0.95
    assert np.all(np.isfinite(res.log["u"]))
    yd = res.log["yd"]
    assert np.isfinite(yd).all(axis=1).mean() > 0.9  # the overlay has a set-point to draw


@pytest.mark.slow
def test_pbvs_finishes_the_shipped_line_from_the_command_line(tmp_path):
    """Issue 28: with the line's old fixed 20 s, `stereo-servo run line --set controller.kind=pbvs`
    ended `timeout` at 67% coverage (pbvs takes 25.5 s at 15 mm/s). The duration now follows
    from the contour (`episode.duration_s = "auto"`), and the run completes: exit 0."""
    import json
    import os
    import subprocess
    import sys

    env = {**os.environ, "STEREO_SERVO_NO_VIDEO": "1"}
    p = subprocess.run([sys.executable, "-m", "stereo_servo.cli", "run", "line", "--set", "controller.kind=pbvs",
                        "--no-video", "-o", str(tmp_path / "run")], env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["status"] == "completed" and m["coverage"] >= 0.99
    assert 20.0 < m["steps"] / m["control_rate_hz"] < m["settings"]["episode"]["duration_s"]  # past the old 20 s


# --- model error: the correspondences break, Chang's law does not need them ------------------
@pytest.mark.slow
@pytest.mark.parametrize("kind", BASELINES)
def test_a_baseline_off_the_true_epipolar_geometry_says_ambiguous_where_changs_law_follows(kind):
    """Issue 28's fair baselines: one model camera panned by 0-20°. The matched pairs are not
    images of one point of C, the baseline is driven off C (centimetres at 20°), and its verdict,
    from the tip's own images (:mod:`stereo_servo.controllers.image_evidence`), says so: never
    ``completed`` off C. Chang's law follows the paper's 20° rigs within 1 mm, with no pairs."""
    p95 = []
    for deg in (0, 10, 20):
        _, run, st = plant_run(kind, "circle", [f"model_error.left.rotation_deg={deg}"])
        p95.append(st["p95_mm"])
        if deg == 0:
            assert run.final_status is Status.COMPLETED and st["p95_mm"] < 1.0, st
        else:
            assert run.final_status in (Status.AMBIGUOUS, Status.STUCK), (deg, run.final_status, st)
            if run.final_status is Status.AMBIGUOUS:
                assert "G_q" in run.controller.ambiguous_reason, run.controller.ambiguous_reason
    assert p95[0] < p95[1] < p95[2] and p95[2] > 10.0, p95  # the triangulation of wrong pairs
    for name in ("circle_rotated", "line_rotated"):  # both cameras 20° off (the paper's case)
        _, run, st = plant_run("chang", name, duration_factor=1.0)
        assert run.final_status is Status.COMPLETED and st["p95_mm"] < 1.0, (name, st)
        assert st["p95_mm"] < p95[2] / 10


@pytest.mark.slow
@pytest.mark.parametrize("kind", BASELINES)
@pytest.mark.parametrize("case", [["model_error.left.rotation_deg=-3", "model_error.right.rotation_deg=3"],
                                  ["model_error.left.rotation_deg=2"], ["model_error.right.principal_px=[5, 5]"]])
def test_a_small_calibration_error_does_not_make_a_baseline_complete_off_the_contour(kind, case):
    """Before the verdict, each of these ended ``completed`` 1.3-13 mm off C (a 3° verge of both
    cameras, a 2° pan of one, a 5 px principal point): the tip's images lay within ε of both
    contour images, but its own pixel pair was 0.3-5 px off G_q's epipolar lines."""
    from stereo_servo.metrics import false_completion

    _, run, st = plant_run(kind, "circle", case)
    assert not false_completion(run.final_status.value, st["p95_mm"], st["coverage"]), (run.final_status, st)
    assert run.final_status is not Status.COMPLETED or st["p95_mm"] <= 0.5, (run.final_status, st)


def test_ibvs_stereo_advances_with_the_tips_progress_not_within_eps_of_each_pair():
    """A 10° pan of one model camera moves G_q's epipolar lines by a few px: no tip position
    reaches a matched pair within ε in both images. The set-point still advances with the tip
    (it used to stall there, ``stuck``), and the verdict says the sweep proves nothing."""
    _, run, _ = plant_run("ibvs_stereo", "circle", ["model_error.left.rotation_deg=10"])
    assert run.final_status is Status.AMBIGUOUS, run.final_status
    assert run.controller.visited_fraction == 1.0  # it swept every pair
    assert np.all(np.isfinite(run.u))


def test_pbvs_gain_guard_backs_off_in_the_verged_band_and_never_with_the_exact_model():
    """The depth-gain guard Chang's law has (``controller.gain_guard``), on pbvs's image error to
    its set-point: quiet with the exact model, backing k off where both cameras are verged 7°
    more than G_q assumes (the band where G_q's depth gain is tens of times too high)."""
    _, run, _ = plant_run("pbvs", "circle")
    assert run.controller.gain_guard.backoffs == 0
    _, run, _ = plant_run("pbvs", "circle", ["model_error.left.rotation_deg=-7", "model_error.right.rotation_deg=7"])
    assert run.controller.gain_guard.backoffs > 0


# --- bad input: every kind the same ------------------------------------------------------------
BAD_CONTOURS = {
    "empty": np.empty((0, 2)),
    "one point": np.array([[10.0, 20.0]]),
    "NaN": np.array([[10.0, 20.0], [np.nan, 30.0], [40.0, 50.0]]),
    "3-D": np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 10.0]]),
}


@pytest.fixture(scope="module")
def circle_scene():
    scene = load_scene("circle")
    c = scene.contour
    return scene, image_contours(scene.rig, c.dense(5e-4), c.closed)


@pytest.mark.parametrize("bad", list(BAD_CONTOURS))
@pytest.mark.parametrize("kind", KINDS)
def test_malformed_contour_is_a_controller_error_at_start(kind, bad, circle_scene):
    scene, (c1, c2) = circle_scene
    ctrl = build(kind, scene)
    arr = BAD_CONTOURS[bad]
    for pair in ((arr, c2), (c1, arr)):
        with pytest.raises(ControllerError):
            ctrl.start(pair)
    if bad == "3-D":
        with pytest.raises(ControllerError, match="2-D"):
            ctrl.start((Polyline(arr), c2))


@pytest.mark.parametrize("kind", KINDS)
def test_open_and_closed_contour_pair_is_a_controller_error(kind, circle_scene):
    scene, (c1, c2) = circle_scene
    with pytest.raises(ControllerError, match="both closed or both open"):
        build(kind, scene).start((c1, Polyline(c2.vertices, closed=False)))


@pytest.mark.parametrize("kind", KINDS)
def test_non_finite_measurement_is_a_controller_error(kind, circle_scene):
    scene, contours = circle_scene
    ctrl = build(kind, scene)
    ctrl.start(contours)
    y = scene.rig.project(np.array([0.46, 0.12, 0.42]))
    cmd = ctrl.step(y, 0.0)
    assert np.all(np.isfinite(cmd.u)) and cmd.u.shape == (3,)
    for bad in (np.full(4, np.nan), np.array([1.0, np.inf, 2.0, 3.0]), y[:3]):
        with pytest.raises(ControllerError):
            ctrl.step(bad, 1 / 30)


@pytest.mark.parametrize("kind", BASELINES)
def test_failed_reconstruction_says_why(kind, circle_scene):
    """Image 2 is image 1 shifted 200 px down: no epipolar line of G_q crosses it."""
    scene, (c1, _) = circle_scene
    with pytest.raises(ControllerError, match="reconstruction failed.*epipolar"):
        build(kind, scene).start((c1, Polyline(c1.vertices + [0.0, 200.0], closed=True)))


# --- scene keys: each kind's own, named with the kind -------------------------------------------
@pytest.mark.parametrize("kind", BASELINES)
def test_changs_key_under_a_baseline_is_a_scene_error_naming_key_and_kinds(kind):
    with pytest.raises(SceneError) as info:
        load_scene("circle", [f"controller.kind={kind}", "controller.tangent_weight=0.5"])
    msg = str(info.value)
    assert "controller.tangent_weight" in msg and f"{kind!r}" in msg and "'chang'" in msg, msg


def test_baseline_key_under_chang_and_bad_values_are_scene_errors():
    with pytest.raises(SceneError, match=r"controller\.follow_speed_mm_s.*'pbvs'"):
        load_scene("circle", ["controller.follow_speed_mm_s=20"])
    with pytest.raises(SceneError, match=r"controller\.follow_speed_mm_s.*v_max.*controller\.kind = 'pbvs'"):
        load_scene("circle", ["controller.kind=pbvs", "controller.follow_speed_mm_s=80"])
    with pytest.raises(SceneError, match=r"controller\.pair_spacing_px.*> 0.*'ibvs_stereo'"):
        load_scene("circle", ["controller.kind=ibvs_stereo", "controller.pair_spacing_px=0"])
    s = load_scene("circle", ["controller.kind=ibvs_stereo", "controller.pair_spacing_px=1.0"])
    assert s.settings["controller"]["pair_spacing_px"] == 1.0
