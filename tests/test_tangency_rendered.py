"""scripts/tangency_rendered.py turns the plant family's closed contours into scenes of the
shipped rigs without changing them: the scene's contour is the family's, point for point, with
the family's start; and the tangency pairs are located on contours captured from rendered images."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from stereo_servo.family import make_family
from stereo_servo.robot import REPO_ROOT
from stereo_servo.scene import load_scene

pytestmark = pytest.mark.slow  # full episodes (the fast tier: pytest -m "not slow")


def _script():
    spec = importlib.util.spec_from_file_location("tangency_rendered", REPO_ROOT / "scripts" / "tangency_rendered.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_family_cases_become_scenes_with_the_same_contour_and_start():
    tr = _script()
    rigs = {m: (load_scene(s).rig, load_scene(s).model_rig) for m, s in tr.SCENES.items()}
    cases = make_family("closed", 6, rigs)
    kinds = set()
    for case in cases:
        sc = tr.case_scene(case, controller={"pairing": {"min_conditioning": 0.3}})
        kinds.add(sc.contour.kind)
        s = np.linspace(0.0, case.contour.length, 50)
        np.testing.assert_allclose(sc.contour.point(s), case.contour.point(s), atol=1e-9)
        np.testing.assert_allclose(sc.settings["arm"]["initial_tip_m"], case.r0)
        assert sc.rig is not None and sc.settings["controller"]["pairing"]["min_conditioning"] == 0.3
        assert (sc.model_rig.cameras[0].rotation != sc.rig.cameras[0].rotation).any() == (case.model == "rotated")
    assert kinds == {"circle", "ellipse"}  # both kinds are covered by the first cases


@pytest.mark.parametrize("name", ["circle", "circle_tilted", "knot"])
def test_tangency_pairs_are_located_on_rendered_contours(name):
    """On the contours captured from rendered images (the shipped resolution), the extremes of
    θ along each image, the zone interpolation's middle pair, lie within 0.3 px of the true
    tangency pair (measured at 1280×960: at most 0.22 px), and are found at most of them."""
    from stereo_servo.pairing import CorrespondenceTracker, EpipolarCoordinate
    from stereo_servo.render import StereoRenderer
    from stereo_servo.scene import load_scene
    from stereo_servo.sensors import arm_clear
    from stereo_servo.vision import extract_contour
    from stereo_servo.world import build_world
    from test_tangency import _true_tangencies

    scene = load_scene(name)
    world = build_world(scene)
    with arm_clear(world), StereoRenderer(world) as r:
        images = r.render()
    cs = tuple(extract_contour(img, closed_hint=True).pieces[0].polyline() for img in images)
    ec = EpipolarCoordinate(scene.rig, cs)
    tr = CorrespondenceTracker(ec)
    errors, missed = [], 0
    for s in _true_tangencies(scene.rig, scene.contour, cs, ec):
        for i in (0, 1):
            e = tr._extremum(i, s[i] - 80, s[i] + 80, 1, 0.0)
            if e is None:
                missed += 1
            else:
                errors.append(abs(e[0] - s[i]))
    assert errors and max(errors) <= 0.3, np.round(errors, 3)
    assert missed <= len(errors) // 4, (missed, len(errors))


def test_a_zone_that_exited_off_counts_with_the_way_back_and_is_no_false_completion():
    """The rendered family's exact-model circle #11 (r = 65 mm, 49° off axis): the arm hides
    part of it at t = 0 (both images bridged, both bridges confirmed later), and a 28-px
    tangency zone (4.7% of image 1) exits with its pair 2.5 mm off. The tip stays off C well
    past that exit (the depth error shows along the contour, which the law weights by 0.1), so
    counting the zone once (4.7% < 5%) said ``completed`` at p95 1.16 mm over 93% of C. Counted
    with its way back it is ``ambiguous``, and the reason says so."""
    from stereo_servo.episode import run_episode

    tr = _script()
    rigs = {m: (load_scene(s).rig, load_scene(s).model_rig) for m, s in tr.SCENES.items()}
    case = next(c for c in make_family("closed", 40, rigs) if c.index == 11 and c.model == "exact")
    r = run_episode(tr.case_scene(case), video=False, figure=False)
    m = r.metrics
    assert all(b["status"] == "confirmed" for b in m["bridges"]) and m["unverified"]["bridged"] == 0.0
    assert m["unverified"]["zone_recovery"] > 0.03 and m["unverified_fraction"] > 0.05
    assert r.status == "ambiguous" and not m["false_completion"]
    assert "way back to C" in m["ambiguous_reason"]


def test_a_rendered_line_is_followed_to_both_of_its_ends():
    """The ablation's rendered family line #3 (86 mm, exact model): its ends were the tracked
    ends trimmed by a fixed half-width, 2.7–4.3 px short of the true ends' projections, and the
    episode said ``completed`` 1.4 mm short of one end and 2.4 mm of the other (coverage 94%,
    a false completion). The ends found where the tube's mass falls to half, less half a flat
    cap's reach, lie within ±0.22 widths + 0.3 px of the truth, and the tip covers the line
    to within about ε of each end (measured 98.8%: one 1-mm bin of 86 short)."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from stereo_servo.ablation import SCENES
    from stereo_servo.episode import run_episode
    from stereo_servo.family import case_scene

    rigs = {m: (load_scene(s).rig, load_scene(s).model_rig) for m, s in SCENES.items()}
    case = next(c for c in make_family("line", 28, rigs) if c.index == 3 and c.model == "exact")
    r = run_episode(case_scene(case, SCENES["exact"]), video=False, figure=False)
    m = r.metrics
    assert r.status == "completed" and not m["false_completion"]
    assert m["coverage"] >= 0.98 and m["following_error_mm"]["p95"] <= 0.5, (m["coverage"], m["following_error_mm"])
