"""Following through epipolar tangencies (issue 10), on the kinematic plant: the pairing map,
the honest statuses and a small random family with zero false completions."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from stereo_servo.contour import Circle, Ellipse
from stereo_servo.controllers.chang.controller import StereoServoController
from stereo_servo.status import Status
from stereo_servo.episode import controller_config
from stereo_servo.errors import SceneError
from stereo_servo.family import OTHER_RIG_NAMES, make_family, other_rigs, run_case, summarize
from stereo_servo.metrics import false_completion, following_stats
from stereo_servo.pairing import CorrespondenceTracker, EpipolarCoordinate
from stereo_servo.plant import image_contours, simulate
from stereo_servo.scene import load_scene

TILTED = Circle([0.5, 0.0, 0.4], 0.07, [0.966, 0.259, 0.0])  # 15° about the vertical axis


@pytest.fixture(scope="module")
def rigs():
    out = {}
    for model, name in (("exact", "circle"), ("rotated", "circle_rotated")):
        sc = load_scene(name)
        out[model] = (sc.rig, sc.model_rig)
    return out


@pytest.fixture(scope="module")
def config():
    return controller_config(load_scene("circle"))


def _r0():
    return np.array([0.46, 0.12, 0.42])


def _true_pairs(rig, contour, contours):
    """(s1, s2) of true corresponding points along the contour, and the image contours."""
    P = contour.dense(1e-3)
    s1 = np.array([contours[0].nearest(p).s for p in rig.cameras[0].project(P)])
    s2 = np.array([contours[1].nearest(p).s for p in rig.cameras[1].project(P)])
    return P, s1, s2


def test_epipolar_coordinate_agrees_for_both_images_of_a_point(rigs):
    rig = rigs["exact"][0]
    cs = image_contours(rig, TILTED.dense(5e-4), True)
    ec = EpipolarCoordinate(rig, cs)
    rng = np.random.default_rng(0)
    X = np.array([0.5, 0.0, 0.4]) + rng.uniform(-0.08, 0.08, (50, 3))
    t1 = ec.theta_pixels(0, rig.cameras[0].project(X))
    t2 = ec.theta_pixels(1, rig.cameras[1].project(X))
    assert np.max(np.abs(t1 - t2)) < 1e-9
    # And different epipolar planes get different values (it is a coordinate, not a constant).
    assert np.ptp(t1) > 1e-2


def test_conditioning_vanishes_at_the_epipolar_tangencies(rigs):
    rig = rigs["exact"][0]
    cs = image_contours(rig, TILTED.dense(5e-4), True)
    ec = EpipolarCoordinate(rig, cs)
    s = np.linspace(0, cs[0].length, 800, endpoint=False)
    c = ec.conditioning(0, s)
    th = ec.theta(0, s)
    # θ's extremes along the contour (the epipolar tangencies) are where the conditioning is ~0.
    for j in (int(np.argmax(th)), int(np.argmin(th))):
        assert c[j] < 0.05
    assert c.max() > 0.9


@pytest.mark.slow
@pytest.mark.parametrize("model", ["exact", "rotated"])
def test_partner_follows_the_true_correspondence_through_tangencies(rigs, model):
    true_rig, model_rig = rigs[model]
    cs = image_contours(true_rig, TILTED.dense(5e-4), True, start_shift=(0.0, 0.37))
    ec = EpipolarCoordinate(model_rig, cs)
    P, s1, s2 = _true_pairs(true_rig, TILTED, cs)
    L1, L2 = cs[0].length, cs[1].length
    S1 = np.unwrap(s1 / L1 * 2 * np.pi) * L1 / (2 * np.pi)
    S2 = np.unwrap(s2 / L2 * 2 * np.pi) * L2 / (2 * np.pi)
    d1 = 1 if S1[-1] > S1[0] else -1
    d2 = 1 if S2[-1] > S2[0] else -1
    tr = CorrespondenceTracker(ec, min_conditioning=0.2)
    k0 = int(np.argmax(ec.conditioning(0, s1)))  # start where the pairing is well conditioned
    tr.start(S1[k0], S2[k0], (d1, d2))
    errs, modes = [], set()
    n = len(P)
    for j in range(k0, k0 + n - 5):
        k = j % n
        off1 = (j // n) * d1 * L1
        off2 = (j // n) * d2 * L2
        y = np.concatenate([true_rig.cameras[0].project(P[k]), true_rig.cameras[1].project(P[k])])
        tr.observe_tip(y, S1[k] + off1)
        k1 = (k + 1) % n  # the set-point, one sample ahead of the tip
        pr = tr.partner(S1[k1] + off1 + (d1 * L1 if k1 < k else 0.0))
        modes.add(pr.mode)
        errs.append(abs(pr.s2 - (S2[k1] + off2 + (d2 * L2 if k1 < k else 0.0))))
    assert {"matched", "interpolated"} <= modes
    tol = 0.1 if model == "exact" else 0.5  # [px along image 2]
    assert np.percentile(errs, 95) < tol, np.percentile(errs, 95)


def _delta_prediction_error(rigs, model, noise_px, degree_test, ahead_px):
    """95th percentile [px] of the tracker's δ, predicted ``ahead_px`` along image 1 from the
    tip's (noisy) pixels, against the true δ there, over a lap of the tilted circle."""
    true_rig, model_rig = rigs[model]
    cs = image_contours(true_rig, TILTED.dense(5e-4), True)
    ec = EpipolarCoordinate(model_rig, cs)
    P, s1, _ = _true_pairs(true_rig, TILTED, cs)
    L1 = cs[0].length
    S1 = np.unwrap(s1 / L1 * 2 * np.pi) * L1 / (2 * np.pi)
    d1 = 1 if S1[-1] > S1[0] else -1
    Y = np.array([np.concatenate([true_rig.cameras[0].project(p), true_rig.cameras[1].project(p)]) for p in P])
    d_true = np.array([ec.epipolar_error(y) for y in Y])
    grad = float(np.median(ec.grad(1, np.linspace(0.0, cs[1].length, 100))))  # rad per px
    tr = CorrespondenceTracker(ec, degree_test=degree_test)
    tr.start(S1[0], 0.0, (d1, 1))
    rng = np.random.default_rng(0)
    errs = []
    for k in range(len(P) - 40):
        tr.observe_tip(Y[k] + rng.normal(0.0, noise_px, 4), S1[k])
        j = int(np.argmin(np.abs(S1 - (S1[k] + d1 * ahead_px))))
        if k > 40:
            errs.append(abs(tr.delta_at(S1[j]) - d_true[j]) / grad)
    return float(np.percentile(errs, 95))


@pytest.mark.slow
def test_delta_fit_keeps_only_the_terms_the_tip_supports(rigs):
    """An exact model's δ is zero plus the tip's measurement noise: a full quadratic at the
    window's edge turns that noise into a slope the tracker carries ahead to a zone's far
    anchor; the degree test keeps δ flat. A 20° model's δ varies: its terms are kept."""
    noisy_full = _delta_prediction_error(rigs, "exact", 0.05, 0.0, 30.0)  # degree_test 0: every term
    noisy = _delta_prediction_error(rigs, "exact", 0.05, 9.0, 30.0)
    assert noisy < 0.05 and noisy < noisy_full / 3, (noisy, noisy_full)
    varying_full = _delta_prediction_error(rigs, "rotated", 0.0, 0.0, 10.0)
    varying = _delta_prediction_error(rigs, "rotated", 0.0, 9.0, 10.0)
    assert varying < 1.1 * varying_full + 0.01, (varying, varying_full)


@pytest.mark.slow
@pytest.mark.parametrize("model,p95_max", [("exact", 0.3), ("rotated", 0.5)])
def test_tilted_circle_follows_within_target(rigs, config, model, p95_max):
    true_rig, model_rig = rigs[model]
    run = simulate(true_rig, model_rig, TILTED, _r0(), config=config, duration_s=40.0)
    st = following_stats(TILTED, run.t, run.r, run.distance, run.s_contour)
    assert run.final_status is Status.COMPLETED
    assert st["p95_mm"] < p95_max
    assert st["coverage"] > 0.97
    assert st["speed_mm_s"] >= 12.0  # not bought by crawling (the paper: ~15 mm/s)


@pytest.mark.slow
def test_confidence_is_logged_per_step(rigs, config):
    true_rig, model_rig = rigs["exact"]
    run = simulate(true_rig, model_rig, TILTED, _r0(), config=config, duration_s=40.0)
    following = run.status == "following"
    assert np.all(np.isnan(run.confidence[run.status == "approaching"]))
    c = run.confidence[following]
    assert np.all((c >= 0) & (c <= 1))
    assert np.any(c == 0.0) and np.any(c > 0.9)  # zones at the tangencies, matched elsewhere
    assert 0.03 < np.mean(c == 0.0) < 0.3


@pytest.mark.slow
def test_frontier_rule_no_longer_claims_completion_on_the_tilted_circle(rigs, config):
    """The equal-lead rule leaves the contour by mm near the tangencies; it must not end
    `completed` (the old false success), since nothing confirmed its pairing there."""
    true_rig, model_rig = rigs["exact"]
    cfg = dataclasses.replace(config, pairing="frontier")
    run = simulate(true_rig, model_rig, TILTED, _r0(), config=cfg, duration_s=40.0)
    st = following_stats(TILTED, run.t, run.r, run.distance, run.s_contour)
    assert st["p95_mm"] > 1.0  # it really is off the contour
    assert run.final_status is Status.AMBIGUOUS


@pytest.mark.slow
def test_random_family_has_no_false_completion(rigs, config):
    rows = []
    for fam, n in (("closed", 5), ("line", 2)):
        for case in make_family(fam, n, rigs, seed=7):
            rows.append(run_case(case, rigs, config, duration_s=45.0))
    s = summarize(rows)
    assert s["false_completions"] == 0, [r for r in rows if r["false_completion"]]
    assert s["completed"] >= 0.5 * s["n"], s["statuses"]  # the rate itself is benchmarked
    done = [r for r in rows if r["status"] == "completed"]
    assert all(r["p95_mm"] < 1.0 and r["coverage"] >= 0.95 for r in done)


def test_family_is_deterministic(rigs):
    a = make_family("closed", 3, rigs, seed=3)
    b = make_family("closed", 3, rigs, seed=3)
    for x, y in zip(a, b):
        assert x.description == y.description
        assert np.array_equal(x.r0, y.r0)
        assert np.array_equal(x.contour.dense(1e-2), y.contour.dense(1e-2))


def test_false_completion_definition():
    assert false_completion("completed", 1.2, 0.99)
    assert false_completion("completed", 0.3, 0.90)
    assert false_completion("completed", None, None)
    assert not false_completion("completed", 0.3, 0.99)
    assert not false_completion("ambiguous", 5.0, 0.5)


def test_statuses_that_end_an_episode():
    assert Status.STUCK.ends_episode and not Status.STUCK.terminal
    for s in (Status.COMPLETED, Status.GHOST, Status.DEGENERATE, Status.AMBIGUOUS):
        assert s.terminal and s.ends_episode
    for s in (Status.APPROACHING, Status.FOLLOWING):
        assert not s.ends_episode


@pytest.mark.parametrize("key,value", [("controller.pairing.enabled", "nearest"),
                                       ("controller.pairing.min_conditioning", 1.5),
                                       ("controller.pairing.min_conditioning", 0.0),
                                       ("controller.verdict.max_unverified_fraction", 1.0)])
def test_bad_pairing_keys_name_the_key(key, value):
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        load_scene("circle", {key: value})


@pytest.mark.parametrize("old,new", [("pairing", "controller.pairing.enabled"),
                                     ("min_conditioning", "controller.pairing.min_conditioning"),
                                     ("min_conditioning_floor", "MIN_CONDITIONING_FLOOR"),
                                     ("learn_epipolar", "controller.learning.enabled"),
                                     ("tangent_weight", "controller.tangent_weight.weight"),
                                     ("max_unverified_fraction", "controller.verdict.max_unverified_fraction"),
                                     ("max_chatter_fraction", "MAX_CHATTER_FRACTION")])
def test_old_flat_keys_name_what_replaced_them(old, new):
    """A scene of an earlier version: its flat key is refused with the key (or constant) that replaced it."""
    with pytest.raises(SceneError, match=rf"controller\.{old}: this key was replaced by .*{re.escape(new)}"):
        load_scene("circle", {f"controller.{old}": 0.3})


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle_tilted", "knot"])
def test_new_scenes_complete_on_the_plant(name):
    from stereo_servo.robot import load_pinocchio_arm

    sc = load_scene(name)
    r0 = load_pinocchio_arm().tip_position(sc.initial_q)
    run = simulate(sc.rig, sc.model_rig, sc.contour, r0, config=controller_config(sc),
                   duration_s=sc.settings["episode"]["duration_s"])
    st = following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour)
    assert run.final_status is Status.COMPLETED
    assert st["p95_mm"] < 0.5 and st["coverage"] > 0.97


@pytest.mark.slow
def test_long_tangency_zones_are_not_claimed_as_verified():
    """The elongated ellipse hugs the epipolar planes over ~20% of its image at each of its two
    tangencies (more than ``max_zone_fraction``): the interpolated pairing there is a guess the
    images cannot check, so the controller says so, although the guess is good here.

    The zones are those of the fixed 0.2 threshold (a sensor that states 0.05 px or more, or
    nothing). The plant's exact measurements are matched down to 0.1, where the zones are short
    enough to be verified: that episode is ``completed``, and truly on C (and so is the rendered
    one, whose vision states 0.04 px: test_episode.py)."""
    from stereo_servo.robot import load_pinocchio_arm

    sc = load_scene("ellipse_tilted")
    r0 = load_pinocchio_arm().tip_position(sc.initial_q)
    exact = simulate(sc.rig, sc.model_rig, sc.contour, r0, config=controller_config(sc),
                     duration_s=sc.settings["episode"]["duration_s"])
    st = following_stats(sc.contour, exact.t, exact.r, exact.distance, exact.s_contour)
    assert exact.final_status is Status.COMPLETED and st["p95_mm"] < 0.5 and st["coverage"] > 0.99
    cfg = dataclasses.replace(controller_config(sc), min_conditioning_floor=0.2)
    ctrl = StereoServoController(sc.model_rig, config=cfg)
    run = simulate(sc.rig, sc.model_rig, sc.contour, r0, controller=ctrl, duration_s=sc.settings["episode"]["duration_s"])
    st = following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour)
    assert run.final_status is Status.AMBIGUOUS
    assert st["p95_mm"] < 0.5 and st["coverage"] > 0.97  # it did follow; it just cannot prove it
    # The verdict says why, by cause: the long zones, each zone counted once.
    parts = ctrl.unverified_parts
    assert parts["zone_long"] > cfg.max_unverified_fraction
    assert sum(parts.values()) == pytest.approx(ctrl.unverified_fraction, abs=1e-9)
    assert "max_zone_fraction" in ctrl.ambiguous_reason and f"{100 * ctrl.unverified_fraction:.1f}%" in ctrl.ambiguous_reason
    lenient = dataclasses.replace(cfg, max_zone_fraction=0.5)
    run = simulate(sc.rig, sc.model_rig, sc.contour, r0, config=lenient, duration_s=sc.settings["episode"]["duration_s"])
    assert run.final_status is Status.COMPLETED  # the zone length alone made the difference


def _true_tangencies(rig, contour, contours, ec):
    """(s1, s2, ds2/ds1) on the image contours at each epipolar tangency of the 3-D contour
    (the extremes of θ along it; exact rig)."""
    X = contour.dense(2e-5)
    P1, P2 = rig.cameras[0].project(X), rig.cameras[1].project(X)
    th = ec.theta_pixels(0, P1)
    n, out = len(th), []
    for j in range(n):
        if (th[j] - th[j - 1]) * (th[(j + 1) % n] - th[j]) < 0:
            a, b = (j - 200) % n, (j + 200) % n  # the map's slope from points 4 mm either side
            s = [[c.nearest(P[k]).s for k in (a, j, b)] for c, P in ((contours[0], P1), (contours[1], P2))]
            ds = [(v[2] - v[0] + 0.5 * c.length) % c.length - 0.5 * c.length for v, c in zip(s, contours)]
            out.append((s[0][1], s[1][1], abs(ds[1] / ds[0])))
    return out


def test_tangency_pair_is_the_two_images_extreme_points(rigs):
    """The zone interpolation's middle pair: where θ_1 + δ and θ_2 have their extremes along
    the two image contours, which is the tangency's true pair, with the map's slope there."""
    rig = rigs["exact"][0]
    cs = image_contours(rig, TILTED.dense(5e-4), True, start_shift=(0.0, 0.37))
    ec = EpipolarCoordinate(rig, cs)
    tr = CorrespondenceTracker(ec)
    found = _true_tangencies(rig, TILTED, cs, ec)
    assert len(found) == 2
    for s1, s2, slope in found:
        (k1, c1), (k2, c2) = tr._extremum(0, s1 - 40, s1 + 40, 1, 0.0), tr._extremum(1, s2 + 40, s2 - 40, -1, 0.0)
        assert abs(k1 - s1) < 0.05 and abs(k2 - s2) < 0.05, (k1 - s1, k2 - s2)
        assert c1 * c2 > 0 and np.sqrt(c1 / c2) == pytest.approx(slope, rel=0.03)
    # No extremum where the contour crosses the epipolar planes steeply: no pair is invented.
    j = int(np.argmax(ec.conditioning(0, np.arange(0, cs[0].length, 1.0))))
    assert tr._extremum(0, j - 15, j + 15, 1, 0.0) is None


def _start_trap(case, rigs, model):
    """What the case's start shows the pairing: the image contours, the epipolar coordinate
    under G_q, the tip's images and their nearest contour points' arc lengths and conditioning.
    Cases picked from a family run assert with it that they still show the trap they were
    picked for (a change to the family's draw would otherwise make them silently easy)."""
    true_rig, model_rig = rigs[model]
    cs = image_contours(true_rig, case.contour.dense(5e-4), getattr(case.contour, "closed", True))
    coord = EpipolarCoordinate(model_rig, cs)
    y = true_rig.project(case.r0)
    s = [cs[i].nearest(y[2 * i: 2 * i + 2]).s for i in (0, 1)]
    cond = [float(coord.conditioning(i, s[i])) for i in (0, 1)]
    return cs, coord, y, s, cond


@pytest.mark.slow
def test_an_approach_into_a_tangency_zone_still_makes_contact(rigs, config):
    """Family contour 64 (a 75-mm circle, normal 17° off axis): from its start both images'
    nearest contour points lie in a tangency zone, the two rows 1.9 px apart. Eq. (4)'s pair
    there does not correspond and hides the depth, so the law settled with the tip's images
    0.6 px either side of the curves, 36 mm off C (status stuck). The approach now heads for the
    nearest well-conditioned point and its partner, and makes contact."""
    case = [c for c in make_family("closed", 65, rigs) if c.index == 64 and c.model == "exact"][0]
    cs, _, _, s, cond = _start_trap(case, rigs, "exact")
    assert max(cond) < 0.2, cond  # the trap: both nearest points inside a zone
    assert abs(cs[0].point_at(s[0])[1] - cs[1].point_at(s[1])[1]) < 3.0  # rows px apart
    true_rig, model_rig = rigs["exact"]
    run = simulate(true_rig, model_rig, case.contour, case.r0, config=config, duration_s=20.0, seed=case.index)
    assert run.final_status is not Status.STUCK
    assert np.nanmin(run.distance) < 1e-3  # contact (the old approach's closest: 34 mm)
    st = following_stats(case.contour, run.t, run.r, run.distance, run.s_contour)
    assert st["p95_mm"] is not None and st["p95_mm"] < 0.3


def _rotated_case(rigs, index):
    return [c for c in make_family("closed", index + 1, rigs) if c.index == index and c.model == "rotated"][0]


@pytest.mark.slow
def test_an_approach_whose_partner_lies_in_the_other_images_zone_makes_contact(rigs, config):
    """Family contour 111 with the 20° model (a 90×48-mm ellipse): image 2's nearest point is
    just conditioned (0.23), its partner in image 1 is not (0.13: the zones differ by image),
    and eq. (4)'s nearest pair, the old fallback, was a ghost that both images see on their
    curves: "contact" 25 mm off C after 12 steps, status degenerate. The approach now moves on
    to the nearest point well past the zone and its partner."""
    case = _rotated_case(rigs, 111)
    cond = _start_trap(case, rigs, "rotated")[4]
    assert cond[0] < 0.2 <= cond[1], cond  # the trap: the zones differ by image
    true_rig, model_rig = rigs["rotated"]
    run = simulate(true_rig, model_rig, case.contour, case.r0, config=config, duration_s=30.0, seed=case.index)
    assert run.final_status is not Status.DEGENERATE
    assert np.nanmin(run.distance) < 0.5e-3  # real contact (the old one: 25 mm off)
    st = following_stats(case.contour, run.t, run.r, run.distance, run.s_contour)
    assert st["p95_mm"] is not None and st["p95_mm"] < 1.0


@pytest.mark.slow
def test_an_approach_settled_on_both_curves_short_of_its_pair_makes_contact(rigs, config):
    """Family contour 76 with the 20° model (a 62-mm circle, normal 57° off axis): the approach
    pair (image 2's point and its partner through the tip's own epipolar error) moves with the
    tip and is never reached: the tip sat on both image curves 0.7 px from the pair in image 1
    until the stall clock said stuck. Settled within ε of both curves is eq. (5)'s contact; the
    follower and the verdict judge that pair."""
    case = _rotated_case(rigs, 76)
    assert max(_start_trap(case, rigs, "rotated")[4]) < 0.2  # the trap: it starts inside a zone
    row = run_case(case, rigs, config, duration_s=45.0)
    assert row["status"] != "stuck"
    assert row["coverage"] >= 0.95 and not row["false_completion"]


@pytest.mark.slow
def test_adaptive_jacobian_removes_the_rotated_models_following_bias(rigs, config):
    """Family closed #19 with the 20° model: Chang's fixed G_q follows a steady 0.6 mm off the
    contour (its depth gain too high, the tip 0.1-0.2 px off both image contours at a lead of
    ~2 px) and too fast; the Jacobian learnt online (``chang_adaptive``) follows the same
    contour within 0.3 mm at the exact model's speed. The family-wide rates are benchmarked
    (docs/results/tangency_adaptive.json)."""
    case = [c for c in make_family("closed", 20, rigs) if c.index == 19 and c.model == "rotated"][0]
    fixed = run_case(case, rigs, config, duration_s=45.0)
    learnt = run_case(case, rigs, config, duration_s=45.0, controller="chang_adaptive")
    assert learnt["status"] == "completed" and not learnt["false_completion"]
    assert learnt["p95_mm"] <= 0.3 and learnt["coverage"] >= 0.99
    assert fixed["p95_mm"] > 2.0 * learnt["p95_mm"]
    assert 15.0 <= learnt["speed_mm_s"] <= fixed["speed_mm_s"]  # not bought by crawling


@pytest.mark.slow
def test_run_case_builds_a_named_controller_kind(rigs, config):
    """``run_case(controller=...)`` runs that kind from its ``[controller]`` table; a key the
    kind does not have is an error naming the allowed keys."""
    from stereo_servo.errors import StereoServoError

    case = make_family("line", 1, rigs, seed=2)[0]
    row = run_case(case, rigs, config, duration_s=2.0, controller="chang_adaptive", settings={"max_update": 0.2})
    assert row["status"] in {s.value for s in Status}
    with pytest.raises(StereoServoError, match="allowed"):
        run_case(case, rigs, config, duration_s=2.0, controller="chang_adaptive", settings={"no_such_key": 1})


def _tangency_family_script():
    import importlib.util

    from stereo_servo.robot import REPO_ROOT

    spec = importlib.util.spec_from_file_location("tangency_family", REPO_ROOT / "scripts" / "tangency_family.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_tangency_family_script_runs_another_kind_and_records_it(tmp_path):
    """``--controller chang_adaptive``: the cases run with that kind, the JSON names it and
    holds its ``[controller]`` table (with the ``--set`` key applied); a key the kind does not
    have is refused with the scene's error."""
    import json

    mod = _tangency_family_script()
    out = tmp_path / "t.json"
    assert mod.main(["--controller", "chang_adaptive", "--set", "max_update=0.2", "--closed", "1", "--knot", "0",
                     "--line", "0", "--spline", "0", "-o", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["controller_kind"] == "chang_adaptive" and d["controller"]["max_update"] == 0.2
    assert "kind" not in d["controller"] and len(d["episodes"]) == 2
    with pytest.raises(SceneError, match="no_such_key"):
        mod.main(["--controller", "chang_adaptive", "--set", "no_such_key=1", "--closed", "1", "--knot", "0",
                  "--line", "0", "--spline", "0", "--quick"])


def test_whole_curve_map_pairs_a_self_crossing_knot(rigs):
    """pairing.whole_curve_map on a trefoil whose images cross themselves (family knot #3):
    the map's partner of each image-1 point is its true correspondent, to a pixel with the exact
    model and to G_q's epipolar error with the 20° one (its δ is unknown away from the tip),
    though each epipolar line meets two strands of the right orientation there."""
    from stereo_servo.controllers.chang.geometry import whole_curve_orientation
    from stereo_servo.pairing import whole_curve_map

    for model, tol in (("exact", 1.0), ("rotated", 3.0)):
        case = [c for c in make_family("knot", 4, rigs) if c.index == 3 and c.model == model][0]
        true_rig, model_rig = rigs[model]
        cs = image_contours(true_rig, case.contour.dense(5e-4), True)
        wm = whole_curve_map(EpipolarCoordinate(model_rig, cs), whole_curve_orientation(model_rig, cs), 0.2)
        assert wm is not None
        P, s1, s2 = _true_pairs(true_rig, case.contour, cs)
        L2 = cs[1].length
        err = np.abs((np.array([wm.partner(0, a) for a in s1]) - s2 + 0.5 * L2) % L2 - 0.5 * L2)
        assert np.median(err) < tol and np.percentile(err, 90) < 5 * tol, (model, np.median(err), np.percentile(err, 90))
        L1 = cs[0].length  # and back
        err1 = np.abs((np.array([wm.partner(1, b) for b in s2]) - s1 + 0.5 * L1) % L1 - 0.5 * L1)
        assert np.median(err1) < tol
    open_cs = image_contours(rigs["exact"][0], np.array([[0.45, -0.05, 0.4], [0.55, 0.05, 0.42]]), False)
    assert whole_curve_map(EpipolarCoordinate(rigs["exact"][1], open_cs), 1, 0.2) is None


@pytest.mark.slow
def test_an_approach_on_a_self_crossing_image_takes_the_corresponding_strand(rigs, config):
    """Family knot #3 (exact model): image 1's nearest point has two epipolar partners of the
    right orientation on image 2's self-crossing curve, 14 and 39 px from the tip's image. The
    nearer is another strand: the tip "contacted" a ghost 50 mm off C and followed a ghost
    branch until stuck (138 mm off). The whole-curve correspondence picks the other."""
    case = [c for c in make_family("knot", 4, rigs) if c.index == 3 and c.model == "exact"][0]
    cs, coord, y, s, _ = _start_trap(case, rigs, "exact")
    same = [a for a, slope in coord.roots(1, float(coord.theta(0, s[0])), 0.0, cs[1].length)
            if np.sign(slope) == np.sign(float(coord.slope(0, s[0])))]
    near = sorted(float(np.linalg.norm(cs[1].point_at(a) - y[2:])) for a in same)
    assert len(near) == 2 and near[1] < 60.0, near  # the trap: two strands of the right orientation
    row = run_case(case, rigs, config, duration_s=45.0)
    assert row["status"] == "completed" and not row["false_completion"]
    assert row["p95_mm"] < 0.3 and row["coverage"] >= 0.99


@pytest.mark.slow
def test_an_open_contour_ending_in_a_tangency_zone_is_paired_to_its_end_points(rigs, config):
    """Family spline #16 (exact model) ends along the epipolar planes: no conditioned pair is
    left before its end, and the map's last slope, carried on (``"extrapolated"``), put the
    tip 0.21 mm off at p95. The two images' end points correspond (the whole-curve
    assumption the end approach rests on), so the tracker now interpolates to that end pair
    (mode ``"end"``): p95 0.03 mm. Nothing past the end confirms that pairing, so the zone
    stays unconfirmed and the traversal is not claimed ``completed``.

    That is the fixed 0.2 threshold's zone (a sensor that states no noise). The plant's exact
    measurements are matched down to 0.1, so most of that stretch is matched instead, and the
    episode may end ``completed``; on C either way."""
    case = [c for c in make_family("spline", 17, rigs) if c.index == 16 and c.model == "exact"][0]
    true_rig, model_rig = rigs["exact"]
    run = simulate(true_rig, model_rig, case.contour, case.r0, config=config, duration_s=60.0, seed=case.index)
    st = following_stats(case.contour, run.t, run.r, run.distance, run.s_contour)
    assert st["p95_mm"] < 0.1 and st["coverage"] >= 0.99
    assert not false_completion(run.final_status.value, st["p95_mm"], st["coverage"])
    config = dataclasses.replace(config, min_conditioning_floor=0.2)
    ctrl = StereoServoController(model_rig, config=config)
    run = simulate(true_rig, model_rig, case.contour, case.r0, controller=ctrl, duration_s=60.0, seed=case.index)
    st = following_stats(case.contour, run.t, run.r, run.distance, run.s_contour)
    tracker = ctrl.tracker
    assert tracker is not None
    zone = tracker.open_zone()
    assert zone is not None and zone.extrapolated  # unconfirmed: it runs into the end
    assert st["p95_mm"] < 0.1 and st["coverage"] >= 0.99
    assert run.final_status is Status.AMBIGUOUS and not false_completion(run.final_status.value, st["p95_mm"], st["coverage"])
    # the last pairs lie on image 2's end, reached with image 1's
    s2_end = ctrl.contours[1].length if tracker.dirs[1] > 0 else 0.0
    assert abs(float(ctrl.follower.state.sd[1]) - s2_end) < 2.0 * config.epsilon_px


@pytest.mark.slow
@pytest.mark.parametrize("model", ["exact", "rotated"])
def test_a_zone_extrapolated_and_matched_again_is_judged_by_its_exit(rigs, config, model):
    """Held-out family spline #2 (seed 1): near its end no pair is conditioned 0.4 (the exit
    pair's requirement) within reach, so two zones carry the map's slope on
    (``extrapolated``), and both are matched again a few pixels later. Their exits were within
    0.2 mm and the tip within 0.11 mm, yet ``extrapolated`` alone made them unverified and the
    episode said ``ambiguous`` on the tip following at p95 0.13 mm (exact) and 0.24 mm (20°):
    two of the ablation's four false alarms. A zone matched again is judged by its exit jump,
    which for a slope carried on is the drift it accumulated; one never matched again (an open
    contour's last zone) stays unverified (the test above)."""
    case = [c for c in make_family("spline", 3, rigs, seed=1) if c.index == 2 and c.model == model][0]
    true_rig, model_rig = rigs[model]
    ctrl = StereoServoController(model_rig, config=config)
    run = simulate(true_rig, model_rig, case.contour, case.r0, controller=ctrl, duration_s=60.0, seed=case.index)
    st = following_stats(case.contour, run.t, run.r, run.distance, run.s_contour)
    zones = ctrl.tracker.judged_zones()
    assert any(z.extrapolated and np.isfinite(z.exit_jump_px) for z in zones)  # the case still shows its trap
    assert ctrl.tracker.open_zone() is None
    assert run.final_status is Status.COMPLETED, ctrl.ambiguous_reason
    assert st["p95_mm"] < 0.5 and st["coverage"] >= 0.99  # truly on C (ground truth)


# --- rigs that no shipped scene uses (family.other_rigs; benchmarked by scripts/rig_family.py) ---
def _other_case(rig: str, family: str, index: int, model: str, seed: int = 7):
    rigs = other_rigs(rig)
    case = [c for c in make_family(family, index + 1, rigs, seed=seed) if c.index == index and c.model == model][0]
    return case, rigs


def test_other_rigs_are_the_shipped_cameras_placed_elsewhere():
    for name in OTHER_RIG_NAMES:
        r = other_rigs(name)
        true_rig, exact = r["exact"]
        _, approx = r["approx"]
        assert exact is true_rig and r["approx"][0] is true_rig
        c = true_rig.cameras[0]
        assert c.resolution == (1280, 960) and c.focal_length == pytest.approx(12e-3)
        # both look at the family's centre; the approx model is off by a few px there
        y = true_rig.project(np.array([0.5, 0.0, 0.4]))
        assert np.allclose(y, [639.5, 479.5, 639.5, 479.5], atol=1e-6)
        assert 3.0 < np.max(np.abs(approx.project(np.array([0.5, 0.0, 0.4])) - y)) < 200.0
    with pytest.raises(ValueError, match="allowed diagonal, vertical, wide_verged"):
        other_rigs("no_such_rig")


@pytest.mark.slow
def test_a_contact_inside_a_tangency_zone_pairs_on_from_the_contact_pair():
    """Diagonal baseline, small calibration error, family closed #18 (contact 0.2-0.4
    conditioned: inside a zone). The interpolation used to start at the conditioned pair behind
    the contact and ignore the contact pair itself: the first set-point lay px behind the tip in
    image 2 and the tip followed 7 mm off C at p95 (ambiguous). It now starts at the contact
    pair, with the slope of the map behind it."""
    case, rigs = _other_case("diagonal", "closed", 18, "approx")
    row = run_case(case, rigs, controller_config(load_scene("circle")))
    assert row["p95_mm"] is not None and row["p95_mm"] < 1.0 and row["coverage"] >= 0.95
    assert not row["false_completion"]


@pytest.mark.slow
def test_an_interpolation_that_loses_its_exit_goes_on_from_its_last_pair():
    """Wide verged pair, exact model, family closed #23: inside a zone whose exit pair vanished
    (image 1 conditioned again, image 2 not yet), the map was extrapolated from the anchor
    behind the zone, 23 px behind where the interpolation had got to: the set-point jumped
    back, the tip stopped 5.6 mm off C and the episode ended stuck at 27% coverage. The
    extrapolation now goes on from the map's last pair."""
    case, rigs = _other_case("wide_verged", "closed", 23, "exact")
    row = run_case(case, rigs, controller_config(load_scene("circle")))
    assert row["status"] != "stuck" and row["coverage"] >= 0.95
    assert row["p95_mm"] < 1.0 and not row["false_completion"]


@pytest.mark.slow
def test_rig_family_script_records_each_rig_and_model(tmp_path):
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "rig_family.py"
    spec = importlib.util.spec_from_file_location("rig_family", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "r.json"
    assert mod.main(["--closed", "1", "--knot", "0", "--line", "1", "--spline", "0", "--rigs", "vertical",
                     "-o", str(out)]) == 0
    d = json.loads(out.read_text())
    assert {(r["rig"], r["model"], r["family"]) for r in d["episodes"]} == {
        ("vertical", m, f) for m in ("exact", "approx") for f in ("closed", "line")}
    assert set(d["summary"]) == {f"vertical/{m}/{f}" for m in ("exact", "approx") for f in ("closed", "line")}
    assert d["command"].startswith("python scripts/rig_family.py")


@pytest.mark.slow
def test_an_open_contour_is_approached_at_its_end_that_is_not_degenerate():
    """Diagonal baseline, exact model, family spline #4: the nearer end runs within 5° of an
    epipolar plane, so contact there ended ``degenerate`` at once (1.6% covered). The other
    end is not degenerate: the approach now heads there and the tip follows the spline."""
    case, rigs = _other_case("diagonal", "spline", 4, "exact")
    config = controller_config(load_scene("circle"))
    ctrl = StereoServoController(rigs["exact"][1], config=config)
    run = simulate(*rigs["exact"], case.contour, case.r0, controller=ctrl, duration_s=60.0, seed=case.index)
    st = following_stats(case.contour, run.t, run.r, run.distance, run.s_contour)
    assert run.final_status is not Status.DEGENERATE
    assert st["coverage"] >= 0.95 and st["p95_mm"] < 1.0
    assert not false_completion(run.final_status.value, st["p95_mm"], st["coverage"])
    angles = ctrl.approach._end_angles
    assert min(angles) < config.min_epipolar_angle_deg <= max(angles)  # one end degenerate, one not


@pytest.mark.slow
def test_an_open_contours_orientation_takes_the_models_error_at_the_tip_off():
    """Wide verged pair with the calibration error (2°, 4 px: 20-25 px of reprojection residual
    on every pair), family line #4, 12° from the epipolar plane: the two end pairings' residuals
    differed by 0.7 px of ~46, and the plain rule paired the wrong ends; the tip headed for a
    point far off the line and the episode ended ``stuck`` before contact. The tip's two pixels
    always correspond, so G_q's residual there is its own error: taken off, the true pairing's
    residual is a few px against tens, and the line is followed."""
    from stereo_servo.controllers.chang.geometry import whole_curve_orientation

    case, rigs = _other_case("wide_verged", "line", 4, "approx")
    true_rig, model_rig = rigs["approx"]
    contours = image_contours(true_rig, case.contour.dense(1e-3), False)
    tip = true_rig.project(case.r0)
    assert whole_curve_orientation(model_rig, contours) == -1  # the plain rule: wrong ends
    assert whole_curve_orientation(model_rig, contours, tip) == 1  # the polylines run the same way
    row = run_case(case, rigs, controller_config(load_scene("circle")))
    assert row["status"] != "stuck" and row["coverage"] >= 0.95 and row["p95_mm"] < 0.5
    assert not row["false_completion"]


@pytest.mark.slow
@pytest.mark.parametrize("model", ["exact", "approx"])
def test_a_stretch_along_one_cameras_rays_is_followed_not_cut_across(model):
    """Diagonal baseline, family spline #6 of seed 3 (a family never tuned on): just after
    contact the spline runs nearly along camera 1's rays, so image 1 shows 30 mm of it within
    a few pixels. Image 1's frontier ran 30 mm ahead of the tip, its partner landed 25 px ahead
    in image 2, and the law drove the tip straight at that pair, across the bend: 4.5 mm off C,
    27% of the spline never traversed, and yet ``completed`` (a false completion, p95 3.5 mm).
    Image 2 now leads where image 1's pair lies beyond the law's proportional range, paired
    back by the map read backwards: the tip follows the bend."""
    case, rigs = _other_case("diagonal", "spline", 6, model, seed=3)
    config = controller_config(load_scene("circle"))
    ctrl = StereoServoController(rigs[model][1], config=config)
    run = simulate(*rigs[model], case.contour, case.r0, controller=ctrl, duration_s=60.0, seed=case.index)
    st = following_stats(case.contour, run.t, run.r, run.distance, run.s_contour)
    assert ctrl.follower.state.lead_limited > 0  # image 2 led through the foreshortened stretch
    assert st["p95_mm"] < 0.5 and st["max_mm"] < 1.5 and st["coverage"] >= 0.95
    assert run.final_status is Status.COMPLETED
    assert not false_completion(run.final_status.value, st["p95_mm"], st["coverage"])


def test_arcs_the_chain_closes_over_are_counted_as_skipped():
    """The chain may close a gap to a falsified rectangle ahead of it (the tip reached a pair a
    little beyond the frontier); the arc in the gap was never within ε of the tip's image, so
    it is counted, per image, as skipped, and the verdict does not count it as traversed."""
    from stereo_servo.controllers.chang.falsifier import Falsifier
    from stereo_servo.polyline import Polyline

    line = Polyline(np.stack([np.linspace(0.0, 100.0, 101), np.zeros(101)], axis=1), closed=False)
    f = Falsifier((line, line))
    f.falsify((0.0, 3.0), (0.0, 3.0), extend_chain=True)
    f.falsify((2.0, 5.0), (2.5, 5.5), extend_chain=True, gap=30.0)  # overlapping: nothing skipped
    assert f.skipped == [0.0, 0.0]
    f.falsify((6.0, 9.0), (25.5, 28.5), extend_chain=True, gap=30.0)  # image 2 jumped 20 px ahead
    assert f.skipped == pytest.approx([1.0, 20.0])
    assert f.chain == [[0.0, 9.0], [0.0, 28.5]]
    f.falsify((70.0, 73.0), (70.0, 73.0), extend_chain=True, gap=30.0)  # beyond the gap: not joined
    assert f.skipped == pytest.approx([1.0, 20.0]) and f.chain == [[0.0, 9.0], [0.0, 28.5]]


@pytest.mark.slow
def test_a_zone_whose_exit_showed_the_pair_off_counts_twice_unless_the_tip_stayed_on_c():
    """The verdict's unverified arc: a zone verified by its exit counts nothing, an unconfirmed
    one (too long) its length, one whose exit jump exceeds MAX_EXIT_JUMP_MM its length twice
    (the zone and the tip's way back to C), unless the tip's own images kept it within
    max_tip_deviation_mm (then nothing; not when the zone's own weak matches contradicted its
    map, which the tip's samples are measured against); a zone whose exit was on the map but
    whose tip's images put it off counts twice too; and the parts by cause add up to the total. In the
    run itself every closed zone was judged on samples of the tip."""
    from stereo_servo.pairing import Zone

    sc = load_scene("circle")
    cfg = controller_config(sc)
    ctrl = StereoServoController(sc.model_rig, config=cfg)
    r0 = np.asarray(sc.contour.point(0.25 * sc.contour.length)) + [0.0, 0.0, 0.004]
    run = simulate(sc.rig, sc.model_rig, sc.contour, r0, controller=ctrl, duration_s=60.0)
    assert run.final_status is Status.COMPLETED
    fol = ctrl.follower
    judged = [z for z in fol.state.tracker.judged_zones() if not z.unanchored]
    assert judged and all(z.tip_samples and math.isfinite(z.tip_deviation_px) for z in judged)
    L = fol.contours[0].length
    y = run.y[-1]
    fol.depth_per_px = lambda y: 1e-3  # 1 mm of depth per pixel: evidence in px reads as mm
    lim = cfg.max_tip_deviation_mm

    def tip(dev_mm):  # twenty samples of the tip, deviations in px and in mm
        return tuple((float(k), dev_mm, dev_mm) for k in range(20))

    long_px = cfg.max_zone_fraction * L + 5.0
    tr = CorrespondenceTracker(fol.epipolar)
    tr.zones = [Zone(0.0, 20.0, 1.0, False, tip_samples=tip(0.1)),  # verified: 1 mm < 1.5 mm
                Zone(30.0, 30.0 + long_px, 0.2, False, tip_samples=tip(0.1)),  # too long
                # as long, but the union of G_q's tangency and the learnt one: two thirds of it
                # a tangency only on G_q's word, so not too long
                Zone(700.0, 700.0 + long_px, 0.2, False, tip_samples=tip(0.1), degenerate_px=long_px / 3),
                Zone(300.0, 310.0, 4.0, False, tip_samples=tip(0.5 * lim)),  # pair off, tip on C
                Zone(400.0, 410.0, -2.0, False, tip_samples=tip(2.0 * lim)),  # pair and tip off
                Zone(500.0, 506.0, 3.0, False),  # pair off, the tip never seen
                # exit on the map, its weak matches inside off it: the tip's samples, measured
                # against that map, cannot forgive it
                Zone(600.0, 608.0, 0.5, False, inconsistency_px=3.0, tip_samples=tip(0.5 * lim),
                     refit_inconsistency_px=2.5),
                # exit on the map, the tip's own images off: they accuse it whatever the exit said
                Zone(800.0, 805.0, 0.5, False, tip_samples=tip(2.0 * lim))]
    fol.state.tracker = tr
    assert fol.unverified_px(y) == pytest.approx(long_px + 2 * 10.0 + 2 * 6.0 + 2 * 8.0 + 2 * 5.0)
    parts = fol.unverified_parts(y)
    assert parts["zone_long"] == pytest.approx(long_px / L)
    assert parts["zone_evidence"] == pytest.approx(29.0 / L) and parts["zone_recovery"] == pytest.approx(29.0 / L)
    assert sum(parts.values()) == pytest.approx(fol.unverified_px(y) / L)


def test_the_refit_inconsistency_judges_weak_matches_against_the_map_the_exit_corrected():
    """A zone's weak matches are judged against the interpolated pairs with the exit's jump
    blended in (0 at the zone's start, all of it at its end), the map the tip's samples are
    measured against: a match the correction explains counts nothing, one it does not counts
    its excess over twice its expected error; either direction along image 1."""
    from stereo_servo.pairing import _weak_match_excess

    assert _weak_match_excess((), 1, 0.0, 10.0, 2.0) == 0.0
    # halfway along, the correction is 1 px: a match 1 px above the interpolation is explained
    assert _weak_match_excess([(5.0, 100.0, 101.0, 0.2)], 1, 0.0, 10.0, 2.0) == pytest.approx(0.0)
    # ... one 1 px below is 2 px off the corrected map, 1.8 px past its expected error
    assert _weak_match_excess([(5.0, 100.0, 99.0, 0.2)], 1, 0.0, 10.0, 2.0) == pytest.approx(1.8)
    # image 1 walked backwards (d1 = -1): the zone runs from 10 down to 0, u = 0.8 at s1 = 2
    assert _weak_match_excess([(2.0, 50.0, 50.0, 0.0)], -1, 10.0, 0.0, 1.0) == pytest.approx(0.8)
    # the largest of several; the jump alone (no weak match off) is not an inconsistency
    W = [(1.0, 10.0, 10.1, 0.0), (9.0, 20.0, 21.8, 0.0)]
    assert _weak_match_excess(W, 1, 0.0, 10.0, 2.0) == pytest.approx(max(abs(0.2 - 0.1), abs(1.8 - 1.8)))


# --- the matching threshold follows the sensor's stated noise (pairing.matching_conditioning) ---
def test_matching_threshold_follows_the_stated_noise():
    from stereo_servo.pairing import MATCH_TOLERANCE_PX, matching_conditioning

    assert matching_conditioning(0.2, 0.1, None) == 0.2  # not stated (rendered vision): fixed
    assert matching_conditioning(0.2, 0.1, 0.0) == 0.1  # exact: down to the floor
    assert matching_conditioning(0.2, 0.1, 0.05) == 0.2  # 0.05 px: as before
    assert matching_conditioning(0.2, 0.1, 0.03) == pytest.approx(0.03 / MATCH_TOLERANCE_PX)
    assert matching_conditioning(0.2, 0.1, 1.0) == 0.2  # never above min_conditioning
    assert matching_conditioning(0.2, 0.3, 0.0) == 0.2  # a floor above it: fixed


def _near_epipolar_line(rigs):
    """Family line #6 (20° model): 72 mm, 8° from an epipolar plane, so both images cross the
    epipolar lines at a sine of 0.13 all along."""
    return [c for c in make_family("line", 7, rigs) if c.index == 6 and c.model == "rotated"][0]


@pytest.mark.slow
def test_a_line_near_an_epipolar_plane_is_matched_when_the_sensor_is_exact(rigs, config):
    """Below the 0.2 threshold the whole line is one tangency zone, interpolated from the contact
    pair to the end pair; the map's slope changes by 10% along it (the true cameras verge, G_q
    is parallel), so the straight interpolation put the pair 1.8 px off mid-line and the tip
    1.9 mm off C (the episode ended ``ambiguous``, 29% coverage). The plant's ideal sensor
    states 0 px of noise, so the tracker matches down to the floor (0.1): on C (within the 20°
    model's steady depth bias), ``completed``."""
    case = _near_epipolar_line(rigs)
    true_rig, model_rig = rigs["rotated"]
    out = {}
    for floor in (0.1, 0.2):
        ctrl = StereoServoController(model_rig, config=dataclasses.replace(config, min_conditioning_floor=floor))
        run = simulate(true_rig, model_rig, case.contour, case.r0, controller=ctrl, duration_s=60.0, seed=case.index)
        assert ctrl.measurement_noise_px == 0.0  # the ideal sensor stated it through the loop
        out[floor] = (run, following_stats(case.contour, run.t, run.r, run.distance, run.s_contour), ctrl)
    run, st, ctrl = out[0.1]
    tr = ctrl.tracker
    assert tr.min_conditioning == 0.1 and tr.anchor_conditioning == 0.2 and tr.open_zone() is None
    assert sum(z.length_px for z in tr.zones) < 3.0  # only the contact's own step or two
    assert run.final_status is Status.COMPLETED
    assert st["p95_mm"] < 0.6 and st["coverage"] >= 0.99  # the 20° model's steady bias (0.46 mm) is left
    run, st, ctrl = out[0.2]  # a fixed threshold: the zone from contact to the end, honestly unconfirmed
    assert ctrl.tracker.min_conditioning == 0.2 and ctrl.tracker.open_zone() is not None
    assert st["p95_mm"] > 1.0 and run.final_status is not Status.COMPLETED


@pytest.mark.slow
def test_noisy_or_unstated_measurements_keep_the_fixed_threshold(rigs, config):
    """0.05 px of noise matches at 0.2 as before, and contours the sensor
    was handed (accuracy unknown) state nothing: the floor then has no effect at all, the runs
    are the same to the bit as with the floor at the threshold."""
    case = _near_epipolar_line(rigs)
    true_rig, model_rig = rigs["rotated"]
    given = image_contours(true_rig, case.contour.dense(5e-4), False, start_shift=(0.0, 0.37))

    def go(floor, **kw):
        ctrl = StereoServoController(model_rig, config=dataclasses.replace(config, min_conditioning_floor=floor))
        run = simulate(true_rig, model_rig, case.contour, case.r0, controller=ctrl, duration_s=8.0, seed=1, **kw)
        return ctrl, run

    for kw, stated in (({"noise_px": 0.05}, 0.05), ({"contours": given}, None)):
        ctrl, run = go(0.1, **kw)
        assert ctrl.measurement_noise_px == stated and ctrl.tracker.min_conditioning == 0.2
        _, ref = go(0.2, **kw)
        np.testing.assert_array_equal(run.u, ref.u)


def test_a_sensor_that_states_nothing_leaves_the_threshold_fixed(rigs, config):
    """The loop hands the controller the sensor's ``measurement_noise_px``, None where the sensor
    has none, whatever the controller held before. The rendered sensor states the scene's
    ``vision.stated_noise_px``."""
    from stereo_servo.errors import ControllerError
    from stereo_servo.loop import run_loop
    from stereo_servo.plants import KinematicPlant
    from stereo_servo.sensors import IdealSensor, RenderedSensor
    from stereo_servo.world import build_world

    sc = load_scene("line")
    rendered = RenderedSensor(sc, build_world(sc), np.random.default_rng(0))
    assert rendered.measurement_noise_px == sc.config.vision.stated_noise_px == 0.04
    case = _near_epipolar_line(rigs)
    true_rig, model_rig = rigs["rotated"]
    contours = image_contours(true_rig, case.contour.dense(5e-4), False)
    plant = KinematicPlant(case.r0)
    ideal = IdealSensor(true_rig, lambda: plant.r, contours, contours_exact=True)

    class Unstated:  # the ideal sensor's data, no stated noise
        acquire, capture, measure = ideal.acquire, ideal.capture, ideal.measure

    ctrl = StereoServoController(model_rig, config=config)
    ctrl.measurement_noise_px = 0.0
    run_loop(Unstated(), ctrl, plant, steps=3, dt=1 / 30)
    assert ctrl.measurement_noise_px is None
    for bad in (float("nan"), -0.1, True, "0.05"):
        with pytest.raises(ControllerError, match="measurement_noise_px"):
            ctrl.measurement_noise_px = bad
    ctrl.measurement_noise_px = np.float32(0.05)  # any real number
    assert ctrl.measurement_noise_px == pytest.approx(0.05)


def test_a_low_conditioned_match_anchors_the_map_only_with_a_plausible_slope(rigs):
    """Below the anchors' conditioning a match's slope is a ratio of two small numbers: it is
    kept only within a factor 2 of the last slope; at or above it, any slope is kept."""
    true_rig, model_rig = rigs["exact"]
    contours = image_contours(true_rig, TILTED.dense(5e-4), True)
    tr = CorrespondenceTracker(EpipolarCoordinate(model_rig, contours), min_conditioning=0.1, anchor_conditioning=0.2)
    assert tr._anchor_slope(1.5, 0.15, 1.0) == 1.5
    assert tr._anchor_slope(6.1, 0.13, 0.97) == 0.97
    assert tr._anchor_slope(0.4, 0.13, 1.0) == 1.0
    assert tr._anchor_slope(None, 0.5, 1.0) == 1.0
    assert tr._anchor_slope(6.1, 0.25, 0.97) == 6.1


@pytest.mark.slow
def test_a_pair_off_at_the_exit_with_the_tip_on_c_is_verified(rigs, config):
    """Family spline #5 (exact model): where its image runs along the epipolar lines the
    set-point pair's exit showed it more than MAX_EXIT_JUMP_MM off, and the exit-jump rule
    alone said ``ambiguous`` (23% unverified) although the tip followed at p95 0.34 mm. The
    tip's own two images kept it within max_tip_deviation_mm there, measured no smaller than
    its true distance to C: ``completed``."""
    from stereo_servo.controllers.chang.layers.verdict import MAX_EXIT_JUMP_MM

    case = [c for c in make_family("spline", 10, rigs) if c.index == 5 and c.model == "exact"][0]
    true_rig, model_rig = rigs["exact"]
    ctrl = StereoServoController(model_rig, config=config)
    run = simulate(true_rig, model_rig, case.contour, case.r0, controller=ctrl, duration_s=60.0, seed=case.index)
    st = following_stats(case.contour, run.t, run.r, run.distance, run.s_contour)
    assert st["p95_mm"] <= 0.5 and st["coverage"] >= 0.99
    fol = ctrl.follower
    mm_per_px = fol.depth_per_px(run.y[-1]) * 1e3
    off = [z for z in fol.state.tracker.judged_zones()
           if math.isfinite(z.evidence_px) and z.evidence_px * mm_per_px > MAX_EXIT_JUMP_MM]
    assert off and all(z.tip_samples for z in off)  # the pair was off at an exit ...
    measured = max(dev_mm for z in off for _, _, dev_mm in z.tip_samples)
    true_max = 1e3 * float(np.max(np.asarray(run.distance)[run.contact_index():]))
    assert true_max <= measured <= config.max_tip_deviation_mm  # ... the tip was not, measured conservatively
    assert run.final_status is Status.COMPLETED
