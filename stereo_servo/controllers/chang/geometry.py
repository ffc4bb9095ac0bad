"""The contour pair's geometry under G_q: which way the two images' parametrisations run
(the whole-curve correspondence), whether a pair of image points with their tangents is
orientation-consistent, and the contour's angle to the epipolar plane there."""

from __future__ import annotations

import math

import numpy as np

from ...camera import StereoRig
from ...errors import ModelError
from ...pairing import EpipolarCoordinate
from ...polyline import NearestPoint, Polyline
from .config import ControllerConfig
from .law import model_left_inverse

__all__ = ["CurveGeometry", "whole_curve_orientation"]


def _signed_area(V: np.ndarray) -> float:
    x, y = V[:, 0], V[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def whole_curve_orientation(rig: StereoRig, contours: tuple[Polyline, Polyline], tip_px: np.ndarray | None = None) -> int:
    """+1 if increasing s_1 corresponds to increasing s_2 along the curve, else -1.

    Closed: the two images of one loop have the same winding (signed area) when both
    cameras see it from the same side, which holds for any stereo pair whose baseline does
    not pierce the loop's surface. Open: the end-to-end pairing (start↔start, end↔end or
    start↔end) whose triangulations under G_q reproject better.

    ``tip_px`` (the tip's pixels [u1, v1, u2, v2], which always correspond): the reprojection
    residual G_q(G_q⁻¹(y)) − y there is G_q's own error, not a pairing's, and it is taken off
    each end pair's residual first. A model 2° and 4 px off puts 20–25 px of residual on
    every pair, true or not; a line 6° from an epipolar plane differs between its two pairings
    by less than a pixel of that, and the uncorrected rule paired the wrong ends (the tip
    then headed for a point 270 mm off the line). Corrected, the true pairing's residual is
    2–9 px against 22–73 px.
    """
    c1, c2 = contours
    if c1.closed:
        a1, a2 = _signed_area(c1.vertices), _signed_area(c2.vertices)
        return 1 if a1 * a2 >= 0 else -1

    def residual(y: np.ndarray) -> np.ndarray:
        return rig.project(rig.triangulate(y)) - y

    ref = np.zeros(4)
    if tip_px is not None:
        try:
            ref = residual(np.asarray(tip_px, float).reshape(4))
        except ModelError:
            pass  # the tip's rays parallel under G_q: no reference, the plain rule

    def res(p1: np.ndarray, p2: np.ndarray) -> float:
        try:
            return float(np.linalg.norm(residual(np.concatenate([p1, p2])) - ref))
        except ModelError:
            return math.inf

    s1, e1, s2, e2 = c1.vertices[0], c1.vertices[-1], c2.vertices[0], c2.vertices[-1]
    same = res(s1, s2) + res(e1, e2)
    crossed = res(s1, e2) + res(e1, s2)
    return 1 if same <= crossed else -1


class CurveGeometry:
    """The two image contours under the model rig G_q (fixed for an episode).

    Attributes:
        rig: G_q; contours: the two image polylines; closed: both closed;
        orientation: +1 if increasing s_1 corresponds to increasing s_2, else −1;
        epipolar: G_q's epipolar coordinate on the two contours (:mod:`stereo_servo.pairing`).
    """

    def __init__(self, rig: StereoRig, contours: tuple[Polyline, Polyline], config: ControllerConfig,
                 tip_px: np.ndarray | None = None) -> None:
        self.rig = rig
        self.contours = contours
        self.closed = contours[0].closed
        self.config = config
        self.orientation = whole_curve_orientation(rig, contours, tip_px)
        self.epipolar = EpipolarCoordinate(rig, contours)

    def tangent_plane_normal(self, cam_index: int, p: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Unit normal of the plane through camera i's centre containing the image line
        through ``p`` along ``direction`` (back-projected under G_q)."""
        cam = self.rig.cameras[cam_index]
        n = np.cross(cam.ray(p), cam.ray(p + direction))
        nn = np.linalg.norm(n)
        return n / nn if nn > 0 else n

    def pair_geometry(self, p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray) -> tuple[float, float]:
        """For image points p_i with oriented image directions d_i (same sense along the
        curve): (orientation agreement a ∈ [-1, 1] (> 0: consistent), angle [deg] of the 3-D
        direction they define to the epipolar plane through the triangulated point)."""
        n1 = self.tangent_plane_normal(0, p1, d1)
        n2 = self.tangent_plane_normal(1, p2, d2)
        T = np.cross(n1, n2)
        nT = np.linalg.norm(T)
        if nT < 1e-12:
            return 0.0, 0.0
        T = T / nT
        try:
            P = model_left_inverse(self.rig, np.concatenate([p1, p2]))
            J = self.rig.jacobian(P)
        except ModelError:
            return 0.0, 0.0
        v1, v2 = J[:2] @ T, J[2:] @ T
        a1 = float(v1 @ d1) / (np.linalg.norm(v1) * np.linalg.norm(d1) + 1e-300)
        a2 = float(v2 @ d2) / (np.linalg.norm(v2) * np.linalg.norm(d2) + 1e-300)
        c1, c2 = (c.position for c in self.rig.cameras)
        m = np.cross(c2 - c1, P - c1)
        nm = np.linalg.norm(m)
        ang = math.degrees(math.asin(min(1.0, abs(float(T @ m)) / nm))) if nm > 0 else 0.0
        return a1 * a2, ang

    def oriented_tangent(self, i: int, s: float) -> np.ndarray:
        """Image i's tangent at s, in the direction that corresponds to increasing s_1."""
        t = self.contours[i].tangent_at(s)
        return t if (i == 0 or self.orientation > 0) else -t

    def epipolar_angle(self, s: tuple[float, float]) -> float:
        """The contour's angle to the epipolar plane near the pair s [deg], from the tangent and
        forward/backward chords in both images (the largest: a curved contour touching an
        epipolar plane at one point is not degenerate)."""
        span = self.config.degeneracy_span_px
        best = 0.0
        p = [self.contours[i].point_at(s[i]) for i in range(2)]
        cands = [(self.oriented_tangent(0, s[0]), self.oriented_tangent(1, s[1]))]
        for sign in (1, -1):
            ds = [sign * span, sign * span * self.orientation]
            q = []
            for i in range(2):
                c = self.contours[i]
                si = s[i] + ds[i]
                if not c.closed:
                    si = min(max(si, 0.0), c.length)
                q.append(c.point_at(si) - p[i])
            if np.linalg.norm(q[0]) > 1e-9 and np.linalg.norm(q[1]) > 1e-9:
                # Chords point the same way along the curve: both "forward" or both "backward".
                cands.append((q[0], q[1]))
        for d1, d2 in cands:
            best = max(best, self.pair_geometry(p[0], d1, p[1], d2)[1])
        return best

    def consistent(self, a: NearestPoint, b: NearestPoint) -> bool:
        agree, _ = self.pair_geometry(a.point, self.oriented_tangent(0, a.s), b.point, self.oriented_tangent(1, b.s))
        return agree >= 0.0
