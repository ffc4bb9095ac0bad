"""Occlusion by the arm at t = 0, on rendered images: the circle started with the tip in front
of it (the wrist hides part of the circle in both images). The capture at the start pose is
refused with a message that names the occlusion (not the controller's pairing); with
``vision.capture = "survey"`` the contours are captured with the arm moved clear, and the
episode completes."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.episode import run_episode
from stereo_servo.sensors import arm_clear
from stereo_servo.errors import SceneError
from stereo_servo.render import StereoRenderer
from stereo_servo.scene import load_scene
from stereo_servo.vision import capture_contours
from stereo_servo.world import build_world

pytestmark = pytest.mark.slow  # full episodes (the fast tier: pytest -m "not slow")

IN_FRONT = "arm.initial_tip_m=[0.60,0.04,0.33]"


def test_capture_at_the_start_pose_blames_the_occlusion():
    """Without joining (vision.max_bridge_px = 0) the split image is an error naming the cause."""
    r = run_episode("circle", overrides=[IN_FRONT, "episode.duration_s=0.1", "vision.max_bridge_px=0"], video=False,
                    figure=False)
    assert r.status == "error"
    msg = r.metrics["error"]
    assert msg.startswith("VisionError: camera '")
    assert "hidden" in msg and "arm" in msg and 'vision.capture = "survey"' in msg
    assert "closed or both open" not in msg  # the controller's complaint, which blamed the wrong thing
    assert "vision.max_bridge_px = 0" in msg


def test_a_contour_split_by_the_arm_is_joined_and_the_episode_completes():
    """At the start pose the wrist hides a stretch of the circle in one image: the pieces are
    joined across the gap (the bridge marked unobserved, counted as unverified) and the
    episode completes on the contour."""
    r = run_episode("circle", overrides=[IN_FRONT], video=False, figure=False)
    assert r.status == "completed", r.metrics.get("error")
    bridged = r.metrics["bridged_px"]
    assert max(bridged.values()) > 0.5 and min(bridged.values()) == 0.0  # one image was split
    fe = r.metrics["following_error_mm"]
    assert fe["p95"] < 1.0 and r.metrics["coverage"] > 0.95 and not r.metrics["false_completion"]
    # Once the arm moved on, a window over the bridge showed the tube along it: the stretch
    # was confirmed and no longer counts as unverified.
    (b,) = r.metrics["bridges"]
    assert b["status"] == "confirmed" and b["confirmed_t_s"] > 0 and b["max_offset_px"] < 0.5
    assert b["length_px"] == pytest.approx(max(bridged.values()))


def test_a_bridge_never_looked_at_again_counts_as_unverified():
    """vision.bridge_confirm_px = 0: the bridged stretch stays unobserved, and the verdict
    counts it."""
    r = run_episode("circle", overrides=[IN_FRONT, "vision.bridge_confirm_px=0"], video=False, figure=False)
    (b,) = r.metrics["bridges"]
    assert b["status"] == "unchecked" and b["looks"] == 0 and b["confirmed_t_s"] is None
    assert r.metrics["unverified_fraction"] > 0


def test_a_wrong_bridge_is_not_confirmed(monkeypatch):
    """A bridge 2 px off the hidden stretch (a bad join): the later looks see the tube beside
    it, not along it, and the stretch stays unobserved."""
    import stereo_servo.bridging as bridging

    plain = bridging._bridge

    def off(p0, t0, p1, t1, spacing=1.0):
        v = plain(p0, t0, p1, t1, spacing)
        c = (p1 - p0) / np.linalg.norm(p1 - p0)
        return v + 2.0 * np.array([-c[1], c[0]])

    monkeypatch.setattr(bridging, "_bridge", off)
    r = run_episode("circle", overrides=[IN_FRONT, "episode.duration_s=3.0"], video=False, figure=False)
    (b,) = r.metrics["bridges"]
    assert b["looks"] >= 2 and b["confirmed_t_s"] is None
    assert b["status"] in ("deviates", "hidden") and b["max_offset_px"] > 1.0


def test_survey_capture_sees_the_whole_contour_and_leaves_the_arm_as_it_was():
    scene = load_scene("circle", [IN_FRONT, "vision.capture=survey"], check_reach=False)
    world = build_world(scene)
    q, tip = world.q, world.tip_position
    with arm_clear(world), StereoRenderer(world) as r:
        clear = dict(zip(r.cameras, r.render()))
    np.testing.assert_array_equal(world.q, q)
    np.testing.assert_array_equal(world.tip_position, tip)
    obs = capture_contours(clear, closed_hint=True)
    for name, o in obs.items():
        assert len(o.pieces) == 1 and o.pieces[0].closed, name
    with StereoRenderer(world) as r:  # and the arm is back in the picture
        back = r.render()
    assert any(np.any(a != clear[n]) for a, n in zip(back, r.cameras))


def test_survey_capture_lets_the_occluded_start_complete():
    r = run_episode("circle", overrides=[IN_FRONT, "vision.capture=survey"], video=False, figure=False)
    assert r.status == "completed", r.metrics.get("error")
    fe = r.metrics["following_error_mm"]
    assert fe["p95"] < 1.0 and r.metrics["coverage"] > 0.95 and not r.metrics["false_completion"]


def test_capture_key_is_checked():
    with pytest.raises(SceneError, match=r"vision\.capture.*'start' or 'survey'"):
        load_scene("circle", ["vision.capture=orbit"], check_reach=False)
    with pytest.raises(SceneError, match=r"vision\.max_bridge_px: must be ≥ 0"):
        load_scene("circle", ["vision.max_bridge_px=-1"], check_reach=False)
    with pytest.raises(SceneError, match=r"vision\.bridge_confirm_px: must be ≥ 0"):
        load_scene("circle", ["vision.bridge_confirm_px=-0.5"], check_reach=False)


def test_a_tip_half_hidden_by_its_own_tool_rod_is_not_a_completion():
    """The tool axis turned so that the rod covers about 100° of the tip's disk in both images on
    every step: the centre rests on a partial outline on every step (at 640×480 the fit was
    biased, 3-D p95 1.3 mm; at 1280×960 0.37 mm, but the images cannot show that), so the
    episode must not say ``completed``: it ends ``ambiguous``, naming the weak measurements."""
    r = run_episode("circle", overrides=["arm.tool_axis=[-0.853,0.522,0]", "arm.initial_tip_m=[0.46,-0.12,0.42]",
                                         "vision.capture=survey"], video=False, figure=False)
    assert r.status == "ambiguous"
    assert r.metrics["weak_tip_fraction"] > 0.5
    assert "outline" in r.metrics["ambiguous_reason"]
    arcs = r.log["tip_arc_deg"]
    assert np.nanmedian(arcs[:, 0]) < 300 and np.nanmedian(arcs[:, 1]) < 300


def test_weak_tip_keys_are_checked():
    with pytest.raises(SceneError, match=r"vision\.min_tip_arc_deg: must be in \(0, 360\]"):
        load_scene("circle", ["vision.min_tip_arc_deg=400"])
    with pytest.raises(SceneError, match=r"vision\.max_weak_tip_fraction: must be in \[0, 1\)"):
        load_scene("circle", ["vision.max_weak_tip_fraction=1"])
