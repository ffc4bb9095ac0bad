"""Offscreen rendering of the two cameras (headless: EGL by default, see ``_gl``).

Besides whole frames, :class:`StereoRenderer` reads out *windows* (a camera's region of
interest): a sub-rectangle of the full image rendered on its own, with the same intrinsics, by
a MuJoCo camera whose sensor is the window's part of the full sensor (``model.cam_sensorsize``)
and whose principal point is shifted by the window's offset (the principal-point part of
``model.cam_intrinsic``), into a :class:`mujoco.Renderer` of the window's size. Without
anti-aliasing the window is pixel-identical to the full frame's crop; with multisampling it
differs by a few thousandths of a grey level on average. The windows are rendered from a copy
of the model, so the world's own cameras are never changed.

With ``parallel=True`` each camera's windows are rendered in a thread of its own, with its own
GL context and model copy (``render.parallel``): the two cameras' windows of a step render at
once, on the CPU renderer's cores, and the images are the same to the bit. Full frames stay on
the calling thread. A GL context belongs to the thread that made it: EGL and OSMesa allow one
per thread, GLFW does not (:func:`parallel_supported`).
"""

from __future__ import annotations

from . import _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import copy
import queue
import threading
import weakref
from typing import Sequence

import mujoco
import numpy as np

from .errors import StereoServoError
from .world import World

__all__ = ["StereoRenderer", "Window", "parallel_supported", "resolve_parallel", "sized_renderer", "window_around",
           "window_intrinsics"]

#: A window (region of interest) of a camera image: (x0, y0, width, height) [px], the
#: top-left pixel and the size; inside the image, except the pinhole source region a lens's
#: window is rendered from (:mod:`stereo_servo.lens`), which may reach beyond it.
Window = tuple[int, int, int, int]


def window_around(center_px: Sequence[float], size: int, resolution: tuple[int, int]) -> Window:
    """The ``size`` × ``size`` window centred (to the nearest pixel) on ``center_px`` = (u, v)
    [px], moved inside an image of ``resolution`` = (W, H) where it would cross its edge."""
    W, H = resolution
    w, h = min(int(size), W), min(int(size), H)
    x0 = int(np.clip(int(np.floor(center_px[0] + 0.5)) - w // 2, 0, W - w))
    y0 = int(np.clip(int(np.floor(center_px[1] + 0.5)) - h // 2, 0, H - h))
    return x0, y0, w, h


def window_intrinsics(sensor_size: np.ndarray, intrinsic: np.ndarray, resolution: tuple[int, int],
                      window: Window) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo ``cam_sensorsize`` and ``cam_intrinsic`` of the camera that sees exactly
    ``window`` of a full camera with ``sensor_size``, ``intrinsic`` (focal lengths and principal
    point, in length units) and ``resolution`` (W, H): the sensor shrinks to the window's part
    and the principal point moves by the window centre's offset from the image centre.

    MuJoCo ≥ 3.6 puts a principal point ``p`` (length) at ``W/2 − p/pixel`` (column) and
    ``H/2 − p/pixel`` (row) from the top-left (world.camera_principal_pixel): a window whose
    centre lies ``d`` px right/below the full image's centre sees the principal point ``d`` px
    further left/up of its own centre, i.e. ``p + d·pixel``."""
    W, H = resolution
    x0, y0, w, h = window
    pix = np.asarray(sensor_size, float) / np.array([W, H], float)  # pixel pitch (x, y) [length]
    sensor = pix * np.array([w, h], float)
    intr = np.asarray(intrinsic, float).copy()
    intr[2] += (x0 + w / 2.0 - W / 2.0) * pix[0]
    intr[3] += (y0 + h / 2.0 - H / 2.0) * pix[1]
    return sensor, intr



def sized_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """A ``mujoco.Renderer`` of ``width`` × ``height`` on ``model`` (a copy the caller owns),
    whose offscreen buffer is that size too. The buffer is allocated when the GL context is
    created, at the model's offwidth × offheight with its MSAA samples: left at the full
    frame's, every window or video renderer would hold a 1280×960 multisample buffer (~40 MB
    each on llvmpipe, in the process's RSS)."""
    g = model.vis.global_
    g.offwidth, g.offheight = int(width), int(height)
    return mujoco.Renderer(model, height=int(height), width=int(width))


#: MuJoCo GL backends whose GL contexts may be made in any thread (one per thread).
THREADED_BACKENDS = ("egl", "osmesa")


def _gl_backend() -> str | None:
    """The GL backend MuJoCo chose when it was imported (``egl``, ``osmesa``, ``glfw``, …)."""
    from mujoco import gl_context

    ctx = getattr(gl_context, "GLContext", None)
    return None if ctx is None else ctx.__module__.rsplit(".", 1)[-1]


def _why_not_parallel(model: mujoco.MjModel | None) -> str | None:
    """Why the cameras cannot render in threads of their own, or None when they can."""
    backend = _gl_backend()
    if backend not in THREADED_BACKENDS:
        return (f"MuJoCo's GL backend is {backend!r}, and only {', '.join(THREADED_BACKENDS)} allow a GL context "
                "per thread (MUJOCO_GL, set before mujoco is imported)")
    if model is not None and (model.nflex or model.nplugin):
        return "the model has flexes or plugins, whose scene update two threads must not run at once"
    return None


def parallel_supported(model: mujoco.MjModel | None = None) -> bool:
    """Whether the cameras can render in threads of their own: MuJoCo's GL backend allows a
    context per thread, and ``model`` (if given) has no flexes or plugins (whose scene update
    writes to the data's scratch stack, so two threads must not run it at once)."""
    return _why_not_parallel(model) is None


def resolve_parallel(setting: str, model: mujoco.MjModel | None = None) -> bool:
    """``render.parallel`` (``auto``, ``on`` or ``off``) as a bool: ``auto`` is on where
    :func:`parallel_supported`; ``on`` where it is not is an error naming the key."""
    if setting == "off":
        return False
    if setting not in ("auto", "on"):
        raise StereoServoError(f"render.parallel must be 'auto', 'on' or 'off', got {setting!r}")
    why = _why_not_parallel(model)
    if why is not None and setting == "on":
        raise StereoServoError(f"render.parallel = 'on' cannot be honoured: {why}; set render.parallel = 'auto' or 'off'")
    return why is None


class _Windows:
    """Window renders of one thread: a model copy whose cameras are moved to each window, and a
    ``mujoco.Renderer`` per window size (each with its GL context, made in this thread)."""

    def __init__(self, world: World, samples: int, segmentation: bool, resolution: tuple[int, int]) -> None:
        self.world = world
        self.samples = samples
        self.segmentation = segmentation
        self.resolution = resolution
        self._model: mujoco.MjModel | None = None
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}

    def render(self, name: str, window: Window) -> np.ndarray:
        if self._model is None:
            self._model = copy.deepcopy(self.world.model)
            self._model.vis.quality.offsamples = self.samples  # read when a GL context is made
        w, h = int(window[2]), int(window[3])
        r = self._renderers.get((w, h))
        if r is None:
            r = self._renderers[(w, h)] = sized_renderer(self._model, w, h)
            if self.segmentation:
                r.enable_segmentation_rendering()
        cid = self.world.model.camera(name).id
        full, m = self.world.model, self._model
        m.cam_sensorsize[cid], m.cam_intrinsic[cid] = window_intrinsics(
            full.cam_sensorsize[cid], full.cam_intrinsic[cid], self.resolution, window)
        r.update_scene(self.world.data, camera=name)  # reads the camera's frustum from m
        return r.render().copy()

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()


class _CameraThread:
    """One camera's window renders in a thread of its own (its GL contexts are made there):
    :meth:`submit` a window (a job number comes back), then :meth:`result` waits for that
    job's image (or raises the render's error). Answers to older jobs, left unread by an
    interrupted wait, are dropped, so an image never comes back for the wrong call. The caller
    does not touch the world's data in between."""

    def __init__(self, world: World, name: str, samples: int, segmentation: bool, resolution: tuple[int, int]) -> None:
        self.name = name
        self._windows = _Windows(world, samples, segmentation, resolution)
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._done: queue.SimpleQueue = queue.SimpleQueue()
        self._seq = 0  # the last job submitted
        self._thread = threading.Thread(target=self._run, name=f"stereo_servo-render-{name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while (job := self._jobs.get()) is not None:
                seq, window = job
                try:
                    self._done.put((seq, True, self._windows.render(self.name, window)))
                except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
                    self._done.put((seq, False, exc))
        finally:
            self._windows.close()

    def submit(self, window: Window) -> int:
        if not self._thread.is_alive():
            raise StereoServoError(f"camera {self.name!r}: its render thread has stopped")
        self._seq += 1
        self._jobs.put((self._seq, window))
        return self._seq

    def _answer(self, seq: int) -> tuple[bool, object]:
        while True:
            got, ok, value = self._done.get()
            if got == seq:
                return ok, value
            # got < seq: the answer to an earlier job whose wait was interrupted: stale

    def result(self, seq: int) -> np.ndarray:
        ok, value = self._answer(seq)
        if not ok:
            raise StereoServoError(f"camera {self.name!r}: rendering a window in its render thread failed "
                                   f"({type(value).__name__}: {value}); render.parallel = 'off' renders "
                                   "on the calling thread") from value  # type: ignore[misc]
        return value  # type: ignore[return-value]

    def discard(self, seq: int) -> None:
        """Wait for job ``seq`` and drop its image (or its error)."""
        self._answer(seq)

    def stop(self) -> None:
        """Let the thread finish its jobs, close its GL contexts and end."""
        self._jobs.put(None)
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=10.0)


def _stop_threads(threads: dict[str, _CameraThread]) -> None:
    for th in threads.values():
        th.stop()
    threads.clear()


class StereoRenderer:
    """Renders both cameras of a world into uint8 RGB images (H, W, 3), row 0 at the top.

    Use as a context manager, or call :meth:`close`; one GL context per thread.
    """

    def __init__(self, world: World, *, segmentation: bool = False, samples: int | None = None,
                 parallel: bool = False) -> None:
        """``samples``: multisample anti-aliasing of the offscreen buffer (0 = none, crisp
        edges; 4 ≈ a real sensor's pixel-area integration); default: the model's setting.
        ``parallel``: render each camera's windows in a thread of its own (see the module's
        doc; :func:`resolve_parallel` turns ``render.parallel`` into this flag)."""
        self.world = world
        W, H = world.scene.resolution
        quality = world.model.vis.quality
        saved = int(quality.offsamples)
        if samples is not None:
            quality.offsamples = int(samples)  # read when the GL context is created
        try:
            self._renderer = mujoco.Renderer(world.model, height=H, width=W)
        except Exception as exc:  # GL context creation failed: say what to do
            raise StereoServoError(
                f"cannot create an offscreen {W}×{H} renderer with MUJOCO_GL="
                f"{__import__('os').environ.get('MUJOCO_GL')!r}: {exc}. On a headless machine "
                "install libegl1 and libgl1-mesa-dri and use MUJOCO_GL=egl (set it before mujoco is imported)."
            ) from exc
        finally:
            quality.offsamples = saved
        self.samples = int(samples) if samples is not None else saved
        self._segmentation = bool(segmentation)
        if segmentation:
            self._renderer.enable_segmentation_rendering()
        self.cameras = tuple(c.name for c in world.scene.rig.cameras)
        from .lens import Lens

        # per camera, its lens (None: a pinhole): an image is the remap of its source region's render
        self.lenses = {c.name: Lens.of(c) for c in world.scene.rig.cameras}
        self.resolution = (W, H)
        self.parallel = bool(parallel)
        self._windows = _Windows(world, self.samples, self._segmentation, self.resolution)  # this thread's
        self._threads: dict[str, _CameraThread] = {}  # per camera, made on its first window (parallel)
        self._inflight: dict[str, tuple[Window, int]] = {}  # per camera, the window its thread renders, job
        # A renderer dropped without close(): its threads (which hold the world) still end.
        self._stop = weakref.finalize(self, _stop_threads, self._threads)

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """Both camera images of the world's current state."""
        return tuple(self.render_camera(name) for name in self.cameras)  # type: ignore[return-value]

    def render_windows(self, windows: Sequence[Window | None]) -> tuple[np.ndarray, np.ndarray]:
        """Both cameras' windows (``None``: that camera's full frame), in camera order. With
        ``parallel`` the windows are first handed to their cameras' threads, so they render at
        once; each image still comes out of :meth:`render_camera` (a subclass that edits
        images sees every one; one that changes the world before ``super()`` would be too late
        for a window already rendering)."""
        windows = list(windows)
        try:
            if self.parallel:
                for name, win in zip(self.cameras, windows):
                    src = self._source(name, win)
                    if not self._is_full(src):
                        self._inflight[name] = (tuple(src), self._thread(name).submit(tuple(src)))
            return tuple(self.render_camera(name, win) for name, win in zip(self.cameras, windows))  # type: ignore[return-value]
        finally:
            for name in list(self._inflight):  # not collected (an error on the way): drop its image
                _, seq = self._inflight.pop(name)
                self._threads[name].discard(seq)

    def render_camera(self, name: str, window: Window | None = None) -> np.ndarray:
        """One camera's full frame, or only its ``window`` (x0, y0, w, h) [px]: an (h, w, 3)
        image equal to the full frame's ``[y0:y0+h, x0:x0+w]`` (see the module's doc). A camera
        with a lens renders the pinhole source region and remaps it (:mod:`stereo_servo.lens`)."""
        lens = self.lenses.get(name)
        if lens is None:
            return self._render_pinhole(name, window)
        full = self._is_full(window)
        src = self._source(name, window)
        return lens.remap(self._render_pinhole(name, src), src, None if full else tuple(window),
                          labels=self._segmentation)

    def _source(self, name: str, window: Window | None) -> Window | None:
        """The pinhole window camera ``name`` renders for its ``window`` (itself for a pinhole)."""
        lens = self.lenses.get(name)
        if lens is None:
            return window
        return lens.source(None if self._is_full(window) else tuple(window))

    def _render_pinhole(self, name: str, window: Window | None) -> np.ndarray:
        if self._is_full(window):
            self._renderer.update_scene(self.world.data, camera=name)
            return self._renderer.render().copy()
        window = tuple(window)
        if self.parallel:
            th = self._thread(name)
            pending = self._inflight.pop(name, None)  # (window, job) handed over by render_windows
            if pending is not None and pending[0] == window:
                return th.result(pending[1])
            if pending is not None:
                th.discard(pending[1])
            return th.result(th.submit(window))
        return self._windows.render(name, window)

    def _is_full(self, window: Window | None) -> bool:
        """``window`` asks for the whole frame (None, or the image itself)."""
        return window is None or (tuple(window[:2]) == (0, 0) and tuple(window[2:]) == self.resolution)

    def _thread(self, name: str) -> _CameraThread:
        th = self._threads.get(name)
        if th is None:
            if not self._stop.alive:  # closed
                raise StereoServoError("the renderer is closed")
            if name not in self.cameras:
                raise StereoServoError(f"no camera {name!r}; cameras: {', '.join(self.cameras)}")
            th = self._threads[name] = _CameraThread(self.world, name, self.samples, self._segmentation,
                                                     self.resolution)
        return th

    def close(self) -> None:
        self._renderer.close()
        self._windows.close()
        self._inflight.clear()
        self._stop()  # the finalizer, run once: the threads finish, close their contexts, end

    def __enter__(self) -> "StereoRenderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
