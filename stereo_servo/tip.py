"""Segmentation of the tool tip: the sub-pixel centre of the red tip sphere in one image (OpenCV).

- :func:`segment_tip` (and the per-camera :class:`TipTracker`): the centre of the tip's disk,
  from the moments of a soft colour mask when the whole disk is seen, or from a robust circle
  fit to the visible part of its outline when something hides part of it. It never invents a
  position: when too little of the outline is seen, ``center_px`` is ``None``.

Algorithm: ROI around the last centre (or a strided coarse search of the whole frame),
connected components, soft moments (the soft mask of :mod:`stereo_servo.vision_base`);
``edge_level`` crossings of the weights between neighbouring pixels are the outline points; a
circle is fitted to the points on the convex hull and refined with iterative rejection of points
inside it (occluders only ever remove parts of a disk, so occluded outline points lie inside the
true circle). The moments are used when the blob is a whole disk, the fit when it is not
(``partial``).

Conventions and settings: see :mod:`stereo_servo.vision_base` (:class:`VisionConfig`, the
``tip_*`` fields). This module imports numpy and OpenCV; never MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import cv2
import numpy as np

from .vision_base import DEFAULT_VISION_CONFIG, VisionConfig, _weights_from_hsv, check_frame, check_image

__all__ = ["TipObservation", "TipTracker", "segment_tip"]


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
        arc_deg: the angular span of the disk's outline the centre rests on [deg]: 360 for a
            whole disk, less for a circle fit to a partly hidden one (None: no centre).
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
    arc_deg: float | None = None

    @staticmethod
    def not_found() -> "TipObservation":
        return TipObservation(center_px=None)


# ----------------------------------------------------------------------------------------
# Outline points and circle fits
# ----------------------------------------------------------------------------------------
_STEP_TOL = 1e-4  # Gauss–Newton stops when no step component exceeds this [px]


def _crossings(w: np.ndarray, level: float = 0.5, x0: int = 0, y0: int = 0) -> np.ndarray:
    """Sub-pixel points (u, v) where ``w`` crosses ``level`` between 4-neighbour pixels;
    ``w`` may be the part [y0:, x0:] of a larger array (the points are then that array's:
    the same arithmetic, in the same row-major order)."""
    out = []
    dw = w - level  # the a - level, b - level of both neighbour pairs (the same subtraction)
    a, b = w[:, :-1], w[:, 1:]
    da, db = dw[:, :-1], dw[:, 1:]
    iy, ix = np.nonzero((da * db < 0) | ((da == 0) & (db != 0)))
    if iy.size:
        av = a[iy, ix]
        q = np.empty((iy.size, 2))  # np.column_stack
        q[:, 0] = (ix + x0) + (level - av) / (b[iy, ix] - av)
        q[:, 1] = iy + y0
        out.append(q)
    a, b = w[:-1, :], w[1:, :]
    da, db = dw[:-1, :], dw[1:, :]
    iy, ix = np.nonzero((da * db < 0) | ((da == 0) & (db != 0)))
    if iy.size:
        av = a[iy, ix]
        q = np.empty((iy.size, 2))
        q[:, 0] = ix + x0
        q[:, 1] = (iy + y0) + (level - av) / (b[iy, ix] - av)
        out.append(q)
    if not out:
        return np.zeros((0, 2))
    return np.vstack(out)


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
        if np.abs(step).max() < _STEP_TOL:
            break
    return c, float(r)


def _points_near_hull(p: np.ndarray, tol: float) -> np.ndarray:
    """Points within ``tol`` of the boundary of their convex hull (the distance to the nearest
    hull edge, per coordinate: the same arithmetic as the (n, m, 2) form, 3–4× faster)."""
    hull = cv2.convexHull(p.astype(np.float32)).reshape(-1, 2).astype(float)
    if len(hull) < 3:
        return np.ones(len(p), bool)
    b = np.concatenate([hull[1:], hull[:1]])  # np.roll(hull, -1, axis=0)
    abx, aby = b[:, 0] - hull[:, 0], b[:, 1] - hull[:, 1]
    L2 = np.maximum(abx * abx + aby * aby, 1e-12)
    apx = p[:, 0, None] - hull[None, :, 0]
    apy = p[:, 1, None] - hull[None, :, 1]
    t = np.clip((apx * abx + apy * aby) / L2, 0.0, 1.0)
    dx = apx - t * abx
    dy = apy - t * aby
    return np.sqrt((dx * dx + dy * dy).min(axis=1)) <= tol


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
        if np.abs(step).max() < _STEP_TOL:
            break
    return c


def _inliers(p: np.ndarray, c: np.ndarray, r: float, cfg: VisionConfig) -> np.ndarray:
    """Outline points on the circle: at most ``tip_fit_tol_px`` inside it, and less than
    ``tip_fit_outer_factor`` times that outside."""
    tol = cfg.tip_fit_tol_px
    res = np.hypot(*(p - c).T) - r
    return (res > -tol) & (res < cfg.tip_fit_outer_factor * tol)


def _robust_circle(
    p: np.ndarray, cfg: VisionConfig, radius: float | None = None, refine: bool = True
) -> tuple[np.ndarray, float, np.ndarray] | None:
    """Circle fitted to the outline points on the true disk boundary; occluded points lie
    inside it. With ``radius`` given, only the centre is fitted. Returns (centre, radius,
    inlier mask) or None."""
    n_min = cfg.tip_fit_min_points
    if len(p) < n_min:
        return None
    sel = _points_near_hull(p, cfg.tip_hull_tol_px)
    if sel.sum() < n_min:
        sel = np.ones(len(p), bool)
    c, r = _kasa(p[sel])
    for _ in range(cfg.tip_fit_max_rounds):
        new = _inliers(p, c, r, cfg)
        if new.sum() < n_min:
            break
        if np.array_equal(new, sel):
            break
        sel = new
        c, r = _kasa(p[sel])
    if refine:
        c, r = _geometric_circle(p[sel], c, r)
    if radius is not None:
        r = float(radius)
        for _ in range(cfg.tip_fit_fixed_radius_rounds):
            c = _geometric_centre(p[sel], c, r)
            new = _inliers(p, c, r, cfg)
            if new.sum() < cfg.tip_fit_min_points_fixed_radius or np.array_equal(new, sel):
                break
            sel = new
    return c, r, _inliers(p, c, r, cfg)


def _arc_span_deg(p: np.ndarray, c: np.ndarray) -> float:
    ang = np.sort(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))
    if len(ang) < 2:
        return 0.0
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
    return float(np.degrees(2 * np.pi - gaps.max()))


# ----------------------------------------------------------------------------------------
# The tip in a search window
# ----------------------------------------------------------------------------------------
_NEAR = object()  # sentinel: blob touches the ROI side, retry with a bigger/recentred ROI


@dataclass(frozen=True)
class _Blob:
    """The tip's pixels in a search window, as far as the whole-disk test needs them."""

    n_components: int
    touches_border: bool
    area: float  # soft area [px²]
    c_mom: np.ndarray  # centre from the soft moments (image coordinates) [px]
    origin: tuple[int, int]  # the window's top-left pixel (x0, y0)


def _tip_blobs(mask: np.ndarray, cfg: VisionConfig):
    """(labels, stats, ids) of the blobs that make up the tip: the biggest one and those near
    it (parts of a tip cut by a thin occluder), or None."""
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
    comps = good[dist <= cfg.tip_group_radius_factor * r_est + cfg.tip_group_margin_px]
    return labels, stats, comps


def _blob_box(stats: np.ndarray, comps: np.ndarray) -> tuple[int, int, int, int]:
    """Bounding box (x0, y0, x1, y1), end exclusive, of the selected blobs."""
    if len(comps) == 1:
        x, y, w, h = stats[comps[0], :4].tolist()  # CC_STAT_LEFT, TOP, WIDTH, HEIGHT
        return x, y, x + w, y + h
    bx0 = stats[comps, cv2.CC_STAT_LEFT].min()
    by0 = stats[comps, cv2.CC_STAT_TOP].min()
    bx1 = (stats[comps, cv2.CC_STAT_LEFT] + stats[comps, cv2.CC_STAT_WIDTH]).max()
    by1 = (stats[comps, cv2.CC_STAT_TOP] + stats[comps, cv2.CC_STAT_HEIGHT]).max()
    return bx0, by0, bx1, by1


def _tip_in_roi(img, cfg: VisionConfig, x0: int, y0: int, x1: int, y1: int, radius_hint: float | None = None):
    """The tip in the window [x0, x1) × [y0, y1): a :class:`TipObservation`, None, or
    ``(_NEAR, (cx, cy, size))`` when the blob reaches the window's side."""
    H, W = img.shape[:2]
    hsv = cv2.cvtColor(img[y0:y1, x0:x1], cv2.COLOR_RGB2HSV)
    blobs = _tip_blobs(cfg.tip.mask(hsv), cfg)
    if blobs is None:
        return None
    labels, stats, comps = blobs
    bx0, by0, bx1, by1 = _blob_box(stats, comps)
    rw, rh = x1 - x0, y1 - y0
    touches_roi = (bx0 <= 0 and x0 > 0) or (by0 <= 0 and y0 > 0) or (bx1 >= rw and x1 < W) or (by1 >= rh and y1 < H)
    if touches_roi:
        return (_NEAR, (x0 + (bx0 + bx1) / 2.0, y0 + (by0 + by1) / 2.0, max(bx1 - bx0, by1 - by0)))
    touches_border = (x0 + bx0 <= 0) or (y0 + by0 <= 0) or (x0 + bx1 >= W) or (y0 + by1 >= H)
    # The weights are those of the blobs' pixels grown by one (a 3×3 dilation), 0 elsewhere:
    # computed in the blobs' box grown by one only (the dilation cannot reach further, and a
    # max over the missing neighbours, all 0, is the same), the rest of the window left at 0.
    ry0, ry1, rx0, rx1 = max(by0 - 1, 0), min(by1 + 1, rh), max(bx0 - 1, 0), min(bx1 + 1, rw)
    lab = labels[ry0:ry1, rx0:rx1]
    sel = (lab == comps[0]) if len(comps) == 1 else np.isin(lab, comps)
    region = cv2.dilate(sel.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    wr = _weights_from_hsv(hsv[ry0:ry1, rx0:rx1], cfg.tip, cfg.chroma_weight)
    wr[~region] = 0.0
    w = np.zeros(hsv.shape[:2], wr.dtype)
    w[ry0:ry1, rx0:rx1] = wr
    m = cv2.moments(w)
    area = float(m["m00"])
    if area <= 0:
        return None
    c_mom = np.array([m["m10"] / area + x0, m["m01"] / area + y0])
    blob = _Blob(int(len(comps)), touches_border, area, c_mom, (x0, y0))
    # w is 0 outside ``region`` (the blobs' box grown by the 1-px dilation): every crossing
    # has both pixels in the box grown by 2, so only that part of the window is scanned.
    cx0, cy0 = max(bx0 - 2, 0), max(by0 - 2, 0)
    pts = _crossings(w[cy0 : min(by1 + 2, rh), cx0 : min(bx1 + 2, rw)], cfg.edge_level, cx0, cy0)
    fit, whole = _fit_outline(pts, blob, cfg, radius_hint)
    return _tip_observation(fit, whole, pts, blob, cfg)


def _fit_outline(pts: np.ndarray, blob: _Blob, cfg: VisionConfig, radius_hint: float | None):
    """(circle fit or None, whole disk?): an algebraic fit decides whether the disk is whole;
    a partial one is then fitted properly (with the known radius, if any)."""
    fit = _robust_circle(pts, cfg, refine=False) if len(pts) else None
    whole = fit is not None and _is_whole(fit, blob, cfg)
    if fit is not None and not whole:
        free = _robust_circle(pts, cfg)
        # Most of the outline seen: its own radius beats a hint from the last whole view, which
        # goes stale while the tip stays partly hidden and its depth changes (a hint 2 % too
        # large keeps only half the outline as inliers, and the tip is lost).
        if radius_hint is None or (free is not None and _arc_span_deg(pts[free[2]], free[0])
                                   >= cfg.tip_free_radius_arc_deg):
            fit = free
        else:
            fit = _robust_circle(pts, cfg, radius=radius_hint)
        whole = fit is not None and _is_whole(fit, blob, cfg)
    return fit, whole


def _is_whole(fit, blob: _Blob, cfg: VisionConfig) -> bool:
    """The blob is a whole disk: one blob, off the border, no outline point inside the fitted
    circle, the area of the circle, and moments agreeing with the fit."""
    c_fit, r_fit, inl = fit
    return bool(
        blob.n_components == 1
        and not blob.touches_border
        and float(np.mean(~inl)) <= cfg.tip_whole_max_inside_frac
        and blob.area >= cfg.tip_whole_min_area_frac * np.pi * r_fit**2
        and np.linalg.norm(c_fit + blob.origin - blob.c_mom) <= cfg.tip_whole_max_centre_diff_px
    )


def _tip_observation(fit, whole: bool, pts: np.ndarray, blob: _Blob, cfg: VisionConfig) -> TipObservation:
    """The measurement: the moments of a whole disk, the fit of a partial one seen over a
    long enough arc, or no centre."""
    base = dict(
        area_px=blob.area,
        found_pixels=True,
        touches_border=bool(blob.touches_border),
        n_components=blob.n_components,
    )
    if fit is None:
        return TipObservation(center_px=None, partial=True, **base)
    c_fit, r_fit, inl = fit
    c_fit = c_fit + blob.origin
    if whole:
        return TipObservation(center_px=blob.c_mom, radius_px=r_fit, visible=True, partial=False, method="moments",
                              arc_deg=360.0, **base)
    span = _arc_span_deg(pts[inl] + blob.origin, c_fit)
    ok = (
        inl.sum() >= cfg.tip_min_outline_points
        and span >= cfg.tip_min_arc_deg
        and r_fit >= cfg.tip_min_radius_px
    )
    if not ok:
        return TipObservation(center_px=None, radius_px=r_fit, partial=True, **base)
    return TipObservation(center_px=c_fit, radius_px=r_fit, visible=True, partial=True, method="circle_fit",
                          arc_deg=float(span), **base)


def _tip_near(img, cfg: VisionConfig, centre, half: int, radius_hint: float | None = None):
    H, W = img.shape[:2]
    cx, cy = float(centre[0]), float(centre[1])
    for _ in range(cfg.tip_roi_max_tries):
        x0 = max(int(round(cx)) - half, 0)
        y0 = max(int(round(cy)) - half, 0)
        x1 = min(int(round(cx)) + half + 1, W)
        y1 = min(int(round(cy)) + half + 1, H)
        if x1 <= x0 or y1 <= y0:
            return None
        res = _tip_in_roi(img, cfg, x0, y0, x1, y1, radius_hint)
        if isinstance(res, tuple) and res[0] is _NEAR:
            cx, cy, size = res[1]
            half = int(max(2 * half, size + cfg.tip_roi_margin_px))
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


# ----------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------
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
    half = max(config.tip_roi_half_px, size // 2 + config.tip_roi_margin_px)
    res = _tip_near(img, config, centre, half, radius_hint)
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
        """The tip in this camera's next whole frame (a uniform frame is a camera fault:
        :class:`~stereo_servo.errors.VisionError` naming the camera)."""
        check_frame(image, self.camera)
        obs = segment_tip(
            image,
            self.config,
            search_center=self.last_center_px,
            radius_hint=self.last_radius_px,
            camera=self.camera,
        )
        self._remember(obs)
        return obs

    def _remember(self, obs: TipObservation) -> None:
        if obs.center_px is not None:
            self.last_center_px = obs.center_px
        if obs.visible and not obs.partial:
            self.last_radius_px = float(np.sqrt(obs.area_px / np.pi))
        elif obs.visible and obs.arc_deg is not None and obs.arc_deg >= self.config.tip_free_radius_arc_deg:
            self.last_radius_px = float(obs.radius_px)  # fitted with its own radius (_fit_outline)

    def update_window(
        self, window_image: np.ndarray, origin: Sequence[int], resolution: tuple[int, int]
    ) -> TipObservation | None:
        """The tip measured in a window of the full image (a camera's region of interest):
        ``window_image`` is the full frame's ``[y0:y0+h, x0:x0+w]`` with ``origin`` = (x0, y0),
        in a full image of ``resolution`` = (W, H). The observation is in full-image pixels.

        Returns ``None``, leaving the tracker as it was, when the window cannot stand in for the
        full frame: the tip is not measured in it, or its disk comes within
        ``tip_window_margin_px`` of a window side that is not the image's border (the full
        frame may see more of it). Otherwise the measurement reads the same pixels as
        :meth:`update` on the full frame, so the two agree."""
        x0, y0 = int(origin[0]), int(origin[1])
        h, w = window_image.shape[:2]
        W, H = resolution
        off = np.array([x0, y0], float)
        search = None if self.last_center_px is None else self.last_center_px - off
        obs = segment_tip(window_image, self.config, search_center=search, radius_hint=self.last_radius_px,
                          camera=self.camera)
        if not obs.visible:
            return None
        c = obs.center_px + off
        r = obs.radius_px if obs.radius_px is not None else float(np.sqrt(obs.area_px / np.pi))
        reach = r + self.config.tip_window_margin_px
        if ((x0 > 0 and c[0] - reach < x0) or (y0 > 0 and c[1] - reach < y0)
                or (x0 + w < W and c[0] + reach > x0 + w) or (y0 + h < H and c[1] + reach > y0 + h)):
            return None
        obs = replace(obs, center_px=c)
        self._remember(obs)
        return obs
