"""The map's tangency zones sit where the learnt (true) geometry puts the tangencies.

Found by the comparison's ladders (comparison.json at e8fcb64): under a 10° roll of both cameras
about their optical axes, G_q placed `ellipse_tilted`'s tangencies 56 px along image 1 from the
true ones. The tracker's zones followed G_q's conditioning, so it matched through the true
tangency on G_q's word; the tip went 2.9 mm off C with both images on the curves (no depth is
seen there), and `chang`, `chang_arm` and `chang_adaptive` said `completed` (p95 1.6-11.8 mm).
The learner had the true geometry long before. The map now trusts a match only where both
geometries are conditioned, and judges a zone's length by the learnt part of it."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

FOLLOWS_NOW = [("ellipse_tilted", "chang", "rotation_roll", 10.0),
               ("ellipse_tilted", "chang_adaptive", "rotation_roll", 10.0)]


def _minima(coord, length: float) -> np.ndarray:
    """Image 1's arc lengths [px] where ``coord`` is at its least conditioned (the tangencies)."""
    s = np.arange(0.0, length, 1.0)
    c = np.abs(coord.conditioning(0, s))
    j = [k for k in range(len(s)) if c[k] < 0.05 and c[k] <= c[k - 1] and c[k] <= c[(k + 1) % len(s)]]
    return s[j]


def _inside(zone, s: float, length: float) -> bool:
    lo, hi = sorted((zone.s1_start, zone.s1_end))
    return any(lo <= s + k * length <= hi for k in (-2, -1, 0, 1))


@pytest.mark.slow
@pytest.mark.parametrize("case", FOLLOWS_NOW, ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}{c[3]:+g}")
def test_a_tangency_g_q_misplaces_is_interpolated_where_it_really_is(case):
    import compare_controllers as cc

    row, _, run = cc.run_plant_case(*case, return_run=True)
    assert row["status"] == "completed", run.controller.follower.state.ambiguous_reason
    assert row["p95_mm"] < 0.5 and row["coverage"] > 0.99  # ground truth: on C (was 1.76 and 11.8 mm)
    tr = run.controller.follower.state.tracker
    learnt = tr.learned()
    assert learnt is not None
    L = run.contours[0].length
    true_tangencies = _minima(learnt, L)
    model_tangencies = _minima(tr.coord, L)
    assert len(true_tangencies) == 2
    # G_q really misplaces them (the case tests something), and the learnt ones are the truth's
    assert min(abs(t - m) for t in true_tangencies for m in model_tangencies) > 20.0
    from stereo_servo.pairing import EpipolarCoordinate
    from stereo_servo.scene import load_scene

    scene = load_scene(case[0], cc.case_overrides(case[1], case[2], case[3], case[0])[1], check_reach=False)
    truth = _minima(EpipolarCoordinate(scene.rig, run.contours), L)
    assert np.allclose(np.sort(true_tangencies), np.sort(truth), atol=3.0)
    zones = tr.judged_zones()
    for t in true_tangencies:
        assert any(_inside(z, t, L) for z in zones), (t, [(z.s1_start, z.s1_end) for z in zones])
    # a zone is the union of both geometries' stretches, but only its learnt part counts as long
    assert all(z.degenerate_px < z.length_px for z in zones)
    assert all(z.degenerate_px <= 0.15 * L for z in zones)  # not `zone_long` (controller.max_zone_fraction)


@pytest.mark.slow
def test_a_tangency_passed_before_the_learner_trusts_its_geometry_is_not_completed():
    """The other sense of the roll meets the first true tangency 3 s after contact, before the
    learner has adopted its geometry: the tip goes off C there, and the zone's exit shows it."""
    import compare_controllers as cc

    row, _, run = cc.run_plant_case("ellipse_tilted", "chang", "rotation_roll", -10.0, return_run=True)
    assert row["p95_mm"] > 1.0  # it really went wrong (ground truth)
    assert row["status"] == "ambiguous" and not row["false_completion"]
    assert run.controller.follower.state.unverified_parts["zone_evidence"] > 0.0


@pytest.mark.slow
def test_a_long_zone_that_both_geometries_call_a_tangency_stays_long():
    """``chang_adaptive`` under a 10° verge of both cameras: a zone that runs more than 15% of
    the image stays `zone_long` (the tip was 1.1 mm off C at p95). A first version of the
    length test counted only the zone's samples below the matching threshold, even with no
    learnt geometry to correct G_q, and passed it. The tip's own images accuse the zone too
    and come first among its causes (`zone_evidence`); the length test still holds it long."""
    import compare_controllers as cc

    row, _, run = cc.run_plant_case("ellipse_tilted", "chang_adaptive", "rotation", 10.0, return_run=True)
    assert row["p95_mm"] > 1.0  # ground truth: off C
    st = run.controller.follower.state
    assert row["status"] == "ambiguous"
    assert st.unverified_parts["zone_long"] + st.unverified_parts["zone_evidence"] > 0.0
    L = run.contours[0].length
    assert max(z.judged_length_px for z in st.tracker.judged_zones()) > run.controller.config.max_zone_fraction * L
