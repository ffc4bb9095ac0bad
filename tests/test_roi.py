"""The cameras' region-of-interest readout (render.roi) and the video off the control path.

- a window renders what the full frame has there, with an off-centre principal point too
  (MuJoCo >= 3.6's sign convention, see world.camera_principal_pixel);
- the tip measured in a window agrees with the full frame's within 0.02 px on every shipped
  scene, and a window that cuts the tip's disk is refused (the episode then reads a full frame);
- an episode reads windows after t = 0 and starts exactly like the full-frame one;
- the two cameras' windows rendered at once in their own threads (render.parallel) are the
  serial ones to the bit, an episode is the same either way, and a failing thread says so;
- the video worker writes every frame it is given, waits instead of dropping, and reports a
  failure.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import SCENE_FILES, tip_poses_across_view
from stereo_servo.camera import StereoRig
from stereo_servo.errors import SceneError, StereoServoError
from stereo_servo import render as render_mod
from stereo_servo.render import StereoRenderer, resolve_parallel, window_around, window_intrinsics
from stereo_servo.roi import roi_size
from stereo_servo.scene import load_scene
from stereo_servo.vision import TipObservation, TipTracker
from stereo_servo.world import build_world

OFFSET = (40.0, -30.0)  # [px] principal point right of and above the image centre


@pytest.fixture(scope="module")
def offset_world():
    scene = load_scene("line")
    rig = StereoRig(tuple(replace(c, principal_offset=OFFSET) for c in scene.rig.cameras))
    return build_world(replace(scene, rig=rig))


def test_window_intrinsics_shift_the_principal_point_by_the_window_offset():
    sensor, intr = window_intrinsics(np.array([6.4e-3, 4.8e-3]), np.array([6e-3, 6e-3, 1e-4, -2e-4]), (640, 480),
                                     (100, 50, 64, 32))
    pix = 1e-5
    np.testing.assert_allclose(sensor, [64 * pix, 32 * pix])
    np.testing.assert_allclose(intr[:2], [6e-3, 6e-3])  # focal lengths unchanged
    np.testing.assert_allclose(intr[2:], [1e-4 + (100 + 32 - 320) * pix, -2e-4 + (50 + 16 - 240) * pix])
    assert window_around((3.2, 470.0), 64, (640, 480)) == (0, 416, 64, 64)  # moved inside the image
    assert window_around((320.4, 240.6), 64, (640, 480)) == (288, 209, 64, 64)


@pytest.mark.parametrize("samples", [0, 4])
def test_a_window_renders_the_full_frames_crop(offset_world, samples):
    """Off-centre principal point; windows in the middle, on the tip, and against two edges.
    Crisp: at most one grey level off (float rounding of the moved frustum); 4× MSAA: a few
    hundredths on average."""
    W, H = offset_world.scene.resolution
    with StereoRenderer(offset_world, samples=samples) as r:
        full = r.render()
        for i, cam in enumerate(offset_world.scene.rig.cameras):
            tip = cam.project(offset_world.tip_position)
            for win in (window_around(tip, 64, (W, H)), (0, 0, 96, 96), (W - 48, H - 48, 48, 48), (200, 100, 64, 40)):
                x0, y0, w, h = win
                img = r.render_camera(cam.name, win)
                assert img.shape == (h, w, 3)
                diff = np.abs(img.astype(int) - full[i][y0:y0 + h, x0:x0 + w])
                assert diff.max() <= (1 if samples == 0 else 64) and diff.mean() < (0.01 if samples == 0 else 0.05), \
                    f"{cam.name} {win}: max {diff.max()}, mean {diff.mean():.4f}"


@pytest.mark.slow
@pytest.mark.parametrize("path", SCENE_FILES, ids=[p.stem for p in SCENE_FILES])
def test_the_tip_in_a_window_agrees_with_the_full_frame(path):
    """Every shipped scene, tip poses across the view, the scene's own anti-aliasing: the
    tracker measures the same centre in a 64-px window (placed off the tip by a step's motion)
    as in the full frame, within 0.02 px."""
    scene = load_scene(path)
    world = build_world(scene)
    worst, measured = 0.0, 0
    with StereoRenderer(world, samples=scene.settings["render"]["samples"]) as r:
        for n, _ in enumerate(tip_poses_across_view(scene, world)):
            if n % 3:
                continue  # every third pose of the walk: 4 poses per scene
            full = r.render()
            for i, cam in enumerate(scene.rig.cameras):
                a, b = TipTracker(camera=cam.name), TipTracker(camera=cam.name)
                first = a.update(full[i])
                if not first.visible:
                    continue
                a.last_center_px = b.last_center_px = first.center_px + np.array([1.5, -1.0])  # last step's centre
                a.last_radius_px = b.last_radius_px = first.radius_px
                ref = a.update(full[i])
                win = window_around(ref.center_px + np.array([2.0, 1.5]), 64, scene.resolution)
                got = b.update_window(r.render_camera(cam.name, win), win[:2], scene.resolution)
                assert got is not None, f"{cam.name}: the window did not hold the tip"
                assert got.visible and got.partial == ref.partial and got.method == ref.method
                worst = max(worst, float(np.abs(got.center_px - ref.center_px).max()))
                np.testing.assert_allclose(b.last_center_px, got.center_px)
                measured += 1
    assert measured >= 6
    assert worst <= 0.02, f"{path.stem}: window and full frame differ by {worst:.4f} px"


def test_a_window_that_cuts_the_tip_is_refused(offset_world):
    scene = offset_world.scene
    cam = scene.rig.cameras[0]
    with StereoRenderer(offset_world) as r:
        tr = TipTracker(camera=cam.name)
        ref = tr.update(r.render_camera(cam.name))
        assert ref.visible
        state = (tr.last_center_px.copy(), tr.last_radius_px)
        c = ref.center_px
        win = (int(c[0]) - 2, int(c[1]) - 32, 64, 64)  # the tip's disk crosses the window's left side
        assert tr.update_window(r.render_camera(cam.name, win), win[:2], scene.resolution) is None
        win = (int(c[0]) + 40, int(c[1]) - 32, 64, 64)  # no tip in it at all
        assert tr.update_window(r.render_camera(cam.name, win), win[:2], scene.resolution) is None
        np.testing.assert_array_equal(tr.last_center_px, state[0])  # left as it was
        assert tr.last_radius_px == state[1]


@pytest.mark.slow
def test_an_episode_reads_windows_and_starts_like_the_full_frame_one():
    from stereo_servo.episode import run_episode

    kw = dict(video=False, figure=False)
    roi = run_episode("line", overrides=["episode.duration_s=1.0"], **kw)
    full = run_episode("line", overrides=["episode.duration_s=1.0", "render.roi=false"], **kw)
    s = roi.metrics["roi"]
    assert s["roi_px"] == roi_size(roi.scene.settings, roi.scene.resolution) == roi.scene.resolution[0] // 10
    assert s["full_steps"] == 2 and s["window_steps"] + s["fallbacks"] == 2 * (roi.metrics["steps"] - 1)
    assert s["fallbacks"] <= 2
    assert full.metrics["roi"] == {"roi_px": None, "window_steps": 0, "full_steps": 2 * full.metrics["steps"], "fallbacks": 0,
                                   "parallel": False}
    assert s["parallel"] is True  # render.parallel = auto under MUJOCO_GL=egl
    n = min(len(roi.log["y"]), len(full.log["y"]))
    assert n >= 25
    # the same measurements while the two runs' states coincide (the loop amplifies MSAA's few
    # thousandths of a grey level only slowly)
    assert np.abs(roi.log["y"][:n] - full.log["y"][:n]).max() <= 0.02


@pytest.mark.slow
def test_windows_fall_back_to_a_full_frame_when_the_tip_is_lost():
    """The tip hidden in every readout for a few steps: full frames until it is seen again."""
    class Hiding(StereoRenderer):
        step = -1

        def render(self):
            self.step += 1
            return super().render()

        def render_windows(self, windows):
            self.step += 1
            return super().render_windows(windows)

        def render_camera(self, name, window=None):
            img = super().render_camera(name, window)
            if name == self.cameras[0] and 10 <= self.step < 13:
                red = (img[..., 0] > 150) & (img[..., 1] < 100) & (img[..., 2] < 100)
                img[red] = 40
            return img

    from stereo_servo.episode import run
    from stereo_servo.stages import build_stages

    r = run(build_stages(load_scene("line", ["episode.duration_s=0.8"]), renderer_class=Hiding), video=False,
            figure=False)
    vis = r.log["visible"][:, 0]
    assert not vis[10:13].any() and vis[13:].all() and vis[:10].all()
    s = r.metrics["roi"]
    assert s["fallbacks"] == 1  # the step the tip vanished from its window
    assert s["full_steps"] == 2 + 3  # t = 0, then full frames while unseen (steps 11, 12, 13)


def test_video_worker_writes_every_frame_and_waits_instead_of_dropping(tmp_path):
    from stereo_servo.records import read_video
    from stereo_servo.video import VideoPipeline

    scene = load_scene("line")
    world = build_world(scene)
    pipe = VideoPipeline(world, tmp_path / "v.mp4", fps=30, scale=0.5, queue_size=1)
    none = (TipObservation.not_found(),) * 2
    for k in range(12):
        pipe.submit(world.data.qpos, none, None, (), k / 30, 0.0)
    stats = pipe.close()
    assert stats["frames_submitted"] == stats["frames_written"] == stats["frames_rendered"] == 12
    assert stats["error"] is None and stats["max_queue_depth"] <= 1
    frames, _ = read_video(tmp_path / "v.mp4")
    W, H = scene.resolution
    assert frames.shape == (12, H // 2 + 28, W, 3)  # both cameras side by side at half scale, a status strip
    # the worker rendered the world's pose: the tip where the camera puts it (at half scale)
    view = frames[5, : H // 2, : W // 2].astype(int)
    red = (view[..., 0] > 150) & (view[..., 1] < 100) & (view[..., 2] < 100)
    ys, xs = np.nonzero(red)
    assert len(xs) > 5
    expected = (scene.rig.cameras[0].project(world.tip_position) + 0.5) * 0.5 - 0.5
    assert np.abs(np.array([xs.mean(), ys.mean()]) - expected).max() < 0.75


def test_a_failing_video_worker_stops_the_episode_and_says_so(tmp_path):
    """The video process fails on a state it cannot render (here joint positions of the wrong
    length): the next submit after the failure is known raises with the process's own error,
    and close() reports it and what was written."""
    import time

    from stereo_servo.video import VideoPipeline

    world = build_world(load_scene("line"))
    pipe = VideoPipeline(world, tmp_path / "v.mp4", fps=30, scale=0.25, queue_size=2)
    none = (TipObservation.not_found(),) * 2
    deadline = time.monotonic() + 60.0
    with pytest.raises(StereoServoError, match=r"video worker failed: ValueError: could not broadcast"):
        k = 0
        while time.monotonic() < deadline:  # the process starts, reads the state and fails
            pipe.submit(world.data.qpos[:3], none, None, (), k / 30, 0.0)
            k += 1
            time.sleep(0.01)
    with pytest.warns(RuntimeWarning, match="frames not written"):
        stats = pipe.close()
    assert stats["error"].startswith("ValueError") and stats["frames_written"] == 0
    assert stats["frames_submitted"] >= 1


def test_the_video_process_makes_the_threads_video_and_runs_below_the_loop(tmp_path):
    """The video rendered in its own process (lowest priority) holds the frames the loop's
    thread would have drawn: the views the process rendered equal ViewRenderer's in this
    process, frame by frame, within the encoder's loss."""
    import os

    from stereo_servo.overlay import VideoComposer
    from stereo_servo.records import read_video
    from stereo_servo.video import VIDEO_NICE, VideoPipeline, ViewRenderer

    scene = load_scene("line")
    world = build_world(scene)
    pipe = VideoPipeline(world, tmp_path / "v.mp4", fps=30, scale=0.25)
    none = (TipObservation.not_found(),) * 2
    q0 = world.data.qpos.copy()
    poses = [q0 + 0.02 * k * np.array([1, -1, 1, 0, 1, 0])[: len(q0)] for k in range(6)]
    for k, q in enumerate(poses):
        pipe.submit(q, none, None, (), k / 30, 0.0)
    stats = pipe.close()
    assert stats["error"] is None and stats["frames_written"] == stats["frames_rendered"] == 6
    assert stats["nice"] == min(19, os.nice(0) + VIDEO_NICE)
    frames, _ = read_video(tmp_path / "v.mp4")
    views = ViewRenderer(world, 0.25)
    comp = VideoComposer(scene, view_size=views.size)
    try:
        here = [comp.frame(views.render(q), none, None, (), k / 30, 0.0) for k, q in enumerate(poses)]
    finally:
        views.close()
    assert frames.shape[0] == 6
    for got, want in zip(frames, here):
        h, w = want.shape[:2]
        err = np.abs(got[:h, :w].astype(int) - want.astype(int))
        assert err.mean() < 2.0  # H.264 at crf 20
    # the poses differ: a frame compared with the next one is farther off than with its own
    assert np.abs(frames[0].astype(int) - frames[5].astype(int)).mean() > \
        np.abs(frames[0][:h, :w].astype(int) - here[0].astype(int)).mean()


@pytest.mark.parametrize("key, value, msg", [("render.roi_px", 8, "render.roi_px"), ("render.roi_px", 1000, "render.roi_px"),
                                             ("render.video_scale", 0, "render.video_scale"),
                                             ("render.video_scale", 1.5, "render.video_scale"),
                                             ("render.parallel", "yes", "render.parallel")])
def test_bad_roi_settings_are_scene_errors(key, value, msg):
    with pytest.raises(SceneError, match=msg):
        load_scene("line", [f"{key}={value}"])


@pytest.mark.slow
def test_parallel_windows_are_the_serial_ones_to_the_bit(offset_world):
    """Windows on the tip, one camera's full frame beside the other's window, a window of
    another size, and a single window through render_camera: the same pixels either way."""
    W, H = offset_world.scene.resolution
    names = [c.name for c in offset_world.scene.rig.cameras]
    wins = [window_around(c.project(offset_world.tip_position), 64, (W, H)) for c in offset_world.scene.rig.cameras]
    batches = [wins, [None, wins[1]], [(0, 0, 96, 48), wins[1]], [wins[0], None]]
    with StereoRenderer(offset_world) as serial, StereoRenderer(offset_world, parallel=True) as par:
        for batch in batches:
            a, b = serial.render_windows(batch), par.render_windows(batch)
            for win, x, y in zip(batch, a, b):
                assert x.shape == y.shape == ((H, W, 3) if win is None else (win[3], win[2], 3))
                np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(serial.render_camera(names[1], wins[1]), par.render_camera(names[1], wins[1]))
        threads = list(par._threads.values())
        assert {t.name for t in threads} == set(names) and all(t._thread.is_alive() for t in threads)
    assert not any(t._thread.is_alive() for t in threads)  # closed with the renderer


@pytest.mark.slow
def test_an_episode_is_the_same_with_the_cameras_rendered_at_once():
    from stereo_servo.episode import run_episode

    kw = dict(video=False, figure=False)
    par = run_episode("circle_tilted", overrides=["episode.duration_s=1.0"], **kw)
    ser = run_episode("circle_tilted", overrides=["episode.duration_s=1.0", "render.parallel=off"], **kw)
    assert par.metrics["roi"]["parallel"] is True and ser.metrics["roi"]["parallel"] is False
    assert par.metrics["roi"]["window_steps"] == ser.metrics["roi"]["window_steps"] > 50
    for key in ("y", "u", "q"):
        np.testing.assert_array_equal(par.log[key], ser.log[key])


@pytest.mark.slow
def test_a_failing_render_thread_names_its_camera_and_the_key(offset_world, monkeypatch):
    def broken(self, name, window):
        raise RuntimeError("GL context lost")

    cams = [c.name for c in offset_world.scene.rig.cameras]
    with StereoRenderer(offset_world, parallel=True) as r:
        monkeypatch.setattr(render_mod._Windows, "render", broken)
        with pytest.raises(StereoServoError, match=rf"camera '{cams[0]}'.*GL context lost.*render.parallel"):
            r.render_windows([(0, 0, 32, 32), (0, 0, 32, 32)])
        assert not r._inflight and all(t._done.empty() for t in r._threads.values())  # every answer read
        monkeypatch.undo()
        assert r.render_windows([(0, 0, 32, 32), (8, 8, 32, 32)])[1].shape == (32, 32, 3)  # and it renders on
    with StereoRenderer(offset_world, parallel=True) as r, pytest.raises(StereoServoError, match="no camera 'nope'"):
        r.render_camera("nope", (0, 0, 32, 32))


def test_render_parallel_follows_the_gl_backend(monkeypatch):
    from types import SimpleNamespace

    assert render_mod._gl_backend() == "egl"  # the test session's MUJOCO_GL
    assert resolve_parallel("auto") is True and resolve_parallel("on") is True and resolve_parallel("off") is False
    flex = SimpleNamespace(nflex=1, nplugin=0)  # a scene update that writes to the data: one thread
    assert resolve_parallel("auto", flex) is False
    with pytest.raises(StereoServoError, match="render.parallel = 'on' cannot be honoured: the model has flexes"):
        resolve_parallel("on", flex)
    monkeypatch.setattr(render_mod, "_gl_backend", lambda: "glfw")  # one GL context, on the main thread
    assert resolve_parallel("auto") is False and resolve_parallel("off") is False
    with pytest.raises(StereoServoError, match="GL backend is 'glfw'.*render.parallel = 'auto' or 'off'"):
        resolve_parallel("on")
    with pytest.raises(SceneError, match=r"line.toml: render.parallel: .*'glfw'"):
        load_scene("line", ['render.parallel="on"'])


@pytest.mark.slow
def test_a_stale_answer_is_never_returned_and_a_dropped_renderer_stops_its_threads(offset_world):
    """An interrupted wait leaves its answer unread: the next call still gets its own window.
    A renderer dropped without close() still ends its threads (which hold the world)."""
    import gc

    name = offset_world.scene.rig.cameras[0].name
    r = StereoRenderer(offset_world, parallel=True)
    th = r._thread(name)
    th.submit((0, 0, 32, 32))  # its wait "interrupted": never collected
    assert th.result(th.submit((0, 0, 48, 40))).shape == (40, 48, 3)
    assert r.render_camera(name, (4, 4, 24, 16)).shape == (16, 24, 3)
    thread = th._thread
    del r, th
    gc.collect()
    thread.join(timeout=10.0)
    assert not thread.is_alive()
    with StereoRenderer(offset_world, parallel=True) as r:
        pass
    with pytest.raises(StereoServoError, match="renderer is closed"):
        r.render_windows([(0, 0, 32, 32), None])


@pytest.mark.slow
def test_whole_camera_frames_go_to_the_video_process_as_they_were_seen(tmp_path, monkeypatch):
    """Full frames at the video's size (``render.roi = false``, ``render.video_scale = 1``) are
    handed over as images, not re-rendered: the video process renders none, writes one frame
    per step, and each frame shows the cameras' views (the green tube in both halves)."""
    from stereo_servo.episode import run_episode
    from stereo_servo.records import read_video

    monkeypatch.delenv("STEREO_SERVO_NO_VIDEO", raising=False)
    r = run_episode("circle", overrides=["render.roi=false", "render.video_scale=1", "rig.resolution=[320,240]",
                                         "episode.duration_s=1.0"], out_dir=tmp_path / "run", video=True, figure=False)
    v = r.metrics["video"]
    assert v["error"] is None and v["frames_rendered"] == 0 and v["frames_written"] == r.metrics["steps"] > 20
    frames, _ = read_video(tmp_path / "run" / "video.mp4")
    assert len(frames) == r.metrics["steps"]
    for f in (frames[0], frames[-1]):
        for half in (f[:240, :320], f[:240, 320:640]):
            green = (half[..., 1] > 120) & (half[..., 0] < 100) & (half[..., 2] < 100)
            assert green.sum() > 50, green.sum()  # a tube ~2 px wide at 320×240
