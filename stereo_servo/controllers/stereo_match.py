"""Point correspondences between the two contour images along G_q's epipolar lines, and the
3-D curve they triangulate to: what the correspondence-based baselines (``pbvs``,
``ibvs_stereo``) are built on, and exactly what Chang's law does without.

Pure numpy. How a pair is found (the textbook procedure, done once at ``start``):

1. **Epipolar lines.** Image 1's contour is sampled every ``spacing_px`` px of its arc length.
   Each sample's epipolar line in image 2 under G_q is the level set θ_2 = θ_1(s_1) of G_q's
   epipolar coordinate (:class:`stereo_servo.pairing.EpipolarCoordinate`: the angle of the
   plane through the baseline and the pixel's ray); its crossings with image 2's contour are
   the candidates (a roots search on a 1-px table of θ_2 along the contour).
2. **Conditioning.** Where either image's contour runs within asin(``min_conditioning``) of
   the epipolar lines the crossing is ill-conditioned (a pixel across the line moves the root
   many pixels along the contour): the sample is skipped (its depth is interpolated, step 5).
3. **Which crossing.** A true pair moves across the epipolar planes the same way in both images
   (dθ_1/ds_1 and dθ_2/ds_2 agree in sign after the whole-curve orientation ±1, which is found
   as Chang's controller does: signed areas for closed contours, the better-reprojecting end
   pairing for open ones): that removes the other branch of a convex contour's two crossings.
   The remaining ambiguity (a helix's loops, a non-convex contour) is settled by the whole
   curve: a dynamic programme picks one candidate per sample so that s_2 advances along image
   2's contour at the rate L_2/L_1 of s_1, in the orientation's sense (least squares on the
   steps; for an open contour also its ends pinned to image 2's ends).
4. **Triangulation.** Each matched pair is triangulated under G_q with
   :func:`stereo_servo.controllers.chang.law.model_left_inverse` (the midpoint of the rays' common
   perpendicular, in front of both cameras): the same G_q⁻¹ a controller applies to the tip.
5. **Gaps.** Skipped samples keep image 1's ray exactly and take the depth along it from a
   cubic interpolation (periodic for a closed contour) of the matched samples' depths; their
   image-2 partner is the G_q projection of that point. They are marked (``matched`` False).

:class:`ControllerError` when a contour is malformed or too little of it can be matched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from ..camera import StereoRig
from ..errors import ControllerError, ModelError
from ..polyline import Polyline
from .chang.geometry import whole_curve_orientation
from .inputs import check_contours

__all__ = ["StereoMatch", "match_contours", "triangulate_pairs", "check_match_settings"]


def check_match_settings(c) -> Iterator[tuple[str, str]]:
    """The (key, message) of each ``[controller]`` value :func:`match_contours` cannot take:
    the scene checks of every kind that matches its contours (``pbvs``, ``ibvs_stereo``)."""
    if not 0 < c["min_conditioning"] < 1:
        yield "min_conditioning", f"must be in (0, 1), got {c['min_conditioning']}"
    if not 0 < c["min_matched_fraction"] <= 1:
        yield "min_matched_fraction", f"must be in (0, 1], got {c['min_matched_fraction']}"


def triangulate_pairs(rig: StereoRig, p1: np.ndarray, p2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """G_q⁻¹ of pixel pairs (n, 2), (n, 2) → (points (n, 3), depth along camera 1's ray (n,)),
    vectorised :func:`stereo_servo.controllers.chang.law.model_left_inverse` (mirrored ray parameters where
    the rays meet behind a camera). NaN where the rays are parallel."""
    c1, c2 = rig.cameras
    d1, d2 = c1.ray(np.atleast_2d(p1)), c2.ray(np.atleast_2d(p2))
    w = c1.position - c2.position
    b = np.einsum("ij,ij->i", d1, d2)
    den = 1.0 - b * b
    p, q = d1 @ w, d2 @ w
    with np.errstate(divide="ignore", invalid="ignore"):
        lam1 = np.where(den > 1e-12, (b * q - p) / den, np.nan)
        lam2 = np.where(den > 1e-12, (q - b * p) / den, np.nan)
    lam1, lam2 = np.abs(lam1), np.abs(lam2)
    P = 0.5 * (c1.position + lam1[:, None] * d1 + c2.position + lam2[:, None] * d2)
    return P, np.einsum("ij,ij->i", P - c1.position, d1)


@dataclass(frozen=True)
class StereoMatch:
    """Matched samples along image 1's contour, in its order (n samples).

    Attributes:
        s1, s2: arc lengths on image 1's and image 2's contour [px] (s2 unwrapped for a closed
            contour: it advances monotonically in the orientation's sense).
        p1, p2: the pixel pairs (n, 2) (p2 of an interpolated sample: G_q's projection of its
            point, not necessarily on image 2's contour).
        points: their triangulation under G_q (n, 3) [m], ordered along the curve.
        matched: (n,) True where the pair came from an epipolar crossing, False where the
            depth was interpolated across an ill-conditioned (tangency) zone.
        conditioning: (n,) the smaller of the two images' contour-to-epipolar-line sines.
        orientation: ±1, the whole-curve orientation s_1 → s_2.
        closed: whether the contour is closed.
    """

    s1: np.ndarray
    s2: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    points: np.ndarray
    matched: np.ndarray
    conditioning: np.ndarray
    orientation: int
    closed: bool

    @property
    def matched_fraction(self) -> float:
        return float(np.mean(self.matched))

    @property
    def image_pairs(self) -> np.ndarray:
        """(n, 4) set-points [u1, v1, u2, v2] [px]."""
        return np.hstack([self.p1, self.p2])

    def curve(self) -> Polyline:
        """The reconstructed 3-D curve, an ordered polyline under G_q [m]."""
        try:
            return Polyline(self.points, closed=self.closed)
        except ModelError as exc:
            raise ControllerError(f"stereo reconstruction failed: the triangulated curve is degenerate ({exc})") from exc


def _dp(cands: list[np.ndarray], s1: np.ndarray, rate: float, L2: float, closed: bool,
        start: float | None, end: float | None) -> np.ndarray:
    """One candidate per sample minimising Σ (Δs_2 − rate·Δs_1)² (Δs_2 wrapped for a closed
    contour; backwards steps cost 100×), plus (s_2 − start)² and (s_2 − end)² at the ends."""
    cost = np.zeros(len(cands[0])) if start is None else (cands[0] - start) ** 2
    back: list[np.ndarray] = []
    for k in range(1, len(cands)):
        d = cands[k][None, :] - cands[k - 1][:, None]
        if closed:
            d = (d + L2 / 2) % L2 - L2 / 2
        dev = d - rate * (s1[k] - s1[k - 1])
        step = dev**2 * np.where(d * np.sign(rate) < -1.0, 100.0, 1.0)
        tot = cost[:, None] + step
        arg = np.argmin(tot, axis=0)
        back.append(arg)
        cost = tot[arg, np.arange(tot.shape[1])]
    if end is not None:
        cost = cost + (cands[-1] - end) ** 2
    j = int(np.argmin(cost))
    pick = [j]
    for arg in reversed(back):
        j = int(arg[j])
        pick.append(j)
    pick.reverse()
    return np.array([cands[k][pick[k]] for k in range(len(cands))])


def match_contours(rig: StereoRig, contours, *, spacing_px: float = 1.0, min_conditioning: float = 0.2,
                   min_matched_fraction: float = 0.5) -> StereoMatch:
    """Match image 1's contour to image 2's along G_q's epipolar lines and triangulate (module
    docstring). Raises :class:`ControllerError` for malformed contours, or when fewer than
    ``min_matched_fraction`` of image 1's samples (or fewer than 4) find a conditioned partner,
    or the triangulation fails."""
    from ..pairing import EpipolarCoordinate

    c1, c2 = check_contours(contours)
    if not (spacing_px > 0 and math.isfinite(spacing_px)):
        raise ControllerError(f"match spacing must be a finite number > 0 px, got {spacing_px}")
    closed = c1.closed
    try:
        ec = EpipolarCoordinate(rig, (c1, c2))
    except (ModelError, ValueError, ZeroDivisionError) as exc:
        raise ControllerError(f"stereo reconstruction failed: no epipolar geometry for these contours ({exc})") from exc
    orientation = whole_curve_orientation(rig, (c1, c2))
    L1, L2 = c1.length, c2.length
    n = max(int(math.ceil(L1 / spacing_px)), 4)
    s1 = np.arange(n) * (L1 / n) if closed else np.linspace(0.0, L1, n + 1)
    th1, sl1, cd1 = ec.theta(0, s1), ec.slope(0, s1), ec.conditioning(0, s1)
    # Image 2's table (1-px grid) and the crossings of every sample's epipolar line with it.
    h2 = ec.grid(1)
    g = np.arange(int(math.ceil(L2 / h2)) + 1) * (L2 / math.ceil(L2 / h2))
    th2 = ec.theta(1, g)
    f = th2[None, :] - th1[:, None]  # (n, m)
    pos = f > 0
    kk, jj = np.nonzero(pos[:, :-1] != pos[:, 1:])
    a, b = f[kk, jj], f[kk, jj + 1]
    r = g[jj] + (g[jj + 1] - g[jj]) * (a / np.where(a != b, a - b, 1.0))
    ok = (np.sign(ec.slope(1, r)) * np.sign(sl1[kk]) * orientation > 0) & (ec.conditioning(1, r) >= min_conditioning)
    ok &= cd1[kk] >= min_conditioning
    kk, r = kk[ok], r[ok]
    keep = np.unique(kk)
    if len(keep) < max(4, min_matched_fraction * len(s1)):
        raise ControllerError(
            f"stereo reconstruction failed: only {len(keep)} of {len(s1)} samples of image 1's contour "
            f"({len(keep) / len(s1):.0%}) cross an epipolar line of G_q on image 2's contour at a sine ≥ "
            f"{min_conditioning:g} with the orientation the whole curve gives (need {min_matched_fraction:.0%}): "
            "the contour lies too close to the epipolar planes, or G_q's epipolar geometry does not fit the images")
    cands = [r[kk == k] for k in keep]
    s2_end = None if closed else (0.0 if orientation > 0 else L2)
    s2_far = None if closed else (L2 if orientation > 0 else 0.0)
    rate = orientation * L2 / L1
    s2k = _dp(cands, s1[keep], rate, L2, closed,
              None if closed else s2_end + rate * s1[keep[0]], None if closed else s2_far - rate * (L1 - s1[keep[-1]]))
    if closed:  # unwrap along the orientation
        d = np.diff(s2k)
        s2k = s2k[0] + np.concatenate([[0.0], np.cumsum((d + L2 / 2) % L2 - L2 / 2)])
    p1 = c1.point_at(s1)
    p2k = c2.point_at(s2k)
    Pk, depth_k = triangulate_pairs(rig, p1[keep], p2k)
    if not np.all(np.isfinite(Pk)):
        raise ControllerError("stereo reconstruction failed: some matched pairs have parallel rays under G_q")
    matched = np.zeros(len(s1), bool)
    matched[keep] = True
    # Interpolate depth (along image 1's rays) and s2 across the skipped samples.
    from scipy.interpolate import CubicSpline, PchipInterpolator

    if closed:
        xs = np.concatenate([s1[keep], [s1[keep[0]] + L1]])
        depth = CubicSpline(xs, np.concatenate([depth_k, depth_k[:1]]), bc_type="periodic")(s1)
        s2 = np.interp(s1, xs, np.concatenate([s2k, [s2k[0] + orientation * L2]]))
        # samples before the first matched one lie on the last wrapped gap
        pre = s1 < s1[keep[0]]
        s2[pre] = np.interp(s1[pre] + L1, xs, np.concatenate([s2k, [s2k[0] + orientation * L2]])) - orientation * L2
    else:
        depth = PchipInterpolator(s1[keep], depth_k, extrapolate=False)(s1) if len(keep) > 1 else np.full(len(s1), depth_k[0])
        depth = np.where(np.isfinite(depth), depth, np.interp(s1, s1[keep], depth_k))
        s2 = np.interp(s1, s1[keep], s2k)
    cam1, cam2 = rig.cameras
    rays = np.stack([(p1[:, 0] - cam1.cx) / cam1.fx, (p1[:, 1] - cam1.cy) / cam1.fy, np.ones(len(p1))], axis=1)
    rays = rays @ cam1.rotation.T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    points = cam1.position + depth[:, None] * rays
    points[keep] = Pk
    p2 = cam2.project(points)
    p2[keep] = p2k
    if not np.all(np.isfinite(points)) or np.any(cam1.depth(points) <= 0) or np.any(cam2.depth(points) <= 0):
        raise ControllerError("stereo reconstruction failed: the triangulated curve leaves the model cameras' view")
    cond = np.minimum(cd1, ec.conditioning(1, s2))
    return StereoMatch(s1=s1, s2=s2, p1=p1, p2=p2, points=points, matched=matched, conditioning=cond,
                       orientation=orientation, closed=closed)
