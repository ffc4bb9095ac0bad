"""Offscreen rendering of the two cameras (headless: EGL by default, see ``_gl``)."""

from __future__ import annotations

from . import _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import mujoco
import numpy as np

from .errors import StereoServoError
from .world import World

__all__ = ["StereoRenderer"]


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
        if segmentation:
            self._renderer.enable_segmentation_rendering()
        self.cameras = tuple(c.name for c in world.scene.rig.cameras)

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """Both camera images of the world's current state."""
        return tuple(self.render_camera(name) for name in self.cameras)  # type: ignore[return-value]

    def render_camera(self, name: str) -> np.ndarray:
        self._renderer.update_scene(self.world.data, camera=name)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> "StereoRenderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
