"""Colour segmentation of the tool tip and the contour, to sub-pixel accuracy (OpenCV).

The controller sees nothing but what this module extracts from the two rendered images:

- :func:`segment_tip` (and the per-camera :class:`TipTracker`): the sub-pixel centre of the red
  tip sphere, from the moments of a soft colour mask when the whole disk is seen, or from a
  robust circle fit to the visible part of its outline when something hides part of it. It
  never invents a position: when too little of the outline is seen, ``center_px`` is ``None``.
- :func:`extract_contour`: the contour's image (the paper's G_i(C)) as ordered sub-pixel
  centreline polylines, one per connected piece, closed when the curve is closed.
- :func:`capture_contours` (t = 0, M(0) in the paper, one per camera; raises
  :class:`~stereo_servo.errors.VisionError` naming a camera that sees no contour) and
  :func:`merge_contours` (later refreshes add what was hidden, never remove anything).

Conventions: images are ``uint8`` RGB, shape (H, W, 3), row 0 at the top. Pixel coordinates
are (u, v) = (column, row) and the centre of pixel (0, 0) is (0, 0), as in
:mod:`stereo_servo.camera`. Colour ranges are OpenCV HSV (hue in [0, 180), S and V in
[0, 255]).

Algorithms, in short:

- Soft mask: a pixel's weight is its chroma (max − min of R, G, B) mapped linearly from
  ``chroma_weight[0]`` → 0 to ``chroma_weight[1]`` → 1, kept only where the hue is in range.
  On a grey background chroma is linear in the fraction of the pixel the object covers, so the
  weights are exact coverage for anti-aliased images and 0/1 for crisp ones.
- Tip: ROI around the last centre (or a strided coarse search of the whole frame), connected
  components, soft moments; 0.5-level crossings of the weights between neighbouring pixels are
  the outline points; a circle is fitted to the points on the convex hull and refined with
  iterative rejection of points inside it (occluders only ever remove parts of a disk, so
  occluded outline points lie inside the true circle). The moments are used when the blob is a
  whole disk, the fit when it is not (``partial``).
- Contour: the tube's centreline is tracked from a seed in both directions with 1-px steps,
  each step corrected across the tube by the centroid of the weight profile along the normal
  (coasting straight through crossings, where the profile mass jumps). Each tracked vertex is
  then refined by a moving least-squares fit (offset across = a + b·s + c·s²) to the weighted
  pixel centres within ±``contour_fit_half_window_px`` along the tube, using only pixels that
  belong to that stretch of the curve (pixels shared with another stretch at a crossing are
  left out, and vertices without support are filled by a cubic through their neighbours).
  Open ends are trimmed by the tube's half-width (the rendered cap extends that far past the
  curve's end) and the result is resampled at ``vertex_spacing_px``.

This module imports numpy, scipy and OpenCV; never MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .errors import VisionError

__all__ = [
    "HSVRange",
    "VisionConfig",
    "DEFAULT_VISION_CONFIG",
    "TipObservation",
    "TipTracker",
    "ContourPiece",
    "ContourObservation",
    "check_image",
    "colour_mask",
    "colour_weights",
    "segment_tip",
    "extract_contour",
    "capture_contours",
    "merge_contours",
]


# ----------------------------------------------------------------------------------------
# Configuration
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HSVRange:
    """An OpenCV HSV colour range (inclusive).

    Attributes:
        hue: (lo, hi) in [0, 180); ``lo > hi`` wraps through 0 (red: ``(170, 10)``).
        saturation: (lo, hi) in [0, 255].
        value: (lo, hi) in [0, 255].
    """

    hue: tuple[int, int]
    saturation: tuple[int, int] = (110, 255)
    value: tuple[int, int] = (90, 255)

    def __post_init__(self) -> None:
        for name, (lo, hi), top in (
            ("hue", self.hue, 179),
            ("saturation", self.saturation, 255),
            ("value", self.value, 255),
        ):
            if not (0 <= lo <= top and 0 <= hi <= top):
                raise VisionError(f"HSVRange.{name} = {(lo, hi)} must lie in [0, {top}]")
            if name != "hue" and lo > hi:
                raise VisionError(f"HSVRange.{name} = {(lo, hi)}: lo must be <= hi")

    def mask(self, hsv: np.ndarray) -> np.ndarray:
        """uint8 mask (0/255) of the pixels of an HSV image inside this range."""
        h0, h1 = self.hue
        s0, s1 = self.saturation
        v0, v1 = self.value
        if h0 <= h1:
            return cv2.inRange(hsv, (h0, s0, v0), (h1, s1, v1))
        a = cv2.inRange(hsv, (h0, s0, v0), (179, s1, v1))
        b = cv2.inRange(hsv, (0, s0, v0), (h1, s1, v1))
        return cv2.bitwise_or(a, b)

    def hue_gate(self, hue: np.ndarray) -> np.ndarray:
        """Boolean array: hue (OpenCV units) inside the hue range."""
        h0, h1 = self.hue
        if h0 <= h1:
            return (hue >= h0) & (hue <= h1)
        return (hue >= h0) | (hue <= h1)


@dataclass(frozen=True)
class VisionConfig:
    """Segmentation settings (immutable; change with ``dataclasses.replace``).

    Attributes:
        tip: colour range of the tip sphere (rendered RGB ≈ (1.0, 0.1, 0.1)).
        contour: colour range of the contour tube (rendered RGB ≈ (0.1, 0.9, 0.1)).
        chroma_weight: chroma (max − min of RGB, grey levels) mapped to soft weight 0 and 1.
        tip_min_area_px: smallest tip blob kept [px].
        tip_roi_half_px: half-size of the search window around the last tip centre [px].
        coarse_stride: pixel stride of the whole-frame search when the tip is not tracked.
        tip_fit_tol_px: outline points farther than this inside the fitted circle are
            treated as occluded [px].
        tip_min_arc_deg: a partly hidden tip is measured only if the visible outline spans at
            least this angle [deg].
        tip_min_outline_points: … and has at least this many outline points.
        contour_min_area_px: smaller contour-coloured blobs are ignored as noise [px].
        contour_min_piece_length_px: shorter centreline pieces are dropped [px].
        contour_fit_half_window_px: half-length along the tube of the refinement fit [px].
        vertex_spacing_px: spacing of the output polyline vertices [px].
    """

    tip: HSVRange = HSVRange(hue=(170, 10))
    contour: HSVRange = HSVRange(hue=(45, 75))
    chroma_weight: tuple[float, float] = (30.0, 150.0)
    tip_min_area_px: int = 4
    tip_roi_half_px: int = 16
    coarse_stride: int = 4
    tip_fit_tol_px: float = 0.7
    tip_min_arc_deg: float = 150.0
    tip_min_outline_points: int = 10
    contour_min_area_px: int = 20
    contour_min_piece_length_px: float = 6.0
    contour_fit_half_window_px: float = 12.0  # [px] long fits average out the crisp tube's pixel steps
    vertex_spacing_px: float = 1.0

    def __post_init__(self) -> None:
        c0, c1 = self.chroma_weight
        if not 0 <= c0 < c1 <= 255:
            raise VisionError(f"VisionConfig.chroma_weight = {self.chroma_weight}: need 0 <= lo < hi <= 255")
        if self.coarse_stride < 1 or self.tip_roi_half_px < 4:
            raise VisionError("VisionConfig: coarse_stride must be >= 1 and tip_roi_half_px >= 4")
        if self.vertex_spacing_px <= 0 or self.contour_fit_half_window_px < 1:
            raise VisionError("VisionConfig: vertex_spacing_px must be > 0, contour_fit_half_window_px >= 1")


DEFAULT_VISION_CONFIG = VisionConfig()


# ----------------------------------------------------------------------------------------
# Input validation and soft masks
# ----------------------------------------------------------------------------------------
def _where(camera: str | None) -> str:
    return f"camera '{camera}': " if camera else ""


def check_image(image: object, camera: str | None = None) -> np.ndarray:
    """Validate an RGB frame: ``uint8`` array of shape (H, W, 3), H, W ≥ 8.

    Returns it as a C-contiguous array; raises :class:`VisionError` otherwise.
    """
    if not isinstance(image, np.ndarray):
        raise VisionError(f"{_where(camera)}image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise VisionError(
            f"{_where(camera)}image dtype must be uint8 (RGB 0–255), got {image.dtype}"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        raise VisionError(
            f"{_where(camera)}image must have shape (H, W, 3) (RGB), got {tuple(image.shape)}"
        )
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise VisionError(f"{_where(camera)}image is too small: {tuple(image.shape)} (need H, W >= 8)")
    return np.ascontiguousarray(image)


def colour_mask(image: np.ndarray, colour: HSVRange) -> np.ndarray:
    """Boolean mask of the pixels of an RGB image inside an HSV range."""
    img = check_image(image)
    return colour.mask(cv2.cvtColor(img, cv2.COLOR_RGB2HSV)) > 0


def _weights_from_hsv(hsv: np.ndarray, colour: HSVRange, chroma_weight: tuple[float, float]) -> np.ndarray:
    s = hsv[..., 1].astype(np.float32)
    v = hsv[..., 2].astype(np.float32)
    c0, c1 = chroma_weight
    w = (s * v * (1.0 / 255.0) - c0) * (1.0 / (c1 - c0))
    np.clip(w, 0.0, 1.0, out=w)
    w[~colour.hue_gate(hsv[..., 0])] = 0.0
    return w


def colour_weights(image: np.ndarray, colour: HSVRange, config: VisionConfig = DEFAULT_VISION_CONFIG) -> np.ndarray:
    """Soft mask in [0, 1] (float32, shape (H, W)): chroma-based coverage of ``colour``."""
    img = check_image(image)
    return _weights_from_hsv(cv2.cvtColor(img, cv2.COLOR_RGB2HSV), colour, config.chroma_weight)


def _crossings(w: np.ndarray, level: float = 0.5) -> np.ndarray:
    """Sub-pixel points (u, v) where ``w`` crosses ``level`` between 4-neighbour pixels."""
    out = []
    a, b = w[:, :-1], w[:, 1:]
    da, db = a - level, b - level
    iy, ix = np.nonzero((da * db < 0) | ((da == 0) & (db != 0)))
    if iy.size:
        t = (level - a[iy, ix]) / (b[iy, ix] - a[iy, ix])
        out.append(np.column_stack([ix + t, iy.astype(float)]))
    a, b = w[:-1, :], w[1:, :]
    da, db = a - level, b - level
    iy, ix = np.nonzero((da * db < 0) | ((da == 0) & (db != 0)))
    if iy.size:
        t = (level - a[iy, ix]) / (b[iy, ix] - a[iy, ix])
        out.append(np.column_stack([ix.astype(float), iy + t]))
    if not out:
        return np.zeros((0, 2))
    return np.vstack(out)


# ----------------------------------------------------------------------------------------
# Tip
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TipObservation:
    """What one image says about the tip.

    Attributes:
        center_px: sub-pixel centre (u, v) of the tip's disk, or ``None`` when not measured.
        area_px: soft area of the visible tip pixels [px²] (0 when none).
        radius_px: radius of the fitted outline circle [px], ``None`` if not fitted.
        visible: a centre was measured (``center_px is not None``).
        partial: part of the disk is hidden (occluded or cut by the image border).
        found_pixels: tip-coloured pixels were found at all (they may be too few to measure).
        method: ``"moments"`` (whole disk), ``"circle_fit"`` (partial) or ``None``.
        touches_border: the blob touches the image border.
        n_components: number of tip-coloured blobs merged into this observation.
    """

    center_px: np.ndarray | None
    area_px: float = 0.0
    radius_px: float | None = None
    visible: bool = False
    partial: bool = False
    found_pixels: bool = False
    method: str | None = None
    touches_border: bool = False
    n_components: int = 0

    @staticmethod
    def not_found() -> "TipObservation":
        return TipObservation(center_px=None)


def _kasa(p: np.ndarray) -> tuple[np.ndarray, float]:
    m = p.mean(axis=0)
    q = p - m
    A = np.empty((len(q), 3))
    A[:, :2] = q
    A[:, 2] = 1.0
    b = -(q * q).sum(axis=1)
    try:
        sol = np.linalg.solve(A.T @ A, A.T @ b)
    except np.linalg.LinAlgError:
        return m, 0.0
    c = -0.5 * sol[:2]
    r2 = c @ c - sol[2]
    return c + m, float(np.sqrt(max(r2, 0.0)))


def _geometric_circle(p: np.ndarray, c: np.ndarray, r: float, iters: int = 3) -> tuple[np.ndarray, float]:
    for _ in range(iters):
        d = p - c
        rho = np.hypot(d[:, 0], d[:, 1])
        rho = np.where(rho < 1e-9, 1e-9, rho)
        J = np.empty((len(p), 3))
        J[:, 0] = -d[:, 0] / rho
        J[:, 1] = -d[:, 1] / rho
        J[:, 2] = -1.0
        res = rho - r
        try:
            step = np.linalg.solve(J.T @ J, -(J.T @ res))
        except np.linalg.LinAlgError:
            break
        c = c + step[:2]
        r = r + step[2]
        if np.abs(step).max() < 1e-4:
            break
    return c, float(r)


def _points_near_hull(p: np.ndarray, tol: float) -> np.ndarray:
    hull = cv2.convexHull(p.astype(np.float32)).reshape(-1, 2).astype(float)
    if len(hull) < 3:
        return np.ones(len(p), bool)
    a = hull
    b = np.roll(hull, -1, axis=0)
    ab = b - a
    L2 = np.maximum((ab**2).sum(axis=1), 1e-12)
    ap = p[:, None, :] - a[None, :, :]
    t = np.clip((ap * ab[None]).sum(axis=2) / L2[None], 0.0, 1.0)
    d = np.linalg.norm(ap - t[..., None] * ab[None], axis=2).min(axis=1)
    return d <= tol


def _geometric_centre(p: np.ndarray, c: np.ndarray, r: float, iters: int = 5) -> np.ndarray:
    """Centre of a circle of known radius r through points p (Gauss–Newton)."""
    for _ in range(iters):
        d = p - c
        rho = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        J = -d / rho[:, None]
        try:
            step = np.linalg.solve(J.T @ J, -(J.T @ (rho - r)))
        except np.linalg.LinAlgError:
            break
        c = c + step
        if np.abs(step).max() < 1e-4:
            break
    return c


def _robust_circle(
    p: np.ndarray, tol: float, radius: float | None = None, refine: bool = True
) -> tuple[np.ndarray, float, np.ndarray] | None:
    """Circle fitted to the outline points on the true disk boundary; occluded points lie
    inside it. With ``radius`` given, only the centre is fitted. Returns (centre, radius,
    inlier mask) or None."""
    if len(p) < 5:
        return None
    sel = _points_near_hull(p, 0.6)
    if sel.sum() < 5:
        sel = np.ones(len(p), bool)
    c, r = _kasa(p[sel])
    for _ in range(10):
        res = np.hypot(*(p - c).T) - r
        new = (res > -tol) & (res < 2.0 * tol)
        if new.sum() < 5:
            break
        if np.array_equal(new, sel):
            break
        sel = new
        c, r = _kasa(p[sel])
    if refine:
        c, r = _geometric_circle(p[sel], c, r)
    if radius is not None:
        r = float(radius)
        for _ in range(3):
            c = _geometric_centre(p[sel], c, r)
            res = np.hypot(*(p - c).T) - r
            new = (res > -tol) & (res < 2.0 * tol)
            if new.sum() < 3 or np.array_equal(new, sel):
                break
            sel = new
    res = np.hypot(*(p - c).T) - r
    sel = (res > -tol) & (res < 2.0 * tol)
    return c, r, sel


def _arc_span_deg(p: np.ndarray, c: np.ndarray) -> float:
    ang = np.sort(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))
    if len(ang) < 2:
        return 0.0
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
    return float(np.degrees(2 * np.pi - gaps.max()))


_NEAR = object()  # sentinel: blob touches the ROI side, retry with a bigger/recentred ROI


def _tip_in_roi(img, cfg: VisionConfig, x0: int, y0: int, x1: int, y1: int, radius_hint: float | None = None):
    H, W = img.shape[:2]
    roi = img[y0:y1, x0:x1]
    hsv = cv2.cvtColor(roi, cv2.COLOR_RGB2HSV)
    mask = cfg.tip.mask(hsv)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    areas = stats[1:, cv2.CC_STAT_AREA]
    good = np.nonzero(areas >= cfg.tip_min_area_px)[0] + 1
    if good.size == 0:
        return None
    big = good[np.argmax(stats[good, cv2.CC_STAT_AREA])]
    r_est = np.sqrt(stats[big, cv2.CC_STAT_AREA] / np.pi)
    dist = np.hypot(*(cents[good] - cents[big]).T)
    comps = good[dist <= 2.5 * r_est + 3.0]
    # bounding box of the selected blobs (ROI coordinates)
    bx0 = stats[comps, cv2.CC_STAT_LEFT].min()
    by0 = stats[comps, cv2.CC_STAT_TOP].min()
    bx1 = (stats[comps, cv2.CC_STAT_LEFT] + stats[comps, cv2.CC_STAT_WIDTH]).max()
    by1 = (stats[comps, cv2.CC_STAT_TOP] + stats[comps, cv2.CC_STAT_HEIGHT]).max()
    rw, rh = x1 - x0, y1 - y0
    touches_roi = (bx0 <= 0 and x0 > 0) or (by0 <= 0 and y0 > 0) or (bx1 >= rw and x1 < W) or (by1 >= rh and y1 < H)
    if touches_roi:
        return (_NEAR, (x0 + (bx0 + bx1) / 2.0, y0 + (by0 + by1) / 2.0, max(bx1 - bx0, by1 - by0)))
    touches_border = (x0 + bx0 <= 0) or (y0 + by0 <= 0) or (x0 + bx1 >= W) or (y0 + by1 >= H)
    sel = (labels == comps[0]) if len(comps) == 1 else np.isin(labels, comps)
    sel = sel.astype(np.uint8)
    region = cv2.dilate(sel, np.ones((3, 3), np.uint8)) > 0
    w = _weights_from_hsv(hsv, cfg.tip, cfg.chroma_weight)
    w[~region] = 0.0
    m = cv2.moments(w)
    area = float(m["m00"])
    if area <= 0:
        return None
    c_mom = np.array([m["m10"] / area + x0, m["m01"] / area + y0])
    pts = _crossings(w)
    # an algebraic fit decides whether the disk is whole; a partial one is then fitted properly
    fit = _robust_circle(pts, cfg.tip_fit_tol_px, refine=False) if len(pts) else None
    whole = fit is not None and _is_whole(fit, comps, touches_border, area, c_mom, x0, y0)
    if fit is not None and not whole:
        fit = _robust_circle(pts, cfg.tip_fit_tol_px, radius=radius_hint)
        whole = fit is not None and _is_whole(fit, comps, touches_border, area, c_mom, x0, y0)
    base = dict(area_px=area, found_pixels=True, touches_border=bool(touches_border), n_components=int(len(comps)))
    if fit is None:
        return TipObservation(center_px=None, partial=True, **base)
    c_fit, r_fit, inl = fit
    c_fit = c_fit + (x0, y0)
    if whole:
        return TipObservation(center_px=c_mom, radius_px=r_fit, visible=True, partial=False, method="moments", **base)
    span = _arc_span_deg(pts[inl] + (x0, y0), c_fit)
    ok = inl.sum() >= cfg.tip_min_outline_points and span >= cfg.tip_min_arc_deg and r_fit >= 1.0
    if not ok:
        return TipObservation(center_px=None, radius_px=r_fit, partial=True, **base)
    return TipObservation(center_px=c_fit, radius_px=r_fit, visible=True, partial=True, method="circle_fit", **base)


def _is_whole(fit, comps, touches_border, area, c_mom, x0, y0) -> bool:
    """The blob is a whole disk: one blob, off the border, no outline point inside the fitted
    circle, the area of the circle, and moments agreeing with the fit."""
    c_fit, r_fit, inl = fit
    return bool(
        len(comps) == 1
        and not touches_border
        and float(np.mean(~inl)) <= 0.04
        and area >= 0.9 * np.pi * r_fit**2
        and np.linalg.norm(c_fit + (x0, y0) - c_mom) <= 0.3
    )


def _tip_near(img, cfg: VisionConfig, centre, half: int, radius_hint: float | None = None):
    H, W = img.shape[:2]
    cx, cy = float(centre[0]), float(centre[1])
    for _ in range(4):
        x0 = max(int(round(cx)) - half, 0)
        y0 = max(int(round(cy)) - half, 0)
        x1 = min(int(round(cx)) + half + 1, W)
        y1 = min(int(round(cy)) + half + 1, H)
        if x1 <= x0 or y1 <= y0:
            return None
        res = _tip_in_roi(img, cfg, x0, y0, x1, y1, radius_hint)
        if isinstance(res, tuple) and res[0] is _NEAR:
            cx, cy, size = res[1]
            half = int(max(2 * half, size + 8))
            continue
        return res
    return None


def _coarse_tip_search(img, cfg: VisionConfig):
    s = cfg.coarse_stride
    small = np.ascontiguousarray(img[::s, ::s]) if s > 1 else img
    mask = cfg.tip.mask(cv2.cvtColor(small, cv2.COLOR_RGB2HSV))
    if s > 1 and not mask.any():
        # nothing on the coarse grid: a small or sliver-like tip may fall between samples
        mask = cfg.tip.mask(cv2.cvtColor(img, cv2.COLOR_RGB2HSV))
        s = 1
    if not mask.any():
        return None
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    size = max(stats[k, cv2.CC_STAT_WIDTH], stats[k, cv2.CC_STAT_HEIGHT]) * s
    return cents[k] * s, int(size)


def segment_tip(
    image: np.ndarray,
    config: VisionConfig = DEFAULT_VISION_CONFIG,
    *,
    search_center: Sequence[float] | np.ndarray | None = None,
    radius_hint: float | None = None,
    camera: str | None = None,
) -> TipObservation:
    """Find the tip sphere in one RGB frame.

    Args:
        image: uint8 RGB, shape (H, W, 3).
        config: colour ranges and settings.
        search_center: last known centre (u, v) [px]; the search starts in a window around it
            and falls back to the whole frame.
        radius_hint: the tip's radius in this image [px] when known (e.g. from the last
            whole view); a partly hidden tip's outline is then fitted with this radius.
        camera: camera name, used in error messages.

    Returns:
        A :class:`TipObservation`; ``center_px`` is ``None`` when the tip is not seen or too
        little of it is seen to measure its centre.
    """
    img = check_image(image, camera)
    if search_center is not None:
        res = _tip_near(img, config, search_center, config.tip_roi_half_px, radius_hint)
        if isinstance(res, TipObservation):
            return res
    found = _coarse_tip_search(img, config)
    if found is None:
        return TipObservation.not_found()
    centre, size = found
    res = _tip_near(img, config, centre, max(config.tip_roi_half_px, size // 2 + 8), radius_hint)
    return res if isinstance(res, TipObservation) else TipObservation.not_found()


class TipTracker:
    """Per-camera tip segmentation that searches around the last measured centre and fits a
    partly hidden tip with the radius of its last whole view."""

    def __init__(self, config: VisionConfig = DEFAULT_VISION_CONFIG, *, camera: str | None = None) -> None:
        self.config = config
        self.camera = camera
        self.last_center_px: np.ndarray | None = None
        self.last_radius_px: float | None = None

    def reset(self) -> None:
        self.last_center_px = None
        self.last_radius_px = None

    def update(self, image: np.ndarray) -> TipObservation:
        obs = segment_tip(
            image,
            self.config,
            search_center=self.last_center_px,
            radius_hint=self.last_radius_px,
            camera=self.camera,
        )
        if obs.center_px is not None:
            self.last_center_px = obs.center_px
        if obs.visible and not obs.partial:
            self.last_radius_px = float(np.sqrt(obs.area_px / np.pi))
        return obs


# ----------------------------------------------------------------------------------------
# Contour
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ContourPiece:
    """One ordered centreline polyline of the contour's image.

    Attributes:
        vertices: (N, 2) pixel coordinates (u, v), in order along the curve.
        closed: the last vertex connects back to the first.
    """

    vertices: np.ndarray
    closed: bool

    @property
    def length(self) -> float:
        v = self.vertices
        seg = np.linalg.norm(np.diff(v, axis=0), axis=1).sum()
        if self.closed and len(v) > 1:
            seg += np.linalg.norm(v[0] - v[-1])
        return float(seg)

    def polyline(self):
        """This piece as a :class:`stereo_servo.polyline.Polyline`."""
        from .polyline import Polyline  # imported lazily: the module is optional here

        return Polyline(self.vertices, closed=self.closed)


@dataclass(frozen=True)
class ContourObservation:
    """The contour as seen in one image (the paper's G_i(C)).

    Attributes:
        pieces: ordered centreline pieces (see :class:`ContourPiece`).
        width_px: apparent width of the tube [px] (median over the pieces).
        mask_area_px: number of contour-coloured pixels used.
        touches_border: the contour's pixels reach the image border (it may continue outside).
        camera: the camera's name, if given.
    """

    pieces: tuple[ContourPiece, ...]
    width_px: float = 0.0
    mask_area_px: int = 0
    touches_border: bool = False
    camera: str | None = None

    @property
    def found(self) -> bool:
        return len(self.pieces) > 0

    @property
    def length(self) -> float:
        """Total length of all pieces [px]."""
        return float(sum(p.length for p in self.pieces))

    @property
    def polylines(self) -> tuple:
        """The pieces as :class:`stereo_servo.polyline.Polyline` objects."""
        return tuple(p.polyline() for p in self.pieces)


_PAD = 8


def _bilinear(wp: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a zero-padded weight image (coordinates of the unpadded one)."""
    x = x + _PAD
    y = y + _PAD
    Hp, Wp = wp.shape
    x = np.clip(x, 0.0, Wp - 1.001)
    y = np.clip(y, 0.0, Hp - 1.001)
    x0 = np.floor(x).astype(np.intp)
    y0 = np.floor(y).astype(np.intp)
    fx = x - x0
    fy = y - y0
    return (
        wp[y0, x0] * (1 - fx) * (1 - fy)
        + wp[y0, x0 + 1] * fx * (1 - fy)
        + wp[y0 + 1, x0] * (1 - fx) * fy
        + wp[y0 + 1, x0 + 1] * fx * fy
    )


_BEND_ANGLES = tuple(a * sgn for a in (0.15, 0.3, 0.45, 0.6, 0.8) for sgn in (1.0, -1.0))


class _Tracker:
    """Follows the tube's centreline through the soft mask, one ~1 px step at a time."""

    def __init__(self, w: np.ndarray, half_width: float) -> None:
        self.wp = np.pad(w, _PAD)
        self.half_width = half_width
        self.half_n = 2.0 * half_width + 3.0  # wide enough to see a neighbouring branch
        self.offs = np.arange(-self.half_n, self.half_n + 1e-9, 0.25)
        self.toffs = np.array([-0.5, 0.0, 0.5])

    def samples(self, p: np.ndarray, t: np.ndarray) -> np.ndarray:
        n = np.array([-t[1], t[0]])
        pts = p[None, None, :] + self.toffs[:, None, None] * t + self.offs[None, :, None] * n
        return _bilinear(self.wp, pts[..., 0], pts[..., 1]).mean(axis=0)

    def profile(self, p: np.ndarray, t: np.ndarray) -> tuple[float, float, float]:
        """(offset of the bump nearest to p along the normal, its mass, its width) [px]."""
        vals = self.samples(p, t)
        on = vals > 0.25
        if not on.any():
            return 0.0, 0.0, 0.0
        idx = np.nonzero(on)[0]
        runs = np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1)
        best = min(runs, key=lambda r: min(abs(self.offs[r[0]]), abs(self.offs[r[-1]]))
                   if self.offs[r[0]] * self.offs[r[-1]] > 0 else 0.0)
        lo = max(best[0] - 2, 0)
        hi = min(best[-1] + 3, len(vals))
        v = vals[lo:hi]
        o = self.offs[lo:hi]
        mass = float(v.sum() * 0.25)
        if mass <= 1e-9:
            return 0.0, 0.0, 0.0
        c = float((v * o).sum() * 0.25 / mass)
        if abs(c) > self.half_width + 1.5:
            return 0.0, 0.0, 0.0
        return c, mass, float(len(best) * 0.25)

    def track(self, p0, t0, ref_mass, max_steps, closure_start=None, consumed=None, cdir=None):
        """Follow the tube from p0 along t0. Returns (points, closed)."""
        pts = [np.asarray(p0, float)]
        t = np.asarray(t0, float)
        p = pts[0]
        omega = 0.0  # turning per step [rad]
        coasting = 0
        run_on_consumed = 0
        last_good = 1
        H, W = consumed.shape if consumed is not None else (0, 0)
        for i in range(max_steps):
            if coasting:
                cs, sn = np.cos(omega), np.sin(omega)
                t = np.array([cs * t[0] - sn * t[1], sn * t[0] + cs * t[1]])
            q = p + t
            delta, mass, width = self.profile(q, t)
            if not coasting and mass >= 1.45 * ref_mass:
                # too wide: a sharp bend seen obliquely, or a crossing. A bend has a direction
                # near the current one across which the tube is one tube wide again.
                for ang in _BEND_ANGLES:
                    cs, sn = np.cos(ang), np.sin(ang)
                    t2 = np.array([cs * t[0] - sn * t[1], sn * t[0] + cs * t[1]])
                    q2 = p + t2
                    d2, m2, _ = self.profile(q2, t2)
                    if 0.6 * ref_mass <= m2 < 1.3 * ref_mass:
                        t, q, delta, mass = t2, q2, d2, m2
                        break
            if mass < 0.5 * ref_mass:
                if coasting and coasting < 40:  # inside a crossing the bump can look odd
                    coasting += 1
                    pts.append(q)
                    p = q
                    continue
                del pts[last_good:]
                break
            if mass < 1.45 * ref_mass:
                # one tube: centre across it
                q = q + delta * np.array([-t[1], t[0]])
                coasting = 0
                last_good = len(pts) + 1
            else:
                # two tubes merged (a crossing): coast on the predicted arc
                coasting += 1
                if coasting > 60:
                    del pts[last_good:]
                    break
            pts.append(q)
            if not coasting:
                d = pts[-1] - pts[-3] if len(pts) >= 3 else q - p
                nd = np.linalg.norm(d)
                if nd > 1e-9:
                    t_new = d / nd
                    turn = np.arctan2(t[0] * t_new[1] - t[1] * t_new[0], t @ t_new)
                    omega = 0.8 * omega + 0.2 * turn
                    t = t_new
            p = q
            if closure_start is not None and i > 10:
                s0, st0 = closure_start
                if np.linalg.norm(q - s0) < 1.0 and t @ st0 > 0.5:
                    pts.pop()
                    return np.array(pts), True
            if consumed is not None:
                ix, iy = int(round(q[0])), int(round(q[1]))
                if 0 <= ix < W and 0 <= iy < H and consumed[iy, ix] and abs(cdir[iy, ix] @ t) > 0.95:
                    run_on_consumed += 1
                    if run_on_consumed >= 6:
                        del pts[-6:]
                        break
                else:
                    run_on_consumed = 0
        # drop a trailing coast that found nothing
        return np.array(pts), False


def _resample(v: np.ndarray, closed: bool, spacing: float) -> np.ndarray:
    if len(v) < 2:
        return v.copy()
    pts = np.vstack([v, v[:1]]) if closed else v
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    L = s[-1]
    if L <= 0:
        return v[:1].copy()
    if closed:
        n = max(int(round(L / spacing)), 3)
        snew = np.linspace(0.0, L, n, endpoint=False)
    else:
        n = max(int(np.ceil(L / spacing)) + 1, 2)
        snew = np.linspace(0.0, L, n)
    return np.column_stack([np.interp(snew, s, pts[:, 0]), np.interp(snew, s, pts[:, 1])])


def _tangents(v: np.ndarray, closed: bool, k: int = 3) -> np.ndarray:
    n = len(v)
    if n < 2:
        return np.tile([1.0, 0.0], (n, 1))
    idx = np.arange(n)
    if closed:
        a = v[(idx + k) % n] - v[(idx - k) % n]
    else:
        a = v[np.minimum(idx + k, n - 1)] - v[np.maximum(idx - k, 0)]
    nrm = np.linalg.norm(a, axis=1, keepdims=True)
    return a / np.maximum(nrm, 1e-12)


def _trim(v: np.ndarray, amount: float) -> np.ndarray:
    """Remove ``amount`` px of arc length from both ends of an open polyline."""
    if amount <= 0 or len(v) < 2:
        return v
    seg = np.linalg.norm(np.diff(v, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    L = s[-1]
    if L <= 2 * amount:
        return v[:0]
    keep = (s > amount) & (s < L - amount)
    a = np.array([np.interp(amount, s, v[:, 0]), np.interp(amount, s, v[:, 1])])
    b = np.array([np.interp(L - amount, s, v[:, 0]), np.interp(L - amount, s, v[:, 1])])
    return np.vstack([a, v[keep], b])


def _away_from(v: np.ndarray, closed: bool, clearance: np.ndarray | None, min_px: float):
    """Split a polyline into the runs of vertices at least ``min_px`` from an occluder
    (``clearance``: distance-to-occluder image); yields (vertices, closed)."""
    if clearance is None:
        yield v, closed
        return
    H, W = clearance.shape
    iu = np.clip(np.round(v).astype(int), 0, [W - 1, H - 1])
    ok = clearance[iu[:, 1], iu[:, 0]] >= min_px
    if ok.all():
        yield v, closed
        return
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    if closed and len(runs) > 1 and runs[0][0] == 0 and runs[-1][-1] == len(v) - 1:
        runs = [np.concatenate([runs[-1], runs[0]])] + runs[1:-1]  # joined across the seam
    for run in runs:
        if len(run) >= 2:
            yield v[run], False


def _fill_gaps(v: np.ndarray, ok: np.ndarray, closed: bool) -> np.ndarray:
    """Replace unrefined vertices by a cubic through the refined ones around them."""
    n = len(v)
    if ok.all() or ok.sum() < 4:
        return v
    out = v.copy()
    idx = np.arange(n)
    bad = np.nonzero(~ok)[0]
    # runs of consecutive bad indices
    runs = np.split(bad, np.nonzero(np.diff(bad) > 1)[0] + 1)
    for run in runs:
        a, b = run[0], run[-1]
        if len(run) > 24 or (not closed and (a == 0 or b == n - 1)):
            continue  # too long to bridge, or at an open end: keep the tracked positions
        lo, hi = a - 10, b + 10
        ks = np.arange(lo, hi + 1)
        if closed:
            kk = ks % n
        else:
            kk = ks[(ks >= 0) & (ks < n)]
            ks = kk
        use = ok[kk]
        if use.sum() < 4:
            continue
        for d in range(2):
            coef = np.polyfit(ks[use].astype(float), v[kk[use], d], 3 if use.sum() >= 6 else 1)
            out[run, d] = np.polyval(coef, run.astype(float) if not closed else np.arange(a, b + 1, dtype=float))
    del idx
    return out


def _refine(paths, w: np.ndarray, width: float, cfg: VisionConfig):
    """Moving least-squares centreline refinement of tracked paths (see module docstring)."""
    ys, xs = np.nonzero(w > 0)
    if xs.size == 0 or not paths:
        return paths
    pix = np.column_stack([xs, ys]).astype(float)
    pw = w[ys, xs].astype(float)
    verts = np.vstack([p for p, _ in paths])
    pid = np.concatenate([np.full(len(p), i) for i, (p, _) in enumerate(paths)])
    kidx = np.concatenate([np.arange(len(p)) for p, _ in paths])
    tans = np.vstack([_tangents(p, c) for p, c in paths])
    tree = cKDTree(verts)
    K = int(min(16, len(verts)))
    d, j = tree.query(pix, k=K)
    if K == 1:
        d, j = d[:, None], j[:, None]
    j0 = j[:, 0]
    band = width / 2.0 + 1.5
    near = d[:, 0] <= band
    # shared pixels: also within the tube of another stretch of the curve
    plen = np.array([len(p) for p, _ in paths])
    closed = np.array([c for _, c in paths])
    dk = np.abs(kidx[j] - kidx[j0][:, None])
    L = plen[pid[j0]][:, None]
    dk = np.where(closed[pid[j0]][:, None], np.minimum(dk, L - dk), dk)
    other = (pid[j] != pid[j0][:, None]) | (dk > (width + 4.0))
    shared = (other & (d <= width / 2.0 + 0.5)).any(axis=1)
    # pixels beyond an open end (their nearest vertex is the end and they lie past it)
    srel = ((pix - verts[j0]) * tans[j0]).sum(axis=1)
    beyond = np.abs(srel) > 0.75
    use = near & ~shared & ~beyond
    pix, pw, g0 = pix[use], pw[use], j0[use]
    order = np.argsort(g0, kind="stable")
    pix, pw, g0 = pix[order], pw[order], g0[order]
    starts = np.searchsorted(g0, np.arange(len(verts) + 1))
    ht = cfg.contour_fit_half_window_px
    m = int(np.ceil(ht)) + 1
    out = []
    offset = 0
    for (p, c) in paths:
        n = len(p)
        newp = p.copy()
        ok = np.zeros(n, bool)
        T = tans[offset : offset + n]
        for k in range(n):
            if c:
                ks = np.arange(k - m, k + m + 1) % n
                if n <= 2 * m + 1:
                    ks = np.arange(n)
                sl = [np.arange(starts[offset + q], starts[offset + q + 1]) for q in ks]
                ii = np.concatenate(sl) if sl else np.zeros(0, int)
            else:
                a = offset + max(k - m, 0)
                b = offset + min(k + m, n - 1)
                ii = np.arange(starts[a], starts[b + 1])
            if ii.size < 4:
                continue
            X = pix[ii] - p[k]
            t = T[k]
            nn = np.array([-t[1], t[0]])
            s = X @ t
            o = X @ nn
            keep = np.abs(s) <= ht + 0.5
            s, o, ww = s[keep], o[keep], pw[ii][keep]
            if ww.sum() < 0.5 * width * ht:
                continue
            kern = ww * (1.0 - np.clip(np.abs(s) / (ht + 1.0), 0, 1) ** 3) ** 3
            two_sided = (s.min() < -0.4 * ht) and (s.max() > 0.4 * ht)
            A = np.column_stack([np.ones_like(s), s, s * s] if two_sided else [np.ones_like(s), s])
            sw = np.sqrt(kern)
            sol, *_ = np.linalg.lstsq(A * sw[:, None], o * sw, rcond=None)
            if not abs(sol[0]) <= band:  # ill-conditioned (or NaN): leave it to the gap fill
                continue
            newp[k] = p[k] + sol[0] * nn
            ok[k] = True
        newp = _fill_gaps(newp, ok, c)
        out.append((newp, c))
        offset += n
    return out


def _seed_direction(w: np.ndarray, p: np.ndarray) -> np.ndarray:
    H, W = w.shape
    x, y = int(round(p[0])), int(round(p[1]))
    x0, x1, y0, y1 = max(x - 4, 0), min(x + 5, W), max(y - 4, 0), min(y + 5, H)
    sub = w[y0:y1, x0:x1]
    yy, xx = np.mgrid[y0:y1, x0:x1]
    m = sub.sum()
    if m <= 0:
        return np.array([1.0, 0.0])
    mx, my = (sub * xx).sum() / m, (sub * yy).sum() / m
    cxx = (sub * (xx - mx) ** 2).sum() / m
    cyy = (sub * (yy - my) ** 2).sum() / m
    cxy = (sub * (xx - mx) * (yy - my)).sum() / m
    evals, evecs = np.linalg.eigh(np.array([[cxx, cxy], [cxy, cyy]]))
    return evecs[:, 1]


def _stamp(consumed, cdir, pts, radius):
    H, W = consumed.shape
    t = _tangents(pts, False, 2)
    r = int(np.ceil(radius))
    for (x, y), tt in zip(pts, t):
        ix, iy = int(round(x)), int(round(y))
        xa, xb, ya, yb = max(ix - r, 0), min(ix + r + 1, W), max(iy - r, 0), min(iy + r + 1, H)
        if xa >= xb or ya >= yb:
            continue
        consumed[ya:yb, xa:xb] = True
        cdir[ya:yb, xa:xb] = tt


def extract_contour(
    image: np.ndarray,
    config: VisionConfig = DEFAULT_VISION_CONFIG,
    closed_hint: bool | None = None,
    *,
    camera: str | None = None,
) -> ContourObservation:
    """Ordered sub-pixel centreline polylines of the contour tube in one RGB frame.

    Args:
        image: uint8 RGB, shape (H, W, 3).
        config: colour ranges and settings.
        closed_hint: ``True`` if the 3-D contour is closed (a piece whose two ends nearly
            meet is then closed), ``False`` if it is open (no piece is closed), ``None`` to
            decide from the image alone.
        camera: camera name, stored in the result and used in error messages.

    Returns:
        A :class:`ContourObservation` (with no pieces if no contour is seen).
    """
    img = check_image(image, camera)
    H, W = img.shape[:2]
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
    mask = config.contour.mask(hsv)
    tip_mask = config.tip.mask(hsv)
    # Distance from the tip sphere's pixels: next to it the tube's pixels mix with the sphere's
    # (and its edge hides the tube's), so the centreline there is not measured.
    tip_clear = cv2.distanceTransform((tip_mask == 0).astype(np.uint8), cv2.DIST_L2, 3) if tip_mask.any() else None
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    keep_ids = np.nonzero(stats[1:, cv2.CC_STAT_AREA] >= config.contour_min_area_px)[0] + 1
    if keep_ids.size == 0:
        return ContourObservation(pieces=(), camera=camera)
    keep = np.isin(labels, keep_ids)
    area = int(keep.sum())
    touches = bool(keep[0].any() or keep[-1].any() or keep[:, 0].any() or keep[:, -1].any())
    w = _weights_from_hsv(hsv, config.contour, config.chroma_weight)
    w[~(cv2.dilate(keep.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)] = 0.0
    dist = cv2.distanceTransform(keep.astype(np.uint8), cv2.DIST_L2, 3)

    # Tube half-width: the median distance-transform value on the ridge (local maxima);
    # seeds are taken on the ridge where it is typical (not at crossings, where it is wider).
    ridge = keep & (dist >= cv2.dilate(dist, np.ones((3, 3), np.uint8))) & (dist > 0)
    half_guess = max(float(np.median(dist[ridge])) if ridge.any() else 1.0, 1.0)
    seed_ok = ridge & (np.abs(dist - half_guess) <= 0.5)
    tracker = _Tracker(w, half_width=half_guess + 0.5)
    consumed = np.zeros((H, W), bool)
    cdir = np.zeros((H, W, 2), float)
    remaining = keep.copy()
    paths = []
    masses = []
    max_steps = 4 * (H + W) * 4
    for _ in range(200):
        cand = remaining & ~consumed
        if cand.sum() < config.contour_min_area_px:
            break
        seeds = cand & seed_ok
        if not seeds.any():
            seeds = cand
        dd = np.where(seeds, dist, 0)
        iy, ix = np.unravel_index(np.argmax(dd), dd.shape)
        if dd[iy, ix] <= 0:
            break
        p0 = np.array([ix, iy], float)
        t0 = _seed_direction(w, p0)
        delta, ref, _ = tracker.profile(p0, t0)
        if ref <= 0.5:
            remaining[iy, ix] = False
            continue
        p0 = p0 + delta * np.array([-t0[1], t0[0]])
        delta, ref, _ = tracker.profile(p0, t0)
        fwd, closed = tracker.track(p0, t0, ref, max_steps, closure_start=(p0, t0), consumed=consumed, cdir=cdir)
        if closed:
            pts = fwd
        else:
            bwd, _ = tracker.track(p0, -t0, ref, max_steps, consumed=consumed, cdir=cdir)
            pts = np.vstack([bwd[::-1], fwd[1:]])
        # mark the traced tube as consumed (also the seed itself, so it cannot repeat)
        _stamp(consumed, cdir, pts, half_guess + 1.5)
        consumed[iy, ix] = True
        masses.append(ref)
        if len(pts) >= 3:
            paths.append((pts, closed))
    if not paths:
        return ContourObservation(pieces=(), mask_area_px=area, touches_border=touches, camera=camera)
    width = float(np.median(masses))
    # resample to ~1 px, refine, trim open ends, resample to the output spacing
    paths = [(_resample(p, c, 1.0), c) for p, c in paths]
    paths = _refine(paths, w, width, config)
    pieces = []
    for p, c in paths:
        if closed_hint is False and c:
            c = False
            p = np.vstack([p, p[:1]])
        if closed_hint and not c and len(p) > 10:
            gap = np.linalg.norm(p[0] - p[-1])
            if gap < max(2.0 * width, 4.0):
                c = True
        if not c:
            p = _trim(p, width / 2.0)
        if len(p) < 2:
            continue
        v = _resample(p, c, config.vertex_spacing_px)
        for run, run_closed in _away_from(v, c, tip_clear, 3.0 * width):
            piece = ContourPiece(vertices=run, closed=run_closed)
            if piece.length >= config.contour_min_piece_length_px:
                pieces.append(piece)
    pieces.sort(key=lambda pc: -pc.length)
    return ContourObservation(
        pieces=tuple(pieces), width_px=width, mask_area_px=area, touches_border=touches, camera=camera
    )


def capture_contours(
    images: Mapping[str, np.ndarray],
    config: VisionConfig = DEFAULT_VISION_CONFIG,
    closed_hint: bool | None = None,
) -> dict[str, ContourObservation]:
    """The t = 0 contour capture (M(0)): one :class:`ContourObservation` per camera.

    Args:
        images: camera name → its first RGB frame (taken before the tip reaches the contour).

    Raises:
        VisionError: a camera sees no contour (the message names the camera).
    """
    out = {}
    for name, image in images.items():
        obs = extract_contour(image, config, closed_hint, camera=name)
        if not obs.found:
            c = config.contour
            raise VisionError(
                f"camera '{name}': no contour found in the first frame (t = 0): no blob of at least "
                f"{config.contour_min_area_px} px in the contour colour range (HSV hue {c.hue}, "
                f"saturation {c.saturation}, value {c.value}); is the contour in this camera's view?"
            )
        out[name] = obs
    return out


def merge_contours(
    base: ContourObservation,
    new: ContourObservation,
    *,
    tol_px: float = 1.5,
    min_length_px: float = 8.0,
) -> ContourObservation:
    """Union of a stored contour and a later observation: never shrinks ``base``.

    Every piece of ``base`` is kept unchanged; the stretches of ``new``'s pieces farther than
    ``tol_px`` from ``base`` (parts that were hidden before) and at least ``min_length_px``
    long are added as new open pieces.
    """
    if not new.found:
        return base
    if not base.found:
        return new
    dense = np.vstack([_resample(p.vertices, p.closed, 0.5) for p in base.pieces])
    tree = cKDTree(dense)
    added = []
    for piece in new.pieces:
        v = piece.vertices
        d, _ = tree.query(v)
        far = d > tol_px
        if not far.any():
            continue
        if far.all() and piece.closed:
            added.append(piece)
            continue
        idx = np.nonzero(far)[0]
        runs = np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1)
        for run in runs:
            seg = ContourPiece(vertices=v[run], closed=False)
            if len(run) >= 2 and seg.length >= min_length_px:
                added.append(seg)
    if not added:
        return base
    return ContourObservation(
        pieces=base.pieces + tuple(added),
        width_px=base.width_px,
        mask_area_px=max(base.mask_area_px, new.mask_area_px),
        touches_border=base.touches_border or new.touches_border,
        camera=base.camera,
    )
