"""``controller.kind = "chang_adaptive"``: Chang's law with Ĵ = J_q·A learnt online.

The ground truth (the true rig's Jacobian at the true tip) is computed here, never by the
controller."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.controllers import CONTROLLERS, default_settings, get_controller_kind
from stereo_servo.controllers.chang_adaptive import AdaptiveChangController, AdaptiveConfig
from stereo_servo.errors import ControllerError, StereoServoError
from stereo_servo.plant import image_contours, simulate
from stereo_servo.status import Status

#: The model rotated 40° about each camera's image-down axis, the way circle_rotated's is 20°
#: (the true cameras verged 40° inwards relative to G_q).
ROT40 = ["model_error.left.rotation_deg=-40", "model_error.right.rotation_deg=40"]


class Recorder:
    """Passes a controller through and keeps each step's info (Ĵ, update counts)."""

    def __init__(self, ctrl) -> None:
        self.ctrl, self.info = ctrl, []

    def start(self, contours) -> None:
        self.ctrl.start(contours)

    def step(self, y, t):
        st = self.ctrl.step(y, t)
        self.info.append(st.info)
        return st


def plant_run(name: str, kind: str = "chang_adaptive", overrides=(), duration_s: float | None = None, **settings):
    from stereo_servo.episode import controller_config
    from stereo_servo.robot import load_pinocchio_arm
    from stereo_servo.scene import load_scene

    scene = load_scene(name, overrides=list(overrides))
    r0 = load_pinocchio_arm().tip_position(scene.initial_q)
    cfg = controller_config(scene)
    ctrl = Recorder(get_controller_kind(kind).build(scene.model_rig, default_settings(kind, **settings), cfg.epsilon_px))
    run = simulate(scene.rig, scene.model_rig, scene.contour, r0, config=cfg, controller=ctrl,
                   duration_s=duration_s or scene.settings["episode"]["duration_s"])
    return scene, run, ctrl


def p95_after_contact(run) -> float:
    ci = run.contact_index()
    return float(np.percentile(run.distance[ci:], 95)) if ci is not None else float("inf")


def jacobian_error(scene, run, rec) -> np.ndarray:
    """Relative Frobenius error of the controller's Ĵ against the true rig's J at the true tip."""
    out = []
    for info, r in zip(rec.info, run.r):
        J = scene.rig.jacobian(r)
        out.append(np.linalg.norm(np.asarray(info["jacobian"]) - J) / np.linalg.norm(J))
    return np.array(out)


def test_registered_with_chang_keys_and_its_own():
    kind = CONTROLLERS["chang_adaptive"]
    from stereo_servo.controllers import chang

    assert set(chang.SCENE_KEYS) <= set(kind.scene_keys)
    assert {"estimator", "min_motion_px", "max_update", "max_correction", "outlier_factor",
            "initial_scale", "initial_rotation_deg"} <= set(kind.scene_keys)
    with pytest.raises(StereoServoError, match="min_motion_px"):
        default_settings("chang_adaptive", min_motion_px=0.0)
    with pytest.raises(StereoServoError, match=r"tangent_weight\.weight"):  # Chang's own checks apply
        default_settings("chang_adaptive", tangent_weight={"weight": 2.0})
    with pytest.raises(ControllerError, match="estimator"):
        AdaptiveConfig(estimator="kalman")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["line", "circle"])
def test_exact_model_completes_the_shipped_scenes(name):
    scene, run, rec = plant_run(name)
    assert run.final_status is Status.COMPLETED
    assert p95_after_contact(run) < 1e-3
    assert run.coverage(tol=1.5e-3) >= 0.95
    # With G_q exact, A stays the identity: Ĵ is G_q's (= the true) Jacobian.
    assert jacobian_error(scene, run, rec).max() < 0.02
    assert rec.info[-1]["updates"] > 100


@pytest.mark.slow
def test_rendered_circle_episode_completes():
    from stereo_servo.episode import run_episode

    res = run_episode("circle", overrides=["controller.kind=chang_adaptive"], video=False, figure=False)
    assert res.status == "completed"
    assert res.metrics["following_error_mm"]["p95"] < 1.0
    assert res.metrics["coverage"] >= 0.95


@pytest.mark.slow
def test_bad_initial_guess_converges_to_the_true_jacobian():
    """A₀ = 3·R_z(40°) with an exact model: Ĵ starts > 200 % off and ends within 10 %."""
    scene, run, rec = plant_run("helix", initial_scale=3.0, initial_rotation_deg=40.0)
    err = jacobian_error(scene, run, rec)
    assert err[0] > 2.0
    assert np.all(err[int(8 * 30):] < 0.10)  # from 8 s on (measured: below 10 % from 4.7 s)
    assert run.final_status is Status.COMPLETED


@pytest.mark.slow
def test_beats_chang_at_40_degrees_rotation():
    """circle at 40°: Chang's law follows at ~1 mm/s and covers ~12 % in 40 s; the adaptive law
    completes (the pairing still uses the bad G_q; the law's Jacobian is what was wrong)."""
    _, chang_run, _ = plant_run("circle", kind="chang", overrides=ROT40, duration_s=40)
    scene, run, rec = plant_run("circle", overrides=ROT40, duration_s=40)
    assert chang_run.final_status is not Status.COMPLETED and chang_run.coverage() < 0.5
    assert run.final_status is Status.COMPLETED and run.coverage() >= 0.95
    assert p95_after_contact(run) < 1e-3
    err = jacobian_error(scene, run, rec)
    assert err[0] > 10 and err[-1] < 0.1 * err[0]  # 18x off at the start


# --- guards, on a hand-driven controller ------------------------------------------------------
def _rig_and_contours():
    from stereo_servo.scene import load_scene

    scene = load_scene("circle")
    return scene, image_contours(scene.rig, scene.contour.dense(5e-4), True)


def _controller(scene, contours, **kw) -> AdaptiveChangController:
    ctrl = AdaptiveChangController(scene.model_rig, config=None, adaptive=AdaptiveConfig(**kw))
    ctrl.start(contours)
    return ctrl


def test_zero_motion_makes_no_update():
    """The tip does not move (the robot stalls although commanded): no update, A unchanged."""
    scene, contours = _rig_and_contours()
    ctrl = _controller(scene, contours)
    y = scene.rig.project(np.array([0.46, 0.12, 0.42]))
    for k in range(200):
        st = ctrl.step(y, k / 30)
        assert np.linalg.norm(st.u) > 0  # commanded, not moved
    assert st.info["updates"] == 0 and st.info["jacobian_update_norm"] == 0.0
    np.testing.assert_array_equal(ctrl.A, np.eye(3))


def _drive(ctrl, rig, r, steps, t0=0.0, dt=1 / 30, corrupt=None):
    """The kinematic plant by hand: y = G(r), r += u dt. ``corrupt(k, y)`` alters a measurement."""
    infos = []
    for k in range(steps):
        y = rig.project(r)
        if corrupt is not None:
            y = corrupt(k, y)
        st = ctrl.step(y, t0 + k * dt)
        assert np.all(np.isfinite(st.u))
        infos.append(st.info)
        r = r + st.u * dt
    return r, infos


def test_outlier_measurement_is_rejected():
    scene, contours = _rig_and_contours()
    ctrl = _controller(scene, contours, initial_scale=2.0)
    r, infos = _drive(ctrl, scene.rig, np.array([0.46, 0.12, 0.42]), 20)
    n0, rej0, A0 = infos[-1]["updates"], infos[-1]["rejected"], ctrl.A.copy()
    assert n0 > 5

    def jump(k, y):
        return y + np.array([40.0, -25.0, 0.0, 0.0]) if k == 0 else y  # a 47 px segmentation glitch

    r, infos = _drive(ctrl, scene.rig, r, 3, t0=20 / 30, corrupt=jump)
    assert infos[0]["rejected"] == rej0 + 1 and infos[0]["jacobian_update_norm"] == 0.0
    np.testing.assert_array_equal(infos[0]["correction"], A0)  # the outlier did not move A
    r, infos = _drive(ctrl, scene.rig, r, 20, t0=23 / 30)
    assert infos[-1]["updates"] > n0  # and learning goes on afterwards


def test_command_is_never_nan_under_garbage_measurements():
    """Random, jumping, still and reversed pixels: the command stays finite and bounded, and A
    keeps a positive determinant and bounded singular values."""
    scene, contours = _rig_and_contours()
    ctrl = _controller(scene, contours, max_correction=10.0)
    rng = np.random.default_rng(3)
    y0 = scene.rig.project(np.array([0.46, 0.12, 0.42]))
    for k in range(300):
        y = y0 + rng.normal(0, 5.0 if k % 7 else 60.0, 4) * (k % 3 != 0)
        st = ctrl.step(y, k / 30)
        assert np.all(np.isfinite(st.u)) and np.linalg.norm(st.u) <= ctrl.config.v_max + 1e-12
        s = np.linalg.svd(ctrl.A, compute_uv=False)
        assert np.all(np.isfinite(ctrl.A)) and np.linalg.det(ctrl.A) > 0
        assert s.max() <= 10.0 + 1e-9 and s.min() >= 0.1 - 1e-9
        if st.status.ends_episode:
            break


def test_malformed_contour_raises_controller_error():
    scene, contours = _rig_and_contours()
    ctrl = AdaptiveChangController(scene.model_rig)
    with pytest.raises(ControllerError, match="malformed"):
        ctrl.start((np.zeros((1, 2)), contours[1]))
    with pytest.raises(ControllerError):
        ctrl.step(np.zeros(4), 0.0)  # not started
    ctrl.start(contours)
    with pytest.raises(ControllerError, match="finite"):
        ctrl.step(np.array([1.0, np.nan, 2.0, 3.0]), 0.0)


def test_zero_gain_is_changs_law():
    """update_gain = 0 never adapts: the commands are Chang's, bit for bit."""
    _, a, _ = plant_run("line", update_gain=0.0, duration_s=6)
    _, b, _ = plant_run("line", kind="chang", duration_s=6)
    np.testing.assert_array_equal(a.u, b.u)
