"""The episode's video off the control path: frames composed and encoded in a worker thread.

The control loop hands each step's *state* to :class:`VideoPipeline` (the arm's joint
positions, the tip observations, the controller's step, the time and distance; and the camera
images when they are whole frames of the video's size already) and goes on. The worker thread
renders the two views from its own copy of the model and data with a full-frame renderer of
``render.video_scale`` × the camera resolution, without anti-aliasing (the control path's renderer may read only
windows, see :mod:`stereo_servo.roi`), draws the overlays (:class:`~stereo_servo.overlay.
VideoComposer`) and streams the frame into the H.264 encoder
(:class:`~stereo_servo.records.VideoWriter`, itself a separate ffmpeg process).

The queue between them is bounded (``queue_size`` steps): when the worker falls behind, the
control loop waits for a free slot, and the time it waited is counted (``stats()``) — no frame
is ever dropped. A worker that fails stops the episode at its next :meth:`submit` with the
worker's error; :meth:`close` drains the queue, finishes the file and reports the counts.
"""

from __future__ import annotations

import copy
import queue
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from . import _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import mujoco
import numpy as np

from .errors import StereoServoError
from .records import VideoWriter
from .render import sized_renderer

__all__ = ["VideoPipeline", "ViewRenderer", "video_shape"]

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


@dataclass(frozen=True)
class _Item:
    qpos: np.ndarray
    images: tuple[np.ndarray, ...] | None
    tips: tuple
    step: Any
    contours: tuple
    t: float
    distance_m: float


class VideoPipeline:
    """Composes, renders and encodes the episode's video in a worker thread.

    Args:
        world: the episode's :class:`~stereo_servo.world.World` (copied: the worker renders
            from its own model and data).
        path, temp_path, fps: as :class:`~stereo_servo.records.VideoWriter`.
        scale: the views' size relative to the camera resolution, in (0, 1].
        queue_size: steps the control loop may run ahead of the encoder.
    """

    def __init__(self, world, path: str | Path, *, fps: float, scale: float = 1.0,
                 temp_path: str | Path | None = None, queue_size: int = 8) -> None:
        from .overlay import VideoComposer

        self.scene = world.scene
        self.scale = float(scale)
        self.view_size = video_shape(self.scene.resolution, self.scale)
        self.composer = VideoComposer(self.scene, view_size=self.view_size)
        self._writer = VideoWriter(path, self.composer.shape, fps=fps, temp_path=temp_path)
        self.temp_path = self._writer.temp_path
        self.path = self._writer.path
        self._views = ViewRenderer(world, self.scale)  # rendered in the worker thread
        self._q: queue.Queue = queue.Queue(maxsize=max(1, int(queue_size)))
        self._error: BaseException | None = None
        self.submitted = 0
        self.rendered = 0  # frames whose views the worker rendered (the others came with the step)
        self.waits = 0  # submits that found the queue full and waited
        self.wait_s = 0.0
        self.max_depth = 0
        self._thread = threading.Thread(target=self._run, name="stereo_servo-video", daemon=True)
        self._thread.start()

    @property
    def frames(self) -> int:
        """Frames encoded so far (all submitted ones after :meth:`close`)."""
        return self._writer.frames

    def submit(self, qpos: np.ndarray, tips: Sequence, step, contours, t: float, distance_m: float,
               images: Sequence[np.ndarray] | None = None) -> None:
        """One step's frame: the world's joint positions ``qpos`` (the worker renders the views
        from them) or ``images``, whole camera frames (used as they are, resized to the video's
        size); the rest as :meth:`VideoComposer.frame`. Waits while the queue is full."""
        self._raise_if_failed()
        item = _Item(np.array(qpos, float), None if images is None else tuple(images), tuple(tips), step,
                     tuple(contours), float(t), float(distance_m))
        try:
            self._q.put_nowait(item)
        except queue.Full:
            self.waits += 1
            t0 = time.perf_counter()
            while True:
                try:
                    self._q.put(item, timeout=0.2)
                    break
                except queue.Full:
                    self._raise_if_failed()
            self.wait_s += time.perf_counter() - t0
        self.submitted += 1
        self.max_depth = max(self.max_depth, self._q.qsize())

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            raise StereoServoError(f"the video worker failed: {type(self._error).__name__}: {self._error}") \
                from self._error
        if not self._thread.is_alive():
            raise StereoServoError("the video worker has stopped")

    def _run(self) -> None:
        try:
            while True:
                item = self._q.get()
                if item is _STOP:
                    return
                views = item.images
                if views is None:
                    views = self._views.render(item.qpos)
                    self.rendered += 1
                self._writer.add(self.composer.frame(views, item.tips, item.step, item.contours, item.t,
                                                     item.distance_m))
        except BaseException as exc:  # noqa: BLE001 - reported to the control loop
            self._error = exc
            while True:  # unblock a waiting submit; what is left is counted as not written
                try:
                    self._q.get_nowait()
                except queue.Empty:
                    break
        finally:
            self._views.close()

    def close(self) -> dict[str, Any]:
        """Encode what is queued, finish the file and return :meth:`stats`."""
        if self._thread.is_alive():
            while True:
                try:
                    self._q.put(_STOP, timeout=0.2)
                    break
                except queue.Full:
                    if not self._thread.is_alive():
                        break
            self._thread.join()
        self._writer.close()
        stats = self.stats()
        if stats["frames_written"] != stats["frames_submitted"]:
            warnings.warn(f"video: {stats['frames_submitted'] - stats['frames_written']} of {stats['frames_submitted']} "
                          f"frames not written ({stats['error']})", RuntimeWarning, stacklevel=2)
        return stats

    def stats(self) -> dict[str, Any]:
        """Frames submitted and encoded (equal unless the worker failed), the views the worker
        rendered, and how often and how long the control loop waited for the encoder."""
        return {
            "frames_submitted": self.submitted, "frames_written": self.frames, "frames_rendered": self.rendered,
            "view_size": list(self.view_size), "scale": self.scale, "queue_size": self._q.maxsize,
            "max_queue_depth": self.max_depth, "waits": self.waits, "wait_s": self.wait_s,
            "error": None if self._error is None else f"{type(self._error).__name__}: {self._error}",
        }
