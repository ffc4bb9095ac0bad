"""Video frames: the two camera views side by side with the controller's state drawn on.

Overlays per view: the measured tip (red ring), the selected set-point yd_i (cyan cross and a
line from the tip), the falsified part of the contour's image (magenta), and a caption with
the time, the true 3-D distance and the controller's status.
"""

from __future__ import annotations

import cv2
import numpy as np

from .scene import Scene

__all__ = ["VideoComposer"]

_CAPTION_H = 28  # [px] caption strip under the two views


def _pt(p: np.ndarray) -> tuple[int, int]:
    """Sub-pixel point → cv2 fixed-point (shift=4) coordinates."""
    return int(round(p[0] * 16)), int(round(p[1] * 16))


class VideoComposer:
    """Builds one RGB frame per control step from the two camera images and the step.

    ``view_size`` = (width, height) of each view in the frame (default: the camera
    resolution); images of another size are resized to it and the overlays scaled with them."""

    def __init__(self, scene: Scene, view_size: tuple[int, int] | None = None) -> None:
        self.scene = scene
        W, H = scene.resolution
        w, h = view_size if view_size is not None else (W, H)
        self.view_shape = (int(h), int(w))
        self.scale = np.array([w / W, h / H], float)  # camera pixels → view pixels
        self.shape = (int(h) + _CAPTION_H, 2 * int(w))

    def frame(self, images, tips, step, contours, t: float, distance_m: float) -> np.ndarray:
        """One frame: ``tips`` the two TipObservations, ``step`` the ControlStep (or None
        while the tip is not seen), ``contours`` the controller's two image Polylines."""
        H, W = self.view_shape
        k = self.scale
        out = np.zeros((*self.shape, 3), dtype=np.uint8)
        for i, img in enumerate(images):
            if img.shape[:2] != (H, W):
                view = cv2.resize(np.ascontiguousarray(img), (W, H), interpolation=cv2.INTER_AREA)
            else:
                view = np.ascontiguousarray(img).copy()
            if step is not None:
                for lo, hi in step.falsified[i]:
                    s = np.linspace(lo, hi, max(int(hi - lo) + 2, 2))
                    pts = np.round(contours[i].point_at(s) * k * 16).astype(np.int32).reshape(-1, 1, 2)
                    cv2.polylines(view, [pts], False, (255, 0, 255), 2, cv2.LINE_AA, shift=4)
            obs = tips[i]
            if obs.visible:
                cv2.circle(view, _pt(obs.center_px * k), 9 * 16, (255, 60, 60), 1, cv2.LINE_AA, shift=4)
            if step is not None:
                yd = np.asarray(step.yd[2 * i : 2 * i + 2])
                if np.all(np.isfinite(yd)):
                    c = _pt(yd * k)
                    s = 5 * 16
                    cv2.line(view, (c[0] - s, c[1]), (c[0] + s, c[1]), (0, 255, 255), 1, cv2.LINE_AA, shift=4)
                    cv2.line(view, (c[0], c[1] - s), (c[0], c[1] + s), (0, 255, 255), 1, cv2.LINE_AA, shift=4)
                    if obs.visible:
                        cv2.line(view, _pt(obs.center_px * k), c, (0, 200, 255), 1, cv2.LINE_AA, shift=4)
            cv2.putText(view, self.scene.rig.cameras[i].name, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (230, 230, 230), 1, cv2.LINE_AA)
            out[:H, i * W : (i + 1) * W] = view
        status = step.status.name.lower() if step is not None else "tip not visible"
        text = f"{self.scene.name}   t = {t:6.2f} s   distance = {distance_m * 1e3:7.2f} mm   {status}"
        cv2.putText(out, text, (8, H + 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (240, 240, 240), 1, cv2.LINE_AA)
        return out
