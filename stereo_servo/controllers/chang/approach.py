"""The approach (eq. 3, 4): the set-point pair the tip is driven to before contact, with
ghost avoidance (a pair whose orientations agree with the whole-curve correspondence, or, for
closed contours, the epipolar partner of the better-conditioned image's nearest point, or of the
nearest well-conditioned point where both nearest points lie in a tangency zone or the kept
point's partner does; on a self-crossing image, the partner on the strand the whole-curve
correspondence names) and an open contour's end pair. Stateless: a function of the tip's pixels
and the contour geometry (the controller makes contact at the nearest points instead when the
approach has settled on both curves short of its pair)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ...errors import ModelError
from ...pairing import WholeCurveMap, whole_curve_map
from ...polyline import NearestPoint
from .config import ControllerConfig
from .geometry import CurveGeometry
from .law import model_left_inverse

__all__ = ["Approach", "TargetEvidence", "TARGET_EVIDENCE_M", "TARGET_BAND_UNSTATED_PX", "TARGET_BAND_FLOOR_PX",
           "TARGET_STRAND_MARGIN_PX", "target_band_px"]

#: A target is ``reached`` only when the two images pin the tip on its ray to within this
#: [m]: the 0.5 mm a ``reached`` claims (``metrics.FALSE_REACHED_MM``) less the model offset
#: the approach accepts at the set-points (``target_tolerance_m``, 0.1 mm) and 0.05 mm for
#: G_q's depth scale.
TARGET_EVIDENCE_M = 3.5e-4
#: The images' cross-contour uncertainty where the sensor states no noise [px]: the rendered
#: vision's measured contour and tip p95 at 1280×960 are 0.08 and 0.07 px
#: (docs/results/vision.json), about 0.1 px together (it now states its 1σ, 0.04 px: a band
#: of 0.08 px).
TARGET_BAND_UNSTATED_PX = 0.1
#: Its floor where the sensor states its noise σ (the band is then 2σ) [px]: the ideal
#: sensor's polylines are exact projections resampled every ~1 px, a few thousandths off.
TARGET_BAND_FLOOR_PX = 0.005
#: A target pixel about as near (within this [px]) two strands of its image's contour (where
#: the image crosses itself) names no one point: ``ambiguous`` at once.
TARGET_STRAND_MARGIN_PX = 1.0
#: Below this sine of its contour's angle to the epipolar lines at the target, the target's
#: own image runs along them and the slope sign that tells a crossing from its ghost is noise.
TARGET_SIGN_CONDITIONING = 0.05
#: The whole-curve correspondence is coarse (G_q's epipolar error away from the tip is not in
#: it) but tells strands apart: a partner farther than this fraction of its contour's length
#: from the one it names is on another strand.
TARGET_MAP_FRACTION = 0.1


def chord_error_px(c, s: float, around: int = 3) -> float:
    """How far polyline ``c`` can lie off the smooth curve it samples near arc length ``s``
    [px]: the sagitta h·φ/8 of its segments there (h their length, φ the turn at a vertex),
    the largest over ``around`` vertices either side, twice (a polyline resampled from another
    one carries both chords' error). A few thousandths of a pixel where the image curves
    gently; a few hundredths at the tight ends of an ellipse seen obliquely, which at an
    epipolar tangency is a millimetre of depth."""
    V = c.vertices
    n = len(V)
    if n < 3:
        return 0.0
    j = int(np.searchsorted(c.s, s % c.length if c.closed else min(max(s, 0.0), c.length)))
    idx = np.arange(j - around, j + around + 1)
    idx = idx % n if c.closed else idx[(idx >= 1) & (idx <= n - 2)]
    if not len(idx):
        return 0.0
    a, b = V[idx] - V[(idx - 1) % n], V[(idx + 1) % n] - V[idx]
    la, lb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    cosphi = np.clip(np.einsum("ij,ij->i", a, b) / np.maximum(la * lb, 1e-300), -1.0, 1.0)
    return float(2.0 * np.max(0.5 * (la + lb) * np.arccos(cosphi) / 8.0))


def target_band_px(noise_px: float | None) -> float:
    """The cross-contour band [px] within which the images cannot tell two contour points apart
    (:meth:`Approach.target_evidence`), from the sensor's stated 1σ noise (None: not stated)."""
    if noise_px is None:
        return TARGET_BAND_UNSTATED_PX
    return max(2.0 * float(noise_px), TARGET_BAND_FLOOR_PX)


@dataclass(frozen=True)
class TargetEvidence:
    """How far the two images pin the tip at a target chosen in one image.

    Attributes:
        depth_m: the largest 3-D distance [m], under G_q, from the target pair's triangulation
            to that of any other point of the other image's contour that lies within the band
            of the target's epipolar line (the images cannot tell them apart); inf when the
            line does not cross that contour there or the band runs on past ``reach``.
        conditioning: the sine of the angle between the other image's contour and the
            epipolar line at the partner (0 where no crossing was found).
        reason: None when ``depth_m`` ≤ :data:`TARGET_EVIDENCE_M`, else why, in words.
    """

    depth_m: float
    conditioning: float
    reason: str | None


class Approach:
    """Eq. (4)'s set-points for the tip's pixels y, on the contour pair ``geom``."""

    def __init__(self, geom: CurveGeometry, config: ControllerConfig) -> None:
        self.geom = geom
        self.config = config
        self.contours = geom.contours
        self.closed = geom.closed
        self.orientation = geom.orientation
        self.epipolar = geom.epipolar
        #: The target camera's fixed set-point: its contour point nearest ``target_px``.
        self.target: NearestPoint | None = None
        if config.target_camera is not None:
            m = config.target_camera
            self.target = self.contours[m].nearest(np.asarray(config.target_px, dtype=float))
        #: The second strand's distance [px] where the target pixel is about as near two strands
        #: of its contour's image (:meth:`target_strands`), else None.
        self.target_strand_px: float | None = (None if self.target is None
                                               else self.target_strands(TARGET_STRAND_MARGIN_PX))

    def candidates(self, i: int, y_i: np.ndarray, k: int = 4) -> list[NearestPoint]:
        """The global nearest point and up to k local minima of the distance along image i."""
        c = self.contours[i]
        best = c.nearest(y_i)
        q = c.vertices - y_i
        d2 = np.einsum("ij,ij->i", q, q)
        if c.closed:
            prev, nxt = np.roll(d2, 1), np.roll(d2, -1)
        else:
            prev = np.concatenate([[np.inf], d2[:-1]])
            nxt = np.concatenate([d2[1:], [np.inf]])
        idx = np.flatnonzero((d2 <= prev) & (d2 < nxt))
        if len(idx) > k:
            idx = idx[np.argpartition(d2[idx], k)[:k]]
        out = [best]
        h = float(np.max(np.diff(c.s))) if len(c.s) > 1 else 0.0
        for j in idx:
            s = float(c.s[j])
            npnt = c.nearest_in_range(y_i, s - 2 * h, s + 2 * h)
            if all(abs(npnt.s - o.s) > 2 * self.config.epsilon_px for o in out):
                out.append(npnt)
        return out

    def end_pair(self, y: np.ndarray) -> tuple[NearestPoint, NearestPoint]:
        """An open contour's nearer end, as a set-point pair: the two images' curves
        correspond as a whole, end to end (``self.orientation``), so their end points are a
        true correspondence, the one pair the paper's assumption gives without any matching."""
        c1, c2 = self.contours
        pairs = []
        for end1 in (0, 1):
            end2 = end1 if self.orientation > 0 else 1 - end1
            pair = []
            for c, end, yi in ((c1, end1, y[:2]), (c2, end2, y[2:])):
                j = 0 if end == 0 else len(c.vertices) - 1
                p = c.vertices[j]
                pair.append(NearestPoint(p.copy(), float(np.linalg.norm(yi - p)), min(j, c.n_segments - 1),
                                         0.0 if end == 0 else c.length))
            pairs.append(tuple(pair))
        # An end where the contour runs within min_epipolar_angle_deg of an epipolar plane
        # ends DEGENERATE at contact; the other end, when it is not, is the one to approach.
        ok = [ab for ab, angle in zip(pairs, self._end_angles) if angle >= self.config.min_epipolar_angle_deg]
        return min(ok or pairs, key=lambda ab: ab[0].distance ** 2 + ab[1].distance ** 2)

    @cached_property
    def _end_angles(self) -> tuple[float, float]:
        """The contour's angle to the epipolar plane at each end pair [deg] (start, end of image 1)."""
        L1, L2 = self.contours[0].length, self.contours[1].length
        ends = ((0.0, 0.0 if self.orientation > 0 else L2), (L1, L2 if self.orientation > 0 else 0.0))
        return tuple(self.geom.epipolar_angle(s) for s in ends)

    def setpoints(self, y: np.ndarray) -> tuple[NearestPoint, NearestPoint]:
        c1, c2 = self.contours
        if not self.closed and self.config.open_approach == "end":
            return self.end_pair(y)
        n1, n2 = c1.nearest(y[:2]), c2.nearest(y[2:])
        if not self.config.avoid_ghosts:  # the plain eq. (4)
            return n1, n2
        if self.closed and self.config.pairing == "epipolar":
            return self.epipolar_partner(y, n1, n2)
        if self.geom.consistent(n1, n2):
            return n1, n2
        pairs = sorted(
            ((a, b) for a in self.candidates(0, y[:2]) for b in self.candidates(1, y[2:])),
            key=lambda ab: ab[0].distance ** 2 + ab[1].distance ** 2,
        )
        for a, b in pairs:
            if self.geom.consistent(a, b):
                return a, b
        return n1, n2

    def epipolar_partner(self, y: np.ndarray, n1: NearestPoint, n2: NearestPoint) -> tuple[NearestPoint, NearestPoint]:
        """Approach pair under G_q's epipolar coordinate (closed contours, ``pairing =
        "epipolar"``): keep the better-conditioned image's nearest point and pair it with the
        root of θ_other = θ_master ± δ (δ: the tip's own epipolar error) whose slope agrees with
        the whole-curve orientation and that lies nearest the tip's image there. Eq. (4)'s two
        independent nearest points can be a ghost pair (non-corresponding points on one
        epipolar plane); this pair is, to G_q's accuracy corrected at the tip, a point of C.
        Where both nearest points are ill-conditioned (a tangency zone), or the kept point's
        partner is, the kept point is the nearest well-conditioned one along that image instead
        (:meth:`_conditioned_near`)."""
        ec, mc = self.epipolar, self.config.min_conditioning
        c = (float(ec.conditioning(0, n1.s)), float(ec.conditioning(1, n2.s)))
        m = 0 if c[0] >= c[1] else 1
        nm = (n1, n2)[m]
        if c[m] < mc:
            # Both nearest points lie in a tangency zone: there eq. (4)'s two nearest points
            # need not correspond, and the depth is unseen (a depth offset moves both images
            # along their contours), so the law can settle with the tip's two images on either
            # side of the two curves, tens of mm off C (the plant family's `stuck` approaches).
            # Approach the nearest well-conditioned point of image m and its partner instead.
            nm = self._conditioned_near(m, y[2 * m : 2 * m + 2], nm)
            if nm is None:
                return n1, n2
        delta = ec.epipolar_error(y)
        best = self._partner(m, nm, y, delta)
        if best is None and c[m] >= mc:
            # The kept point is conditioned but its partner is not (it lies just outside image
            # m's tangency zone and inside image o's: the zones differ by image). Eq. (4)'s
            # nearest pair there can be a ghost tens of mm off C that both images see on their
            # curves (the 20° family's `degenerate` contacts); move on to the nearest point well
            # past the zone, as above.
            nm = self._conditioned_near(m, y[2 * m : 2 * m + 2], nm)
            best = None if nm is None else self._partner(m, nm, y, delta)
        if best is None:
            return n1, n2
        return (nm, best) if m == 0 else (best, nm)

    def _partner(self, m: int, nm: NearestPoint, y: np.ndarray, delta: float) -> NearestPoint | None:
        """Image o = 1 - m's point paired with image m's ``nm``: the root of θ_o = θ_m ± δ whose
        slope agrees with the whole-curve orientation, conditioned at least ``min_conditioning``,
        nearest the tip's image o; None if there is none."""
        ec, mc, o = self.epipolar, self.config.min_conditioning, 1 - m
        target = float(ec.theta(m, nm.s)) + (delta if m == 0 else -delta)
        sm = float(ec.slope(m, nm.s))
        y_o = y[2 * o : 2 * o + 2]
        roots = [r for r, sl in ec.roots(o, target, 0.0, self.contours[o].length)
                 if sl * sm * self.orientation > 0 and float(ec.conditioning(o, r)) >= mc]
        if not roots:
            return None
        if len(roots) > 1 and (wm := self._whole_curve) is not None:
            # Several partners with the right orientation: a self-crossing image (another
            # strand on the same epipolar line). The nearest to the tip's image can be a ghost
            # (the family's knots: 14 px against the true one's 39, and the tip "contacted" C
            # 50 mm off it); the whole-curve correspondence says which strand corresponds.
            L = self.contours[o].length
            want = wm.partner(m, nm.s)
            r = min(roots, key=lambda r: abs((r - want + 0.5 * L) % L - 0.5 * L))
            return self.contours[o].nearest_in_range(y_o, r, r)
        points = [self.contours[o].nearest_in_range(y_o, r, r) for r in roots]
        return min(points, key=lambda p: p.distance)

    @cached_property
    def _whole_curve(self) -> WholeCurveMap | None:
        """The contours' whole-curve correspondence (:func:`~stereo_servo.pairing.whole_curve_map`),
        computed once, on first need (a closed contour with a self-crossing image)."""
        return whole_curve_map(self.epipolar, self.orientation, self.config.min_conditioning)

    def _conditioned_near(self, i: int, y_i: np.ndarray, n: NearestPoint) -> NearestPoint | None:
        """The point of image contour i nearest along it to ``n`` (either way, within half its
        length) where it crosses the epipolar lines at a conditioning of at least twice
        ``min_conditioning`` (past the zone, as a zone's exit pair is); None if there is none."""
        ec, c = self.epipolar, self.contours[i]
        h = ec.grid(i)
        half = 0.5 * c.length if c.closed else c.length
        off = h * np.arange(1, int(half / h) + 1)
        ds = np.empty(2 * len(off))
        ds[0::2], ds[1::2] = off, -off
        s = n.s + ds
        if not c.closed:
            s = s[(s >= 0.0) & (s <= c.length)]
        ok = np.flatnonzero(ec.conditioning(i, s) >= 2.0 * self.config.min_conditioning)
        if not len(ok):
            return None
        r = float(s[ok[0]])
        return c.nearest_in_range(y_i, r, r)  # the curve's point at r, as epipolar_partner takes its partner

    def feet(self, y: np.ndarray, n1: NearestPoint, n2: NearestPoint) -> tuple[NearestPoint, NearestPoint]:
        """Where the tip is on each image curve near the approached set-points. For eq. (4)'s
        nearest points that is the set-points themselves; for an end pair it is the nearest
        point within a few ε of the end: the two images locate a tube's ends only to a
        fraction of a pixel along it, so an end pair is a correspondence only to that
        accuracy, and contact is the tip on both curves at the ends.

        For the same reason a tip *beyond* an end, by up to those few ε, is measured against
        the curve's extension there (the chord over the last few ε): the two segmented end
        points need not lie on one epipolar line of the true rig, and then no tip position
        reaches both. The tip settles between them, past one end and short of the other
        (at 1280×960 the 20° line's ends were 0.61 px apart a side, above the contact radius:
        the approach never made contact)."""
        if self.closed or self.config.open_approach != "end":
            return n1, n2
        reach = 4.0 * self.config.epsilon_px
        out = []
        for c, n, yi in zip(self.contours, (n1, n2), (y[:2], y[2:])):
            at_start = n.s <= 0.0
            lo, hi = (0.0, reach) if at_start else (c.length - reach, c.length)
            foot = c.nearest_in_range(yi, lo, hi)
            if foot.s <= 0.0 or foot.s >= c.length:
                out.append(self._beyond_end(c, foot, yi, reach))
            else:
                out.append(foot)
        return out[0], out[1]

    @staticmethod
    def _beyond_end(c, foot: NearestPoint, yi: np.ndarray, reach: float) -> NearestPoint:
        """The foot at an end, with the distance to the curve's extension past that end where
        the tip lies beyond it by at most ``reach`` [px]."""
        inner = c.point_at(min(reach, c.length) if foot.s <= 0.0 else max(c.length - reach, 0.0))
        t = foot.point - inner
        norm = float(np.hypot(t[0], t[1]))
        if not norm > 0.0:
            return foot
        t = t / norm
        d = np.asarray(yi, float) - foot.point
        along = float(d @ t)
        if not 0.0 < along <= reach:
            return foot
        return NearestPoint(foot.point, float(np.hypot(*(d - along * t))), foot.segment, foot.s)

    def target_pair(self, y: np.ndarray) -> tuple[NearestPoint, NearestPoint]:
        """The set-point chosen in one image (``target_camera``, ``target_px``).

        That camera's set-point is its contour point nearest the pixel, held fixed. The other
        image's is a point of its own contour: the crossing of the fixed point's epipolar line
        (G_q's θ, corrected by the epipolar error δ that the tip's own two pixels measure) with
        its contour whose slope agrees with the whole-curve orientation. The other crossing is
        the ghost (a non-corresponding point on the same epipolar plane). eq. (4)'s nearest
        point alone would not do: it may sit on the ghost branch, and where the contour runs
        along the epipolar lines it cannot see the depth at all (a depth offset moves both
        images along their contours). The iteration's fixed point is the true target whatever
        G_q's error: with the tip there, δ is the model's epipolar error at that very point, so
        the crossing is the tip's own image. Without a consistent crossing under G_q the other
        image takes eq. (4)'s nearest point."""
        assert self.target is not None
        m = self.config.target_camera
        o = 1 - m
        tg = self.target
        nm = NearestPoint(tg.point, float(np.linalg.norm(y[2 * m : 2 * m + 2] - tg.point)), tg.segment, tg.s)
        c_o = self.contours[o]
        y_o = y[2 * o : 2 * o + 2]
        _, consistent = self._target_roots(y)
        if not consistent:
            n_o = c_o.nearest(y_o)
        else:
            r = self._target_root(consistent, y_o)
            r = float(r % c_o.length) if c_o.closed else float(min(max(r, 0.0), c_o.length))
            p = c_o.point_at(r)
            n_o = NearestPoint(p, float(np.linalg.norm(y_o - p)), 0, r)
        return (nm, n_o) if m == 0 else (n_o, nm)

    def _target_roots(self, y: np.ndarray) -> tuple[float, list[float]]:
        """The target's epipolar coordinate in the other image (G_q's θ corrected by the tip's
        own epipolar error δ) and the arc lengths where that image's contour crosses it with
        the slope the whole-curve orientation asks for (the other crossings are ghosts)."""
        m = self.config.target_camera
        o = 1 - m
        ec = self.epipolar
        delta = ec.epipolar_error(y)
        theta = float(ec.theta(m, self.target.s)) + (delta if m == 0 else -delta)
        sm = float(ec.slope(m, self.target.s))
        roots = [r for r, sl in ec.roots(o, theta, 0.0, self.contours[o].length) if sl * sm * self.orientation > 0]
        return theta, roots

    def _target_root(self, roots: list[float], y_o: np.ndarray) -> float:
        """Of several consistent crossings (a self-crossing image: other strands on the same
        epipolar line), the one the whole-curve correspondence names where it can be told,
        else the one nearest the tip's image."""
        o = 1 - self.config.target_camera
        c_o = self.contours[o]
        if len(roots) > 1 and self.closed and (wm := self._whole_curve) is not None:
            L = c_o.length
            want = wm.partner(self.config.target_camera, self.target.s)
            return min(roots, key=lambda r: abs((r - want + 0.5 * L) % L - 0.5 * L))
        return min(roots, key=lambda r: float(np.linalg.norm(c_o.point_at(r) - y_o)))

    def target_strands(self, margin_px: float) -> float | None:
        """Where the target pixel is about as near two strands of its image's contour (within
        ``margin_px`` of the nearest; a self-crossing image): the second strand's distance
        [px], else None. Which contour point is meant cannot then be told."""
        m = self.config.target_camera
        c = self.contours[m]
        px = np.asarray(self.config.target_px, float)
        near = self.target
        for cand in self.candidates(m, px, k=6):
            sep = abs(cand.s - near.s)
            if c.closed:
                sep = min(sep, c.length - sep)
            if sep > 4.0 * (near.distance + margin_px) + 2.0 * self.config.epsilon_px \
                    and cand.distance <= near.distance + margin_px:
                return float(cand.distance)
        return None

    def target_evidence(self, y: np.ndarray, pair: tuple[NearestPoint, NearestPoint], band_px: float,
                        reach_px: float = 100.0) -> TargetEvidence:
        """Whether the images confirm the target pair ``pair`` (:meth:`target_pair`) with the
        tip's pixels y there: the target camera's point is a pixel, so only the other image
        says where along the target's viewing ray the tip is. Its contour points whose epipolar
        coordinate lies within ``band_px`` (across the epipolar lines) of the target's
        (G_q's θ corrected by the tip's own epipolar error δ) are pairs the images cannot
        tell apart; their spread along the ray, triangulated under G_q, is the depth the
        images leave open. Where the contour crosses the epipolar line steeply that is the
        band over the sine, a few hundredths of a mm; at an epipolar tangency the contour
        runs along the line and the spread is millimetres (the shipped circle's top, 1.4 mm
        off C with both images on their curves), or the line misses the contour altogether."""
        m = self.config.target_camera
        o = 1 - m
        ec, c_o = self.epipolar, self.contours[o]
        n_t, n_o = pair[m], pair[o]
        theta, roots = self._target_roots(y)
        r = float(n_o.s)

        # Both images' contours are uncertain by the band (and by their polylines' chords): the
        # target's point across its epipolar lines moves θ, the other contour across them too.
        band_m = band_px + chord_error_px(self.contours[m], n_t.s)
        band_o = band_px + chord_error_px(c_o, r)
        slack = band_m * float(ec.grad(m, n_t.s))

        def excess(s: np.ndarray) -> np.ndarray:  # < 0: within the band of the target's epipolar line
            d = np.abs((ec.theta(o, s) - theta + np.pi) % (2 * np.pi) - np.pi)
            return d - np.hypot(slack, band_o * ec.grad(o, s))  # the two images' errors are independent

        cond = float(ec.conditioning(o, r))
        if float(np.abs((ec.theta(o, r) - theta + np.pi) % (2 * np.pi) - np.pi)) > band_o * float(ec.grad(o, r)):
            return TargetEvidence(math.inf, 0.0, f"the target's epipolar line does not cross image {o + 1}'s contour "
                                                 "near the tip (an epipolar tangency): the images cannot place the "
                                                 "tip along the target's viewing ray")
        h = 0.25 * ec.grid(o)
        ends = []
        for sign in (1.0, -1.0):
            s = r + sign * h * np.arange(1, int(reach_px / h) + 1)
            if not c_o.closed:
                s = s[(s >= 0.0) & (s <= c_o.length)]
            f = excess(s)
            out = np.flatnonzero(f > 0.0)
            if not len(out):
                if len(s) and (c_o.closed or 0.0 < s[-1] < c_o.length):
                    ends = None  # the band runs on past reach_px: no place along the ray
                    break
                ends.append(float(s[-1]) if len(s) else r)  # an open contour's end bounds it
                continue
            j = int(out[0])
            a, fa = (r, float(excess(np.array([r]))[0])) if j == 0 else (float(s[j - 1]), float(f[j - 1]))
            b, fb = float(s[j]), float(f[j])
            ends.append(a + (b - a) * (-fa / (fb - fa)) if fb != fa else a)
        if ends is None:
            return TargetEvidence(math.inf, cond, f"image {o + 1}'s contour runs along the target's epipolar line for "
                                                  f"more than {reach_px:g} px: the images cannot place the tip along "
                                                  "the target's viewing ray")
        try:
            x0 = model_left_inverse(self.geom.rig, np.concatenate([n_t.point, c_o.point_at(r)]))
            depth = max(float(np.linalg.norm(model_left_inverse(
                self.geom.rig, np.concatenate([n_t.point, c_o.point_at(e)])) - x0)) for e in ends)
            cond_m = float(ec.conditioning(m, n_t.s))
            if cond_m < TARGET_SIGN_CONDITIONING:
                # The target itself sits at a tangency of its image: the slope sign that tells a
                # crossing from its ghost is noise there, so every crossing is a candidate.
                roots = [q for q, _ in ec.roots(o, theta, 0.0, c_o.length)]
                trusted = False
            else:
                trusted = self.closed and self._whole_curve is not None
            if trusted:
                # The whole-curve correspondence names the strand; a crossing far from it is a
                # ghost the tip's own δ made self-consistent (a wrong G_q far from the target).
                L = c_o.length
                want = self._whole_curve.partner(m, n_t.s)
                off = abs((r - want + 0.5 * L) % L - 0.5 * L)
                if off > TARGET_MAP_FRACTION * L:
                    return TargetEvidence(math.inf, cond, f"the target's partner in image {o + 1} lies "
                                                          f"{off:.0f} px along its contour from where the whole-curve "
                                                          "correspondence puts it: a crossing of another strand")
            if len(roots) > 1 and not trusted:
                # Other strands cross the target's epipolar line and nothing says which one
                # corresponds: each is a place the tip could be.
                others = [q for q in roots if min(abs(q - e) for e in (r, *ends)) > 2.0 * ec.grid(o)]
                for q in others:
                    d = float(np.linalg.norm(model_left_inverse(
                        self.geom.rig, np.concatenate([n_t.point, c_o.point_at(q)])) - x0))
                    if d > TARGET_EVIDENCE_M:
                        return TargetEvidence(math.inf, cond, f"the target's epipolar line crosses image {o + 1}'s "
                                                              f"contour {len(roots)} times, {d * 1e3:.1f} mm apart "
                                                              "along the target's viewing ray, and nothing tells "
                                                              "which crossing corresponds")
        except ModelError:
            depth = math.inf
        if depth <= TARGET_EVIDENCE_M:
            return TargetEvidence(depth, cond, None)
        return TargetEvidence(depth, cond, f"the target's partner in image {o + 1} lies where its contour crosses the "
                                           f"epipolar line at a sine of {cond:.2f}: within the images' {max(band_m, band_o):.2g} px "
                                           f"the tip could be {depth * 1e3:.2f} mm along the target's viewing ray "
                                           f"(more than {TARGET_EVIDENCE_M * 1e3:g} mm)")
