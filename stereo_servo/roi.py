"""The cameras' region-of-interest readout: after t = 0 each camera renders only a window
around where the tip is predicted, as a real camera's ROI readout does.

The contours are captured once, from the full t = 0 frames; from then on the vision reads
only the tip, in a search window of ``VisionConfig.tip_roi_half_px`` around its last centre. So
each step :class:`RoiReadout` renders, per camera, a ``render.roi_px`` square centred on the
tip predicted at constant image velocity from its last two measurements, with the same
intrinsics as the full frame (:meth:`StereoRenderer.render_camera`), and measures the tip in it
(:meth:`TipTracker.update_window`). When the window cannot stand in for the full frame (the tip
is not measured in it, or its disk comes near a window side that is not the image's border),
that camera renders a full frame for that step and the tracker re-acquires the tip there, so a
step's measurement is always the full frame's (within MSAA's few thousandths of a grey level).
A camera whose tip was not seen in the last step renders a full frame too.

Pure orchestration: MuJoCo stays in :mod:`stereo_servo.render`, the vision in
:mod:`stereo_servo.tip`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from .render import StereoRenderer, Window, window_around
from .tip import TipObservation, TipTracker

__all__ = ["RoiReadout", "roi_size"]


def roi_size(settings: dict, resolution: tuple[int, int]) -> int:
    """The window side [px] of ``render.roi_px`` (0: a tenth of the image width, even)."""
    px = int(settings["render"]["roi_px"])
    if px == 0:
        px = 2 * int(round(resolution[0] / 20.0))
    return max(16, min(px, *resolution))


class RoiReadout:
    """Both cameras' images and tip measurements per control step, windows after the first.

    Args:
        renderer: the episode's renderer (full frames and windows).
        trackers: one :class:`TipTracker` per camera, in camera order.
        size: the window side [px] (``None``: full frames every step, today's path).
        noise: applied to every image read out (pixel noise), ``images → images``.
    """

    def __init__(self, renderer: StereoRenderer, trackers: Sequence[TipTracker], size: int | None,
                 noise: Callable[[tuple], tuple] = lambda images: images) -> None:
        self.renderer = renderer
        self.trackers = list(trackers)
        self.size = None if size is None else int(size)
        self.noise = noise
        self.resolution = renderer.resolution
        n = len(self.trackers)
        self._prev: list[np.ndarray | None] = [None] * n  # the centre measured the step before last
        self._last: list[np.ndarray | None] = [None] * n  # … and last step
        self.windows: list[Window | None] = [None] * n  # what this step renders (None: full frame)
        self.window_steps = 0  # camera-steps measured in a window
        self.full_steps = 0  # camera-steps on a full frame that was planned (first step, tip unseen)
        self.fallbacks = 0  # camera-steps whose window did not do and were rendered again in full

    def predicted(self, i: int) -> np.ndarray | None:
        """Camera ``i``'s predicted tip [px]: the last centre moved by the last step's motion."""
        last, prev = self._last[i], self._prev[i]
        if last is None:
            return None
        return last if prev is None else 2.0 * last - prev

    def render(self) -> tuple[np.ndarray, ...]:
        """This step's images: full frames, or a window per camera where the tip is predicted."""
        if self.size is None:
            self.windows = [None] * len(self.trackers)
            return self.noise(self.renderer.render())
        self.windows = [None if (p := self.predicted(i)) is None else window_around(p, self.size, self.resolution)
                        for i in range(len(self.trackers))]
        if all(w is None for w in self.windows):
            return self.noise(self.renderer.render())
        return self.noise(self.renderer.render_windows(self.windows))

    def measure(self, images: Sequence[np.ndarray]) -> tuple[list[TipObservation], tuple[np.ndarray | None, ...]]:
        """The tip in each of this step's images (falling back to a full frame where a window
        does not do); returns the observations and, per camera, the full frame that was read
        (``None`` where a window was)."""
        obs: list[TipObservation] = []
        frames: list[np.ndarray | None] = []
        for i, (tr, img, win) in enumerate(zip(self.trackers, images, self.windows)):
            o = None if win is None else tr.update_window(img, win[:2], self.resolution)
            if o is not None:
                self.window_steps += 1
                frames.append(None)
            else:
                if win is not None:
                    self.fallbacks += 1
                    img = self.noise((self.renderer.render_camera(self.renderer.cameras[i]),))[0]
                else:
                    self.full_steps += 1
                o = tr.update(img)
                frames.append(img)
            obs.append(o)
            if o.visible:
                self._prev[i] = self._last[i]
                self._last[i] = np.asarray(o.center_px, float).copy()
            else:
                self._prev[i] = self._last[i] = None  # re-acquire on a full frame next step
        return obs, tuple(frames)

    def stats(self) -> dict[str, int | None]:
        """Counts for the metrics: window, planned full-frame and fall-back camera-steps, and
        whether the two cameras' windows rendered at once (``render.parallel``)."""
        return {"roi_px": self.size, "window_steps": self.window_steps, "full_steps": self.full_steps,
                "fallbacks": self.fallbacks,
                "parallel": self.size is not None and self.renderer.parallel}
