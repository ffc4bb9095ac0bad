"""Controller on the kinematic plant: the paper's reproduction claims, the deadlock of the naive
rule, ghosts, degeneracy, no hidden correspondence, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.camera import CameraSpec, StereoRig, look_at_rotation
from stereo_servo.contour import Circle, Line
from stereo_servo.controllers.chang.variants import NaiveRuleController, RateMatchedController
from stereo_servo.controllers.chang.config import ControllerConfig
from stereo_servo.controllers.chang.controller import StereoServoController
from stereo_servo.controllers.chang.law import saturated_law
from stereo_servo.status import Status
from stereo_servo.errors import ControllerError
from stereo_servo.metrics import following_stats
from stereo_servo.plant import image_contours, simulate
from stereo_servo.polyline import Polyline

# Under pytest-xdist (scripts/test.sh --dist loadgroup) one worker runs all of this module's
# tests, so its module-scoped fixtures (episodes, runs) are computed once, not once per worker.
pytestmark = pytest.mark.xdist_group("test_controller")

RATE = 30.0  # [Hz]
#: The shipped scenes' ε = 0.01 mm (0.73 px): at their 0.95 m working distance the same 3-D
#: falsifier radius (~0.8 mm) as the paper's 0.02 mm at its ~0.5 m. PAPER is ε = 0.02 mm.
CFG = ControllerConfig(epsilon_px=0.7273)
PAPER = ControllerConfig()
#: With leads matched to the images' arc-length rates along the tip's motion (an experiment
#: variant, RateMatchedController): on the plant's perfect measurements it halves the 20°-model
#: error; rendered images' noise makes it worse there, so it is not the default.
RATE_SPAN_M = 0.012


def rig(rot_deg: float = 0.0, z: float = 0.35) -> StereoRig:
    cams = []
    for name, yy in (("left", -0.2), ("right", 0.2)):
        pos = np.array([1.45, yy, z])
        R = look_at_rotation(pos, pos + np.array([-1.0, 0, 0]))
        cams.append(CameraSpec(name, pos, R, 12e-3, (8.8e-3, 6.6e-3), (640, 480)))
    r = StereoRig(tuple(cams))
    return r.with_errors(({"rotation_deg": rot_deg}, {"rotation_deg": -rot_deg})) if rot_deg else r


CENTER = np.array([0.5, 0.0, 0.35])
CIRCLE = Circle(CENTER, 0.1, [1.0, 0.0, 0.0])


def line_at(angle_deg: float, half: float = 0.1) -> Line:
    """A line through CENTER at ``angle_deg`` to the horizontal epipolar plane z = 0.35."""
    a = np.radians(angle_deg)
    d = np.array([0.0, np.cos(a), np.sin(a)]) * half
    return Line(CENTER - d, CENTER + d)


def tracking(run, eps=CFG.epsilon_px):
    """Steps while following with the set-point just ahead (not the return jump of an open
    curve to its other frontier), from 0.5 s after contact."""
    ci = run.contact_index()
    assert ci is not None, "never came within 1 mm"
    k = np.arange(len(run.t))
    mask = (run.status == "following") & (np.max(np.abs(run.e), axis=1) <= 2 * eps) & (k > ci + int(0.5 * RATE))
    return mask


def along_speed(run, mask):
    ds = np.abs(np.diff(run.s_contour)) * RATE
    m = mask[1:] & mask[:-1] & (ds < 0.2)
    return float(np.median(ds[m]))


@pytest.fixture(scope="module")
def line_runs():
    return {rot: simulate(rig(rot), rig(0), line_at(70), [0.7, -0.1, 0.45], config=CFG, duration_s=40) for rot in (0.0, 20.0)}


@pytest.fixture(scope="module")
def circle_runs():
    return {rot: simulate(rig(rot), rig(0), CIRCLE, [0.7, -0.15, 0.2], config=CFG, duration_s=60,
                          controller=None if rot == 0 else RateMatchedController(rig(0), config=CFG, rate_span_m=RATE_SPAN_M))
            for rot in (0.0, 20.0)}


@pytest.mark.slow
@pytest.mark.parametrize("rot", [0.0, 20.0])
def test_line_approach_at_vmax_then_follows_end_to_end(line_runs, rot):
    run = line_runs[rot]
    assert run.final_status is Status.COMPLETED
    ci = run.contact_index()
    # Approach at almost constant v_max (all but the last few samples saturated).
    assert np.mean(np.abs(run.speed[: ci - 8] - 0.05) < 1e-6) > 0.9
    # Exponential convergence of the distance: it halves quickly once unsaturated.
    k = np.flatnonzero(run.distance < 5e-3)[0]
    assert run.distance[k + 10] < 0.5e-3
    m = tracking(run)
    assert run.distance[m].max() < 1e-3
    assert along_speed(run, m) >= 15e-3
    assert run.coverage() >= 0.98  # end to end, to within ε at each end


@pytest.mark.slow
@pytest.mark.parametrize("trim_px", [0.0, 1.2, 2.0])
def test_line_whose_segmented_ends_do_not_correspond_still_makes_contact(trim_px):
    """The images locate a tube's ends only to a fraction of a pixel along it, so the two end
    points of an end pair need not lie on one epipolar line: image 2's line here ends
    ``trim_px`` short of the true end at both ends. No tip position reaches both ends; the
    tip settles past one and short of the other, which must still count as contact (at
    2 px it settles more than ε past image 2's end, where no part of that curve is within ε)."""
    true_rig = rig(20.0)
    line = line_at(70)
    c1, c2 = image_contours(true_rig, line.dense(5e-4), False)
    s = np.linspace(trim_px, c2.length - trim_px, 400)
    cs = (c1, Polyline(c2.point_at(s), closed=False))
    run = simulate(true_rig, rig(0), line, [0.7, -0.1, 0.45], config=CFG, duration_s=40, contours=cs)
    assert run.final_status is Status.COMPLETED, run.final_status
    assert run.coverage() >= 0.95
    assert run.distance[tracking(run)].max() < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("rot", [0.0, 20.0])
def test_circle_is_covered_within_1mm(circle_runs, rot):
    run = circle_runs[rot]
    assert run.final_status is Status.COMPLETED
    m = tracking(run)
    assert along_speed(run, m) >= 15e-3
    assert np.percentile(run.distance[m], 95) < 1e-3
    assert run.coverage() >= (0.99 if rot == 0.0 else 0.95)
    if rot == 0.0:
        assert run.distance[m].max() < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("angle", [70.0, 90.0])
@pytest.mark.parametrize("r0", [[0.7, -0.1, 0.45], [0.6, 0.12, 0.2]])
def test_lines_at_several_orientations_from_both_sides(angle, r0):
    run = simulate(rig(), rig(), line_at(angle), r0, config=CFG, duration_s=40)
    assert run.final_status is Status.COMPLETED
    m = tracking(run)
    assert run.distance[m].max() < 1e-3
    assert run.coverage() >= 0.98


@pytest.mark.slow
@pytest.mark.parametrize("angle", [15.0, 20.0, 45.0])
def test_lines_closer_to_the_epipolar_plane(angle):
    run = simulate(rig(), rig(), line_at(angle), [0.6, 0.12, 0.2], config=CFG, duration_s=40)
    assert run.final_status is Status.COMPLETED
    assert run.distance[tracking(run)].max() < 1e-3


@pytest.mark.slow
def test_naive_rule_deadlocks_where_frontier_rule_does_not():
    # Contact in the middle of the line (eq. 4's nearest point): unvisited contour on both sides.
    start = [0.6, 0.12, 0.2]
    mid = dict(open_approach="nearest")
    naive = simulate(rig(), rig(), line_at(45), start, duration_s=30,
                     controller=NaiveRuleController(rig(), config=ControllerConfig(**mid)))
    ours = simulate(rig(), rig(), line_at(45), start, config=ControllerConfig(**mid), duration_s=30)
    assert naive.final_status is Status.STUCK
    assert naive.coverage(tol=3e-3) < 0.2
    assert ours.final_status is Status.COMPLETED
    assert ours.coverage(tol=3e-3) > 0.95


@pytest.mark.slow
def test_degenerate_line_in_the_epipolar_plane_is_detected():
    run = simulate(rig(), rig(), line_at(0.0), [0.7, -0.1, 0.45], duration_s=20)
    assert run.final_status is Status.DEGENERATE
    assert np.all(run.u[-1] == 0)


@pytest.mark.slow
def test_ghost_is_reported_when_avoidance_is_off():
    # The shipped circle scene's start behind the circle converges to a ghost ~60 mm away.
    circle = Circle([0.5, 0.0, 0.4], 0.07, [1.0, 0.0, 0.3])
    R = rig(z=0.40)
    run = simulate(R, R, circle, [0.42, -0.02, 0.36], config=ControllerConfig(avoid_ghosts=False), duration_s=20)
    assert run.final_status is Status.GHOST
    assert run.distance[-1] > 0.03
    assert np.max(np.abs(run.e[-1])) < 1.0  # e ≈ 0 although the tip is off the contour


@pytest.mark.slow
@pytest.mark.parametrize(
    "variant",
    [dict(spacing_px=(0.5, 2.0)), dict(spacing_px=(1.7, 0.6), start_shift=(0.3, 0.81)), dict(reverse=(False, True))],
)
def test_no_hidden_correspondence(circle_runs, variant):
    base = circle_runs[0.0]
    run = simulate(rig(), rig(), CIRCLE, [0.7, -0.15, 0.2], config=CFG, duration_s=60, **variant)
    assert run.final_status is Status.COMPLETED
    assert run.coverage() >= 0.985
    m = tracking(run)
    assert run.distance[m].max() < 1e-3
    assert abs(run.t[-1] - base.t[-1]) < 1.0


@pytest.mark.slow
def test_line_with_one_image_reversed():
    c1, c2 = image_contours(rig(), line_at(70).dense(5e-4), False, spacing_px=(0.7, 1.9), reverse=(True, False))
    run = simulate(rig(), rig(), line_at(70), [0.7, -0.1, 0.45], contours=(c1, c2), config=CFG, duration_s=40)
    assert run.final_status is Status.COMPLETED and run.coverage() >= 0.98


# --- law and bad input -------------------------------------------------------------------
def controller(**kw) -> StereoServoController:
    cs = image_contours(rig(), CIRCLE.dense(5e-4), True)
    return StereoServoController(rig(), cs, ControllerConfig(**kw))


@pytest.mark.parametrize("name,value", [("epsilon_px", 0.0), ("epsilon_px", -1.0), ("v_max", 0.0), ("k", -2.0), ("k", float("nan"))])
def test_bad_parameters_name_the_parameter(name, value):
    with pytest.raises(ControllerError, match=name):
        ControllerConfig(**{name: value})


def test_saturation_and_small_error_gain():
    R = rig()
    J = R.jacobian(CENTER)
    big = saturated_law(np.array([100.0, 0, 100, 0]), J, 20.0, 0.05)
    assert np.linalg.norm(big) == pytest.approx(0.05)
    e = np.array([0.5, 0.2, 0.5, 0.2])
    small = saturated_law(e, J, 20.0, 0.05)
    np.testing.assert_allclose(small, -20.0 * np.linalg.solve(J.T @ J, J.T @ e))


def test_depth_gain_guard_backs_off_on_alternation_only():
    """k is lowered when the error along the depth (e's component along the image motion of
    J_q's weakest direction) swings sign by more than DEPTH_PX on two consecutive steps, never
    for one reversal (a contour's depth turning back) or for noise-sized swings, and grows back
    by e per GAIN_RECOVERY_S; ``backoff = 1`` is the paper's fixed k."""
    from stereo_servo.controllers.chang.law import DEPTH_PX, GAIN_RECOVERY_S, DepthGainGuard

    J = rig().jacobian(CENTER)
    m = J @ np.linalg.svd(J)[2][-1]
    m /= np.linalg.norm(m)
    side = J[:, 1] - (J[:, 1] @ m) * m  # image motion of a lateral step, less its depth part
    side /= np.linalg.norm(side)
    dt = 1.0 / RATE

    g = DepthGainGuard(0.5)
    for k, sign in enumerate([1, 1, 1, -1, -1, -1]):  # one turn of the depth: no back-off
        assert not g.observe(0.6 * sign * m + 2.0 * side, J, k * dt)
    assert g.factor == 1.0 and g.backoffs == 0

    g = DepthGainGuard(0.5)
    for k in range(6):  # an overshooting loop: the depth error alternates every step
        g.observe(0.4 * (-1) ** k * m + 1.5 * side, J, k * dt)
    # backs off at steps 2-5; recovers over the three steps after the first back-off
    assert g.backoffs == 4 and g.factor == pytest.approx(0.5 ** 4 * np.exp(3 * dt / GAIN_RECOVERY_S))
    f = g.factor
    g.observe(-0.4 * m, J, 5 * dt + GAIN_RECOVERY_S)  # same sign as the last one: recovery
    assert g.factor == pytest.approx(min(1.0, f * np.e))

    g = DepthGainGuard(0.5)
    for k in range(6):  # an asymmetric swing about an offset (the lead): still an overshoot
        g.observe((0.08 if k % 2 else -0.7) * m + 1.5 * side, J, k * dt)
    assert g.backoffs == 4

    g = DepthGainGuard(0.5)
    for k in range(12):  # noise-sized alternation: not an overshoot
        g.observe(0.4 * DEPTH_PX * (-1) ** k * m + 1.5 * side, J, k * dt)
    assert g.backoffs == 0

    # A sensor that states its noise σ: gaussian depth errors of σ = 0.25 px reverse by more
    # than DEPTH_PX most steps (two samples differ by σ√2); stated, they are not overshoots,
    # while the overshooting loop's 1.6 px swings still are.
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 0.25, 300)
    blind, told = DepthGainGuard(0.5), DepthGainGuard(0.5, noise_px=0.25)
    fb, ft = [], []
    for k, c in enumerate(noise):
        blind.observe(c * m + 1.5 * side, J, k * dt)
        told.observe(c * m + 1.5 * side, J, k * dt)
        fb.append(blind.factor)
        ft.append(told.factor)
    assert blind.backoffs > 20 and np.mean(fb) < 0.3, (blind.backoffs, np.mean(fb))
    assert told.backoffs <= 8 and np.mean(ft) > 0.85, (told.backoffs, np.mean(ft))  # now and then, recovered
    told = DepthGainGuard(0.5, noise_px=0.25)
    for k in range(6):
        told.observe(0.8 * (-1) ** k * m + 1.5 * side, J, k * dt)
    assert told.backoffs == 4

    off = DepthGainGuard(1.0)
    for k in range(6):
        assert not off.observe(0.7 * (-1) ** k * m, J, k * dt)
    assert off.factor == 1.0
    with pytest.raises(ControllerError, match="gain_backoff"):
        ControllerConfig(gain_backoff=0.0)
    with pytest.raises(ControllerError, match="gain_backoff"):
        ControllerConfig(gain_backoff=1.5)


def test_bad_input_raises_never_nan():
    ctl = controller()
    with pytest.raises(ControllerError):
        ctl.step(np.array([1.0, np.nan, 3.0, 4.0]), 0.0)
    with pytest.raises(ControllerError):
        ctl.step(np.zeros(3), 0.0)
    # Parallel rays (same pixel in both parallel cameras: a point at infinity): G_q singular.
    with pytest.raises(ControllerError):
        ctl.step(np.array([320.0, 240.0, 320.0, 240.0]), 0.0)
    with pytest.raises(ControllerError, match="empty"):
        StereoServoController(rig(), (np.empty((0, 2)), Polyline(np.array([[0.0, 0], [1, 1]]))))
    with pytest.raises(ControllerError):
        StereoServoController(rig(), (Polyline(np.array([[0.0, 0], [1, 1], [0, 2]]), closed=True),
                                      Polyline(np.array([[0.0, 0], [1, 1]]))))


def test_step_result_is_complete_and_finite():
    ctl = controller()
    st = ctl.step(rig().project(np.array([0.7, -0.15, 0.2])), 0.0)
    assert st.status is Status.APPROACHING
    assert st.u.shape == (3,) and st.e.shape == (4,) and st.yd.shape == (4,)
    assert np.all(np.isfinite(st.u)) and np.linalg.norm(st.u) <= 0.05 + 1e-12
    assert st.falsified == ((), ())


# --- the shipped scenes' geometry on the plant ------------------------------------------------
def scene_run(name: str, **kw):
    from stereo_servo.episode import controller_config
    from stereo_servo.robot import load_pinocchio_arm
    from stereo_servo.scene import load_scene

    scene = load_scene(name)
    r0 = kw.pop("r0", None)
    r0 = load_pinocchio_arm().tip_position(scene.initial_q) if r0 is None else np.asarray(r0)
    return scene, simulate(scene.rig, scene.model_rig, scene.contour, r0, config=controller_config(scene),
                           duration_s=scene.settings["episode"]["duration_s"], **kw)


@pytest.mark.slow
@pytest.mark.parametrize("eps", ["paper", "scenes"])
@pytest.mark.parametrize("shape", ["line", "circle"])
def test_papers_epsilon_exact_calibration(shape, eps):
    """The paper's own ε = 0.02 mm (1.45 px) with exact calibration: < 1 mm at ≥ 15 mm/s."""
    cfg = PAPER if eps == "paper" else CFG
    contour, r0 = (line_at(70), [0.7, -0.1, 0.45]) if shape == "line" else (CIRCLE, [0.7, -0.15, 0.2])
    run = simulate(rig(), rig(), contour, r0, config=cfg, duration_s=60)
    assert run.final_status is Status.COMPLETED
    m = tracking(run, cfg.epsilon_px)
    assert np.percentile(run.distance[m], 95) < 1e-3 and along_speed(run, m) >= 15e-3
    assert run.coverage() >= 0.99


@pytest.mark.slow
@pytest.mark.parametrize("name", ["helix", "helix_rotated"])
def test_helix_is_followed_over_its_whole_length_without_jumping_loops(name):
    scene, run = scene_run(name)
    assert run.final_status is Status.COMPLETED
    m = tracking(run)
    assert np.percentile(run.distance[m], 95) < 1e-3 and run.distance[m].max() < 1.5e-3
    assert run.coverage() >= 0.97
    # Monotone progress along the curve: no jump to another loop (the images cross themselves).
    ci = run.contact_index()
    ds = np.diff(run.s_contour[ci:])
    assert np.all(np.abs(ds) < 5e-3)  # < 5 mm per 33 ms step: never a jump between loops
    assert along_speed(run, m) >= 15e-3


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle", "circle_rotated"])
def test_shipped_circles_on_the_plant(name):
    scene, run = scene_run(name)
    assert run.final_status is Status.COMPLETED
    m = tracking(run)
    assert np.percentile(run.distance[m], 95) < 1e-3
    assert run.coverage(tol=1.5e-3) >= 0.95
    assert along_speed(run, m) >= 15e-3


@pytest.mark.slow
@pytest.mark.parametrize("r0", [[0.46, 0.12, 0.42], [0.46, -0.13, 0.38], [0.44, 0.10, 0.30], [0.55, -0.12, 0.45]])
def test_circle_approach_from_several_starts_reaches_the_circle_or_says_ghost(r0):
    """From outside the circle's images the approach reaches the circle itself; the status
    never claims completion while the tip sits on a ghost."""
    scene, run = scene_run("circle", r0=r0)
    assert run.final_status in (Status.COMPLETED, Status.GHOST)
    if run.final_status is Status.COMPLETED:
        assert run.coverage(tol=1.5e-3) >= 0.95
    else:
        assert run.distance[-1] > 5e-3


def test_singular_model_jacobian_is_an_error_not_a_nan():
    J = np.zeros((4, 3))
    J[:, 0] = 1.0  # rank 1: J_q' J_q singular
    with pytest.raises(ControllerError, match="singular"):
        saturated_law(np.ones(4), J, 20.0, 0.05)
    # A point on the baseline lies in both cameras' focal planes: no Jacobian at all.
    from stereo_servo.errors import ModelError

    R = rig()
    c1, c2 = (c.position for c in R.cameras)
    with pytest.raises(ModelError, match="not in front"):
        R.jacobian(0.5 * (c1 + c2))


def test_tangent_weight_one_is_the_papers_law():
    R = rig()
    J = R.jacobian(CENTER)
    e = np.array([0.3, -0.2, 0.4, 0.1])
    np.testing.assert_allclose(saturated_law(e, J, 20.0, 0.05, W=np.eye(4)), saturated_law(e, J, 20.0, 0.05))


def test_cross_track_integral_acts_across_the_contour_only_and_is_capped():
    """The integral adds gain × ∫ n·e dt along each image's normal n: a steady cross-track
    error builds a correction linearly in time, the along-contour components (the lead) are
    untouched, the correction stops at the cap, and gain 0 is the paper's law (e itself)."""
    from stereo_servo.controllers.chang.law import CrossTrackIntegral

    n = np.array([[0.0, 1.0], [np.sqrt(0.5), np.sqrt(0.5)]])
    t_along = np.array([[1.0, 0.0], [np.sqrt(0.5), -np.sqrt(0.5)]])
    e = np.concatenate([0.2 * n[0] + 2.0 * t_along[0], -0.1 * n[1] + 1.5 * t_along[1]])
    ig = CrossTrackIntegral(gain=3.0, limit_px=0.5)
    dt = 1.0 / RATE
    for k in range(11):
        out = ig.correct(e, n, k * dt)
    T = 10 * dt  # the first step only starts the clock
    for i, (en, ea) in enumerate([(0.2, 2.0), (-0.1, 1.5)]):
        d = out[2 * i : 2 * i + 2] - e[2 * i : 2 * i + 2]
        assert d @ t_along[i] == pytest.approx(0.0, abs=1e-12)  # nothing along the contour
        assert d @ n[i] == pytest.approx(3.0 * en * T)  # gain × the integral, across it
    for k in range(11, 400):  # a long steady error: the correction stops at the cap
        out = ig.correct(e, n, k * dt)
    assert (out[:2] - e[:2]) @ n[0] == pytest.approx(0.5)
    assert (out[2:] - e[2:]) @ n[1] == pytest.approx(-0.5)
    off = CrossTrackIntegral(gain=0.0)
    assert off.correct(e, n, 0.0) is e and off.correct(e, n, 1.0) is e
    for bad in (-1.0, float("inf"), float("nan")):
        with pytest.raises(ControllerError, match="integral_gain"):
            ControllerConfig(integral_gain=bad)


@pytest.mark.slow
def test_the_cross_track_integral_removes_the_offset_a_rotated_model_leaves():
    """On the plant with ideal measurements and the 20°-rotated model, the proportional law
    holds the tip's images off the contour's images while following (the lead mapped through
    the wrong Jacobian); the integral (gain 10 = k/2, the kinematic loop's ζ ≈ 0.7) drives that
    offset out, and the tip follows closer to C at the same speed."""
    import dataclasses

    from stereo_servo.episode import controller_config
    from stereo_servo.family import make_family, run_case
    from stereo_servo.scene import load_scene

    sc = load_scene("circle_rotated")
    rigs = {"rotated": (sc.rig, sc.model_rig)}
    cfg = controller_config(sc)
    cases = [c for c in make_family("closed", 8, {"exact": rigs["rotated"], **rigs}, seed=0) if c.model == "rotated"]
    p95 = {0.0: [], 10.0: []}
    for case in cases[:4]:
        offset = {}
        for gain in p95:
            ctrl = StereoServoController(sc.model_rig, config=dataclasses.replace(cfg, integral_gain=gain))
            run = simulate(sc.rig, sc.model_rig, case.contour, case.r0, controller=ctrl, duration_s=60.0)
            st = following_stats(case.contour, run.t, run.r, run.distance, run.s_contour)
            assert run.final_status is Status.COMPLETED
            p95[gain].append(st["p95_mm"])
            offset[gain] = (float(np.median(ctrl.follower.state.cross_track_px)), st["speed_mm_s"])
        assert offset[10.0][0] < 0.7 * offset[0.0][0], offset  # the images' offset from the curves
        assert offset[10.0][1] == pytest.approx(offset[0.0][1], rel=0.1)  # at the same speed
        assert p95[10.0][-1] < 1.05 * p95[0.0][-1], p95
    assert np.median(p95[10.0]) < 0.85 * np.median(p95[0.0]), p95


def test_the_loop_gain_estimate_measures_how_much_more_the_images_move_than_predicted():
    """LoopGain on synthetic steps: the true Jacobian 1.5× G_q's gives ρ = 1.5 and k's factor
    1/1.5; an exact one 1 (and so does a lagging arm, whose motion arrives late but whole); a
    smaller motion than predicted never raises k; steps without a command are skipped."""
    from stereo_servo.controllers.chang.law import LoopGain

    rng = np.random.default_rng(0)
    Jq = rng.normal(size=(4, 3)) * 2e3  # [px/m]
    dt = 1.0 / RATE
    for scale, rho in ((1.5, 1.5), (1.0, 1.0), (0.7, 0.7)):
        lg = LoopGain()
        y = np.array([300.0, 200.0, 340.0, 210.0])
        for k in range(90):
            u = 0.02 * rng.normal(size=3)
            lg.commanded(y, Jq, u, k * dt)
            y = y + scale * (Jq @ u) * dt + rng.normal(0.0, 0.05, 4)  # 0.05 px of noise
            lg.observe(y, (k + 1) * dt)
        assert lg.rho == pytest.approx(rho, rel=0.03)
        assert lg.factor == pytest.approx(1.0 / max(rho, 1.0), rel=0.03)
    lagging = LoopGain()
    y, pending = np.zeros(4), np.zeros(4)
    for k in range(120):  # each command's motion: 60% in its period, 40% in the next
        u = 0.02 * np.array([np.cos(k / 9.0), np.sin(k / 7.0), 0.3])
        lagging.commanded(y, Jq, u, k * dt)
        step = (Jq @ u) * dt
        y = y + 0.6 * step + pending
        pending = 0.4 * step
        lagging.observe(y, (k + 1) * dt)
    assert lagging.rho == pytest.approx(1.0, abs=0.05)
    held = LoopGain()
    held.commanded(np.zeros(4), Jq, np.array([0.01, 0.0, 0.0]), 0.0)
    held.observe(np.ones(4), dt)  # the first interval sets the step
    held.commanded(np.ones(4), Jq, np.array([0.01, 0.0, 0.0]), dt)
    den = held._den
    held.observe(np.ones(4) * 50.0, 5 * dt)  # four steps later, nothing commanded in between
    assert held._den == den
    off = LoopGain(enabled=False)
    off.commanded(np.zeros(4), Jq, np.ones(3), 0.0)
    off.observe(np.ones(4) * 1e3, dt)
    assert off.factor == 1.0


@pytest.mark.slow
def test_the_measured_loop_gain_brings_a_rotated_models_following_speed_back():
    """On the plant, the 20°-rotated model's commands move the tip's images 1.3–1.66× farther
    than G_q predicts and the circle is followed at ~24 mm/s; with the measured loop gain
    divided out of k it is followed at the exact model's speed, as accurately. With the exact
    model ρ is 1 and the episode is the paper's law's."""
    import dataclasses

    from stereo_servo.bench import _initial_tip
    from stereo_servo.episode import controller_config
    from stereo_servo.scene import load_scene

    out = {}
    for name in ("circle", "circle_rotated"):
        sc = load_scene(name)
        for on in (False, True):
            ctrl = StereoServoController(sc.model_rig, config=dataclasses.replace(controller_config(sc),
                                                                                  normalise_gain=on))
            run = simulate(sc.rig, sc.model_rig, sc.contour, _initial_tip(sc), controller=ctrl, duration_s=60.0)
            assert run.final_status is Status.COMPLETED
            st = following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour)
            out[name, on] = (st["speed_mm_s"], st["p95_mm"], ctrl.loop_gain.rho, run.u)
    exact_off, exact_on = out["circle", False], out["circle", True]
    assert exact_on[2] == pytest.approx(1.0, abs=1e-3)  # (the projection's curvature over a step: 1e-4)
    assert exact_on[0] == pytest.approx(exact_off[0], rel=0.01)
    assert exact_on[1] == pytest.approx(exact_off[1], rel=0.1, abs=0.005)
    rot_off, rot_on = out["circle_rotated", False], out["circle_rotated", True]
    assert 1.3 < rot_on[2] < 1.66
    assert rot_off[0] > 1.3 * exact_off[0]  # the rotated model follows too fast
    assert rot_on[0] == pytest.approx(exact_off[0], rel=0.1)  # measured gain: the exact model's speed
    assert rot_on[1] < 1.1 * rot_off[1] + 0.01  # as accurately


@pytest.mark.slow
def test_a_noisy_sensor_that_states_its_noise_does_not_stall_the_follower():
    """The Monte Carlo's stall: the shipped line on the plant with 0.25 px of pixel noise (the
    ideal sensor states it). The guard read the noise as overshoots and held k at a tenth: the
    tip crawled at 2 mm/s and covered half the line in 60 s. It completes now, on C."""
    from stereo_servo.metrics import following_stats
    from stereo_servo.plant import simulate_scene
    from stereo_servo.scene import load_scene

    sc = load_scene("line", ["episode.plant_noise_px=0.25", "episode.duration_s=60"], check_reach=False)
    run = simulate_scene(sc, seed=3)
    st = following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour)
    assert run.final_status.value == "completed" and st["coverage"] >= 0.99
    assert st["speed_mm_s"] > 10.0 and st["p95_mm"] < 1.0, st
