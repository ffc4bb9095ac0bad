"""Keeping the set-point pair corresponding: G_q's epipolar coordinate along the two image
contours, and a correspondence map s_1 → s_2 that survives epipolar tangencies.

Pure numpy. Why it is needed (issue 10): eq. (7) picks one set-point per image, and nothing in
the images ties the two picks to one 3-D point. Where the contour crosses the epipolar planes
steeply that does not matter: the two back-projected contour cones meet transversally, the
normal part of e pins the tip onto the contour, and the pair's leads only set the speed. Near an
*epipolar tangency* (the contour's tangent in an epipolar plane) the cones touch: a depth
offset moves both tip images *along* the contour images, only the along-curve part of e can
see it, and that part carries the leads. Leads that do not correspond (equal pixel leads, the
frontier rule) then put the tip off the contour by ~2.5 mm per pixel of pairing error while
both images show it on the contour's image, and the tip may slide onto a "ghost branch".

The rule here, in six facts:

1. **An epipolar coordinate.** Every pixel p of camera i lies on one epipolar plane of the model
   rig G_q, the plane through the baseline and p's ray; its angle θ_i(p) about the baseline is
   the same for both images of one 3-D point (exactly for G_q-consistent points). Along image
   contour i it is a function θ_i(s_i), stored on a 1-px grid.
2. **The tip measures G_q's local epipolar error for free.** The tip's two pixels always
   correspond, on the contour or off it, so δ = θ_2(y_2) − θ_1(y_1) is the model's epipolar
   error where the tip is (0 for an exact model). It is smooth along the contour, so it is fitted
   over the recent travel (a span the data choose, see :meth:`CorrespondenceTracker._delta_model`)
   and used for set-points a few pixels away.
3. **Matching where it is conditioned, interpolating where it is not.** Where both image
   tangents cross the epipolar lines at a sine of at least the matching threshold (a match
   errs by the measurements' error over that sine: ``min_conditioning``, 0.2, for the rendered
   vision; down to ``min_conditioning_floor``, 0.1, for a sensor that states exact
   measurements, :func:`matching_conditioning`), the partner of
   s_1 is the root of θ_2(s_2) = θ_1(s_1) + δ near the predicted s_2 whose slope has the same
   sign in both images (a true pair moves across the epipolar planes the same way in both
   images; the other root is the ghost branch), smoothed by a weighted local cubic fit of the
   neighbouring matches. Inside an ill-conditioned zone (a tangency) the
   partner is a cubic Hermite interpolation of the map between the last conditioned pair behind
   and the first conditioned pair beyond the zone (matched past the image-2 tangency by the slope
   sign), with slopes ds_2/ds_1 = (θ_1' + δ')/θ_2' at both ends. The map is smooth and monotone, so an
   interpolation over a short zone errs far less than the ill-conditioned matching would.
   A zone that runs into an open contour's end has no pair beyond it; the images' end points
   correspond (the whole-curve assumption, on which the end approach rests too), so the
   interpolation runs to that end pair (mode ``end``; family spline #16, exact model: p95
   0.21 → 0.03 mm against carrying the last slope on), and the zone stays unconfirmed.
4. **The tangency itself is a pair.** Where θ_1 + δ has its extremum along image 1, θ_2 has
   its extremum along image 2 (the epipolar plane tangent to C touches it at one point, seen in
   both images), and near it the map's slope is √((θ_1 + δ)''/θ_2''). Each extremum is
   located by a cubic fit to θ over a window a quarter of the image's radius of curvature there
   long: tens of samples, so the contours' sub-pixel noise averages out instead of being
   amplified by the ill-conditioning. The interpolation runs through that pair, anchor →
   tangency → exit (:meth:`CorrespondenceTracker._tangency_knot`). Measured at 1280×960 on
   rendered captures of the shipped closed contours, each located within 0.22 px; on the
   rendered circle the zone's pairing error fell from 0.5–0.7 px to 0.2–0.3 px and the episode's
   p95 from 0.47 to 0.25 mm. Where no clear single extremum shows in both images (an
   inflection, a flat stretch) the zone keeps the plain interpolation.
5. **Which strand, where an image crosses itself.** On a knot's image an epipolar line can meet
   two strands with the right slope sign, and only one corresponds. The whole-curve
   correspondence (:func:`whole_curve_map`) settles it globally, from the paper's assumption
   that both images show the same curve as a whole: one candidate per well-conditioned sample
   of image 1, chosen so that the partners go once round image 2 at the steadiest rate. The
   approach takes its partner there (the tracker then follows the map locally from contact).

6. **The true epipolar geometry, learnt** (``controller.learn_epipolar``). The tip's pixel
   pairs all correspond, so together they fix a fundamental matrix F̂
   (:mod:`stereo_servo.fundamental`). Where F̂ predicts the stretch of contour it had not seen
   (held out of a refit) and G_q does not, the pair past a zone is F̂'s epipolar match there and
   the tangency pair is where F̂'s epipolar lines touch the two images: the far predictions no
   longer rest on δ's tangent line, which errs by 1–2 px at an exit 30 px ahead under the 20°
   model (F̂'s: 0.01–0.1 px on the rendered family's ellipse #4). The matching near the tip
   keeps G_q with δ (measured there, it needs no extrapolation), and so does everything before
   F̂ is trusted: before the first tangency the tip's samples lie near a critical
   configuration (a planar curve and the approach that reached it) and F̂ is refused.

Each answer carries how it was obtained (``matched``, ``interpolated``, ``end``, ``extrapolated``) and its
conditioning, and each zone the evidence of how well it was paired (:class:`Zone`), so the
controller can refuse to call a traversal ``completed`` on evidence the images do not give.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .camera import StereoRig
from .polyline import Polyline

__all__ = ["EpipolarCoordinate", "Pairing", "Zone", "CorrespondenceTracker", "WholeCurveMap", "whole_curve_map",
           "MATCH_TOLERANCE_PX", "matching_conditioning"]

#: The pairing error a trusted match may carry [px]: a match errs by about the measurements'
#: error across the epipolar lines over its conditioning, so a sensor with noise σ has its
#: matches trusted down to the sine σ / MATCH_TOLERANCE_PX (0.16 for the rendered vision's
#: stated 0.04 px; 0.2, ``controller.min_conditioning``'s default, from 0.05 px up).
MATCH_TOLERANCE_PX = 0.25
#: The tip's own evidence of a zone (:attr:`Zone.tip_deviation_px`) covers the zone and the
#: stretch past its exit this many zone lengths long (at least :data:`TIP_EVIDENCE_MIN_PX`):
#: a tip off C at the exit comes back slowly (the law weights errors along the contour's
#: images by ``tangent_weight``), so the way back is where the deviation shows.
TIP_EVIDENCE_MARGIN = 2.0
#: ... and at least this [px].
TIP_EVIDENCE_MIN_PX = 10.0
#: How many of the last matched pairs a zone's evidence keeps from before its entry: the map
#: where the tip still is when its set-point enters the zone (a set-point leads by at most a
#: window, a pair a step).
TIP_EVIDENCE_RECENT = 64
#: The running median's length [samples] over which the tip's deviation is taken: one frame's
#: foot, off by the vision's noise, does not make a zone.
TIP_EVIDENCE_MEDIAN = 5


def matching_conditioning(min_conditioning: float, floor: float, noise_px: float | None) -> float:
    """The sine at and above which the tracker trusts an epipolar match (fact 3's threshold).

    ``noise_px``: the sensor's stated measurement noise σ [px] (None: not stated). Unstated,
    the threshold is ``min_conditioning``. Stated, it is
    σ / :data:`MATCH_TOLERANCE_PX`, kept between ``floor`` and ``min_conditioning``: exact
    measurements (σ = 0) are matched down to ``floor``, 0.05 px of noise at 0.2 as before.

    Why a floor at all with exact measurements: the true root and the ghost root of
    θ_2 = θ_1 + δ merge at the tangency itself, so very near it the slope-sign test that tells
    them apart fails; an interpolation over the last few pixels either side of it does not.
    Why lower the threshold where the measurements allow it: a contour that runs within
    5–15° of an epipolar plane crosses the epipolar lines at a sine of 0.1–0.3 all along. Below
    the threshold such a line is one tangency zone from contact to its end, interpolated
    between its contact pair and its end pair, which cannot follow the map's projective
    curvature: with the 20°-rotated model (true cameras verged, G_q parallel) the map's slope
    changes by 10% along a 72-mm line, and the straight interpolation put the set-point pair
    1.8 px off (1.9 mm) mid-line. Matched with δ, with exact measurements, it is exact.
    Measured on the plant family (ideal measurements, 20° model): lines within 0.5 mm 24 → 29
    of 30, the whole family 242 → 255 of 260; exact model within 0.3 mm 249 → 255 of 260.
    On rendered images the contours' sub-pixel error over a small sine is what a match is off
    by, so the rendered vision states its measured error (``vision.stated_noise_px``, 0.04 px
    with anti-aliasing: :data:`stereo_servo.vision.STATED_NOISE_PX`) and matches down to 0.16.
    Measured on the shipped elongated tilted ellipse: stating nothing (0.2) it followed at
    p95 0.36 mm and ended ``ambiguous`` (its two tangency zones 20% of the image each, over
    ``max_zone_fraction``); stating 0.04 px it ends ``completed`` at 0.39 mm; stating 0.02 px
    (0.1, the floor) it follows at 0.83 mm: a threshold below what the images support costs
    accuracy."""
    if noise_px is None:
        return float(min_conditioning)
    return float(min(min_conditioning, max(floor, float(noise_px) / MATCH_TOLERANCE_PX)))


def _h01(tt: float) -> float:
    """Hermite's h01 (the end point's weight) at tt clipped to [0, 1]."""
    tt = min(max(tt, 0.0), 1.0)
    return -2 * tt**3 + 3 * tt**2


def _grid_roots(grid: np.ndarray, values: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the sampled function ``values`` (on ``grid``) crosses each of ``targets`` (n,),
    cell by cell: ``(cross, roots, rise)``, each (n, len(grid) − 1): whether the cell holds a
    crossing, its linearly interpolated position, and the function's change across the cell
    (its sign: the slope's at the root)."""
    F = values[None, :] - targets[:, None]
    a0, a1 = F[:, :-1], F[:, 1:]
    cross = (a0 <= 0) != (a1 <= 0)
    den = np.where(a0 != a1, a0 - a1, 1.0)
    roots = grid[None, :-1] + np.clip(a0 / den, 0.0, 1.0) * np.diff(grid)[None, :]
    return cross, roots, a1 - a0


def _hermite(x: float, X: float, Y: float, m0: float, m1: float) -> float:
    """The cubic Hermite curve from (0, 0) with slope m0 to (X, Y) with slope m1, at x."""
    if X <= 1e-9:
        return Y
    tt = min(max(x / X, 0.0), 1.0)
    h10, h11 = tt**3 - 2 * tt**2 + tt, tt**3 - tt**2
    return h10 * X * m0 + _h01(tt) * Y + h11 * X * m1  # h00's term: the start itself, 0 here


class EpipolarCoordinate:
    """θ_i(s_i), dθ_i/ds_i and the conditioning along both image contours under G_q.

    Args:
        rig: the model rig G_q.
        contours: the two image contours [px].
        grid_px: spacing of the tables along each contour [px].
        slope_span_px: half-width of the central difference for dθ/ds [px] (a few px: the
            measured contours carry sub-pixel noise).
    """

    def __init__(self, rig: StereoRig, contours: tuple[Polyline, Polyline], *, grid_px: float = 1.0,
                 slope_span_px: float = 3.0) -> None:
        self.rig = rig
        self.contours = contours
        c1, c2 = rig.cameras
        b = c2.position - c1.position
        self._bh = b / np.linalg.norm(b)
        k = c1.rotation[:, 2] + c2.rotation[:, 2]
        e1 = np.cross(self._bh, k)
        if np.linalg.norm(e1) < 1e-9:
            e1 = np.cross(self._bh, c1.rotation[:, 1])
        self._e1 = e1 / np.linalg.norm(e1)
        self._e2 = np.cross(self._bh, self._e1)
        self._bh_list = self._bh.tolist()
        self.h = float(grid_px)
        self._tables = [self._table(i, slope_span_px) for i in range(2)]

    # --- θ of pixels ----------------------------------------------------------------
    def theta_pixels(self, i: int, pixels: np.ndarray) -> np.ndarray:
        """θ [rad] of pixels (n, 2) of camera i."""
        cam = self.rig.cameras[i]
        p = np.atleast_2d(np.asarray(pixels, float))
        d_cam = np.stack([(p[:, 0] - cam.cx) / cam.fx, (p[:, 1] - cam.cy) / cam.fy, np.ones(len(p))], axis=1)
        d = d_cam @ cam.rotation.T
        n = np.cross(self._bh, d)
        return np.arctan2(n @ self._e2, n @ self._e1)

    def theta_pixel(self, i: int, pixel: np.ndarray) -> float:
        """θ [rad] of one pixel: :meth:`theta_pixels`' arithmetic on a (1, ·) row, without the
        stacking and ``np.cross``' generality (the tracker asks for two pixels a step)."""
        cam = self.rig.cameras[i]
        u, v = np.asarray(pixel, float).reshape(2).tolist()
        d0, d1, d2 = (np.array([[(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0]]) @ cam.rotation.T)[0].tolist()
        b0, b1, b2 = self._bh_list
        n = np.array([[b1 * d2 - b2 * d1, b2 * d0 - b0 * d2, b0 * d1 - b1 * d0]])  # np.cross(b̂, d)
        return float(np.arctan2(n @ self._e2, n @ self._e1)[0])

    def epipolar_error(self, y: np.ndarray) -> float:
        """δ = θ_2(y_2) − θ_1(y_1) [rad] of a corresponding pixel pair y = [u1, v1, u2, v2]:
        G_q's epipolar error there (0 for an exact model)."""
        y = np.asarray(y, float)
        return self.theta_pixel(1, y[2:]) - self.theta_pixel(0, y[:2])

    def _table(self, i: int, span: float) -> dict[str, np.ndarray | float | bool]:
        c = self.contours[i]
        L = c.length
        n = max(int(math.ceil(L / self.h)), 4)
        h = L / n
        s = np.arange(n + (0 if c.closed else 1)) * h
        P = c.point_at(s)
        th = self.theta_pixels(i, P)
        # Slope along the curve: central difference over ±span (clipped at an open curve's ends).
        sp = c.point_at(s + span) if c.closed else c.point_at(np.minimum(s + span, L))
        sm = c.point_at(s - span) if c.closed else c.point_at(np.maximum(s - span, 0.0))
        ds = np.full(len(s), 2.0 * span) if c.closed else (np.minimum(s + span, L) - np.maximum(s - span, 0.0))
        slope = (self.theta_pixels(i, sp) - self.theta_pixels(i, sm)) / ds
        # |∇θ| in the image: θ's change per pixel across the epipolar lines.
        gx = self.theta_pixels(i, P + [0.5, 0.0]) - self.theta_pixels(i, P - [0.5, 0.0])
        gy = self.theta_pixels(i, P + [0.0, 0.5]) - self.theta_pixels(i, P - [0.0, 0.5])
        grad = np.hypot(gx, gy)
        cond = np.clip(np.abs(slope) / np.maximum(grad, 1e-300), 0.0, 1.0)
        T = {"s": s, "h": h, "L": L, "closed": c.closed, "theta": th, "slope": slope, "grad": grad, "cond": cond}
        if c.closed:  # the wrap-around sample, appended once
            T = {k: (np.append(v, L if k == "s" else v[0]) if isinstance(v, np.ndarray) else v) for k, v in T.items()}
        return T

    # --- tables along the contours ---------------------------------------------------
    def _interp(self, i: int, key: str, s: float | np.ndarray) -> np.ndarray:
        T = self._tables[i]
        if T["closed"]:
            # One arc length (most calls): float % is np.mod's arithmetic (fmod, then + L
            # where the signs differ), without the ufunc.
            if type(s) is float or type(s) is np.float64:
                return np.interp(s % T["L"], T["s"], T[key])
            return np.interp(np.mod(s, T["L"]), T["s"], T[key])
        return np.interp(s, T["s"], T[key])

    def theta(self, i: int, s: float | np.ndarray) -> np.ndarray:
        """θ_i at arc length(s) s of image contour i [rad]."""
        return self._interp(i, "theta", s)

    def slope(self, i: int, s: float | np.ndarray) -> np.ndarray:
        """dθ_i/ds_i [rad/px]."""
        return self._interp(i, "slope", s)

    def conditioning(self, i: int, s: float | np.ndarray) -> np.ndarray:
        """|sin| of the angle between image contour i and the epipolar line at s, in [0, 1]."""
        return self._interp(i, "cond", s)

    def grad(self, i: int, s: float | np.ndarray) -> np.ndarray:
        """|∇θ_i| [rad/px] at s: converts θ differences to pixels across the epipolar lines."""
        return self._interp(i, "grad", s)

    def grid(self, i: int) -> float:
        return float(self._tables[i]["h"])

    def clip(self, i: int, s: float) -> float:
        T = self._tables[i]
        return s if T["closed"] else min(max(s, 0.0), T["L"])

    def roots(self, i: int, target: float, lo: float, hi: float) -> list[tuple[float, float]]:
        """Arc lengths s in [lo, hi] (unwrapped) where θ_i(s) = target, with the slope there."""
        h = self.grid(i)
        if not self._tables[i]["closed"]:
            lo, hi = self.clip(i, lo), self.clip(i, hi)
        if hi - lo < h:
            return []
        s = np.linspace(lo, hi, int(math.ceil((hi - lo) / h)) + 1)
        f = self.theta(i, s) - target
        k = np.flatnonzero((f[:-1] <= 0) != (f[1:] <= 0))
        out = []
        for j in k:
            a, b = f[j], f[j + 1]
            x = s[j] + (s[j + 1] - s[j]) * (a / (a - b)) if a != b else s[j]
            out.append((float(x), float((b - a) / (s[j + 1] - s[j]))))
        return out


@dataclass(frozen=True)
class WholeCurveMap:
    """A closed contour pair's correspondence s_1 → s_2 as a whole (:func:`whole_curve_map`),
    sampled where both images cross the epipolar lines well. Coarse: G_q's epipolar error is
    not known away from the tip, so it tells *which* of several epipolar partners corresponds
    (on a self-crossing image they lie on different strands, tens of px apart), not exactly
    where it lies.

    Attributes:
        s1: (n,) arc lengths on image 1, unwrapped, increasing over one loop [px].
        t2: (n,) orientation · s_2 on image 2, unwrapped, increasing over one loop [px].
        orientation: +1 if s_2 increases with s_1, else −1.
        lengths: the two contours' lengths [px].
    """

    s1: np.ndarray
    t2: np.ndarray
    orientation: int
    lengths: tuple[float, float]

    def partner(self, i: int, s: float) -> float:
        """The other image's arc length (in [0, its length)) paired with image i's ``s`` [px]."""
        L1, L2 = self.lengths
        o = self.orientation
        if i == 0:
            x, y, Lx, Ly, q = self.s1, self.t2, L1, L2, float(s)
        else:
            x, y, Lx, Ly, q = self.t2, self.s1, L2, L1, float(o * s)
        q = x[0] + (q - x[0]) % Lx  # one period of the periodic extension below
        xp = np.concatenate([x - Lx, x, x + Lx])
        yp = np.concatenate([y - Ly, y, y + Ly])
        v = float(np.interp(q, xp, yp))
        return (o * v) % L2 if i == 0 else v % L1


def whole_curve_map(coord: "EpipolarCoordinate", orientation: int, min_conditioning: float,
                    step_px: float = 3.0, max_candidates: int = 6) -> WholeCurveMap | None:
    """The correspondence of two closed image contours as a whole, or None where it cannot be
    told: every well-conditioned sample of image 1 (every ``step_px``) has as candidates its
    epipolar partners on image 2 (roots of θ_2 = θ_1, slope agreeing with ``orientation``,
    conditioned at least ``min_conditioning``); a dynamic programme picks one per sample so
    that the partners run once round image 2, monotonically, at the rate closest to steady
    (cost: the squared log-ratio of each step's Δs_2 to the mean rate's). This is the paper's
    assumption used globally: the two images show the same curve as a whole. A ghost partner
    (another strand on the same epipolar line) is a jump of tens of px in s_2 for a few px in
    s_1, and a path through one must jump back.

    None where fewer than 8 samples have a partner, or the chosen path does not go round
    image 2 exactly once (within a quarter of its length), or it jumps anywhere (a step of
    more than 4× the mean rate plus 10 px): then only the other strand's partners were
    conditioned over a stretch, and the map would guess."""
    if not (coord.contours[0].closed and coord.contours[1].closed):
        return None
    L1, L2 = float(coord.contours[0].length), float(coord.contours[1].length)
    xs = np.arange(0.0, L1, step_px)
    xs = xs[coord.conditioning(0, xs) >= min_conditioning]
    if len(xs) < 8:
        return None
    h = coord.grid(1)
    g = np.linspace(0.0, L2, int(math.ceil(L2 / h)) + 1)
    cross, roots, rise = _grid_roots(g, coord.theta(1, g), coord.theta(0, xs))
    ok = cross & (rise * (coord.slope(0, xs) * orientation)[:, None] > 0)
    cand_t = []
    keep = []
    for i in range(len(xs)):
        r = roots[i, ok[i]]
        r = r[coord.conditioning(1, r) >= min_conditioning]
        if len(r) == 0 or len(r) > max_candidates:
            continue
        keep.append(i)
        cand_t.append((orientation * r) % L2)
    if len(keep) < 8:
        return None
    s1 = xs[keep]
    # Start the cycle at the sample with the fewest candidates.
    k0 = int(np.argmin([len(c) for c in cand_t]))
    order = list(range(k0, len(s1))) + list(range(k0))
    s1o = s1[order]
    T = [cand_t[k] for k in order]
    rate = L2 / L1
    a = 4.0  # [px] so a near-zero step is not an infinite log-ratio

    def step_cost(t_from: np.ndarray, t_to: np.ndarray, ds1: float) -> np.ndarray:
        dt = (t_to[None, :] - t_from[:, None]) % L2
        return np.log((dt + a) / (rate * ds1 + a)) ** 2

    # The cheapest path through the samples' candidates: from sample k a step may skip up to
    # ``max_skip`` samples (a partner missed where image 2 is ill-conditioned), at
    # ``skip_cost`` each; a strand switch (a jump of tens of px) costs more than a few skips.
    n, max_skip, skip_cost = len(T), 16, 0.3
    best = None
    for j0 in range(len(T[0])):
        cost = [np.full(len(T[0]), np.inf)]
        cost[0][j0] = 0.0
        back: list[tuple[np.ndarray, np.ndarray]] = [(np.zeros(len(T[0]), int), np.zeros(len(T[0]), int))]
        for k in range(1, n + 1):  # k = n: back to the start sample, one loop on
            tk = T[k % n] if k < n else T[0][j0:j0 + 1]
            top = np.full(len(tk), np.inf)
            arg_k, arg_j = np.zeros(len(tk), int), np.zeros(len(tk), int)
            for d in range(1, max_skip + 2):
                p = k - d
                if p < 0:
                    break
                c = step_cost(T[p], tk, float((s1o[k % n] - s1o[p]) % L1) or L1)
                tot = cost[p][:, None] + c + skip_cost * (d - 1)
                j = np.argmin(tot, axis=0)
                v = tot[j, np.arange(len(tk))]
                better = v < top
                top[better], arg_k[better], arg_j[better] = v[better], p, j[better]
            cost.append(top)
            back.append((arg_k, arg_j))
        if best is None or cost[n][0] < best[0]:
            best = (float(cost[n][0]), j0, back)
    if best is None or not math.isfinite(best[0]):
        return None
    _, j0, back = best
    nodes = []
    k, j = n, 0
    while k > 0:
        pk, pj = int(back[k][0][j]), int(back[k][1][j])
        nodes.append((pk, pj))
        k, j = pk, pj
    nodes.reverse()  # from (0, j0) to the last sample before the loop closes
    s1o = s1o[[k for k, _ in nodes]]
    t = np.array([T[k][j] for k, j in nodes])
    dt = np.diff(np.concatenate([t, t[:1]])) % L2
    if abs(float(dt.sum()) - L2) > 0.25 * L2:
        return None
    # A path that had to jump (a stretch where only another strand's partners are conditioned)
    # is no evidence of which strand corresponds there: no map.
    d1 = np.diff(np.concatenate([s1o, s1o[:1] + L1])) % L1
    if np.any(dt > 4.0 * rate * d1 + 10.0):
        return None
    t_un = t[0] + np.concatenate([[0.0], np.cumsum(dt[:-1])])
    s1_un = np.where(s1o < s1o[0], s1o + L1, s1o)  # one loop from the start sample on
    return WholeCurveMap(s1_un, t_un, int(orientation), (L1, L2))


@dataclass(frozen=True)
class Pairing:
    """The partner of a set-point in image 1.

    Attributes:
        s2: arc length on image contour 2 (unwrapped like the caller's) [px].
        mode: ``"matched"`` (epipolar root, well conditioned), ``"interpolated"`` (across a
            tangency zone between conditioned pairs), ``"end"`` (no conditioned pair left before
            an open contour's end: interpolated towards the images' end points, which
            correspond), ``"extrapolated"`` (no conditioned pair ahead within reach: the map's
            last slope carried on). A zone with ``"end"`` or ``"extrapolated"`` pairs is
            unconfirmed (:attr:`Zone.extrapolated`).
        conditioning: the smaller conditioning of the two images at the pair, in [0, 1].
    """

    s2: float
    mode: str
    conditioning: float


def _exit_blend(s1: np.ndarray, d1: int, s1_start: float, s1_end: float) -> np.ndarray:
    """How much of a zone's exit jump is blended into its interpolated pairs at image-1 arc
    lengths ``s1`` [px]: linearly from 0 at the zone's start to 1 at its end (1 throughout a
    zone of no length)."""
    X = d1 * (s1_end - s1_start)
    x = d1 * (np.asarray(s1, dtype=float) - s1_start)
    return np.clip(x / X, 0.0, 1.0) if X > 1e-9 else np.ones_like(x)


def _weak_match_excess(weak, d1: int, s1_start: float, s1_end: float, jump: float) -> float:
    """The weak matches' largest excess [px] over twice their expected error, against the
    zone's interpolated pairs corrected by the exit's ``jump`` (:func:`_exit_blend`, as
    :meth:`CorrespondenceTracker._tip_deviation` corrects them); ``jump`` 0: against the
    interpolation itself (:attr:`Zone.inconsistency_px`). 0 without weak matches. ``weak``:
    ((s1, interpolated s2, weak match s2, twice its expected error), ...) [px]."""
    if not weak:
        return 0.0
    W = np.asarray(weak, dtype=float)
    u = _exit_blend(W[:, 0], d1, s1_start, s1_end)
    return float(max(0.0, np.max(np.abs(W[:, 1] + jump * u - W[:, 2]) - W[:, 3])))


@dataclass(frozen=True)
class Zone:
    """A stretch of image 1 followed without a conditioned epipolar match.

    Attributes:
        s1_start, s1_end: its ends on image contour 1 (unwrapped) [px].
        exit_jump_px: on leaving it, the matched partner minus where the interpolation was
            heading [px along image 2]; NaN while the zone is still open.
        extrapolated: part of it had no conditioned pair within reach ahead (the map's slope
            carried on, or interpolated to an open contour's end pair): unconfirmed.
        drift_px: the largest error of the pair past the zone (the interpolation's far anchor)
            while the tip crossed it, judged on leaving by the match at the same place with the
            δ measured since, and weighted by its share in that step's set-point [px along
            image 2]; NaN while open.
        unanchored: the pass began inside it (contact in a tangency zone), so its entry pair
            was never confirmed by a conditioned match.
        inconsistency_px: the most the interpolation strayed from the weak (ill-conditioned)
            matches inside the zone beyond twice their expected error (``noise_px`` over the
            conditioning) [px along image 2].
        tip_deviation_px: how far the tip itself was off the map while it crossed the zone and
            the stretch past it (:data:`TIP_EVIDENCE_MARGIN` zone lengths): its own pixels
            (the two feet of one point) against the set-point pairs with the exit's correction
            blended in [px along image 2], the largest of a running median of
            :data:`TIP_EVIDENCE_MEDIAN` samples; NaN until the tip has crossed it (or where no
            sample was taken).
        tip_samples: that deviation along the way, ((s1 [px, image 1], deviation [px],
            deviation [mm] in depth, NaN where the caller gave no scale), ...).
        refit_inconsistency_px: :attr:`inconsistency_px` against the map re-fitted with the
            exit's jump (blended in along the zone, the map the tip's samples are measured
            against) [px along image 2]: where it is large, the zone's weak matches contradict
            that map too, and the tip's samples cannot vouch for the zone.
        degenerate_px: its length less the part that only G_q held ill-conditioned while the
            learnt geometry, trusted on leaving it, held it conditioned [px]; NaN (the whole
            length counts) while open or where the learner trusts no geometry. A zone is the
            union of G_q's ill-conditioned stretch and the learnt one
            (:meth:`CorrespondenceTracker._cond`); the stretch only G_q calls a tangency is not
            one the true geometry cannot check.
    """

    s1_start: float
    s1_end: float
    exit_jump_px: float
    extrapolated: bool
    drift_px: float = 0.0
    unanchored: bool = False
    inconsistency_px: float = 0.0
    tip_deviation_px: float = math.nan
    tip_samples: tuple = ()
    refit_inconsistency_px: float = 0.0
    degenerate_px: float = math.nan

    @property
    def evidence_px(self) -> float:
        """The zone's pairing uncertainty as observed: the largest of the exit jump, the drift
        and the inconsistency [px]; NaN while open."""
        return max(abs(self.exit_jump_px), self.drift_px, self.inconsistency_px)

    @property
    def length_px(self) -> float:
        return abs(self.s1_end - self.s1_start)

    @property
    def judged_length_px(self) -> float:
        """The length the verdict's ``max_zone_fraction`` test judges [px]: :attr:`degenerate_px`
        where set, else the whole zone."""
        return self.degenerate_px if math.isfinite(self.degenerate_px) else self.length_px


class CorrespondenceTracker:
    """The online correspondence map s_1 → s_2 while following (see the module docstring).

    Args:
        coord: the epipolar coordinate of the two image contours.
        directions: the heading in each image (+1: increasing s), fixed for one pass.
        min_conditioning: sine of the smallest angle between an image contour and the epipolar
            lines at which θ-matching is trusted.
        max_zone_px: how far ahead along image 1 a conditioned pair is looked for [px].
        delta_span_px: the shortest span of travel in s_1 over which the tip's δ is fitted [px].
        max_history: the most δ samples kept.
        delta_levels: how many doublings of ``delta_span_px`` δ's fit may use.
        exit_factor: the pair beyond a zone that anchors the interpolation (and the contact
            pair, to anchor the map) must be conditioned at least ``exit_factor ×
            anchor_conditioning`` in both images.
        anchor_conditioning: the base of that requirement (default ``min_conditioning``). The
            controller keeps it at ``controller.min_conditioning`` when the matching threshold is
            lowered for exact measurements (:func:`matching_conditioning`): an exit pair is
            matched far ahead of the tip, where a low-conditioned root may lie on another
            strand of a knot's image (family knot #6, 20° model: an exit at 0.2 sent the
            pair 113 px astray and the episode ended ``stuck``).
        noise_px: the assumed error of the image contours across the epipolar lines [px]
            (a match's error is noise / conditioning: it weighs the smoothing and the in-zone
            consistency check).
        degree_test: δ's fit keeps its slope and curvature terms only where each lowers the
            residual by more than this many residual variances (:meth:`_lowest_degree_fit`).
        use_tangency: interpolate a zone through its tangency pair (fact 4 of the module
            docstring); False keeps the plain anchor → exit interpolation.
        knot_half_px: the shortest half-window of the cubic fit that locates an extremum of θ,
            also its first, curvature-measuring fit [px].
        knot_radius_frac: the fit's half-window as a fraction of the contour image's radius of
            curvature relative to the epipolar lines at the extremum [–].
        knot_max_half_px: the longest half-window [px].
        knot_max_error_px: an extremum located less precisely than this (the fitted slope's
            noise over the curvature) is not used [px].
        learner: an :class:`~stereo_servo.fundamental.EpipolarLearner` (fed by the controller)
            whose coordinate, while it has one, gives the tangency pair and the pair past a
            zone (fact 6 of the module docstring); None: G_q's coordinate and δ only.
    """

    def __init__(self, coord: EpipolarCoordinate, *, min_conditioning: float = 0.2, max_zone_px: float = 200.0,
                 delta_span_px: float = 30.0, noise_px: float = 0.05, max_history: int = 400,
                 exit_factor: float = 2.0, delta_levels: int = 3, smooth_px: float = 20.0,
                 sample_conditioning: float = 0.08, degree_test: float = 9.0, use_tangency: bool = True,
                 knot_half_px: float = 10.0, knot_radius_frac: float = 0.25, knot_max_half_px: float = 40.0,
                 knot_max_error_px: float = 0.5, learner=None, anchor_conditioning: float | None = None) -> None:
        self.coord = coord
        self.learner = learner
        self.use_tangency = bool(use_tangency)
        self.knot_half_px = float(knot_half_px)
        self.knot_max_error_px = float(knot_max_error_px)
        self.knot_radius_frac = float(knot_radius_frac)
        self.knot_max_half_px = float(knot_max_half_px)
        self.min_conditioning = float(min_conditioning)
        self.anchor_conditioning = float(min_conditioning if anchor_conditioning is None else anchor_conditioning)
        self.max_zone_px = float(max_zone_px)
        self.delta_span_px = float(delta_span_px)
        self.max_history = int(max_history)
        self.exit_factor = float(exit_factor)
        self.delta_levels = int(delta_levels)
        self.smooth_px = float(smooth_px)
        self.sample_conditioning = float(sample_conditioning)
        self.degree_test = float(degree_test)
        # The tip's δ samples (s1, δ), oldest first: the first ``_n_hist`` rows of a buffer of
        # 4 × max_history + 1 (trimmed to the newest max_history when full), so a step's fit
        # reads a slice instead of converting a list of tuples.
        self._hbuf = np.empty((4 * self.max_history + 1, 2))
        self._n_hist = 0
        self._dm_key = -1
        self._dm = (0.0, 0.0, 0.0, 0.0)
        self.noise_px = float(noise_px)
        self.dirs = (1, 1)
        self.anchor: tuple[float, float, float] | None = None  # (s1, s2, ds2/ds1 in progress units)
        self.last: tuple[float, float] | None = None
        self.zones: list[Zone] = []
        self._last_exit: tuple[float, float, float] | None = None
        self._zone: dict | None = None
        # Closed zones the tip has not yet crossed (with the stretch past them): their pairs,
        # the tip's feet, and where their evidence ends (:meth:`observe_feet`).
        self._pending: list[dict] = []
        self._recent: list[tuple[float, float, float]] = []  # the last matched pairs

    def start(self, s1: float, s2: float, directions: tuple[int, int]) -> None:
        """Begin a pass at the corresponding pair (s1, s2) (the tip's feet at contact)."""
        for p in list(self._pending):  # the previous pass's zones: judged on what was seen
            self._finish(p)
        self.dirs = (int(directions[0]), int(directions[1]))
        self.last = (float(s1), float(s2))
        m = self._slope_ratio(s1, s2)
        cond = self._pair_cond(s1, s2)
        self.anchor = (float(s1), float(s2), m if m is not None else self._length_ratio())
        if m is None or cond < self.exit_factor * self.anchor_conditioning:
            # The contact pair is only as good as the images' depth resolution there: trust it
            # as an anchor only where the contour crosses the epipolar lines well.
            # Contact inside a tangency zone: the tip's feet need not correspond there (the
            # ghost branch touches C at the tangency), so mark the zone: its entry was never
            # confirmed by the images. The map's slope comes from the first well-conditioned
            # pair behind; the interpolation still starts at the contact pair, where the tip
            # is: a Hermite from the pair behind ignored it, and the first set-point of a
            # 40-mm circle lay 8 px behind the tip in image 2 (an 80-mm ellipse's 20 px), a
            # pair the law could not reach, and the episode ended stuck.
            self.anchor = None
            self._fallback_anchor = (float(s1), float(s2), self._length_ratio())
            self.dirs = (-self.dirs[0], -self.dirs[1])
            back = self._exit_pair(float(s1))
            self.dirs = (int(directions[0]), int(directions[1]))
            if back is not None:
                # Interpolate on from the contact pair itself (the tip was on both image
                # curves there), at the slope of the conditioned map behind it.
                self.anchor = (float(s1), float(s2), back[2])
                self._fallback_anchor = self.anchor
            # The zone starts where the tip does: the stretch behind the contact is followed
            # at the end of the pass (a closed contour's chain closes there) and judged then,
            # as a zone of its own; counting it here too put a rendered circle whose
            # re-traversal of it was confirmed (0.09 px) at 9.7% unverified.
            self._zone = {"s1_start": float(s1), "extrapolated": False,
                          "unanchored": True, "pred": (float(s1), float(s2)),
                          "slope": self._fallback_anchor[2]}
        else:
            self._fallback_anchor = self.anchor

    def _length_ratio(self) -> float:
        c1, c2 = self.coord.contours
        return c2.length / c1.length

    def observe_tip(self, y: np.ndarray, s1: float) -> float:
        """Record the tip's epipolar error δ [rad] (its two pixels y (4,) correspond) at its
        foot s1 on image contour 1; returns δ's local fit at s1."""
        n = self._n_hist
        self._hbuf[n] = (float(s1), self.coord.epipolar_error(y))
        n += 1
        if n > 4 * self.max_history:
            self._hbuf[: self.max_history] = self._hbuf[n - self.max_history : n].copy()
            n = self.max_history
        self._n_hist = n
        return self.delta_at(s1)

    @property
    def wants_feet(self) -> bool:
        """Whether :meth:`observe_feet` would record anything now: a zone is open, or the tip
        has not yet crossed a closed one and the stretch past it."""
        return self.last is not None and (self._zone is not None or bool(self._pending))

    def observe_feet(self, s1: float, s2: float, mm_per_px: float = math.nan) -> None:
        """Record the tip's feet on both image contours [px] (the two images of one point) for
        the tip's own evidence of the zones it is crossing (:attr:`Zone.tip_deviation_px`);
        ``mm_per_px``: what a pixel of image-2 shift along the epipolar line costs in depth
        there [mm] (NaN: not known)."""
        if self.last is None:
            return
        s1, s2 = self._unwrap(0, s1, self.last[0]), self._unwrap(1, s2, self.last[1])
        sample = (s1, s2, float(mm_per_px))
        if self._zone is not None:
            self._zone.setdefault("tip", []).append(sample)
        for p in list(self._pending):
            p["tip"].append(sample)
            if p["d1"] * (s1 - p["s1_end"]) > p["margin"]:
                self._finish(p)

    def _unwrap(self, i: int, s: float, ref: float) -> float:
        c = self.coord.contours[i]
        s = float(s)
        return s + c.length * round((ref - s) / c.length) if c.closed else s

    def _tip_deviation(self, p: dict) -> tuple[float, tuple]:
        """The tip's largest deviation [px along image 2] from the zone's map and its samples
        (see :attr:`Zone.tip_deviation_px`) on the samples taken so far."""
        if not p["tip"]:
            return math.nan, ()
        P = np.asarray(p["pairs"], dtype=float)
        T = np.asarray(p["tip"], dtype=float)
        d1, a1 = p["d1"], p["s1_start"]
        X = d1 * (p["s1_end"] - a1)
        x = d1 * (P[:, 0] - a1)
        # The interpolated pairs corrected by the exit's jump, blended in along the zone; the
        # matched ones (the exit and past it) as they are.
        u = _exit_blend(P[:, 0], d1, a1, p["s1_end"])
        m2 = P[:, 1] + np.where(P[:, 2] > 0, p["jump"] * u, 0.0)
        order = np.argsort(x, kind="stable")
        x, m2 = x[order], m2[order]
        xt = d1 * (T[:, 0] - a1)
        keep = (xt >= x[0]) & (xt <= x[-1]) & (xt <= X + p["margin"])
        if not keep.any():
            return math.nan, ()
        s1, mmpp = T[keep, 0], T[keep, 2]
        dev = np.abs(T[keep, 1] - np.interp(xt[keep], x, m2))
        k = TIP_EVIDENCE_MEDIAN
        if len(dev) >= k:
            dev = np.median(np.lib.stride_tricks.sliding_window_view(dev, k), axis=1)
            s1, mmpp = s1[k // 2 : k // 2 + len(dev)], mmpp[k // 2 : k // 2 + len(dev)]
        return float(dev.max()), tuple(zip(s1.tolist(), dev.tolist(), (dev * mmpp).tolist()))

    def _judged(self, p: dict) -> Zone:
        dev, samples = self._tip_deviation(p)
        return replace(self.zones[p["index"]], tip_deviation_px=dev, tip_samples=samples)

    def _finish(self, p: dict) -> None:
        self._pending.remove(p)
        self.zones[p["index"]] = self._judged(p)

    def judged_zones(self) -> list[Zone]:
        """The closed zones, each with the tip's evidence so far (a zone the tip is still
        crossing, or the stretch past it, judged on the samples taken until now)."""
        zones = list(self.zones)
        for p in self._pending:
            zones[p["index"]] = self._judged(p)
        return zones

    def delta_model(self) -> tuple[float, float, float, float]:
        """Cached :meth:`_delta_model` (one fit per new δ sample)."""
        key = self._n_hist
        if self._dm_key != key:
            self._dm = self._delta_model()
            self._dm_key = key
        return self._dm

    def delta_extrapolation_error(self, s1: float | np.ndarray) -> float | np.ndarray:
        """A scale [rad] of δ's extrapolation error at s1: the fit's quadratic term, which the
        tangent-line extrapolation leaves out."""
        s_now, _, _, curv = self.delta_model()
        return abs(curv) * (np.asarray(s1) - s_now) ** 2

    def _delta_model(self) -> tuple[float, float, float, float]:
        """(s_now, δ(s_now), dδ/ds_1, d²δ/ds_1²/2) from the tip's δ history: a quadratic fit in
        s_1 evaluated at the newest sample (no time lag), over a span chosen by the data.

        Longer spans average more measurement noise, shorter ones follow a model error that
        varies along the contour. Spans double from ``delta_span_px``; the longest is kept whose
        value at s_now stays within the confidence intervals of every shorter one (the
        intersection-of-confidence-intervals rule), with the noise level estimated from each
        span's quadratic residual. Each span's fit keeps only the terms its data support
        (:meth:`_lowest_degree_fit`). An exact model (δ ≡ 0 plus noise) ends on a constant
        over the longest span; a strongly varying δ (a 20° model error) on a quadratic over
        the shortest."""
        n = self._n_hist
        if not n:
            return 0.0, 0.0, 0.0, 0.0
        h = self._hbuf[max(n - self.max_history, 0) : n]
        s_now = float(h[-1, 0])
        S = h[:, 0] - s_now
        D = h[:, 1]
        aS = np.abs(S)
        near = aS <= self.delta_span_px
        Sn = S[near]
        if len(Sn) < 8 or Sn.max() - Sn.min() < 0.3 * self.delta_span_px:  # np.ptp
            return s_now, float(D[-min(len(D), 5):].mean()), 0.0, 0.0
        best, lo, hi = None, -math.inf, math.inf
        span = self.delta_span_px
        for _ in range(self.delta_levels):
            keep = aS <= span
            x, d = S[keep] / span, D[keep]
            if len(x) < 8 or x.max() - x.min() < 0.6:  # np.ptp
                break
            A = np.empty((len(x), 3))  # np.stack([1, x, x²], axis=1)
            A[:, 0] = 1.0
            A[:, 1] = x
            A[:, 2] = x * x
            c, var0 = self._lowest_degree_fit(A, d)
            half = 2.0 * math.sqrt(var0)
            lo, hi = max(lo, c[0] - half), min(hi, c[0] + half)
            if lo > hi and best is not None:
                break
            best = (float(c[0]), float(c[1]) / span, float(c[2]) / span**2)
            span *= 2.0
        if best is None:
            return s_now, float(D[-min(len(D), 5):].mean()), 0.0, 0.0
        return s_now, *best

    def _lowest_degree_fit(self, A: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, float]:
        """δ's coefficients [1, x, x²] over one span with only the terms the data support,
        and the variance of the fit's value at s_now (σ² (AᵀA)⁻¹[0, 0] over the kept terms).

        A term is kept when it lowers the residual sum of squares by more than
        ``degree_test`` σ² (an F-test at about 3σ), σ² being the residual variance of the full
        quadratic. An exact model's δ is zero plus the tip's measurement noise (rendered:
        0.054 px per sample, correlated over a few steps): its quadratic fit, evaluated at the
        newest sample (the window's edge), swung ±0.09 px with a slope of ±0.016 px/px, and
        the tracker carried that slope 35 px ahead to a tangency zone's far anchor, a pairing
        error of 0.9 px there, 2 mm off the contour in 3-D (a rendered 51-mm circle at 36°
        ended ``completed`` with p95 1.6 mm). The constant fit keeps δ ≈ 0 there. A 20° model
        error varies δ by ±1.6 px around the contour: its slope and curvature pass the test."""
        # The normal equations once; each lower degree is a leading block of them, solved
        # in closed form (a few floats: numpy's per-call overhead would dominate), and
        # RSS_k = dᵀd − c_kᵀ (A_kᵀ d). (x = S/span lies in [−1, 0]: well conditioned.)
        (g00, g01, g02), (_, g11, g12), (_, _, g22) = (A.T @ A).tolist()
        b0, b1, b2 = (A.T @ d).tolist()
        dd = float(d @ d)
        c1 = (b0 / g00,)
        det2 = g00 * g11 - g01 * g01
        c2 = ((b0 * g11 - b1 * g01) / det2, (g00 * b1 - g01 * b0) / det2)
        m00, m01, m02 = g11 * g22 - g12 * g12, g02 * g12 - g01 * g22, g01 * g12 - g02 * g11  # adjugate, row 0
        m11, m12, m22 = g00 * g22 - g02 * g02, g01 * g02 - g00 * g12, g00 * g11 - g01 * g01
        det3 = g00 * m00 + g01 * m01 + g02 * m02
        c3 = ((m00 * b0 + m01 * b1 + m02 * b2) / det3, (m01 * b0 + m11 * b1 + m12 * b2) / det3,
              (m02 * b0 + m12 * b1 + m22 * b2) / det3)
        rss = (dd - c1[0] * b0, dd - c2[0] * b0 - c2[1] * b1, dd - c3[0] * b0 - c3[1] * b1 - c3[2] * b2)
        sig2 = max(rss[2], 0.0) / max(len(d) - 3, 1)
        k = 1
        while k < 3 and rss[k - 1] - rss[k] > self.degree_test * sig2:
            k += 1
        c = np.zeros(3)
        c[:k] = (c1, c2, c3)[k - 1]
        inv00 = (1.0 / g00, g11 / det2, m00 / det3)[k - 1]
        return c, inv00 * sig2

    def delta_at(self, s1: float) -> float:
        """δ [rad] predicted at arc length s1 on image 1 (the local fit's tangent line)."""
        s_now, d0, d1, _ = self.delta_model()
        return d0 + d1 * (s1 - s_now)

    # --- the map ------------------------------------------------------------------------
    def _slope_ratio(self, s1: float, s2: float, coord=None) -> float | None:
        """ds_2/ds_1 in progress units (> 0 for a consistent pair) where both are conditioned
        (:meth:`_cond`: under G_q, and the learnt geometry where trusted). With ``coord`` (a
        learnt geometry's coordinate) its slopes, no δ'."""
        c = self.coord
        if self._pair_cond(s1, s2) < self.min_conditioning:
            return None
        # θ_2(φ(s_1)) = θ_1(s_1) + δ(s_1)  ⇒  φ' = (θ_1' + δ') / θ_2'.
        m_coord, dd = (c, self.delta_model()[2]) if coord is None else (coord, 0.0)
        m = (float(m_coord.slope(0, s1)) + dd) / float(m_coord.slope(1, s2)) * self.dirs[0] * self.dirs[1]
        return m if m > 0 else None

    def _anchor_slope(self, m: float | None, cond: float, last: float) -> float:
        """The slope a new matched pair anchors the map with: its own ``m`` (None: ``last``).

        Below the anchors' conditioning (a threshold lowered for exact measurements) the slope
        (θ_1' + δ')/θ_2' is a ratio of two small numbers, more ill-conditioned than the match
        itself: family knot #6 (20° model) entered a zone with a match at 0.13 whose slope was
        6.1 against 0.97 one step (0.7 px) before; the zone was interpolated 4 px off at once,
        its exit, searched along that slope, landed on another strand, and the episode ended
        ``stuck``. The map is smooth, so there a slope is kept only within a factor 2 of the
        last one; keeping the last well-conditioned slope instead regardless was worse on the
        ordinary tangencies (the map's slope changes fastest there: the exact family's median
        p95 0.026 → 0.029 mm). The bound is against the last slope kept, so a run of
        low-conditioned matches could walk it by up to 2× a step; the families never did
        (each such run is a few steps into a zone)."""
        if m is None:
            return last
        if cond >= self.anchor_conditioning or 0.5 * last <= m <= 2.0 * last:
            return m
        return last

    def _match(self, s1: float, guess: float, reach: float, min_cond: float | None = None,
               coord=None) -> float | None:
        """The conditioned root (image 2's conditioning ≥ ``min_cond``, default
        ``min_conditioning``) of θ_2 = θ_1(s1) + δ nearest ``guess`` within ``reach`` whose
        slope agrees in sign with image 1's (in progress units). With ``coord`` (a learnt
        geometry's coordinate) the root of θ̂_2 = θ̂_1(s1), no δ. The conditioning is
        :meth:`_cond`'s either way."""
        min_cond = self.min_conditioning if min_cond is None else min_cond
        c = self.coord
        m = c if coord is None else coord
        target = float(m.theta(0, s1)) + (self.delta_at(s1) if coord is None else 0.0)
        sgn = math.copysign(1.0, float(m.slope(0, s1)) * self.dirs[0])
        best = None
        for s2, sl in m.roots(1, target, guess - reach, guess + reach):
            if sl * self.dirs[1] * sgn <= 0 or float(self._cond(1, s2)) < min_cond:
                continue
            if best is None or abs(s2 - guess) < abs(best - guess):
                best = s2
        return best

    def match_inverse(self, s2: float, guess: float, lo: float, hi: float) -> float | None:
        """The map read backwards: the conditioned root s1 in [lo, hi] of θ_1 = θ_2(s2) − δ
        nearest ``guess`` whose slope agrees in sign with image 2's (in progress units), or
        None. No bookkeeping: the tracker's state is unchanged."""
        c = self.coord
        if float(self._cond(1, s2)) < self.min_conditioning:
            return None
        target = float(c.theta(1, s2)) - self.delta_at(guess)
        sgn = math.copysign(1.0, float(c.slope(1, s2)) * self.dirs[1])
        best = None
        for r, sl in c.roots(0, target, lo, hi):
            if sl * self.dirs[0] * sgn <= 0 or float(self._cond(0, r)) < self.min_conditioning:
                continue
            if best is None or abs(r - guess) < abs(best - guess):
                best = r
        return best

    def _smoothed(self, s1: float, guess: float, slope: float) -> float | None:
        """The map at s1 from a weighted local cubic fit s_2(s_1) to epipolar matches over
        ±``smooth_px`` around s1 (weights cond² × tricube kernel: a match's error is the
        contours' cross-curve error over its conditioning). In a tangency zone the matches are
        weightless and the fit interpolates between both sides; elsewhere it averages the
        measured contours' sub-pixel errors over neighbouring matches. Returns s2, or None
        without support on both sides of s1."""
        c = self.coord
        d1, d2 = self.dirs
        # The window scales with the contour's image (a small, tightly curved image has a
        # map that bends within a few tens of pixels).
        H = min(self.smooth_px, 0.1 * c.contours[0].length)
        h = min(2.0, H / 10.0)
        xs = s1 + np.arange(-H, H + 0.5 * h, h)
        if not c.contours[0].closed:
            xs = xs[(xs >= 0.0) & (xs <= c.contours[0].length)]
        c1 = self._cond(0, xs)
        ok1 = c1 >= self.sample_conditioning
        xs, c1 = xs[ok1], c1[ok1]  # np.interp is pointwise: the same values as a second lookup
        if len(xs) < 8:
            return None
        sgn = np.sign(c.slope(0, xs) * d1)
        s_now, d0, dd, _ = self.delta_model()
        targets = c.theta(0, xs) + d0 + dd * (xs - s_now)
        guesses = guess + d1 * d2 * slope * (xs - s1)
        reach = 2.0 + 0.05 * np.abs(xs - s1)
        # All candidate roots at once: θ_2 on one grid spanning every guess ± reach.
        lo, hi = float(np.min(guesses - reach)), float(np.max(guesses + reach))
        hg = c.grid(1)
        grid = np.linspace(lo, hi, int(math.ceil((hi - lo) / hg)) + 1)
        if not c.contours[1].closed:
            grid = np.clip(grid, 0.0, c.contours[1].length)
        cross, roots, rise = _grid_roots(grid, c.theta(1, grid), targets)  # (n, m - 1) each
        ok = cross & (rise * d2 * sgn[:, None] > 0) & (np.abs(roots - guesses[:, None]) <= reach[:, None])
        dist = np.where(ok, np.abs(roots - guesses[:, None]), np.inf)
        j = np.argmin(dist, axis=1)
        have = np.isfinite(dist[np.arange(len(xs)), j])
        if np.count_nonzero(have) < 8:
            return None
        xs, c1, Y = xs[have], c1[have], roots[np.arange(len(j)), j][have]
        cw = np.minimum(c1, self._cond(1, Y))
        keep = cw >= self.sample_conditioning
        xs, Y, cw = xs[keep], Y[keep], cw[keep]
        u = np.abs(xs - s1) / (H + h)
        # Matches ahead of the tip rest on an extrapolated δ: weigh them by its error scale.
        ex = self.delta_extrapolation_error(xs) / np.maximum(c.grad(1, Y), 1e-300)
        cw = cw / np.sqrt(1.0 + (ex / self.noise_px) ** 2)
        X, Wt = xs - s1, cw * cw * (1.0 - u**3) ** 3
        if len(X) < 8:
            return None
        left, right = Wt[X < 0].sum(), Wt[X > 0].sum()
        if min(left, right) < 0.05 * (left + right):
            return None
        A = np.stack([np.ones_like(X), X / H, (X / H) ** 2, (X / H) ** 3], axis=1)
        sw = np.sqrt(Wt)
        coef, *_ = np.linalg.lstsq(A * sw[:, None], Y * sw, rcond=None)
        return float(coef[0])

    def _exit_pair(self, s1: float) -> tuple[float, float, float] | None:
        """The first conditioned pair at or ahead of s1 along image 1, matched in image 2 ahead
        of the anchor (past the image-2 tangency, by the slope sign)."""
        c = self.coord
        d1, d2 = self.dirs
        h = c.grid(0)
        a1, a2, m = self.anchor if self.anchor is not None else self._fallback_anchor
        n = int(self.max_zone_px / h)
        steps = s1 + d1 * h * np.arange(1, n + 1)
        if not c.contours[0].closed:
            steps = steps[(steps >= 0) & (steps <= c.contours[0].length)]
        cond = self._cond(0, steps)
        exit_cond = self.exit_factor * self.anchor_conditioning  # well past the zone: a stable anchor
        good = cond >= exit_cond
        bad = np.flatnonzero(~good)
        # Past the zone: after its first ill-conditioned sample ahead (or at s1 itself), a few
        # consecutive conditioned samples (not a noisy spike).
        first_bad = 0 if float(self._cond(0, s1)) < self.min_conditioning or not len(bad) else int(bad[0])
        L = self.learned()
        for j in np.flatnonzero(good[first_bad:]) + first_bad:
            if j + 2 < len(cond) and np.all(good[j : j + 3]):
                z1 = float(steps[j + 2])
                # The match far ahead: on the learnt geometry's coordinate where there is one
                # (no δ to extrapolate), else on G_q's with δ's tangent line.
                m_coord = c if L is None else L
                target = float(m_coord.theta(0, z1)) + (self.delta_at(z1) if L is None else 0.0)
                sgn = math.copysign(1.0, float(m_coord.slope(0, z1)) * d1)
                span = abs(z1 - a1) * max(m, 0.2) * 3.0 + 20.0
                lo, hi = (a2, a2 + span) if d2 > 0 else (a2 - span, a2)
                roots = [r for r, sl in m_coord.roots(1, target, lo, hi)
                         if sl * d2 * sgn > 0 and float(self._cond(1, r)) >= exit_cond
                         and d2 * (r - a2) > 0]
                if not roots:
                    continue  # image 2 is still inside its zone there: look further ahead
                s2 = min(roots, key=lambda r: d2 * (r - a2))
                mz = self._slope_ratio(z1, s2, L)
                return (z1, s2, mz if mz is not None else m)
        return None

    def learned(self):
        """The learnt epipolar geometry's coordinate (:mod:`stereo_servo.fundamental`) while
        the learner trusts it, else None."""
        return None if self.learner is None else self.learner.coordinate

    def _degenerate_px(self, a: float, b: float) -> float:
        """The zone a → b on image 1 [px] less the part of it that only G_q holds
        ill-conditioned (below ``min_conditioning``) while the learnt geometry, trusted now, holds
        it conditioned: NaN (the whole zone counts) where the learner trusts no geometry."""
        L = self.learned()
        if L is None:
            return math.nan
        h = self.coord.grid(0)
        xs = np.arange(min(a, b), max(a, b), h)
        only_gq = (self.coord.conditioning(0, xs) < self.min_conditioning) & (L.conditioning(0, xs) >= self.min_conditioning)
        return float(max(abs(b - a) - h * np.count_nonzero(only_gq), 0.0))

    def _cond(self, i: int, s: float | np.ndarray) -> np.ndarray:
        """The conditioning the map trusts a match by: G_q's, and where the learner trusts its
        geometry the lower of the two. A tangency is where the true geometry puts it: under a
        10° roll of both cameras G_q placed ``ellipse_tilted``'s 56 px from the learnt (and
        true) one, the map matched through the true tangency on G_q's word, and the tip
        followed 2.9 mm off C with both images on the curves."""
        c = self.coord.conditioning(i, s)
        L = self.learned()
        return c if L is None else np.minimum(c, L.conditioning(i, s))

    def _pair_cond(self, s1: float, s2: float) -> float:
        """A pair's conditioning: the lower of :meth:`_cond` on image 1 at s1 and image 2 at s2."""
        return min(float(self._cond(0, s1)), float(self._cond(1, s2)))

    def partner(self, s1: float) -> Pairing:
        """The partner on image 2 of the set-point at arc length s1 on image 1 (and the zone
        bookkeeping: see :class:`Zone`)."""
        prev = self.last
        pr = self._partner(s1)
        for p in self._pending:  # the map past a closed zone, where its tip evidence goes on
            p["pairs"].append((float(s1), float(pr.s2), 0.0))
        if pr.mode != "matched":
            if self._zone is None:
                # The map behind the zone too: the tip lags its set-point, and a tip the zone's
                # pairs pull off C leaves it before its own feet reach the zone.
                self._zone = {"s1_start": float(s1), "extrapolated": False, "pairs": list(self._recent)}
                self._recent = []
            self._zone.setdefault("pairs", []).append((float(s1), float(pr.s2), 1.0))
            self._zone["extrapolated"] |= pr.mode in ("extrapolated", "end")
            self._zone["pred"] = (float(s1), pr.s2)
            if pr.mode == "interpolated" and self._last_exit is not None:
                self._zone.setdefault("exits", []).append((*self._last_exit, self._last_exit_weight))
            # Inside the zone the images still pair weakly: a match there is off by about the
            # contours' error over its conditioning. An interpolation farther than twice that
            # from it is one the images contradict.
            cw = self._pair_cond(s1, pr.s2)
            if cw >= self.sample_conditioning:
                weak = self._match(s1, pr.s2, reach=5.0, min_cond=self.sample_conditioning)
                if weak is not None:
                    sigma = self.noise_px / cw
                    self._zone.setdefault("weak", []).append((float(s1), float(pr.s2), float(weak), 2.0 * sigma))
            self._zone["slope"] = (self.anchor or self._fallback_anchor)[2]
        elif self._zone is not None and prev is not None:
            # Leaving a zone: where the map, matched again, lands against where the
            # interpolation was heading is the evidence of how well the zone was paired.
            p1, p2 = self._zone["pred"]
            d1, d2 = self.dirs
            pred = p2 + d1 * d2 * self._zone["slope"] * (s1 - p1)
            # How wrong the pair past the zone was while the tip crossed it: each step's exit
            # anchor against the match at the same place with what is known now (δ measured
            # through the zone), times the weight that anchor had in that step's set-point
            # (Hermite's h01).
            # What is known now: the learnt geometry where the learner trusts it (δ's tangent
            # line, fitted behind the tip, errs by tenths of a pixel at an exit 30 px ahead
            # under the 20° model, where the learnt geometry's match is within 0.04 px).
            drift = 0.0
            L = self.learned()
            for z1, zc, mc, w in self._zone.get("exits", []):
                if w * 10.0 < drift:
                    continue
                now = self._match(z1, zc, reach=5.0, coord=L)
                if now is not None:
                    drift = max(drift, w * abs(zc - now))
            weak, a1 = self._zone.get("weak", ()), self._zone["s1_start"]
            self.zones.append(Zone(a1, float(s1), float(pr.s2 - pred), self._zone["extrapolated"],
                                   float(drift), bool(self._zone.get("unanchored", False)),
                                   _weak_match_excess(weak, d1, a1, float(s1), 0.0),
                                   refit_inconsistency_px=_weak_match_excess(weak, d1, a1, float(s1),
                                                                             float(pr.s2 - pred)),
                                   degenerate_px=self._degenerate_px(a1, float(s1))))
            length = abs(float(s1) - self._zone["s1_start"])
            self._pending.append({
                "index": len(self.zones) - 1, "d1": d1, "s1_start": self._zone["s1_start"], "s1_end": float(s1),
                "jump": float(pr.s2 - pred),
                "pairs": self._zone.get("pairs", []) + [(float(s1), float(pr.s2), 0.0)],
                "tip": list(self._zone.get("tip", [])),
                "margin": max(TIP_EVIDENCE_MARGIN * length, TIP_EVIDENCE_MIN_PX)})
            self._zone = None
        if pr.mode == "matched":
            self._recent.append((float(s1), float(pr.s2), 0.0))
            del self._recent[: -TIP_EVIDENCE_RECENT]
        return pr

    def open_zone(self) -> Zone | None:
        """The zone the pass is in now (not yet closed by a matched pair), if any."""
        if self._zone is None:
            return None
        return Zone(self._zone["s1_start"], self._zone["pred"][0], math.nan, self._zone["extrapolated"], math.nan,
                    bool(self._zone.get("unanchored", False)))

    def _partner(self, s1: float) -> Pairing:
        self._last_exit = None
        c = self.coord
        d1, d2 = self.dirs
        assert self.last is not None
        l1, l2 = self.last
        base = self.anchor if self.anchor is not None else self._fallback_anchor
        guess = l2 + d1 * d2 * base[2] * (s1 - l1)
        c1 = float(self._cond(0, s1))  # image 1's at the set-point: every branch below judges by it
        if self.smooth_px > 0 and min(c1, float(self._cond(1, guess))) >= self.min_conditioning:
            sm = self._smoothed(s1, guess, base[2])
            if sm is not None and float(self._cond(1, sm)) >= self.min_conditioning:
                s2 = sm
                cond = min(c1, float(self._cond(1, s2)))
                m = self._slope_ratio(s1, s2)
                self.anchor = (s1, s2, self._anchor_slope(m, cond, base[2]))
                self.last = (s1, s2)
                return Pairing(s2, "matched", cond)
        s2 = None
        if c1 >= self.min_conditioning:
            s2 = self._match(s1, guess, reach=10.0 + 0.5 * abs(s1 - l1))
        if s2 is not None:
            m = self._slope_ratio(s1, s2)
            if m is not None:
                cond = min(c1, float(self._cond(1, s2)))
                self.anchor = (s1, s2, self._anchor_slope(m, cond, base[2]))
                self.last = (s1, s2)
                return Pairing(s2, "matched", cond)
        # Ill-conditioned here: interpolate between the anchor behind and the exit ahead.
        a1, a2, ma = base
        ex = self._exit_pair(s1)
        x = d1 * (s1 - a1)
        cond = min(c1, float(self._cond(1, guess)))
        end = ex is None and not c.contours[0].closed
        if end:
            # No conditioned pair left before an open contour's end: the two images' end
            # points correspond (the whole-curve assumption the approach's end pair rests
            # on), so the zone runs from the anchor to the end pair. It stays open, hence
            # unverified: nothing past it can confirm the interpolation.
            L1, L2 = c.contours[0].length, c.contours[1].length
            z1, zc = (L1 if d1 > 0 else 0.0), (L2 if d2 > 0 else 0.0)
            X, Y = d1 * (z1 - a1), d2 * (zc - a2)
            if X > 1e-9 and Y > 0.0:
                ex = (z1, zc, Y / X)
        if ex is None:
            # On from the map's last pair (the interpolation may have left the anchor's line).
            s2 = guess
            self.last = (s1, s2)
            return Pairing(s2, "extrapolated", cond)
        z1, zc, mc = ex
        self._last_exit = None if end else ex
        self._last_exit_weight = 1.0
        X = d1 * (z1 - a1)
        Y = d2 * (zc - a2)
        knot = self._tangency_knot(a1, a2, z1, zc) if self.use_tangency else None
        if X <= 1e-9:
            s2 = zc
        elif knot is None:
            s2 = a2 + d2 * _hermite(x, X, Y, ma, mc)
            self._last_exit_weight = _h01(x / X)
        else:
            # Through the tangency pair: anchor → tangency, then tangency → exit.
            k1, k2, mk = knot
            X1, Y1 = d1 * (k1 - a1), d2 * (k2 - a2)
            if x <= X1:
                s2 = a2 + d2 * _hermite(x, X1, Y1, ma, mk)
                self._last_exit_weight = 0.0
            else:
                s2 = a2 + d2 * (Y1 + _hermite(x - X1, X - X1, Y - Y1, mk, mc))
                self._last_exit_weight = _h01((x - X1) / (X - X1))
        self.last = (s1, s2)
        return Pairing(s2, "end" if end else "interpolated", cond)

    def _tangency_knot(self, a1: float, a2: float, z1: float, zc: float) -> tuple[float, float, float] | None:
        """The pair at the epipolar tangency inside a zone, (s1, s2, ds2/ds1 in progress
        units), or None where the zone holds no clear tangency in both images.

        On the true map θ_2(φ(s_1)) = g(s_1) := θ_1(s_1) + δ(s_1), so g' = θ_2'(φ) φ'. With φ
        monotone, where g has its extremum θ_2 has its extremum: the two images' extreme
        points along the epipolar direction correspond (the tangent epipolar plane touches C
        there). Each extremum is located by a cubic fit to θ over a window around it: many
        samples, so its error is the contours' noise averaged, not amplified by the
        ill-conditioning that defeats matching there. Near it g ≈ g* + g''u²/2 and
        θ_2 ≈ θ_2* + θ_2''v²/2, so the map's slope there is √(g''/θ_2'')."""
        d1, d2 = self.dirs
        L = self.learned()
        if L is not None:
            # The learnt geometry's epipolar lines touch the two images at the tangency pair:
            # both extrema on its coordinate, no δ.
            e1 = self._extremum(0, a1, z1, d1, 0.0, L)
            e2 = None if e1 is None else self._extremum(1, a2, zc, d2, 0.0, L)
        else:
            s_now, _, dd, curv = self.delta_model()
            e1 = self._extremum(0, a1, z1, d1, dd)  # δ's tangent line: its curvature term extrapolates worse (measured)
            if e1 is None:
                return None
            # The tangent line's slope is off by about 2·curv·(distance ahead) there, which moves
            # image 1's extremum by that over its curvature: a flat tangency far ahead of the tip
            # under a varying model error is not located (the elongated tilted ellipse's was 0.7 mm
            # worse than the plain interpolation on the plant).
            if 2.0 * abs(curv) * abs(e1[0] - s_now) / abs(e1[1]) > self.knot_max_error_px:
                return None
            e2 = self._extremum(1, a2, zc, d2, 0.0)
        if e2 is None:
            return None
        (k1, c1), (k2, c2) = e1, e2
        if c1 * c2 <= 0:  # a maximum against a minimum: not one tangency
            return None
        X1, Y1, X, Y = d1 * (k1 - a1), d2 * (k2 - a2), d1 * (z1 - a1), d2 * (zc - a2)
        if not (0.0 < X1 < X and 0.0 < Y1 < Y):
            return None
        return k1, k2, math.sqrt(c1 / c2)

    def _extremum(self, i: int, lo: float, hi: float, direction: int, dslope: float, coord=None):
        """(s, curvature [rad/px²]) of the one extremum of θ_i(s) + dslope·s strictly inside the
        span from ``lo`` to ``hi`` (walked in ``direction``), from a cubic fit around it; None
        where there is none, more than one, or it is not well located. θ is ``coord``'s
        (default G_q's)."""
        c = self.coord if coord is None else coord
        h = c.grid(i)
        n = int(abs(hi - lo) / h)
        if n < 6:
            return None
        xs = lo + direction * h * np.arange(1, n)
        sl = c.slope(i, xs) + dslope
        k = np.flatnonzero((sl[:-1] > 0) != (sl[1:] > 0))
        # One extremum: one sign change of the slope, or a few within a short stretch (the
        # slope's noise where it is nearly zero).
        if len(k) == 0 or (len(k) > 1 and h * (k[-1] - k[0]) > self.knot_half_px):
            return None
        s0 = float(xs[(k[0] + k[-1] + 1) // 2]) if len(k) > 1 else \
            float(xs[k[0]] + (xs[k[0] + 1] - xs[k[0]]) * sl[k[0]] / (sl[k[0]] - sl[k[0] + 1]))
        # A first fit over a short window measures the curvature; the window is then a fixed
        # fraction of the contour image's radius of curvature there (relative to the epipolar
        # lines): long enough to average the contour's sub-pixel noise, short enough for a
        # cubic to hold.
        fit = self._cubic_extremum(i, s0, self.knot_half_px, dslope, c)
        if fit is None:
            return None
        radius = float(c.grad(i, s0)) / abs(fit[1])
        w = min(max(self.knot_radius_frac * radius, self.knot_half_px), self.knot_max_half_px)
        fit = self._cubic_extremum(i, s0, w, dslope, c)
        if fit is None:
            return None
        ustar, curv, err = fit
        if err > self.knot_max_error_px:
            return None
        return s0 + ustar, curv

    def _cubic_extremum(self, i: int, s0: float, w: float, dslope: float, coord=None):
        """(offset from s0, curvature, location error [px]) of the extremum of a cubic fit to
        θ_i + dslope·s over s0 ± w (θ: ``coord``'s, default G_q's), or None where it has none
        within w / 2."""
        c = self.coord if coord is None else coord
        h = c.grid(i)
        if not c.contours[i].closed:  # θ is not defined past an open contour's ends
            w = min(w, s0, c.contours[i].length - s0)
            if w < self.knot_half_px:
                return None
        u = np.arange(-w, w + 0.5 * h, h)
        g = c.theta(i, s0 + u) + dslope * u
        A = np.stack([np.ones_like(u), u / w, (u / w) ** 2, (u / w) ** 3], axis=1)
        coef, res, *_ = np.linalg.lstsq(A, g, rcond=None)
        b1, b2, b3 = coef[1] / w, coef[2] / w**2, coef[3] / w**3
        # g'(u) = b1 + 2 b2 u + 3 b3 u² = 0 nearest u = 0.
        disc = b2 * b2 - 3.0 * b1 * b3
        if b3 == 0 or disc < 0:
            if b2 == 0:
                return None
            ustar = -b1 / (2.0 * b2)
        else:
            r = math.sqrt(disc)
            ustar = min((-b2 + r) / (3.0 * b3), (-b2 - r) / (3.0 * b3), key=abs)
        if abs(ustar) > 0.5 * w:
            return None
        curv = 2.0 * b2 + 6.0 * b3 * ustar  # g''(u*) [rad/px²]
        if curv == 0:
            return None
        # How well located: the slope's noise over the curvature.
        sig = math.sqrt(float(res[0]) / max(len(u) - 4, 1)) if len(res) else 0.0
        sig_slope = sig / (w * math.sqrt(len(u) / 3.0))
        return float(ustar), float(curv), sig_slope / abs(curv)
