"""Lens distortion on the true cameras: OpenCV's model, applied to MuJoCo's pinhole renders.

A camera's ``distortion = [k1, k2, p1, p2, k3]`` (``rig.camera[i].distortion``) maps the
normalised pinhole coordinates (x, y) = (X/Z, Y/Z) to distorted ones (OpenCV's model)::

    r² = x² + y²,  f = 1 + k1 r² + k2 r⁴ + k3 r⁶
    x_d = x f + 2 p1 x y + p2 (r² + 2 x²),   y_d = y f + p1 (r² + 2 y²) + 2 p2 x y

and the pixel is (fx x_d + cx, fy y_d + cy). MuJoCo renders pinhole cameras only, so a
distorted image is made from a pinhole render of its *source region* (the pinhole pixels that
the distorted pixels look at) remapped, bicubic, with maps computed once per camera (:class:`Lens`). A
window of the distorted image (the ROI readout) renders the bounding box of its own source
region, with the full frame's intrinsics, and is remapped with its part of the maps.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Lens", "distort_normalized", "distortion_jacobian", "undistort_normalized", "fold_reason"]

SOURCE_QUANTUM_PX = 32  # source windows' sizes are multiples of this [px]
_NEWTON_STEPS = 20  # Gauss-Newton steps of the inverse map (converges to < 1e-12 in 3-6 on sane lenses)


def distort_normalized(x: np.ndarray, y: np.ndarray, d) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's distortion of normalised pinhole coordinates (any shapes alike)."""
    k1, k2, p1, p2, k3 = d
    r2 = x * x + y * y
    f = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * f + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * f + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def _jacobian_entries(x, y, d):
    """(a, b, c) of ∂(x_d, y_d)/∂(x, y) = [[a, b], [b, c]] (any shapes alike)."""
    k1, k2, p1, p2, k3 = d
    r2 = x * x + y * y
    f = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    df = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r2 * r2  # ∂f/∂(r²)
    a = f + 2.0 * x * x * df + 2.0 * p1 * y + 6.0 * p2 * x
    b = 2.0 * x * y * df + 2.0 * p1 * x + 2.0 * p2 * y
    c = f + 2.0 * y * y * df + 6.0 * p1 * y + 2.0 * p2 * x
    return a, b, c


def distortion_jacobian(x: float, y: float, d) -> np.ndarray:
    """∂(x_d, y_d)/∂(x, y), 2×2, at one point."""
    a, b, c = _jacobian_entries(x, y, d)
    return np.array([[a, b], [b, c]])


def undistort_normalized(xd: np.ndarray, yd: np.ndarray, d) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`distort_normalized` by Gauss-Newton from (x_d, y_d) (arrays)."""
    xd = np.asarray(xd, float)
    yd = np.asarray(yd, float)
    x, y = xd.copy(), yd.copy()
    for _ in range(_NEWTON_STEPS):
        fx, fy = distort_normalized(x, y, d)
        ex, ey = fx - xd, fy - yd
        a, b, c = _jacobian_entries(x, y, d)
        det = a * c - b * b
        x = x - (c * ex - b * ey) / det
        y = y - (a * ey - b * ex) / det
        if max(float(np.max(np.abs(ex), initial=0.0)), float(np.max(np.abs(ey), initial=0.0))) < 1e-13:
            break
    return x, y


def fold_reason(d, K: np.ndarray, resolution: tuple[int, int]) -> str | None:
    """Why ``d`` folds the image (the distortion map is not one-to-one over the pinhole region
    that the frame sees), or None when it does not. Checks the radial map's slope out to the
    radius the frame's corners need, and the map's Jacobian determinant over that disk."""
    d = tuple(float(v) for v in d)
    W, H = resolution
    corners = np.array([[-0.5, -0.5], [W - 0.5, -0.5], [-0.5, H - 0.5], [W - 0.5, H - 0.5]])
    xn = (corners[:, 0] - K[0, 2]) / K[0, 0]
    yn = (corners[:, 1] - K[1, 2]) / K[1, 1]
    r_corner = float(np.max(np.hypot(xn, yn)))  # the distorted frame's corner radius
    k1, k2, _, _, k3 = d
    r = np.linspace(0.0, 4.0 * r_corner + 1e-9, 4001)
    r2 = r * r
    rd = r * (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)))
    slope = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2 + 7.0 * k3 * r2 ** 3
    reach = np.flatnonzero(rd >= r_corner)
    if len(reach) == 0 or np.any(slope[: reach[0] + 1] <= 0):
        bad = float(r[np.argmax(slope <= 0)]) if np.any(slope <= 0) else float(r[-1])
        return (f"the radial map r(1 + k1 r² + k2 r⁴ + k3 r⁶) stops growing at r = {bad:.3f} before it reaches "
                f"the frame's corners (r = {r_corner:.3f}): the image would fold")
    R = float(r[reach[0]]) * 1.05
    g = np.linspace(-R, R, 161)
    X, Y = np.meshgrid(g, g)
    inside = X * X + Y * Y <= R * R
    a, b, c = _jacobian_entries(X[inside], Y[inside], d)
    if np.any(a * c - b * b <= 0):
        return "the distortion map's Jacobian changes sign inside the frame (the tangential terms fold it)"
    return None


@dataclass
class Lens:
    """One camera's distortion as remap tables: for each pixel of the distorted image of
    ``resolution``, the pinhole pixel it looks at (``map_x``, ``map_y``, float32 H×W)."""

    distortion: tuple[float, float, float, float, float]
    K: np.ndarray
    resolution: tuple[int, int]

    def __post_init__(self) -> None:
        W, H = self.resolution
        u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        K = self.K
        x, y = undistort_normalized((u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], self.distortion)
        self.map_x = (x * K[0, 0] + K[0, 2]).astype(np.float32)
        self.map_y = (y * K[1, 1] + K[1, 2]).astype(np.float32)

    @classmethod
    def of(cls, camera, size: tuple[int, int] | None = None) -> "Lens | None":
        """The lens of a :class:`~stereo_servo.camera.CameraSpec` (None for a pinhole), for its
        image of ``size`` (width, height) [px] (default: its resolution; the intrinsics scaled
        with it)."""
        if not any(camera.distortion):
            return None
        W, H = camera.resolution
        w, h = (W, H) if size is None else (int(size[0]), int(size[1]))
        K = camera.K.copy()
        if (w, h) != (W, H):
            sx, sy = w / W, h / H
            K[0, 0] *= sx
            K[1, 1] *= sy
            K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
            K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return cls(tuple(float(v) for v in camera.distortion), K, (w, h))

    def source(self, window: tuple[int, int, int, int] | None = None, quantum: int = SOURCE_QUANTUM_PX
               ) -> tuple[int, int, int, int]:
        """The pinhole window (x0, y0, w, h) [px] whose pixels the distorted ``window`` (None:
        the whole frame) looks at, with a margin for bicubic interpolation, its size rounded up
        to a multiple of ``quantum`` (a renderer per size: few sizes, few GL contexts); it may
        reach beyond the frame."""
        mx, my = self._maps(window)
        x0 = int(np.floor(mx.min())) - 2  # bicubic reads 2 pixels either side
        y0 = int(np.floor(my.min())) - 2
        w = int(np.ceil(mx.max())) + 3 - x0
        h = int(np.ceil(my.max())) + 3 - y0
        q = max(1, int(quantum))
        W, H = -(-w // q) * q, -(-h // q) * q
        return x0 - (W - w) // 2, y0 - (H - h) // 2, W, H

    def remap(self, pinhole: np.ndarray, source: tuple[int, int, int, int],
              window: tuple[int, int, int, int] | None = None, *, labels: bool = False) -> np.ndarray:
        """The distorted ``window`` from ``pinhole``, the render of ``source`` (bicubic: the
        tip's centre through k1 = -0.2 lies a median 0.035 px from its analytic projection on
        the shipped scenes, against 0.059 px bilinear and 0.025 px for the pinhole itself);
        ``labels``: a segmentation image, remapped nearest."""
        mx, my = self._maps(window)
        # labels (a segmentation render: object ids) are looked up, never blended
        return cv2.remap(np.ascontiguousarray(pinhole), mx - np.float32(source[0]), my - np.float32(source[1]),
                         interpolation=cv2.INTER_NEAREST if labels else cv2.INTER_CUBIC,
                         borderMode=cv2.BORDER_REPLICATE)

    def _maps(self, window):
        if window is None:
            return self.map_x, self.map_y
        x0, y0, w, h = window
        return self.map_x[y0:y0 + h, x0:x0 + w], self.map_y[y0:y0 + h, x0:x0 + w]

