"""The verdict's residual evidence: a tip whose images rest a steady fraction of a pixel off the
two curves, where that fraction allows millimetres off C, is not `completed`.

Found by the comparison's ladders (comparison.json at 4f82b70): under a 20° outward verge of both
cameras, or a 10° roll of one or both about the optical axis, G_q's equilibrium sits off C. The
tip followed 1–3 mm off it with both images 0.2–0.3 px off the curves, inside the median-offset
test's 0.36 px, and `chang` said `completed` on five plant cases (`chang_arm` on two more)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from stereo_servo.controllers.chang.follow import residual_offsets
from stereo_servo.controllers.chang.layers.verdict import (MAX_RESIDUAL_OFFSET_FRACTION, MAX_RESIDUAL_OFFSET_MM,
                                                           MIN_RESIDUAL_CONDITIONING, RESIDUAL_CHUNKS)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

PX_PER_MM = 1e3  # rows below are in px/m: 1 px/mm


def _rows(n: int, weak_px_per_mm: float) -> np.ndarray:
    """(n, 2, 3) G_q rows with singular values 2 and ``weak`` px/mm (the tangent is z)."""
    return np.tile(np.array([[2.0, 0.0, 0.0], [0.0, weak_px_per_mm, 0.0]]) * PX_PER_MM, (n, 1, 1))


def test_zero_mean_noise_allows_no_offset():
    rng = np.random.default_rng(0)
    d = rng.normal(0.0, 0.3, size=(1600, 2))  # 0.3 px of noise, no bias
    out = residual_offsets(d, _rows(1600, 0.3), RESIDUAL_CHUNKS, MIN_RESIDUAL_CONDITIONING)
    assert len(out) == RESIDUAL_CHUNKS
    # three standard errors cover the noise's mean in (almost) every chunk
    assert np.mean(np.array(out) > MAX_RESIDUAL_OFFSET_MM) <= MAX_RESIDUAL_OFFSET_FRACTION


def test_a_steady_residual_counts_in_the_worst_direction():
    # 0.3 px off in image 1, whose row is the strong one (2 px/mm): the minimum-norm offset is
    # 0.15 mm, but the weak direction (0.3 px/mm) allows 1 mm, and that is the evidence
    d = np.tile([0.3, 0.0], (800, 1))
    out = residual_offsets(d, _rows(800, 0.3), 8, MIN_RESIDUAL_CONDITIONING)
    assert out == pytest.approx([1.0] * 8)


def test_a_tangency_chunk_is_left_to_the_zone_tests():
    d = np.tile([0.005, 0.005], (400, 1))  # a perfect plant's polyline error
    rows = _rows(400, 0.3)
    rows[100:200, 1] = rows[100:200, 0] * [1.0, 0.004, 0.0] / 2.0  # the two rows nearly parallel
    out = residual_offsets(d, rows, 4, MIN_RESIDUAL_CONDITIONING)
    assert math.isnan(out[1]) and all(math.isfinite(v) and v < 0.05 for v in (out[0], out[2], out[3]))


# The comparison's false completions (plant): all end `ambiguous` now, the residual named.
FALSE_BEFORE = [("helix", "chang", "rotation", -20.0), ("ellipse_tilted", "chang", "rotation_roll", 10.0),
                ("knot", "chang", "rotation_right_roll", -10.0), ("knot", "chang_arm", "rotation_right_roll", 10.0)]


@pytest.mark.slow
@pytest.mark.parametrize("case", FALSE_BEFORE, ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}{c[3]:+g}")
def test_a_tip_resting_off_c_is_not_completed(case):
    import compare_controllers as cc

    row, _, run = cc.run_plant_case(*case, return_run=True)
    assert row["p95_mm"] > 1.0 or row["coverage"] < 0.95  # it really went wrong (ground truth)
    assert row["status"] == "ambiguous" and not row["false_completion"]
    st = run.controller.follower.state
    assert st.residual_offset_fraction > MAX_RESIDUAL_OFFSET_FRACTION
    assert "allows the tip" in st.ambiguous_reason


# Healthy following the check must not cry wolf on: tangencies (circle_tilted), a one-camera
# principal-point error, and chang_arm at a 30° verge, whose tip rests 0.1-0.25 px off the curves.
HEALTHY = [("circle_tilted", "chang", "principal", 20.0), ("circle", "chang_arm", "rotation", 30.0),
           ("knot", "chang", "focal_right", 5.0)]


@pytest.mark.slow
@pytest.mark.parametrize("case", HEALTHY, ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}{c[3]:+g}")
def test_healthy_following_still_completes(case):
    import compare_controllers as cc

    row, _, run = cc.run_plant_case(*case, return_run=True)
    assert row["p95_mm"] < 0.5 and row["coverage"] > 0.99  # it really followed (ground truth)
    assert row["status"] == "completed", run.controller.follower.state.ambiguous_reason
