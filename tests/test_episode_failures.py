"""Failing episodes end with an explicit status, stop the arm safely and keep their logs."""

from __future__ import annotations

import json

import numpy as np
import pytest

import stereo_servo.episode as episode_mod
from stereo_servo.cli import main as cli_main
from stereo_servo.episode import run
from stereo_servo.render import StereoRenderer
from stereo_servo.scene import load_scene
from stereo_servo.stages import build_stages

pytestmark = pytest.mark.slow  # full episodes (the fast tier: pytest -m "not slow")


def edited_run(name, edit, overrides=(), **run_kw):
    """The episode of scene ``name`` with a renderer that passes every image it reads out
    through ``edit(k, images)`` at step k: full frames, the windows of the ROI readout
    (render.roi) and its fall-back full frames alike (``images`` is a pair; the camera's own
    slot is kept). The episode's own stages, given that renderer (nothing is patched)."""

    class Edited(StereoRenderer):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self.k = -1

        def render(self):  # one call per step: full frames …
            self.k += 1
            return super().render()

        def render_windows(self, windows):  # … or windows
            self.k += 1
            return super().render_windows(windows)

        def render_camera(self, name, window=None):
            img = super().render_camera(name, window)
            return edit(self.k, (img.copy(), img.copy()))[self.cameras.index(name)]

    scene = load_scene(name, list(overrides))
    return run(build_stages(scene, renderer_class=Edited), **run_kw)


def paint_out(img, channel_hi, others_lo):
    r, g, b = (img[..., i].astype(int) for i in range(3))
    chans = (r, g, b)
    mask = (chans[channel_hi] > 150) & np.all([chans[i] < others_lo for i in range(3) if i != channel_hi], axis=0)
    img[mask] = 40  # dark grey background
    return img


def hide_tip(img):
    """The tip's disk hidden from the vision: every pixel its tip mask sees, grown by 2 px
    (the anti-aliased rim), painted the background grey. (A colour threshold on bright red
    leaves the sphere's shaded crescent, which at 1280×960 is big enough to be measured as a
    tip in the wrong place.)"""
    import cv2

    from stereo_servo.vision import DEFAULT_VISION_CONFIG, colour_mask

    mask = colour_mask(img, DEFAULT_VISION_CONFIG.tip).astype(np.uint8)
    img[cv2.dilate(mask, np.ones((5, 5), np.uint8)) > 0] = 40
    return img


def test_tip_hidden_for_too_long_ends_tip_lost_with_the_arm_stopped(tmp_path):
    hide_from = 15  # frames: the tip vanishes from the left image at t = 0.5 s

    def edit(k, images):
        if k >= hide_from:
            images = (hide_tip(images[0]), images[1])
        return images

    r = edited_run("line", edit, ["episode.tip_lost_timeout_s=0.3"], out_dir=tmp_path, video=False)
    assert r.status == "tip_lost"
    t = r.log["t"]
    assert t[-1] == pytest.approx(hide_from / 30 + 0.3, abs=1 / 30 + 1e-9)
    lost = ~r.log["visible"][:, 0]
    assert lost[hide_from:].all() and not lost[:hide_from].any()
    np.testing.assert_array_equal(r.log["u"][lost], 0.0)  # no command while the tip is unseen
    q_cmd = r.log["q_cmd"]
    assert np.abs(q_cmd[hide_from + 1 :] - q_cmd[hide_from + 1]).max() < 1e-12  # targets frozen
    assert json.loads((tmp_path / "metrics.json").read_text())["status"] == "tip_lost"
    assert (tmp_path / "log.npz").is_file()


def test_tip_back_in_time_resumes():
    def edit(k, images):
        if 15 <= k < 20:  # hidden for 5 frames = 0.17 s < 0.5 s timeout
            images = (hide_tip(images[0]), images[1])
        return images

    r = edited_run("line", edit, ["episode.duration_s=1.5"], video=False)
    assert r.status == "timeout"  # ran its full (short) length instead of ending tip_lost
    vis = r.log["visible"]
    assert not vis[15:20, 0].any() and vis[15:20, 1].all()  # hidden in the left image only …
    assert vis[:15].all() and vis[20:].all()  # … and seen again after
    u, q_cmd = r.log["u"], r.log["q_cmd"]
    np.testing.assert_array_equal(u[15:20], 0.0)  # held while hidden
    assert np.abs(q_cmd[16:21] - q_cmd[16]).max() < 1e-12
    speed = np.linalg.norm(u, axis=1)
    assert speed[20:].min() > 0.5 * speed[10:15].mean()  # and moving again at the approach speed
    assert np.linalg.norm(q_cmd[-1] - q_cmd[20]) > 1e-3


def test_ctrl_c_ends_interrupted_and_keeps_the_log(monkeypatch, tmp_path):
    monkeypatch.delenv("STEREO_SERVO_NO_VIDEO", raising=False)

    def edit(k, images):
        if k == 12:
            raise KeyboardInterrupt
        return images

    r = edited_run("circle", edit, out_dir=tmp_path, video=True)
    assert r.status == "interrupted"
    assert r.metrics["steps"] == 12
    from stereo_servo.records import read_video

    frames, _ = read_video(tmp_path / "video.mp4")
    assert len(frames) == 12
    assert len(np.load(tmp_path / "log.npz")["t"]) == 12


def test_no_contour_at_t0_is_an_error_naming_the_camera(tmp_path):
    r = edited_run("line", lambda k, images: (images[0], paint_out(images[1], 1, 120)), out_dir=tmp_path, video=False)
    assert r.status == "error"
    assert "camera 'right'" in r.metrics["error"] and "no contour" in r.metrics["error"]
    assert json.loads((tmp_path / "metrics.json").read_text())["status"] == "error"


def test_cli_run_list_render_export(tmp_path, capsys):
    assert cli_main(["list"]) == 0
    out = capsys.readouterr().out
    assert "circle_rotated" in out and "helix" in out
    code = cli_main(["run", "line", "-o", str(tmp_path / "run"), "--no-video", "--set", "episode.duration_s=1"])
    out = capsys.readouterr().out
    assert code == 1 and "status: timeout" in out  # not completed in 1 s: exit status 1
    assert (tmp_path / "run" / "metrics.json").is_file() and (tmp_path / "run" / "figure.png").is_file()
    assert cli_main(["render", "circle", "-o", str(tmp_path / "png")]) == 0
    assert sorted(p.name for p in (tmp_path / "png").iterdir()) == ["circle_left.png", "circle_right.png"]
    assert cli_main(["export", "helix", "-o", str(tmp_path / "world.xml")]) == 0
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(tmp_path / "world.xml"))  # opens on its own
    assert model.ncam == 2 and model.nu == 6


def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    assert cli_main(["run", "line", "--set", "controller.kk=3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "controller.kk" in err and "did you mean 'k'" in err
    assert "Traceback" not in err


def occluded_near(centre_m, radius_m):
    """A renderer with a fixed occluder in front of the left camera: the tip's disk is painted
    out of the left image whenever the true tip is within ``radius_m`` of ``centre_m`` (the
    contour stays visible, so the t = 0 capture is whole)."""

    class Occluded(StereoRenderer):
        def render_camera(self, name, window=None):
            img = super().render_camera(name, window)
            if name == self.cameras[0] and np.linalg.norm(self.world.tip_position - centre_m) < radius_m:
                img = hide_tip(img.copy())
            return img

    return Occluded


@pytest.mark.parametrize("policy", ["hold", "coast"])
def test_an_occluder_on_the_path_ends_held_tips_and_is_coasted_through(policy):
    """Holding leaves the tip behind a fixed occluder until tip_lost; coasting on the last
    command carries it through (0.4 s at ~15 mm/s), the episode resumes and completes."""
    sc = episode_mod.load_scene("line", [f"episode.unseen_tip={policy}"])
    centre = sc.contour.point(0.5 * sc.contour.length)
    r = run(build_stages(sc, renderer_class=occluded_near(centre, 3e-3)), video=False, figure=False)
    hidden = ~r.log["visible"][:, 0]
    assert hidden.any() and r.log["visible"][:, 1].all()  # the left image lost the tip on the way
    if policy == "hold":
        assert r.status == "tip_lost"
        assert hidden[-1]  # still behind the occluder
        np.testing.assert_array_equal(r.log["u"][hidden], 0.0)
    else:
        assert r.status == "completed", r.metrics.get("error")
        assert not hidden[-1]
        k = np.flatnonzero(hidden)
        assert np.all(np.linalg.norm(r.log["u"][k], axis=1) > 5e-3)  # it kept moving while unseen
        assert r.metrics["following_error_mm"]["p95"] < 1.0 and r.metrics["coverage"] > 0.95


def test_ctrl_c_between_the_log_row_and_the_video_frame_keeps_them_together(tmp_path, monkeypatch):
    """SIGINT delivered while a step is being recorded (here: inside the video submission,
    after the log row was appended) used to end the episode with one log row more than video
    frames (CI: 88 frames for 89 steps). The recorder now holds the signal until the step's
    row and frame are both written, then ends the episode `interrupted`."""
    import os
    import signal

    from stereo_servo.records import read_video
    from stereo_servo.video import VideoPipeline

    monkeypatch.delenv("STEREO_SERVO_NO_VIDEO", raising=False)
    # Python's own SIGINT handler, whatever this process inherited: a test run started in the
    # background of a non-interactive shell inherits SIGINT ignored, and the kill below would
    # then do nothing.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    calls = {"n": 0}
    submit = VideoPipeline.submit

    def interrupting_submit(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 6:
            os.kill(os.getpid(), signal.SIGINT)  # the default handler raises at the next bytecode
        return submit(self, *args, **kwargs)

    monkeypatch.setattr(VideoPipeline, "submit", interrupting_submit)
    try:
        r = episode_mod.run_episode("circle", overrides=["episode.duration_s=2.0"], out_dir=tmp_path / "run",
                                    video=True, figure=False)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert r.metrics["status"] == "interrupted"
    assert r.metrics["steps"] == 6 == len(r.log["t"])
    frames, _ = read_video(tmp_path / "run" / "video.mp4")
    assert len(frames) == r.metrics["steps"]
