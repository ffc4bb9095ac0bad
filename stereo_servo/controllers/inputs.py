"""What every controller's ``start`` and ``step`` receive, checked once for all kinds: the two
t = 0 contour images and the tip's measured pixels. Bad input is a :class:`ControllerError`
that says what is wrong (never a NaN command further down)."""

from __future__ import annotations

import numpy as np

from ..errors import ControllerError, ModelError
from ..polyline import Polyline

__all__ = ["check_contours", "check_measurement"]


def check_contours(contours) -> tuple[Polyline, Polyline]:
    """The two t = 0 contour images as 2-D polylines (both open or both closed), or a
    :class:`ControllerError` saying what is wrong with them."""
    if contours is None or isinstance(contours, (str, bytes)):
        raise ControllerError(f"need exactly 2 contour images, got {contours!r:.80}")
    try:
        contours = tuple(contours)
    except TypeError:
        raise ControllerError(f"need exactly 2 contour images, got {type(contours).__name__}") from None
    if len(contours) != 2:
        raise ControllerError(f"need exactly 2 contour images, got {len(contours)}")
    out = []
    for n, c in enumerate(contours, start=1):
        if not isinstance(c, Polyline):
            try:
                arr = np.asarray(c, dtype=float) if c is not None else np.empty((0, 2))
            except (TypeError, ValueError):
                raise ControllerError(f"contour image {n} is not an array of pixels: {c!r:.80}") from None
            if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 2:
                raise ControllerError(
                    f"contour image {n} is empty or malformed: need an (N ≥ 2, 2) polyline, got shape {arr.shape}")
            try:
                c = Polyline(arr)
            except ModelError as exc:
                raise ControllerError(f"contour image {n}: {exc}") from exc
        if c.dim != 2:
            raise ControllerError(f"contour image {n} must be 2-D (pixels), got D = {c.dim}")
        if not c.length > 0:
            raise ControllerError(f"contour image {n} has zero length")
        out.append(c)
    if out[0].closed != out[1].closed:
        raise ControllerError("the two contour images must be both closed or both open")
    return out[0], out[1]


def check_measurement(y) -> np.ndarray:
    """y as a finite (4,) float array [u1, v1, u2, v2] [px], or a :class:`ControllerError`."""
    try:
        y = np.asarray(y, dtype=float)
    except (TypeError, ValueError):
        raise ControllerError(f"tip measurement y must be 4 numbers [u1, v1, u2, v2], got {y!r:.80}") from None
    if y.shape != (4,):
        raise ControllerError(f"tip measurement y must have shape (4,), got {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ControllerError(f"tip measurement y must be finite, got {y}")
    return y
