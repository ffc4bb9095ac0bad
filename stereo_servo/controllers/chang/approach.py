"""The approach (eq. 3, 4): the set-point pair the tip is driven to before contact, with
ghost avoidance (a pair whose orientations agree with the whole-curve correspondence, or, for
closed contours, the epipolar partner of the better-conditioned image's nearest point, or of the
nearest well-conditioned point where both nearest points lie in a tangency zone or the kept
point's partner does; on a self-crossing image, the partner on the strand the whole-curve
correspondence names) and an open contour's end pair. Stateless: a function of the tip's pixels
and the contour geometry (the controller makes contact at the nearest points instead when the
approach has settled on both curves short of its pair)."""

from __future__ import annotations

from functools import cached_property

import numpy as np

from ...pairing import WholeCurveMap, whole_curve_map
from ...polyline import NearestPoint
from .config import ControllerConfig
from .geometry import CurveGeometry

__all__ = ["Approach"]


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
        ec, tg = self.epipolar, self.target
        nm = NearestPoint(tg.point, float(np.linalg.norm(y[2 * m : 2 * m + 2] - tg.point)), tg.segment, tg.s)
        delta = ec.epipolar_error(y)
        theta = float(ec.theta(m, nm.s)) + (delta if m == 0 else -delta)
        sm = float(ec.slope(m, nm.s))
        c_o = self.contours[o]
        y_o = y[2 * o : 2 * o + 2]
        consistent = [r for r, sl in ec.roots(o, theta, 0.0, c_o.length) if sl * sm * self.orientation > 0]
        if not consistent:
            n_o = c_o.nearest(y_o)
        else:
            r = min(consistent, key=lambda r: float(np.linalg.norm(c_o.point_at(r) - y_o)))
            r = float(r % c_o.length) if c_o.closed else float(min(max(r, 0.0), c_o.length))
            p = c_o.point_at(r)
            n_o = NearestPoint(p, float(np.linalg.norm(y_o - p)), 0, r)
        return (nm, n_o) if m == 0 else (n_o, nm)
