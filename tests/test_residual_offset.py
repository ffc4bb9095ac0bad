"""The verdict's residual evidence: a tip whose images rest a steady fraction of a pixel off the
two curves, where that fraction puts it more than 0.5 mm off C, is not `completed`.

Found by the comparison's ladders (comparison.json at 4f82b70): under a 20° outward verge of both
cameras, or a 10° roll of one about its optical axis, G_q's equilibrium sits off C. The tip
followed 0.6-0.8 mm off it (p95 1.1-1.2 mm) with both images 0.15-0.3 px off the curves, inside
the median-offset test's 0.36 px, and `chang` or `chang_arm` said `completed`."""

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

def _evidence(n: int, offset_m: np.ndarray, roll_deg: float = 0.0, noise_px: float = 0.0, seed: int = 0):
    """n following steps of a synthetic rig: the curve and the tip's motion run along x (0.5 mm
    per step), G_q's Jacobian is ``J`` and the true one is J rolled in the image plane by
    ``roll_deg`` (the images' normals are the true ones); the tip sits ``offset_m`` (in y, z)
    off the curve."""
    rng = np.random.default_rng(seed)
    J = np.array([[1000.0, 0.0, 300.0], [0.0, 1000.0, 300.0],   # camera 1 [px/m]
                  [1000.0, 0.0, -300.0], [0.0, 1000.0, -300.0]])  # camera 2: the other side
    c, s_ = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
    R = np.array([[c, -s_], [s_, c]])
    Jt = np.vstack([R @ J[:2], R @ J[2:]])
    tangents = [Jt[2 * i : 2 * i + 2, 0] / np.linalg.norm(Jt[2 * i : 2 * i + 2, 0]) for i in range(2)]
    normals = np.tile(np.array([[-t[1], t[0]] for t in tangents]), (n, 1, 1))  # the images' own normals
    d = np.tile([normals[0, i] @ (Jt[2 * i : 2 * i + 2] @ offset_m) for i in range(2)], (n, 1))
    d = d + rng.normal(0.0, noise_px, size=d.shape)
    dr = np.tile([5e-4, 0.0, 0.0], (n, 1))
    dy = np.tile(Jt @ dr[0], (n, 1)) + rng.normal(0.0, noise_px, size=(n, 4))
    return d, normals, np.tile(J, (n, 1, 1)), dy, dr


def test_zero_mean_noise_measures_no_offset():
    d, *rest = _evidence(1600, np.zeros(3), noise_px=0.3)
    out = residual_offsets(d, *rest, RESIDUAL_CHUNKS, MIN_RESIDUAL_CONDITIONING)
    assert len(out) == RESIDUAL_CHUNKS
    # three standard errors cover the noise's mean in (almost) every chunk
    assert np.mean(np.array(out) > MAX_RESIDUAL_OFFSET_MM) <= MAX_RESIDUAL_OFFSET_FRACTION


@pytest.mark.parametrize("offset_mm", [0.3, 1.0])
def test_a_steady_residual_measures_the_offset_across_c(offset_mm):
    off = np.array([0.0, 0.6, 0.8]) * offset_mm * 1e-3  # across the curve (its tangent is x)
    d, *rest = _evidence(800, off)
    assert residual_offsets(d, *rest, 8, MIN_RESIDUAL_CONDITIONING) == pytest.approx([offset_mm] * 8, rel=1e-6)


def test_the_motion_corrects_a_camera_roll_that_g_q_does_not_know():
    # G_q's map is the true one rolled by 10°: uncorrected, the normal rows mix in the strong
    # along-curve sensitivity; the chunk's own motion measures the roll and takes it out
    off = np.array([0.0, 0.6, 0.8]) * 1e-3
    d, normals, J, dy, dr = _evidence(800, off, roll_deg=10.0)
    got = residual_offsets(d, normals, J, dy, dr, 8, MIN_RESIDUAL_CONDITIONING)
    assert got == pytest.approx([1.0] * 8, rel=1e-3)
    blind = residual_offsets(d, normals, J, dy, np.zeros_like(dr), 8, MIN_RESIDUAL_CONDITIONING)  # no motion
    assert abs(blind[0] - 1.0) > 0.05


def test_an_arm_that_hardly_moved_leaves_g_q_uncorrected():
    # settling at an open end: 1 µm per step, 0.1 px of noise. Fitted, the gain would be the
    # noise's (the offset read anywhere from 0.04 to 3 mm); below MIN_MOTION_PX it is not fitted
    off = np.array([0.0, 0.45, 0.6]) * 1e-3
    d, normals, J, dy, dr = _evidence(240, off, noise_px=0.1, seed=3)
    dr = dr * 2e-3
    dy = np.einsum("kij,kj->ki", J, dr) + np.random.default_rng(4).normal(0.0, 0.1, size=dy.shape)
    got = residual_offsets(d, normals, J, dy, dr, 8, MIN_RESIDUAL_CONDITIONING)
    assert all(0.6 < v <= 0.75 for v in got)  # 0.75 mm, less the three standard errors of 0.1 px


def test_a_tangency_chunk_is_left_to_the_zone_tests():
    d, normals, J, dy, dr = _evidence(400, np.array([0.0, 5e-6, 0.0]))
    J[100:200, 3] = J[100:200, 1] * [1.0, 1.0, 1.0 + 1e-3]  # image 2's normal row ≈ image 1's
    out = residual_offsets(d, normals, J, dy, dr, 4, MIN_RESIDUAL_CONDITIONING)
    assert math.isnan(out[1]) and all(math.isfinite(v) and v < 0.05 for v in (out[0], out[2], out[3]))


# The comparison's false completions (plant): all end `ambiguous` now, the residual named.
FALSE_BEFORE = [("helix", "chang", "rotation", -20.0), ("knot", "chang", "rotation", -20.0),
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
    assert "puts the tip" in st.ambiguous_reason


# Healthy following the check must not cry wolf on: tangencies (circle_tilted), chang_arm at a
# 30° verge, and a roll of both cameras, whose tips rest 0.1-0.25 px off the curves (the first
# version of the check, G_q's rows in their worst direction, said `ambiguous` on the last two).
HEALTHY = [("circle_tilted", "chang", "principal", 20.0), ("circle", "chang_arm", "rotation", 30.0),
           ("line", "chang", "rotation_roll", 10.0), ("circle_tilted", "chang", "rotation_roll", -10.0)]


@pytest.mark.slow
@pytest.mark.parametrize("case", HEALTHY, ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}{c[3]:+g}")
def test_healthy_following_still_completes(case):
    import compare_controllers as cc

    row, _, run = cc.run_plant_case(*case, return_run=True)
    assert row["p95_mm"] < 0.5 and row["coverage"] > 0.99  # it really followed (ground truth)
    assert row["status"] == "completed", run.controller.follower.state.ambiguous_reason
