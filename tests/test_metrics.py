"""The one coverage definition (metrics.coverage), used by the episode, the plant and the
families: bins of the contour's arc length visited within the tolerance."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from stereo_servo.metrics import coverage


def curve(length: float, closed: bool):
    return SimpleNamespace(length=length, closed=closed)


def test_a_continuous_pass_within_tolerance_covers_what_it_passed():
    c = curve(0.100, closed=False)  # 100 mm, 1 mm bins
    s = np.linspace(0.0, 0.050, 200)  # the first half, continuously
    assert coverage(c, s, np.zeros_like(s)) == pytest.approx(0.5, abs=0.011)
    s = np.linspace(0.0, 0.100, 200)  # all of it, the last sample exactly at the open end
    assert coverage(c, s, np.zeros_like(s)) == 1.0


def test_samples_beyond_the_tolerance_and_gaps_between_them_do_not_count():
    c = curve(0.100, closed=False)
    s = np.linspace(0.0, 0.100, 101)
    d = np.where(s < 0.030, 0.0, 5e-3)  # only the first 30 mm within 1 mm
    assert coverage(c, s, d) == pytest.approx(0.30, abs=0.011)  # bins 0–29 mm
    # two far-apart samples within tolerance are not joined through an excursion between them
    s = np.array([0.010, 0.050, 0.090])
    d = np.array([0.0, 9e-3, 0.0])
    assert coverage(c, s, d) == pytest.approx(0.02)


def test_a_closed_contour_joins_across_its_seam_the_short_way():
    c = curve(0.100, closed=True)
    s = np.array([0.098, 0.001])  # 2 mm across the seam, not 97 mm back
    assert coverage(c, s, np.zeros(2)) <= 0.05
    s = np.concatenate([np.linspace(0.090, 0.0999, 20), np.linspace(0.0, 0.010, 20)])
    assert coverage(c, s, np.zeros_like(s)) == pytest.approx(0.21, abs=0.011)


def test_bin_size_sets_the_resolution_and_nothing_is_ever_above_one():
    c = curve(0.100, closed=True)
    rng = np.random.default_rng(1)
    s = np.sort(rng.uniform(0.0, 0.100, 50))
    d = rng.uniform(0.0, 2e-3, 50)
    for bin_m in (5e-4, 1e-3, 5e-3):
        v = coverage(c, s, d, bin_m=bin_m)
        assert 0.0 <= v <= 1.0
    assert coverage(c, s, np.full(50, 1.0)) == 0.0
