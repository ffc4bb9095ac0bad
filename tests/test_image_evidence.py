"""The correspondence baselines' verdict (:mod:`stereo_servo.controllers.image_evidence`): each of
its four tests turns a synthetic path that fails it into a reason, and lets the path that
passes them all (noise included) complete."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.controllers.image_evidence import MAX_EPIPOLAR_BIAS_PX, OnContourEvidence
from stereo_servo.polyline import Polyline

#: A rectified pair: the epipolar line of (u1, v1) is the row v2 = v1.
F_ROWS = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _circle(centre, r=100.0, n=720):
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.c_[centre[0] + r * np.cos(a), centre[1] + r * np.sin(a)]


def _evidence(shift2=(0.0, 0.0), F=None):
    c1 = _circle((300.0, 300.0))
    c2 = _circle((300.0 + shift2[0], 300.0 + shift2[1]))
    return OnContourEvidence((Polyline(c1, closed=True), Polyline(c2, closed=True)), tol_px=1.0, orientation=1,
                             fundamental=F)


def _lap(ev, *, frac=1.0, sense2=1, off2=(0.0, 0.0), shift2=(0.0, 0.0), noise=0.0, n=600, seed=0):
    rng = np.random.default_rng(seed)
    for a in np.linspace(0.0, 2 * np.pi * frac, n, endpoint=False):
        p1 = np.array([300 + 100 * np.cos(a), 300 + 100 * np.sin(a)])
        p2 = np.array([300 + shift2[0] + 100 * np.cos(sense2 * a), 300 + shift2[1] + 100 * np.sin(sense2 * a)])
        ev.observe(np.r_[p1, p2 + np.asarray(off2)] + rng.normal(0.0, noise, 4))
    return ev.reason()


def test_a_tip_on_both_contour_images_over_the_whole_lap_completes():
    assert _lap(_evidence()) is None


def test_a_tip_off_a_contour_image_by_more_than_the_tolerance_is_ambiguous():
    ev = _evidence()
    _lap(ev, off2=(1.5, 0.0))  # 1.5 px off image 2's circle, radially at a = 0 and less elsewhere
    assert ev.off_fraction > 0.05 and "off the contour's images" in ev.reason()


def test_a_tip_that_swept_part_of_the_contour_images_is_ambiguous():
    ev = _evidence()
    assert "swept" in _lap(ev, frac=0.8)
    assert max(ev.image_coverage) < 0.85


def test_a_tip_moving_against_the_curves_orientation_is_a_ghost():
    """Both images on their contours and swept whole, but image 2 runs the other way round."""
    assert "against the curve's orientation" in _lap(_evidence(), sense2=-1)


def test_a_bias_off_the_models_epipolar_lines_is_ambiguous_and_noise_is_not():
    # image 2's circle 0.5 px lower: every tip pair is 0.5 px off the rows G_q's F predicts
    ev = _evidence(shift2=(0.0, 0.5), F=F_ROWS)
    r = _lap(ev, shift2=(0.0, 0.5))
    assert r is not None and "epipolar" in r, r
    bias, bound = ev.epipolar_bias_px
    assert bias == pytest.approx(0.5, abs=1e-6) and bound == pytest.approx(MAX_EPIPOLAR_BIAS_PX)
    # the same pair without the bias, with 0.3 px of noise in every coordinate: no false alarm
    ev = _evidence(F=F_ROWS)
    assert _lap(ev, noise=0.3) is None, ev.reason()
    bias, bound = ev.epipolar_bias_px
    assert bias <= bound and bound > MAX_EPIPOLAR_BIAS_PX  # the median's standard error widens it


def test_no_following_sample_is_no_evidence():
    assert "no following sample" in _evidence().reason()
    with pytest.raises(ValueError, match="tol_px"):
        OnContourEvidence((Polyline(_circle((0, 0)), closed=True),) * 2, tol_px=0.0)
