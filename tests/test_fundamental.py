"""The epipolar geometry learnt from the tip's own pixel pairs (stereo_servo.fundamental, issue
10): the fit, its degeneracy measure, the coordinate it gives the pairing, the learner's
checks, and what it does on the plant."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.fundamental import (EpipolarLearner, FundamentalCoordinate, epipolar_distances,
                                      fit_fundamental, rig_fundamental)
from stereo_servo.metrics import following_stats
from stereo_servo.plant import image_contours, simulate_scene
from stereo_servo.scene import load_scene


@pytest.fixture(scope="module")
def rotated():
    return load_scene("circle_rotated")


def _points(rng, n, centre=(0.5, 0.0, 0.4), spread=0.08):
    return np.asarray(centre) + rng.uniform(-spread, spread, size=(n, 3))


def _pixels(rig, P):
    return rig.cameras[0].project(P), rig.cameras[1].project(P)


def test_a_rigs_fundamental_matrix_holds_its_projections(rotated):
    rng = np.random.default_rng(0)
    for rig in (rotated.rig, rotated.model_rig):
        x1, x2 = _pixels(rig, _points(rng, 50))
        d = epipolar_distances(rig_fundamental(rig), x1, x2)
        assert np.abs(d).max() < 1e-6  # [px]
    # and the 20° model's does not hold the true cameras' (G_q's epipolar error)
    x1, x2 = _pixels(rotated.rig, _points(rng, 50))
    assert np.abs(epipolar_distances(rig_fundamental(rotated.model_rig), x1, x2)).max() > 0.5


def test_the_fit_recovers_the_true_geometry_from_correspondences(rotated):
    rng = np.random.default_rng(1)
    x1, x2 = _pixels(rotated.rig, _points(rng, 200))
    fit = fit_fundamental(x1, x2)
    t1, t2 = _pixels(rotated.rig, _points(rng, 100))  # points it never saw
    assert np.abs(epipolar_distances(fit.F, t1, t2)).max() < 1e-6
    noisy = fit_fundamental(x1 + rng.normal(0.0, 0.05, x1.shape), x2 + rng.normal(0.0, 0.05, x2.shape))
    assert np.sqrt(np.mean(epipolar_distances(noisy.F, t1, t2) ** 2)) < 0.05
    assert fit_fundamental(x1[:7], x2[:7]) is None


def test_the_sampson_jacobian_is_its_finite_difference():
    from stereo_servo.fundamental import _sampson, _sampson_jacobian

    rng = np.random.default_rng(5)
    p = np.c_[rng.normal(size=(30, 2)), np.ones(30)]
    q = np.c_[p[:, :2] + rng.normal(0.0, 0.1, (30, 2)) + [0.3, 0.0], np.ones(30)]
    g = rng.normal(size=9)
    h = 1e-7
    fd = np.array([(_sampson(g + e, p, q) - _sampson(g - e, p, q)) / (2 * h) for e in np.eye(9) * h]).T
    J = _sampson_jacobian(g, p, q)
    assert J.shape == (32, 9)
    assert np.allclose(J, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_points_on_one_plane_are_reported_as_not_fixing_the_geometry(rotated):
    """Points on a plane (the tip's path along a straight line and its approach) satisfy a
    whole family of fundamental matrices: the fit's null ratio says so."""
    rng = np.random.default_rng(2)
    general = fit_fundamental(*_pixels(rotated.rig, _points(rng, 200)))
    uv = rng.uniform(-0.08, 0.08, size=(200, 2))
    plane = np.array([0.5, 0.0, 0.4]) + uv[:, :1] * np.array([0.3, 1.0, 0.0]) + uv[:, 1:] * np.array([0.0, 0.2, 1.0])
    x1, x2 = _pixels(rotated.rig, plane)
    flat = fit_fundamental(x1 + rng.normal(0, 0.03, x1.shape), x2 + rng.normal(0, 0.03, x2.shape))
    assert general.null_ratio > 100.0
    assert flat is None or flat.null_ratio < 2.0


def test_the_learnt_coordinate_is_the_same_for_both_images_of_a_point(rotated):
    rig = rotated.rig
    contours = image_contours(rig, rotated.contour.dense(5e-4), True)
    coord = FundamentalCoordinate(rig_fundamental(rig), contours, np.array([640.0, 480.0]))
    rng = np.random.default_rng(3)
    x1, x2 = _pixels(rig, _points(rng, 40))
    th1, th2 = coord.theta_pixels(0, x1), coord.theta_pixels(1, x2)
    assert np.allclose(th1, th2, rtol=0, atol=1e-6 * np.ptp(th1))
    # a point off the other's epipolar line has another coordinate
    assert not np.allclose(coord.theta_pixels(1, x2 + [0.0, 2.0]), th1, rtol=0, atol=1e-3 * np.ptp(th1))
    # and the conditioning vanishes where the contour image runs along the learnt epipolar lines
    assert coord._tables[0]["cond"].min() < 0.05 < coord._tables[0]["cond"].max()


def _feed(learner, rig, P, noise, rng):
    for p in P:
        y = np.concatenate(rig.project(p).reshape(2, 2)) + rng.normal(0.0, noise, 4)
        learner.add(y)


@pytest.mark.slow
def test_the_learner_adopts_the_geometry_only_when_it_predicts_and_g_q_does_not(rotated):
    rng = np.random.default_rng(4)
    contour = rotated.contour
    images = image_contours(rotated.rig, contour.dense(5e-4), True)
    on_c = contour.point(np.linspace(0.0, 0.9 * contour.length, 600))
    # The samples on the circle and a straight approach ending on it are a critical
    # configuration (one ruled quadric holds the conic, the line and both camera centres): they
    # do not fix the geometry, and the learner refuses it.
    critical = np.concatenate([np.linspace([0.46, 0.12, 0.42], on_c[0], 40), on_c])
    planar = EpipolarLearner(rotated.model_rig, images)
    _feed(planar, rotated.rig, critical, 0.03, rng)
    assert planar.refits > 10 and planar.adopted == 0
    # The tip's path in an episode leaves that configuration (its approach under the 20°
    # model curves; it follows C within tenths of a mm): after half a turn its samples fix the
    # geometry.
    run = simulate_scene(rotated, noise_px=0.03, seed=0)
    path = run.y[np.isfinite(run.y).all(axis=1)]
    lr = EpipolarLearner(rotated.model_rig, images)
    for y in path:
        lr.add(y)
    # the 20°-rotated model: G_q's epipolar error is px, the learnt geometry's hundredths
    assert lr.coordinate is not None and lr.adopted > 0
    t1, t2 = _pixels(rotated.rig, contour.dense(2e-3))
    err = epipolar_distances(lr.F, t1, t2)
    assert np.abs(err).max() < 0.05
    assert np.abs(epipolar_distances(lr.Fq, t1, t2)).max() > 20 * np.abs(err).max()
    assert lr.check["forward_px"] < 0.1 and lr.check["gq_px"] > 0.3
    # an exact model: G_q predicts as well, nothing is adopted
    exact = EpipolarLearner(rotated.rig, images)
    for y in path:
        exact.add(y)
    assert exact.refits > 10 and exact.adopted == 0 and exact.coordinate is None
    # ... and where G_q already predicts the held-out stretch the two fits are skipped (they
    # could not pass); the 20° model's held-out stretches never were
    assert exact.unfitted > 0.5 * exact.refits and exact.check["fit_px"] is None
    assert lr.unfitted == 0
    # a straight path (all samples on one plane with the approach: a family of geometries
    # holds them): refused
    flat = EpipolarLearner(rotated.model_rig, images)
    _feed(flat, rotated.rig, np.linspace([0.45, -0.1, 0.35], [0.55, 0.1, 0.45], 600), 0.03, rng)
    assert flat.refits > 10 and flat.adopted == 0
    # a generic space curve: what it adopts holds the contour's true pairs
    t = np.linspace(0.0, 1.0, 600)
    curve = np.c_[0.5 + 0.05 * np.sin(3 * np.pi * t), 0.08 * np.cos(2 * np.pi * t), 0.4 + 0.06 * np.sin(5 * np.pi * t)]
    gen = EpipolarLearner(rotated.model_rig, images)
    worst = 0.0
    for p in curve:
        gen.add(np.concatenate(rotated.rig.project(p).reshape(2, 2)) + rng.normal(0.0, 0.03, 4))
        if gen.F is not None:
            worst = max(worst, float(np.abs(epipolar_distances(gen.F, t1, t2)).max()))
    assert gen.adopted > 0 and worst < 0.1
    # non-finite measurements are not samples
    n = lr._n
    lr.add(np.array([np.nan, 1.0, 2.0, 3.0]))
    assert lr._n == n


@pytest.mark.slow
def test_the_learnt_geometry_keeps_the_rotated_circles_tangency_pairs(rotated):
    """On the plant with 0.03 px of tip noise the 20° circle's p95 is set by its tangency
    passages, where δ's extrapolation errs; with the learnt geometry giving the tangency pair
    and the pair past the zone once it predicts (after the first zone), p95 falls, on every seed,
    at the same speed, and the exact model's episode is the same to the bit."""
    out = {}
    for learn in (False, True):
        sc = load_scene("circle_rotated", [f"controller.learning.enabled={str(learn).lower()}"])
        for seed in range(3):
            run = simulate_scene(sc, noise_px=0.03, seed=seed)
            st = following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour)
            assert run.final_status.value == "completed"
            out[learn, seed] = (st["p95_mm"], st["speed_mm_s"])
        if learn:
            assert run.controller.follower.learner.adopted > 0
    for seed in range(3):
        assert out[True, seed][0] < out[False, seed][0] - 0.03, out
        assert out[True, seed][1] == pytest.approx(out[False, seed][1], rel=0.05)
    for noise in (0.03, 0.0):  # (noise-free, G_q's and the fit's residuals are both ~1e-10 px)
        runs = [simulate_scene(load_scene("circle", [f"controller.learning.enabled={v}"]), noise_px=noise, seed=0)
                for v in ("false", "true")]
        assert np.array_equal(runs[0].r, runs[1].r)
        lr = runs[1].controller.follower.learner
        assert lr.adopted == 0 and lr.unfitted > 0.5 * lr.refits
