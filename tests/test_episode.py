"""Closed-loop episodes in MuJoCo: rendered images → vision → controller → IK → dynamic arm.

For the line, the circle and the helix, with exact calibration and with the 20°-inwards
cameras: the 3-D distance converges below 1 mm, stays within 0.5 mm (95th percentile) after
contact at >= 15 mm/s, as the README claims; the closed contours are covered to >= 99%, joint
limits hold and the status is ``completed``;
where the images may not confirm the pairing through tangencies (the 20° circle, the tilted
circle), the episode never ends in a false ``completed``.
"""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.episode import EPISODE_STATUSES, controller_config, run_episode
from stereo_servo.robot import load_pinocchio_arm

# Under pytest-xdist (scripts/test.sh --dist loadgroup) one worker runs all of this module's
# tests, so its module-scoped fixtures (episodes, runs) are computed once, not once per worker.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("test_episode")]

#: (circle_rotated completes since the pairing takes its far pairs from the epipolar geometry
#: learnt from the tip's pixel pairs: without it, it ended ``ambiguous``.)
#: (ellipse_tilted completes since the rendered vision states its error, 0.04 px: its
#: tangency zones, matched down to the sine 0.16, are short enough to be verified; stating
#: nothing, at 0.2, it ended ``ambiguous`` at p95 0.36 mm.)
SCENES = ["line", "line_rotated", "circle", "circle_rotated", "helix", "helix_rotated", "circle_panda", "ellipse_tilted"]
#: Scenes where the images may not confirm the pairing through the epipolar tangencies (README,
#: "Following through epipolar tangencies"). Required of them: never a false success, and a
#: bounded error.
HONEST = ["circle_rotated", "circle_tilted"]


@pytest.fixture(scope="module")
def episodes():
    """Each scene's episode, run once (video off) and shared by the assertions below."""
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = run_episode(name, video=False)
        return cache[name]

    return get


@pytest.mark.parametrize("name", SCENES)
def test_episode_reaches_and_follows_the_contour(episodes, name):
    r = episodes(name)
    m = r.metrics
    assert m["status"] == "completed", (m["status"], m["error"])
    assert m["time_to_contact_s"] is not None
    log = r.log
    i0 = int(np.argmax(log["distance"] < 1e-3))
    # README: every shipped scene follows within 0.5 mm (p95) at >= 15 mm/s at 1280x960
    assert m["following_error_mm"]["p95"] <= 0.5, m["following_error_mm"]
    assert log["distance"][-1] < 1e-3
    # The approach runs at almost constant v_max (50 mm/s) until it gets close.
    v = np.linalg.norm(np.diff(log["tip"], axis=0), axis=1) / np.diff(log["t"])
    far = log["distance"][1:] > 0.02
    far[: int(0.5 * 30)] = False  # the arm accelerates during the first half second
    assert np.median(v[far]) > 0.040, np.median(v[far])
    # Following: it moves along the contour rather than hovering.
    assert m["mean_speed_mm_s"] >= 15.0, m["mean_speed_mm_s"]
    assert i0 > 0


@pytest.mark.parametrize("name", HONEST)
def test_tangency_scenes_never_claim_a_false_success(episodes, name):
    m = episodes(name).metrics
    assert m["status"] in ("completed", "ambiguous"), (m["status"], m.get("error"))
    assert m["false_completion"] is False, (m["status"], m["following_error_mm"], m["coverage"])
    assert m["following_error_mm"]["p95"] <= 0.5, m["following_error_mm"]
    assert m["coverage"] >= 0.99
    assert m["mean_speed_mm_s"] >= 15.0
    if m["status"] == "ambiguous":  # the verdict says why, and its parts add up
        assert m["ambiguous_reason"], m
        if m["unverified_fraction"] > 0.05:
            assert sum(m["unverified"].values()) == pytest.approx(m["unverified_fraction"], abs=1e-9)


def test_the_learnt_epipolar_geometry_is_trusted_only_where_g_q_is_wrong(episodes):
    """On rendered images: the 20° circle's tip pairs fix the true epipolar geometry after its
    first tangency (not before: the approach and a quarter turn are near a critical
    configuration) and it stays trusted; the exact circle's G_q predicts as well and the learnt
    one is never used. metrics.json records both."""
    rot = episodes("circle_rotated").metrics["epipolar_learning"]
    exact = episodes("circle").metrics["epipolar_learning"]
    assert rot["trusted_refits"] > 0.3 * rot["refits"] and rot["trusted_now"]
    assert 3.0 < rot["trusted_from_s"] < 20.0
    assert rot["last_check"]["forward_px"] < 0.1 and rot["last_check"]["gq_px"] > 1.0
    assert exact["refits"] > 20 and exact["trusted_refits"] == 0 and exact["trusted_from_s"] is None


@pytest.mark.parametrize("name", ["circle", "circle_rotated", "helix", "helix_rotated", "circle_panda"])
def test_the_closed_contours_are_covered(episodes, name):
    assert episodes(name).metrics["coverage"] >= 0.99  # README: coverage >= 99% on closed contours


@pytest.mark.parametrize("name", ["line", "line_rotated"])
def test_the_line_is_traversed_end_to_end(episodes, name):
    assert episodes(name).metrics["coverage"] >= 0.98  # README's resolution table: 98.4%


@pytest.mark.parametrize("name", SCENES + HONEST)
def test_joint_limits_and_commands_stay_valid(episodes, name):
    r = episodes(name)
    arm = load_pinocchio_arm(robot=r.scene.robot)
    q, dq, u = r.log["q"], r.log["dq"], r.log["u"]
    assert q.shape[1] == arm.model.nq  # 6 joints for the UR5, 7 for the Panda
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(q))
    assert np.all(q >= arm.lower - 1e-9) and np.all(q <= arm.upper + 1e-9)
    assert np.all(np.abs(dq) <= arm.velocity_limit)
    assert np.all(np.linalg.norm(u, axis=1) <= 0.05 + 1e-9)  # the law's saturation at v_max


def test_same_seed_gives_identical_episodes():
    kw = dict(overrides=["episode.duration_s=1.5", "vision.noise_sigma=3", "episode.seed=7"], video=False)
    a, b = run_episode("line", **kw), run_episode("line", **kw)
    for key in ("t", "q", "tip", "y", "u", "distance"):
        np.testing.assert_array_equal(a.log[key], b.log[key])
    drop = {"wall_s", "realtime_factor", "timing_ms"}
    assert {k: v for k, v in a.metrics.items() if k not in drop} == {k: v for k, v in b.metrics.items() if k not in drop}
    c = run_episode("line", overrides=["episode.duration_s=1.5", "vision.noise_sigma=3", "episode.seed=8"], video=False)
    assert not np.array_equal(a.log["y"], c.log["y"])  # the seed does reach the pixel noise


def test_statuses_are_documented():
    assert {"completed", "timeout", "tip_lost", "ik_failure", "interrupted", "error"} <= set(EPISODE_STATUSES)


def test_a_short_episode_times_out_and_writes_everything(tmp_path, monkeypatch):
    monkeypatch.delenv("STEREO_SERVO_NO_VIDEO", raising=False)  # this test checks the video
    r = run_episode("circle", overrides=["episode.duration_s=1.0"], out_dir=tmp_path, video=True)
    assert r.status == "timeout"
    for f in ("metrics.json", "log.npz", "figure.png", "video.mp4"):
        assert (tmp_path / f).is_file(), f
    from stereo_servo.records import read_video

    frames, fps = read_video(tmp_path / "video.mp4")
    assert len(frames) == r.metrics["steps"] and fps == 30.0
    assert frames.shape[1] % 2 == 0 and frames.shape[2] % 2 == 0
    log = np.load(tmp_path / "log.npz")
    for key in ("t", "q", "dq", "tip", "y", "yd", "e", "u", "distance", "status"):
        assert len(log[key]) == r.metrics["steps"], key
    assert r.metrics["settings"]["episode"]["duration_s"] == 1.0


def test_following_off_the_contour_is_not_a_completion():
    """At 10° vergence error (G_q parallel) the paper's fixed-k law (``gain_backoff = 1``)
    cannot place the tip on the line: it follows ~1.3 mm off it with both images a fraction of
    a pixel off the curves. That used to end ``completed``; the median image offset (0.46 px at
    1280×960, above 0.25 ε = 0.36 px and the 0.25 px floor) makes it ``ambiguous``, whatever
    the other evidence says."""
    from stereo_servo.controllers.chang.config import OFFSET_FLOOR_PX
    from conftest import verged

    r = run_episode(verged("line_rotated", 10.0, gain_guard={"enabled": False}), video=False, figure=False)
    assert r.metrics["following_error_mm"]["p95"] > 1.0  # really off (ground truth)
    assert r.status == "ambiguous" and not r.metrics["false_completion"]
    cfg = controller_config(r.scene)
    assert r.metrics["offset_px"] > max(cfg.max_offset_eps * r.scene.epsilon_px, OFFSET_FLOOR_PX)
    assert "off the contour's images" in r.metrics["ambiguous_reason"]


def test_the_depth_gain_guard_holds_the_tip_on_the_contour_on_rendered_images():
    """The same episode with the depth-gain guard (the default): the depth error's step-to-step
    alternation, seen in the rendered images, backs k off, and the tip follows within 1 mm
    (measured 0.58 mm, at 11 mm/s: too slowly to finish in 40 s, so it ends ``timeout``,
    never a false ``completed``)."""
    from conftest import verged

    r = run_episode(verged("line_rotated", 10.0), video=False, figure=False)
    assert r.metrics["gain_backoffs"] > 0
    assert r.metrics["following_error_mm"]["p95"] < 1.0
    assert not r.metrics["false_completion"]
    log = r.log
    assert np.all((log["info_gain_factor"] > 0) & (log["info_gain_factor"] <= 1.0))
    assert np.min(log["info_gain_factor"]) < 0.5  # backed off at least twice in a row


def test_a_user_rig_no_scene_uses_follows_on_rendered_images(tmp_path):
    """circle.toml with the cameras moved as a user would write them: one above the other
    (a vertical baseline, each aimed at the contour with look_at_m). Every shipped scene has the
    paper's horizontal baseline; the rendered loop (segmentation, the epipolar pairing, the
    arm) must not depend on it. Measured: completed, p95 0.25 mm at 17 mm/s, coverage 99.8%.
    It used to end ``ambiguous``: the tip made contact inside a tangency zone, and the zone
    counted as unverified included the 62 px behind the contact, which the tip only follows at
    the end of the loop, where that stretch was confirmed as a zone of its own (0.09 px): 9.7% of
    the contour counted twice. The contact's zone now starts at the contact (0.2%)."""
    from stereo_servo.robot import REPO_ROOT

    text = (REPO_ROOT / "scenes" / "circle.toml").read_text()
    for old, new in (("position_m = [1.45, -0.2, 0.40]", "position_m = [1.45, 0.0, 0.20]"),
                     ("position_m = [1.45, 0.2, 0.40]", "position_m = [1.45, 0.0, 0.60]")):
        assert old in text
        text = text.replace(old, new)
    text = text.replace('direction = [-1.0, 0.0, 0.0]', 'look_at_m = [0.5, 0.0, 0.4]\nup = [0.0, 1.0, 0.0]')
    path = tmp_path / "circle_vertical.toml"
    path.write_text(text)
    r = run_episode(path, video=False, figure=False)
    m = r.metrics
    assert r.scene.rig.cameras[1].position[2] - r.scene.rig.cameras[0].position[2] == pytest.approx(0.4)
    assert m["status"] == "completed", (m["status"], m["error"], m["unverified_fraction"])
    assert m["unverified_fraction"] < 0.05
    assert m["following_error_mm"]["p95"] < 0.6 and m["coverage"] >= 0.99
    assert m["mean_speed_mm_s"] >= 15.0 and not m["false_completion"]
