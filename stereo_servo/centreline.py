"""The contour's image as sub-pixel centreline polylines (OpenCV, scipy).

- :func:`extract_contour`: the contour's image (the paper's G_i(C)) as ordered sub-pixel
  centreline polylines, one per connected piece, closed when the curve is closed.
- :func:`capture_contours` (t = 0, M(0) in the paper, one per camera; raises
  :class:`~stereo_servo.errors.VisionError` naming a camera that sees no contour) and
  :func:`merge_contours` (later refreshes add what was hidden, never remove anything).

Algorithm: the tube's centreline is tracked from a seed in both directions with 1-px steps,
each step corrected across the tube by the centroid of the weight profile along the normal
(coasting straight through crossings, where the profile mass jumps). Each tracked vertex is
then refined by a moving least-squares fit (offset across = a + b·s + c·s²) to the weighted
pixel centres within ±``contour_fit_half_window_px`` along the tube, using only pixels that
belong to that stretch of the curve (pixels shared with another stretch at a crossing are left
out, and vertices without support are filled by a cubic through their neighbours). An open
end is put where the tube's mass across it, sampled out along its last tangent, falls to half
its own, less half the reach of the tube's flat cap seen at an angle (:func:`_end_offset`), and
the result is resampled at ``vertex_spacing_px``.

Conventions and settings: see :mod:`stereo_servo.vision_base` (:class:`VisionConfig`, the
``contour_*`` fields). This module imports numpy, scipy and OpenCV; never MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .errors import VisionError
from .vision_base import DEFAULT_VISION_CONFIG, VisionConfig, _weights_from_hsv, check_frame, check_image

__all__ = ["ContourPiece", "ContourObservation", "extract_contour", "capture_contours", "merge_contours"]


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


# ----------------------------------------------------------------------------------------
# Tracking the tube through the soft mask
# ----------------------------------------------------------------------------------------
_PAD = 8  # zero padding of the weight image, so that profiles may reach past its border [px]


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


def _rotated(t: np.ndarray, ang: float) -> np.ndarray:
    cs, sn = np.cos(ang), np.sin(ang)
    return np.array([cs * t[0] - sn * t[1], sn * t[0] + cs * t[1]])


class _Tracker:
    """Follows the tube's centreline through the soft mask, one ~1 px step at a time."""

    def __init__(self, w: np.ndarray, half_width: float, cfg: VisionConfig) -> None:
        self.wp = np.pad(w, _PAD)
        self.half_width = half_width
        self.half_n = cfg.contour_profile_span_widths * half_width + cfg.contour_profile_span_margin_px
        self.step = cfg.contour_profile_step_px
        self.offs = np.arange(-self.half_n, self.half_n + 1e-9, self.step)
        self.toffs = np.array(cfg.contour_profile_along_px)
        self.on_level = cfg.contour_profile_on_level
        self.pad_lo, self.pad_hi = cfg.contour_profile_pad
        self.max_offset = half_width + cfg.contour_profile_max_offset_px
        self.crossing = cfg.contour_crossing_mass_ratio
        self.bend_angles = cfg.contour_bend_angles_rad
        self.bend_lo, self.bend_hi = cfg.contour_bend_mass_range
        self.lost = cfg.contour_lost_mass_ratio
        self.max_weak_coast = cfg.contour_max_weak_coast_steps
        self.max_coast = cfg.contour_max_coast_steps
        self.resume_offset = cfg.contour_resume_offset_widths * half_width
        self.resume_steps = cfg.contour_resume_steps
        self.turn_gain = cfg.contour_turn_gain
        self.turn_keep = 1.0 - cfg.contour_turn_gain
        self.closure_min_steps = cfg.contour_closure_min_steps
        self.closure_dist = cfg.contour_closure_dist_px
        self.closure_cos = cfg.contour_closure_min_cos
        self.consumed_cos = cfg.contour_consumed_cos
        self.consumed_steps = cfg.contour_consumed_steps

    def samples(self, p: np.ndarray, t: np.ndarray) -> np.ndarray:
        n = np.array([-t[1], t[0]])
        pts = p[None, None, :] + self.toffs[:, None, None] * t + self.offs[None, :, None] * n
        return _bilinear(self.wp, pts[..., 0], pts[..., 1]).mean(axis=0)

    def profile(self, p: np.ndarray, t: np.ndarray) -> tuple[float, float, float]:
        """(offset of the bump nearest to p along the normal, its mass, its width) [px]."""
        vals = self.samples(p, t)
        on = vals > self.on_level
        if not on.any():
            return 0.0, 0.0, 0.0
        idx = np.nonzero(on)[0]
        runs = np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1)
        best = min(runs, key=lambda r: min(abs(self.offs[r[0]]), abs(self.offs[r[-1]]))
                   if self.offs[r[0]] * self.offs[r[-1]] > 0 else 0.0)
        lo = max(best[0] - self.pad_lo, 0)
        hi = min(best[-1] + self.pad_hi, len(vals))
        v = vals[lo:hi]
        o = self.offs[lo:hi]
        mass = float(v.sum() * self.step)
        if mass <= 1e-9:
            return 0.0, 0.0, 0.0
        c = float((v * o).sum() * self.step / mass)
        if abs(c) > self.max_offset:
            return 0.0, 0.0, 0.0
        return c, mass, float(len(best) * self.step)

    def _tube_resumes_ahead(self, p: np.ndarray, t: np.ndarray, omega: float, ref_mass: float) -> bool:
        """Coasting on from p along the predicted arc (turning ``omega`` per step), the tube is
        one tube wide again, centred on the arc, before it ends: the widening at p is a
        crossing, not a bend. (A bend has no tube ahead: its mass falls away, off-centre.)"""
        run = 0
        for _ in range(self.max_coast):
            t = _rotated(t, omega)
            p = p + t
            delta, mass, _ = self.profile(p, t)
            if mass < self.lost * ref_mass:
                return False
            one = self.bend_lo * ref_mass <= mass < self.bend_hi * ref_mass and abs(delta) <= self.resume_offset
            run = run + 1 if one else 0
            if run >= self.resume_steps:
                return True
        return False

    def _step(self, p: np.ndarray, t: np.ndarray, ref_mass: float, coasting: int, omega: float = 0.0):
        """The next point ahead of p: (q, offset across, mass, direction)."""
        q = p + t
        delta, mass, _ = self.profile(q, t)
        if not coasting and mass >= self.crossing * ref_mass and not self._tube_resumes_ahead(p, t, omega, ref_mass):
            # too wide: a sharp bend seen obliquely, or a crossing. A crossing has the tube
            # resume ahead (coast through it); a bend has a direction near the current one
            # across which the tube is one tube wide again.
            for ang in self.bend_angles:
                t2 = _rotated(t, ang)
                q2 = p + t2
                d2, m2, _ = self.profile(q2, t2)
                if self.bend_lo * ref_mass <= m2 < self.bend_hi * ref_mass:
                    return q2, d2, m2, t2
        return q, delta, mass, t

    def _heading(self, pts: list, p: np.ndarray, q: np.ndarray, t: np.ndarray, omega: float):
        """New direction (along the last two steps) and running turning rate [rad/step]."""
        d = pts[-1] - pts[-3] if len(pts) >= 3 else q - p
        nd = np.linalg.norm(d)
        if nd > 1e-9:
            t_new = d / nd
            turn = np.arctan2(t[0] * t_new[1] - t[1] * t_new[0], t @ t_new)
            omega = self.turn_keep * omega + self.turn_gain * turn
            t = t_new
        return t, omega

    def _closes(self, q: np.ndarray, t: np.ndarray, closure_start) -> bool:
        s0, st0 = closure_start
        return bool(np.linalg.norm(q - s0) < self.closure_dist and t @ st0 > self.closure_cos)

    def _retraces(self, q: np.ndarray, t: np.ndarray, consumed: np.ndarray, cdir: np.ndarray) -> bool:
        """q lies on an already traced stretch, heading along it (either way)."""
        H, W = consumed.shape
        ix, iy = int(round(q[0])), int(round(q[1]))
        return bool(0 <= ix < W and 0 <= iy < H and consumed[iy, ix] and abs(cdir[iy, ix] @ t) > self.consumed_cos)

    def track(self, p0, t0, ref_mass, max_steps, closure_start=None, consumed=None, cdir=None):
        """Follow the tube from p0 along t0. Returns (points, closed)."""
        pts = [np.asarray(p0, float)]
        t = np.asarray(t0, float)
        p = pts[0]
        omega = 0.0  # turning per step [rad]
        coasting = 0
        run_on_consumed = 0
        last_good = 1
        for i in range(max_steps):
            if coasting:
                t = _rotated(t, omega)
            q, delta, mass, t = self._step(p, t, ref_mass, coasting, omega)
            if mass < self.lost * ref_mass:
                if coasting and coasting < self.max_weak_coast:  # inside a crossing the bump can look odd
                    coasting += 1
                    pts.append(q)
                    p = q
                    continue
                del pts[last_good:]
                break
            if mass < self.crossing * ref_mass:
                # one tube: centre across it
                q = q + delta * np.array([-t[1], t[0]])
                coasting = 0
                last_good = len(pts) + 1
            else:
                # two tubes merged (a crossing): coast on the predicted arc
                coasting += 1
                if coasting > self.max_coast:
                    del pts[last_good:]
                    break
            pts.append(q)
            if not coasting:
                t, omega = self._heading(pts, p, q, t, omega)
            p = q
            if closure_start is not None and i > self.closure_min_steps and self._closes(q, t, closure_start):
                pts.pop()
                return np.array(pts), True
            if consumed is not None:
                run_on_consumed = run_on_consumed + 1 if self._retraces(q, t, consumed, cdir) else 0
                if run_on_consumed >= self.consumed_steps:
                    del pts[-self.consumed_steps:]
                    break
        return np.array(pts), False


# ----------------------------------------------------------------------------------------
# Polyline helpers
# ----------------------------------------------------------------------------------------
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


def _end_offset(wp: np.ndarray, v: np.ndarray, width: float, cfg: VisionConfig) -> tuple[float, np.ndarray | None]:
    """Where the tube ends past the last vertex of the tracked polyline ``v`` [px, along its
    last tangent; negative: before it], and that tangent (the chord over its last 1.5
    widths; None where it has no length). The mass across the tube, sampled out along the
    tangent, falls to ``contour_end_level`` of the tube's own (the median 2–4 widths back) at
    the edge of the mask: the fall nearest the tracked end, so another strand just past it is
    not taken. The flat cap seen at an angle reaches 0 to 0.43 widths past the curve's end at
    that level, and half of that is taken off. 0 where no fall is seen within
    ``contour_end_search_widths`` (the tube goes on: tracking stopped at a bend or a crossing);
    a piece too short to measure the tube's own mass on is trimmed by the cap's full reach
    less half, as if its cap were round (a half-width less that)."""
    seg = np.linalg.norm(np.diff(v, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    L = s[-1]
    back = min(1.5 * width, L)
    if back <= 0:
        return 0.0, None
    j = int(np.searchsorted(s, L - back, side="right")) - 1
    t = v[-1] - v[max(j, 0)]
    nt = np.linalg.norm(t)
    if nt < 1e-9:
        return 0.0, None
    t = t / nt
    n = np.array([-t[1], t[0]])
    step = cfg.contour_profile_step_px
    reach = cfg.contour_end_search_widths * width
    ds = np.arange(-max(4.0 * width, reach), reach + 1e-9, step)
    offs = np.arange(-(width / 2 + cfg.contour_band_margin_px), width / 2 + cfg.contour_band_margin_px + 1e-9, step)
    pts = v[-1][None, None, :] + ds[:, None, None] * t + offs[None, :, None] * n
    mass = _bilinear(wp, pts[..., 0], pts[..., 1]).sum(axis=1) * step
    inside = (ds >= -4.0 * width) & (ds <= -2.0 * width) & (ds >= -L)
    ref = float(np.median(mass[inside])) if inside.any() else 0.0
    if ref <= 1e-9:
        return -(0.5 - cfg.contour_end_cap_widths) * width, t
    r = mass / ref
    lvl = cfg.contour_end_level
    win = ds >= -reach
    falls = np.nonzero(win[:-1] & (r[:-1] >= lvl) & (r[1:] < lvl))[0]
    if falls.size == 0:
        return 0.0, t
    k = falls[np.argmin(np.abs(ds[falls]))]
    d = ds[k] + (r[k] - lvl) / (r[k] - r[k + 1]) * step
    return float(d - cfg.contour_end_cap_widths * width), t


def _moved_end(v: np.ndarray, d: float, t: np.ndarray | None) -> np.ndarray:
    """The open polyline ``v`` with its last end moved ``d`` px along its path (cut back) or
    past it (extended along its end tangent ``t``)."""
    if d >= 0:
        return np.vstack([v, v[-1] + d * t]) if d > 1e-6 and t is not None else v
    seg = np.linalg.norm(np.diff(v, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    cut = s[-1] + d
    if cut <= 0:
        return v[:0]
    keep = s < cut
    b = np.array([np.interp(cut, s, v[:, 0]), np.interp(cut, s, v[:, 1])])
    return np.vstack([v[keep], b])


def _open_ends(v: np.ndarray, wp: np.ndarray, width: float, cfg: VisionConfig) -> np.ndarray:
    """Both ends of an open polyline put where the tube ends (:func:`_end_offset`)."""
    if len(v) < 2:
        return v
    v = _moved_end(v, *_end_offset(wp, v, width, cfg))
    if len(v) < 2:
        return v
    v = v[::-1]
    v = _moved_end(v, *_end_offset(wp, v, width, cfg))
    return v[::-1]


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


def _fill_gaps(v: np.ndarray, ok: np.ndarray, closed: bool, cfg: VisionConfig) -> np.ndarray:
    """Replace unrefined vertices by a cubic through the refined ones around them."""
    n = len(v)
    n_min = cfg.contour_gap_min_support
    if ok.all() or ok.sum() < n_min:
        return v
    out = v.copy()
    bad = np.nonzero(~ok)[0]
    # runs of consecutive bad indices
    runs = np.split(bad, np.nonzero(np.diff(bad) > 1)[0] + 1)
    ctx = cfg.contour_gap_context_vertices
    for run in runs:
        a, b = run[0], run[-1]
        if len(run) > cfg.contour_gap_max_vertices or (not closed and (a == 0 or b == n - 1)):
            continue  # too long to bridge, or at an open end: keep the tracked positions
        ks = np.arange(a - ctx, b + ctx + 1)
        if closed:
            kk = ks % n
        else:
            kk = ks[(ks >= 0) & (ks < n)]
            ks = kk
        use = ok[kk]
        if use.sum() < n_min:
            continue
        deg = 3 if use.sum() >= cfg.contour_gap_cubic_support else 1
        at = run.astype(float) if not closed else np.arange(a, b + 1, dtype=float)
        for d in range(2):
            coef = np.polyfit(ks[use].astype(float), v[kk[use], d], deg)
            out[run, d] = np.polyval(coef, at)
    return out


# ----------------------------------------------------------------------------------------
# Moving least-squares refinement
# ----------------------------------------------------------------------------------------
def _shared_pixels(paths, pid, kidx, d, j, width: float, cfg: VisionConfig) -> np.ndarray:
    """Pixels also within the tube of another stretch of the curve (at a crossing): one of
    their nearest vertices is on another piece, or far along the same one."""
    plen = np.array([len(p) for p, _ in paths])
    closed = np.array([c for _, c in paths])
    j0 = j[:, 0]
    dk = np.abs(kidx[j] - kidx[j0][:, None])
    L = plen[pid[j0]][:, None]
    dk = np.where(closed[pid[j0]][:, None], np.minimum(dk, L - dk), dk)
    other = (pid[j] != pid[j0][:, None]) | (dk > (width + cfg.contour_shared_gap_margin))
    return (other & (d <= width / 2.0 + cfg.contour_shared_margin_px)).any(axis=1)


def _supporting_pixels(paths, tans, w, ys, xs, width: float, cfg: VisionConfig):
    """(pixel centres, weights, starts): the pixels that support the refinement, sorted by
    their nearest vertex (over all paths); vertex g's are ``starts[g]:starts[g + 1]``."""
    pix = np.column_stack([xs, ys]).astype(float)
    pw = w[ys, xs].astype(float)
    verts = np.vstack([p for p, _ in paths])
    pid = np.concatenate([np.full(len(p), i) for i, (p, _) in enumerate(paths)])
    kidx = np.concatenate([np.arange(len(p)) for p, _ in paths])
    tree = cKDTree(verts)
    K = int(min(cfg.contour_refine_neighbours, len(verts)))
    d, j = tree.query(pix, k=K)
    if K == 1:
        d, j = d[:, None], j[:, None]
    j0 = j[:, 0]
    near = d[:, 0] <= width / 2.0 + cfg.contour_band_margin_px
    shared = _shared_pixels(paths, pid, kidx, d, j, width, cfg)
    # pixels beyond an open end (their nearest vertex is the end and they lie past it)
    srel = ((pix - verts[j0]) * tans[j0]).sum(axis=1)
    beyond = np.abs(srel) > cfg.contour_beyond_end_px
    use = near & ~shared & ~beyond
    pix, pw, g0 = pix[use], pw[use], j0[use]
    order = np.argsort(g0, kind="stable")
    pix, pw, g0 = pix[order], pw[order], g0[order]
    starts = np.searchsorted(g0, np.arange(len(verts) + 1))
    return pix, pw, starts


def _window_pixels(k: int, n: int, closed: bool, m: int, starts: np.ndarray) -> np.ndarray:
    """Indices of the pixels supporting the vertices within ±m of vertex k of one path
    (``starts``: that path's slice of the pixel starts)."""
    if closed:
        ks = np.arange(k - m, k + m + 1) % n
        if n <= 2 * m + 1:
            ks = np.arange(n)
        sl = [np.arange(starts[q], starts[q + 1]) for q in ks]
        return np.concatenate(sl) if sl else np.zeros(0, int)
    a = max(k - m, 0)
    b = min(k + m, n - 1)
    return np.arange(starts[a], starts[b + 1])


def _fit_offset(X: np.ndarray, ww: np.ndarray, t: np.ndarray, width: float, cfg: VisionConfig):
    """(offset across, normal) of the centreline at a vertex from its pixels ``X`` (relative
    to the vertex) and weights ``ww``, or None when they are too few."""
    ht = cfg.contour_fit_half_window_px
    nn = np.array([-t[1], t[0]])
    s = X @ t
    o = X @ nn
    keep = np.abs(s) <= ht + cfg.contour_fit_window_pad_px
    s, o, ww = s[keep], o[keep], ww[keep]
    if ww.sum() < cfg.contour_fit_min_mass_frac * width * ht:
        return None
    kern = ww * (1.0 - np.clip(np.abs(s) / (ht + cfg.contour_fit_kernel_pad_px), 0, 1) ** 3) ** 3
    f = cfg.contour_fit_two_sided_frac
    two_sided = (s.min() < -f * ht) and (s.max() > f * ht)
    A = np.column_stack([np.ones_like(s), s, s * s] if two_sided else [np.ones_like(s), s])
    sw = np.sqrt(kern)
    sol, *_ = np.linalg.lstsq(A * sw[:, None], o * sw, rcond=None)
    return sol[0], nn


def _refine_path(p, closed, T, pix, pw, starts, width: float, cfg: VisionConfig):
    """Refined vertices of one path and which of them were refined."""
    n = len(p)
    newp = p.copy()
    ok = np.zeros(n, bool)
    m = int(np.ceil(cfg.contour_fit_half_window_px)) + 1
    band = width / 2.0 + cfg.contour_band_margin_px
    for k in range(n):
        ii = _window_pixels(k, n, closed, m, starts)
        if ii.size < cfg.contour_fit_min_pixels:
            continue
        fit = _fit_offset(pix[ii] - p[k], pw[ii], T[k], width, cfg)
        if fit is None:
            continue
        off, nn = fit
        if not abs(off) <= band:  # ill-conditioned (or NaN): leave it to the gap fill
            continue
        newp[k] = p[k] + off * nn
        ok[k] = True
    return newp, ok


def _refine(paths, w: np.ndarray, width: float, cfg: VisionConfig):
    """Moving least-squares centreline refinement of tracked paths (see module docstring)."""
    ys, xs = np.nonzero(w > 0)
    if xs.size == 0 or not paths:
        return paths
    tans = np.vstack([_tangents(p, c) for p, c in paths])
    pix, pw, starts = _supporting_pixels(paths, tans, w, ys, xs, width, cfg)
    out = []
    offset = 0
    for (p, c) in paths:
        n = len(p)
        sl = slice(offset, offset + n)
        newp, ok = _refine_path(p, c, tans[sl], pix, pw, starts[offset : offset + n + 1], width, cfg)
        out.append((_fill_gaps(newp, ok, c, cfg), c))
        offset += n
    return out


# ----------------------------------------------------------------------------------------
# Seeds and traces
# ----------------------------------------------------------------------------------------
def _seed_direction(w: np.ndarray, p: np.ndarray, half: int) -> np.ndarray:
    H, W = w.shape
    x, y = int(round(p[0])), int(round(p[1]))
    x0, x1, y0, y1 = max(x - half, 0), min(x + half + 1, W), max(y - half, 0), min(y + half + 1, H)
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


def _next_seed(cand: np.ndarray, seed_ok: np.ndarray, dist: np.ndarray):
    """(row, column) of the next seed: the deepest candidate pixel, preferring those where the
    tube has its typical width; None when none is left."""
    seeds = cand & seed_ok
    if not seeds.any():
        seeds = cand
    dd = np.where(seeds, dist, 0)
    iy, ix = np.unravel_index(np.argmax(dd), dd.shape)
    if dd[iy, ix] <= 0:
        return None
    return iy, ix


def _trace_from(tracker: _Tracker, w, p0, max_steps, consumed, cdir, cfg: VisionConfig):
    """Trace the tube through seed p0 both ways: (points, closed, seed mass), or None when
    the seed's profile is too weak."""
    t0 = _seed_direction(w, p0, cfg.contour_seed_window_half_px)
    delta, ref, _ = tracker.profile(p0, t0)
    if ref <= cfg.contour_min_seed_mass_px:
        return None
    p0 = p0 + delta * np.array([-t0[1], t0[0]])
    delta, ref, _ = tracker.profile(p0, t0)
    fwd, closed = tracker.track(p0, t0, ref, max_steps, closure_start=(p0, t0), consumed=consumed, cdir=cdir)
    if closed:
        return fwd, True, ref
    bwd, _ = tracker.track(p0, -t0, ref, max_steps, consumed=consumed, cdir=cdir)
    return np.vstack([bwd[::-1], fwd[1:]]), False, ref


def _trace_all(w: np.ndarray, keep: np.ndarray, cfg: VisionConfig):
    """Trace every piece of the tube: ([(points, closed)], [seed mass of each trace])."""
    H, W = keep.shape
    dist = cv2.distanceTransform(keep.astype(np.uint8), cv2.DIST_L2, 3)
    # Tube half-width: the median distance-transform value on the ridge (local maxima);
    # seeds are taken on the ridge where it is typical (not at crossings, where it is wider).
    ridge = keep & (dist >= cv2.dilate(dist, np.ones((3, 3), np.uint8))) & (dist > 0)
    floor = cfg.contour_min_half_width_px
    half_guess = max(float(np.median(dist[ridge])) if ridge.any() else floor, floor)
    if keep.all() or not half_guess <= min(H, W) / 4:  # the colour fills the view: no thin tube
        raise VisionError(f"the contour's colour covers {100 * keep.mean():.0f}% of the {W}×{H} image "
                          f"as a band {2 * half_guess:.3g} px wide: not a thin tube (the contour must be "
                          "a curve well inside the view, not a surface filling it)")
    seed_ok = ridge & (np.abs(dist - half_guess) <= cfg.contour_seed_tol_px)
    tracker = _Tracker(w, half_guess + cfg.contour_half_width_pad_px, cfg)
    consumed = np.zeros((H, W), bool)
    cdir = np.zeros((H, W, 2), float)
    remaining = keep.copy()
    paths, masses = [], []
    max_steps = cfg.contour_max_trace_steps_factor * (H + W)
    for _ in range(cfg.contour_max_seeds):
        cand = remaining & ~consumed
        if cand.sum() < cfg.contour_min_area_px:
            break
        seed = _next_seed(cand, seed_ok, dist)
        if seed is None:
            break
        iy, ix = seed
        traced = _trace_from(tracker, w, np.array([ix, iy], float), max_steps, consumed, cdir, cfg)
        if traced is None:
            remaining[iy, ix] = False
            continue
        pts, closed, ref = traced
        # mark the traced tube as consumed (also the seed itself, so it cannot repeat)
        _stamp(consumed, cdir, pts, half_guess + cfg.contour_stamp_margin_px)
        consumed[iy, ix] = True
        masses.append(ref)
        if len(pts) >= cfg.contour_min_trace_vertices:
            paths.append((pts, closed))
    return paths, masses


# ----------------------------------------------------------------------------------------
# From traces to pieces
# ----------------------------------------------------------------------------------------
def _contour_blobs(hsv: np.ndarray, cfg: VisionConfig) -> np.ndarray | None:
    """Boolean mask of the contour-coloured blobs big enough to keep, or None."""
    mask = cfg.contour.mask(hsv)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    keep_ids = np.nonzero(stats[1:, cv2.CC_STAT_AREA] >= cfg.contour_min_area_px)[0] + 1
    if keep_ids.size == 0:
        return None
    return np.isin(labels, keep_ids)


def _tip_clearance(hsv: np.ndarray, cfg: VisionConfig) -> np.ndarray | None:
    """Distance from the tip sphere's pixels [px] (None if there are none): next to it the
    tube's pixels mix with the sphere's (and its edge hides the tube's), so the centreline
    there is not measured."""
    tip_mask = cfg.tip.mask(hsv)
    if not tip_mask.any():
        return None
    return cv2.distanceTransform((tip_mask == 0).astype(np.uint8), cv2.DIST_L2, 3)


def _closed_as_hinted(p: np.ndarray, c: bool, width: float, closed_hint: bool | None, cfg: VisionConfig):
    """(vertices, closed) of a refined path after the hint: an open contour has no closed
    piece; a closed one closes a piece whose ends nearly meet."""
    if closed_hint is False and c:
        return np.vstack([p, p[:1]]), False
    if closed_hint and not c and len(p) > cfg.contour_close_min_vertices:
        gap = np.linalg.norm(p[0] - p[-1])
        if gap < max(cfg.contour_close_gap_widths * width, cfg.contour_close_gap_min_px):
            return p, True
    return p, c


def _pieces(paths, width: float, closed_hint: bool | None, tip_clear, w: np.ndarray,
            cfg: VisionConfig) -> list[ContourPiece]:
    """The output pieces, longest first: open ends put where the tube ends, resampled, the
    stretches near the tip dropped, short ones dropped."""
    pieces = []
    wp = None  # the padded weights, made once and only where a piece is open
    for p, c in paths:
        p, c = _closed_as_hinted(p, c, width, closed_hint, cfg)
        if not c:
            wp = np.pad(w, _PAD) if wp is None else wp
            p = _open_ends(p, wp, width, cfg)
        if len(p) < 2:
            continue
        v = _resample(p, c, cfg.vertex_spacing_px)
        for run, run_closed in _away_from(v, c, tip_clear, cfg.contour_tip_clearance_widths * width):
            piece = ContourPiece(vertices=run, closed=run_closed)
            if piece.length >= cfg.contour_min_piece_length_px:
                pieces.append(piece)
    pieces.sort(key=lambda pc: -pc.length)
    return pieces


# ----------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------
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
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
    keep = _contour_blobs(hsv, config)
    if keep is None:
        return ContourObservation(pieces=(), camera=camera)
    area = int(keep.sum())
    touches = bool(keep[0].any() or keep[-1].any() or keep[:, 0].any() or keep[:, -1].any())
    w = _weights_from_hsv(hsv, config.contour, config.chroma_weight)
    w[~(cv2.dilate(keep.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)] = 0.0
    try:
        paths, masses = _trace_all(w, keep, config)
    except VisionError as exc:
        raise VisionError(f"camera '{camera}': {exc}" if camera is not None else str(exc)) from None
    if not paths:
        return ContourObservation(pieces=(), mask_area_px=area, touches_border=touches, camera=camera)
    width = float(np.median(masses))
    # resample to ~1 px, refine, put open ends where the tube ends, resample to the output spacing
    paths = [(_resample(p, c, config.contour_track_spacing_px), c) for p, c in paths]
    paths = _refine(paths, w, width, config)
    pieces = _pieces(paths, width, closed_hint, _tip_clearance(hsv, config), w, config)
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
        VisionError: a camera's frame is not a valid, non-uniform RGB image, or it sees no
            contour (the message names the camera).
    """
    out = {}
    for name, image in images.items():
        check_frame(image, name)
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


_MERGE_DENSE_SPACING_PX = 0.5  # the stored pieces are resampled this finely for the distance test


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
    dense = np.vstack([_resample(p.vertices, p.closed, _MERGE_DENSE_SPACING_PX) for p in base.pieces])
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
