"""The episode's video off the control path: frames rendered, composed and encoded in a
process of their own.

The control loop hands each step's *state* to :class:`VideoPipeline` (the arm's joint
positions, the tip observations, the controller's step, the time and distance; and the camera
images when they are whole frames of the video's size already) and goes on. A feeder thread
pickles the states into a pipe to a separate Python process (``python -m
stereo_servo._video_process``, started with a copy of the scene and the world's model). That
process renders the two views with a full-frame renderer of ``render.video_scale`` × the
camera resolution, without anti-aliasing (the control path's renderer may read only windows,
see :mod:`stereo_servo.roi`), draws the overlays (:class:`~stereo_servo.overlay.VideoComposer`)
and streams the frame into the H.264 encoder (:class:`~stereo_servo.records.VideoWriter`, an
ffmpeg process of its own).

Off the control path means off its CPU time too: the video process runs at the lowest
priority (``nice`` +19, :data:`VIDEO_NICE`), so it takes the cores the loop leaves idle and
finishes the frames it is behind on after the loop ends (:meth:`VideoPipeline.close` waits for
it; ``close_wait_s`` in the statistics). In a thread of the control process it shared the
interpreter and the cores with the loop, which then ran at the video's pace (2.8× the step).
The video is the same either way: the process renders from the same model and states.

States wait in an in-process queue bounded at ``queue_size`` steps (and whole frames at
``max_pending_mib``): when the video falls that far behind, the control loop waits for room,
and the time it waited is counted (``stats()``) — no frame is ever dropped. A video process
that fails stops the episode at the next :meth:`~VideoPipeline.submit` after its failure is
known, with the process's error; :meth:`~VideoPipeline.close` finishes the file (the frames
written so far) and reports the counts. Ctrl-C reaches only the control process (the video
process runs in its own session), which then closes the video properly; a control process
that dies closes the pipe, and the video process finishes the file with what it received.
"""

from __future__ import annotations

import copy
import os
import pickle
import struct
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from collections import deque
from pathlib import Path
from typing import Any, Sequence

from . import _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import mujoco
import numpy as np

from .errors import StereoServoError
from .render import sized_renderer

__all__ = ["VIDEO_NICE", "VideoPipeline", "ViewRenderer", "video_shape"]

_STOP = object()


def video_shape(resolution: tuple[int, int], scale: float) -> tuple[int, int]:
    """(width, height) [px] of one camera's view in the video at ``scale`` (even, ≥ 16)."""
    W, H = resolution
    return max(16, 2 * int(round(W * scale / 2))), max(16, 2 * int(round(H * scale / 2)))


class ViewRenderer:
    """Both cameras' whole views at ``scale`` × their resolution, rendered from joint positions
    on a copy of the world's model (the control path's renderer may read only windows), without
    anti-aliasing. Its GL context belongs to the thread that renders first; :meth:`close` it
    there. The video's worker, the Gymnasium environment's pixel observations and the Rerun
    recording use it."""

    def __init__(self, world, scale: float) -> None:
        self.scene = world.scene
        self.size = video_shape(self.scene.resolution, scale)
        self._model = copy.deepcopy(world.model)  # the full cameras, whatever the control path does
        self._model.vis.quality.offsamples = 0  # no MSAA (2-4× cheaper on CPU)
        self._data = mujoco.MjData(self._model)
        self._cameras = tuple(c.name for c in self.scene.rig.cameras)
        self._renderer = None
        from types import SimpleNamespace

        from .lens import Lens
        from .render import _Windows

        # a camera with a lens: its view is the remap of its pinhole source region, rendered as a
        # window (the intrinsics of the view's own size)
        self._lenses = {c.name: Lens.of(c, self.size) for c in self.scene.rig.cameras}
        self._windows = _Windows(SimpleNamespace(model=self._model, data=self._data), 0, False, self.size)

    def render(self, qpos: np.ndarray) -> list[np.ndarray]:
        """The views (height, width, 3) uint8 of the arm at ``qpos``, one per camera."""
        self._data.qpos[:] = qpos
        mujoco.mj_kinematics(self._model, self._data)
        mujoco.mj_camlight(self._model, self._data)
        views = []
        for name in self._cameras:
            lens = self._lenses[name]
            if lens is not None:
                src = lens.source()
                views.append(lens.remap(self._windows.render(name, src), src))
                continue
            if self._renderer is None:
                self._renderer = sized_renderer(self._model, *self.size)
            self._renderer.update_scene(self._data, camera=name)
            views.append(self._renderer.render())
        return views

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._windows.close()


#: The video process's niceness (+19, the lowest priority): it renders on the cores the
#: control loop leaves idle instead of slowing it, and catches up after the loop.
VIDEO_NICE = 19
#: Steps the control loop may run ahead of the video by default (a state is ~2 KB).
QUEUE_STEPS = 20_000


def _write_msg(f, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    f.write(struct.pack("<Q", len(data)))
    f.write(data)


def _read_msg(f) -> Any:
    """The next message, or :data:`_EOF` when the stream ended."""
    head = f.read(8)
    if len(head) < 8:
        return _EOF
    (n,) = struct.unpack("<Q", head)
    data = f.read(n)
    if len(data) < n:
        return _EOF
    return pickle.loads(data)


_EOF = object()


class VideoPipeline:
    """Renders, composes and encodes the episode's video in a process of its own.

    Args:
        world: the episode's :class:`~stereo_servo.world.World` (its scene and model are copied
            into the video process).
        path, temp_path, fps: as :class:`~stereo_servo.records.VideoWriter`.
        scale: the views' size relative to the camera resolution, in (0, 1].
        queue_size: steps the control loop may run ahead of the video (default
            :data:`QUEUE_STEPS`).
        max_pending_mib: whole camera frames handed over (``images``) that may wait at once.
        nice: the video process's niceness (default :data:`VIDEO_NICE`).
    """

    def __init__(self, world, path: str | Path, *, fps: float, scale: float = 1.0,
                 temp_path: str | Path | None = None, queue_size: int | None = None,
                 max_pending_mib: float = 256.0, nice: int = VIDEO_NICE) -> None:
        from .records import _temp_name

        self.scene = world.scene
        self.scale = float(scale)
        self.view_size = video_shape(self.scene.resolution, self.scale)
        self.path = Path(path)
        self.temp_path = Path(temp_path) if temp_path is not None else _temp_name(self.path)
        self.queue_size = QUEUE_STEPS if queue_size is None else max(1, int(queue_size))
        self._max_bytes = int(max_pending_mib * 2**20)
        self._items: deque = deque()
        self._cv = threading.Condition()
        self._pending_frames = 0
        self._pending_bytes = 0
        self._error: str | None = None
        self._done: dict[str, Any] | None = None
        self._contours: tuple | None = None
        self.submitted = 0
        self.waits = 0  # submits that found the queue full and waited
        self.wait_s = 0.0
        self.close_wait_s = 0.0
        self.max_depth = 0
        self._closed = False
        root = str(Path(__file__).resolve().parents[1])  # this package, whatever sys.path the child gets
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])]))
        self._stderr = tempfile.TemporaryFile()
        self._proc = subprocess.Popen([sys.executable, "-m", "stereo_servo._video_process"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr,
                                      env=env, start_new_session=True)
        init = {"scene": self.scene, "model": world.model, "path": str(self.path),
                "temp_path": None if temp_path is None else str(temp_path), "fps": float(fps),
                "scale": self.scale, "nice": int(nice)}
        self._items.append((("init", init), 0))
        self._feeder = threading.Thread(target=self._feed, name="stereo_servo-video-feed", daemon=True)
        self._feeder.start()
        self._listener = threading.Thread(target=self._listen, name="stereo_servo-video-report", daemon=True)
        self._listener.start()

    @property
    def frames(self) -> int:
        """Frames encoded (known after :meth:`close`; 0 before)."""
        return int(self._done["frames_written"]) if self._done else 0

    def submit(self, qpos: np.ndarray, tips: Sequence, step, contours, t: float, distance_m: float,
               images: Sequence[np.ndarray] | None = None) -> None:
        """One step's frame: the world's joint positions ``qpos`` (the video process renders the
        views from them) or ``images``, whole camera frames (used as they are, resized to the
        video's size); the rest as :meth:`VideoComposer.frame`. Waits while the queue is full."""
        self._raise_if_failed()
        contours = tuple(contours)
        if self._contours is None or len(contours) != len(self._contours) or \
                any(a is not b for a, b in zip(contours, self._contours)):
            self._put(("contours", contours), 0)  # sent once, not with every step
            self._contours = contours
        # copied: the process reads them seconds later, and a renderer may reuse its buffers
        imgs = None if images is None else tuple(np.array(im, copy=True) for im in images)
        nbytes = sum(im.nbytes for im in imgs) if imgs else 0
        self._put(("frame", np.array(qpos, float), imgs, tuple(tips), step, float(t), float(distance_m)), nbytes)
        self.submitted += 1

    def _put(self, msg, nbytes: int) -> None:
        frame = msg[0] == "frame"
        with self._cv:
            if self._full(frame, nbytes):
                self.waits += 1
                t0 = time.perf_counter()
                while self._full(frame, nbytes):
                    self._cv.wait(timeout=0.2)
                    self._raise_if_failed()
                self.wait_s += time.perf_counter() - t0
            self._items.append((msg, nbytes))
            self._pending_frames += frame
            self._pending_bytes += nbytes
            self.max_depth = max(self.max_depth, self._pending_frames)
            self._cv.notify_all()

    def _full(self, frame: bool, nbytes: int) -> bool:
        if not frame or not self._pending_frames:
            return False
        return self._pending_frames >= self.queue_size or self._pending_bytes + nbytes > self._max_bytes

    def _feed(self) -> None:
        stdin = self._proc.stdin
        try:
            while True:
                with self._cv:
                    while not self._items:
                        self._cv.wait()
                    msg, nbytes = self._items[0]
                if msg is _STOP:
                    break
                _write_msg(stdin, msg)
                with self._cv:
                    self._items.popleft()
                    self._pending_frames -= msg[0] == "frame"
                    self._pending_bytes -= nbytes
                    self._cv.notify_all()
            stdin.flush()
        except BaseException as exc:  # noqa: BLE001 - a broken pipe: the process failed, see its report
            with self._cv:
                if self._error is None and self._proc.poll() is None:
                    self._error = f"{type(exc).__name__}: {exc}"
                self._items.clear()
                self._pending_frames = self._pending_bytes = 0
                self._cv.notify_all()
        finally:
            try:
                stdin.close()
            except OSError:
                pass

    def _listen(self) -> None:
        """Read the video process's one report (at its end, or as soon as it fails)."""
        msg = _read_msg(self._proc.stdout)  # EOF when the process exits without one
        if msg is _EOF:
            self._proc.wait()  # for its exit status (a failed process reads its input to the end)
        with self._cv:
            if isinstance(msg, tuple) and msg and msg[0] == "done":
                self._done = msg[1]
                if msg[1].get("error") and self._error is None:
                    self._error = msg[1]["error"]
            elif self._error is None:
                self._stderr.seek(0)
                tail = self._stderr.read()[-2000:].decode(errors="replace").strip()
                self._error = f"the video process exited {self._proc.returncode} without a report" + \
                    (f": {tail}" if tail else "")
            self._cv.notify_all()

    def _raise_if_failed(self) -> None:
        if self._error is None and not self._closed and not self._listener.is_alive():
            self._error = f"the video process ended early (exit {self._proc.returncode})"
        if self._error is not None:
            raise StereoServoError(f"the video worker failed: {self._error}")

    def close(self) -> dict[str, Any]:
        """Hand over the last state, wait for the video process to encode everything and finish
        the file, and return :meth:`stats`."""
        if not self._closed:
            self._closed = True
            t0 = time.perf_counter()
            with self._cv:
                self._items.append((_STOP, 0))
                self._cv.notify_all()
            self._feeder.join()
            self._listener.join()
            self._proc.wait()
            self._proc.stdout.close()
            self.close_wait_s = time.perf_counter() - t0
            self._stderr.close()
        stats = self.stats()
        if stats["frames_written"] != stats["frames_submitted"]:
            warnings.warn(f"video: {stats['frames_submitted'] - stats['frames_written']} of {stats['frames_submitted']} "
                          f"frames not written ({stats['error']})", RuntimeWarning, stacklevel=2)
        return stats

    def stats(self) -> dict[str, Any]:
        """Frames submitted and encoded (equal unless the video process failed), the views it
        rendered, how often and how long the control loop waited for room in the queue, and how
        long :meth:`close` waited for the video to finish."""
        done = self._done or {}
        return {
            "frames_submitted": self.submitted, "frames_written": int(done.get("frames_written", 0)),
            "frames_rendered": int(done.get("frames_rendered", 0)),
            "view_size": list(self.view_size), "scale": self.scale, "queue_size": self.queue_size,
            "max_queue_depth": self.max_depth, "waits": self.waits, "wait_s": self.wait_s,
            "close_wait_s": self.close_wait_s, "process": "separate", "nice": done.get("nice"),
            "error": self._error,
        }


def serve(inp, out) -> int:
    """The video process: read the start message and the states from ``inp``, render,
    compose and encode each frame, and write one report to ``out`` at the end. Returns the
    exit status."""
    import signal
    import traceback
    from types import SimpleNamespace

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the control process closes us properly
    report: dict[str, Any] = {"frames_written": 0, "frames_rendered": 0, "error": None, "nice": None}
    writer = views = None
    try:
        msg = _read_msg(inp)
        if msg is _EOF:
            return 0
        init = msg[1]
        try:  # POSIX; elsewhere the video runs at the control process's priority
            report["nice"] = os.nice(int(init["nice"])) if hasattr(os, "nice") else None
        except OSError:
            report["nice"] = None
        from .overlay import VideoComposer
        from .records import VideoWriter

        scene = init["scene"]
        views = ViewRenderer(SimpleNamespace(scene=scene, model=init["model"]), init["scale"])
        composer = VideoComposer(scene, view_size=views.size)
        writer = VideoWriter(init["path"], composer.shape, fps=init["fps"], temp_path=init["temp_path"])
        contours: tuple = ()
        while True:
            msg = _read_msg(inp)
            if msg is _EOF:  # the control process closed the pipe: the last state is in
                break
            if msg[0] == "contours":
                contours = msg[1]
                continue
            _, qpos, images, tips, step, t, dist = msg
            if images is None:
                images = views.render(qpos)
                report["frames_rendered"] += 1
            writer.add(composer.frame(images, tips, step, contours, t, dist))
    except BaseException as exc:  # noqa: BLE001 - reported to the control process
        report["error"] = f"{type(exc).__name__}: {exc}"
        report["traceback"] = traceback.format_exc()
    try:
        if writer is not None:
            report["frames_written"] = writer.frames
            writer.close()  # the frames written so far make a valid file
    except Exception as exc:  # noqa: BLE001
        report["error"] = report["error"] or f"{type(exc).__name__}: {exc}"
    if views is not None:
        views.close()
    try:
        _write_msg(out, ("done", report))
        out.flush()
    except OSError:
        pass
    if report["error"] is not None:  # read to the end: the control process's feeder never blocks
        try:
            while inp.read(1 << 16):
                pass
        except OSError:
            pass
    return 0 if report["error"] is None else 1
