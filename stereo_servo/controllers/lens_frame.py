"""A controller on a model rig G_q with lens distortion: it runs on the pinhole images.

Every controller here is written for pinhole cameras (straight epipolar lines, a fundamental
matrix, J_q = ∂G_q/∂r of a pinhole). Where G_q has a lens (``rig.camera[i].distortion`` known to
the model, ``model_error.<cam>.pinhole = false``), :class:`Undistorting` hands the controller
the *undistorted* images, under G_q's own distortion: the t = 0 contour images and each tip
measurement are mapped to the pinhole pixels of the same rays, the controller runs on G_q's
pinhole, and its set-points are mapped back to the measured images for the log and the video.
A G_q that ignores the lens (``pinhole = true``) gets the images as they are: the distortion is
then one more calibration error.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..polyline import Polyline

__all__ = ["Undistorting"]


class _Step:
    """The inner controller's command with its set-points in the measured (distorted) images."""

    def __init__(self, inner, yd: np.ndarray | None, falsified) -> None:
        self.u, self.status = inner.u, inner.status
        self._info = dict(inner.info)
        if yd is not None:
            self._info["yd"] = yd
        if falsified is not None:
            self._info["falsified"] = falsified

    @property
    def info(self) -> Mapping[str, Any]:
        return self._info


class Undistorting:
    """``inner`` (built on ``model_rig``'s pinhole) fed with images undistorted by ``model_rig``."""

    _OWN = ("inner", "cameras", "_arcs")

    def __init__(self, inner, model_rig) -> None:
        object.__setattr__(self, "inner", inner)
        object.__setattr__(self, "cameras", model_rig.cameras)
        object.__setattr__(self, "_arcs", None)

    def start(self, contours) -> None:
        measured = [c if isinstance(c, Polyline) else Polyline(np.asarray(c, float)) for c in contours]
        pinhole = [Polyline(cam.undistort(np.asarray(c.vertices, float)), closed=c.closed)
                   for cam, c in zip(self.cameras, measured)]
        # arc length on each pinhole contour ↔ on the measured one, vertex by vertex (the
        # falsified arcs drawn on the measured images)
        self._arcs = [(np.append(p.s, p.length), np.append(m.s, m.length)) if m.closed else (p.s, m.s)
                      for p, m in zip(pinhole, measured)]
        self.inner.start(tuple(pinhole))

    def step(self, y: np.ndarray, t: float, arm_tip: np.ndarray | None = None):
        y = np.asarray(y, float).reshape(-1)
        if y.shape == (4,):
            y = np.concatenate([cam.undistort(y[2 * i:2 * i + 2]) for i, cam in enumerate(self.cameras)])
        out = self.inner.step(y, t, arm_tip=arm_tip)
        yd = out.info.get("yd")
        back = None
        if yd is not None:
            yd = np.asarray(yd, float).reshape(4)
            back = np.concatenate([cam.project_pinhole_pixel(yd[2 * i:2 * i + 2]) for i, cam in enumerate(self.cameras)])
        falsified = out.info.get("falsified")
        if falsified is not None and self._arcs is not None:
            falsified = tuple(tuple((float(np.interp(lo, *arc)), float(np.interp(hi, *arc))) for lo, hi in arcs)
                              for arcs, arc in zip(falsified, self._arcs))
        return _Step(out, back, falsified)

    def __getattr__(self, name: str):  # the verdict's figures, the stated noise: the inner controller's
        return getattr(self.inner, name)

    def __setattr__(self, name: str, value) -> None:  # measurement_noise_px and the like reach the controller
        if name in self._OWN:
            object.__setattr__(self, name, value)
        else:
            setattr(self.inner, name, value)
