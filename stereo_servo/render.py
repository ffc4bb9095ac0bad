"""Offscreen rendering of the two cameras (headless: EGL by default, see ``_gl``).

Besides whole frames, :class:`StereoRenderer` reads out *windows* (a camera's region of
interest): a sub-rectangle of the full image rendered on its own, with the same intrinsics, by
a MuJoCo camera whose sensor is the window's part of the full sensor (``model.cam_sensorsize``)
and whose principal point is shifted by the window's offset (the principal-point part of
``model.cam_intrinsic``), into a :class:`mujoco.Renderer` of the window's size. Without
anti-aliasing the window is pixel-identical to the full frame's crop; with multisampling it
differs by a few thousandths of a grey level on average. The windows are rendered from a copy
of the model, so the world's own cameras are never changed.
"""

from __future__ import annotations

from . import _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import copy
from typing import Sequence

import mujoco
import numpy as np

from .errors import StereoServoError
from .world import World

__all__ = ["StereoRenderer", "Window", "sized_renderer", "window_around", "window_intrinsics"]

#: A window (region of interest) of a camera image: (x0, y0, width, height) [px], the
#: top-left pixel and the size, inside the image.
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


class StereoRenderer:
    """Renders both cameras of a world into uint8 RGB images (H, W, 3), row 0 at the top.

    Use as a context manager, or call :meth:`close`; one GL context per thread.
    """

    def __init__(self, world: World, *, segmentation: bool = False, samples: int | None = None) -> None:
        """``samples``: multisample anti-aliasing of the offscreen buffer (0 = none, crisp
        edges; 4 ≈ a real sensor's pixel-area integration); default: the model's setting."""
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
        self.resolution = (W, H)
        self._windows: dict[tuple[int, int], mujoco.Renderer] = {}  # one per window size
        self._win_model: mujoco.MjModel | None = None  # the model copy whose cameras are moved

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """Both camera images of the world's current state."""
        return tuple(self.render_camera(name) for name in self.cameras)  # type: ignore[return-value]

    def render_windows(self, windows: Sequence[Window | None]) -> tuple[np.ndarray, np.ndarray]:
        """Both cameras' windows (``None``: that camera's full frame), in camera order."""
        return tuple(self.render_camera(name, win) for name, win in zip(self.cameras, windows))  # type: ignore[return-value]

    def render_camera(self, name: str, window: Window | None = None) -> np.ndarray:
        """One camera's full frame, or only its ``window`` (x0, y0, w, h) [px]: an (h, w, 3)
        image equal to the full frame's ``[y0:y0+h, x0:x0+w]`` (see the module's doc)."""
        if window is None or tuple(window[2:]) == self.resolution:
            self._renderer.update_scene(self.world.data, camera=name)
            return self._renderer.render().copy()
        r, m = self._window_renderer(int(window[2]), int(window[3]))
        cid = self.world.model.camera(name).id
        full = self.world.model
        m.cam_sensorsize[cid], m.cam_intrinsic[cid] = window_intrinsics(
            full.cam_sensorsize[cid], full.cam_intrinsic[cid], self.resolution, window)
        r.update_scene(self.world.data, camera=name)  # reads the camera's frustum from m
        return r.render().copy()

    def _window_renderer(self, w: int, h: int) -> tuple[mujoco.Renderer, mujoco.MjModel]:
        if self._win_model is None:
            self._win_model = copy.deepcopy(self.world.model)
            self._win_model.vis.quality.offsamples = self.samples  # read when a GL context is made
        r = self._windows.get((w, h))
        if r is None:
            r = self._windows[(w, h)] = sized_renderer(self._win_model, w, h)
            if self._segmentation:
                r.enable_segmentation_rendering()
        return r, self._win_model

    def close(self) -> None:
        self._renderer.close()
        for r in self._windows.values():
            r.close()
        self._windows.clear()

    def __enter__(self) -> "StereoRenderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
