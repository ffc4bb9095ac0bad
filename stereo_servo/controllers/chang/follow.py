"""Following (eq. 5–7): contact, the falsifier on the tip's local feet, and the set-point rule.

The rule (:meth:`Follower.select`): the order-consistent admissible pairs of M(t) lie beyond the
falsified chain's frontier in both images; image 1's set-point is its nearest point in the window
just beyond its frontier, and image 2's is its partner under the correspondence map of
:mod:`stereo_servo.pairing` (``pairing = "epipolar"``) or its own nearest point past its frontier
(``"frontier"``). When M(t) is exhausted the verdict is COMPLETED, or AMBIGUOUS when too much of
the contour was crossed through tangency zones the images did not confirm.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ...errors import ModelError
from ...pairing import CorrespondenceTracker, Pairing, matching_conditioning
from ...polyline import NearestPoint
from ...status import Status
from .config import OFFSET_FLOOR_PX, ControllerConfig
from .falsifier import Falsifier
from .geometry import CurveGeometry
from .law import Stall, model_left_inverse

__all__ = ["FollowState", "Follower", "residual_offsets"]


#: The causes the verdict's unverified fraction is made of, and what each means (the keys of
#: ``metrics.json``'s ``unverified``).
UNVERIFIED_CAUSES = {
    "zone_unanchored": "tangency zones the pass began in (their entry never confirmed)",
    "zone_extrapolated": "tangency zones with no well-conditioned pair in reach ahead, never matched again (an open contour's last zone)",
    "zone_evidence": "tangency zones whose exit jump or drift exceeded the verdict's MAX_EXIT_JUMP_MM, the tip's own images putting it off too, whose weak matches inside contradicted the map by as much, or where the tip's own images put it more than max_tip_deviation_mm off whatever the exit said",
    "zone_long": "tangency zones longer than controller.max_zone_fraction of the image (less any stretch only G_q called a tangency where the learnt geometry is trusted)",
    "zone_corner": "tangency zones that meet a corner of the contour's image (the map they interpolate is not smooth there)",
    "zone_recovery": "the way back to C past the exits of zones that showed the pairing off (as long again as the zone)",
    "bridged": "stretches hidden at t = 0 and bridged, never confirmed by a later look",
    "skipped": "arcs the falsified chain closed over without the tip's image within ε",
    "ill_conditioned": "image 1's arc below controller.min_conditioning (pairing = \"frontier\" has no evidence there)",
}


#: A corner of the contour's image this close to a tangency zone's end counts as in it [px].
CORNER_MARGIN_PX = 8.0
#: When one image's chain has reached an open contour's end, the other's remainder is let go
#: only where it holds less than this much contour [m]: the false-completion bound. The images
#: place a tube's ends to about a pixel, so the two ends need not correspond and the tip may
#: settle within ε of neither; but where the rest of the curve runs along the first camera's
#: rays, a pixel of the second's remainder can hold millimetres.
END_SHORTFALL_M = 1e-3
#: The contour's length per pixel of an image's arc at the end is the tip's own: its G_q path
#: over its last this many pixels of progress along that image's contour [px].
END_RATE_PX = 10.0
#: Finishing an end that the tip cannot reach (the two images' ends do not correspond) is let
#: go within 2ε once the remainder has not shrunk by this much [px] ...
FINISH_PROGRESS_PX = 0.05
#: ... for this many control steps (1 s at 30 Hz).
FINISH_SETTLE_STEPS = 30


#: The smallest RMS image motion per step [px] that G_q predicts for the arm's motion over a
#: chunk for :func:`residual_offsets` to correct G_q's map by it: following at 15 mm/s moves an
#: image about 1 px per step; settling at an open end, about nothing.
MIN_MOTION_PX = 0.2


def residual_offsets(d: np.ndarray, normals: np.ndarray, jac: np.ndarray, dy: np.ndarray, dr: np.ndarray,
                     chunks: int, min_conditioning: float) -> list[float]:
    """The tip's 3-D offset from C that its images' residual measures, per chunk of the
    following [mm]. Per following step: ``d`` (n, 2) the tip's signed distances to the two
    contour images along their normals [px], ``normals`` (n, 2, 2) those unit normals,
    ``jac`` (n, 4, 3) G_q's Jacobian at the tip [px/m], ``dy`` (n, 4) the tip's image motion since
    the previous step [px] and ``dr`` (n, 3) the arm's tip motion over it [m] (zeros where unknown).

    In each of ``chunks`` chunks of equal step count:

    - G_q's image map is corrected by what the chunk's motion measured: per image the complex
      gain z_i = Σ ẏ_i conj(J_i ṙ) / Σ |J_i ṙ|² (the 2-D vectors as complex numbers), a rotation
      and a scale of the image-plane map, which is what a roll of the camera about its axis or
      a wrong depth does to it (1 where the arm moved less than :data:`MIN_MOTION_PX` per step);
    - the residuals are averaged (d̄, shrunk towards zero by three standard errors, so that
      zero-mean noise leaves nothing), and so are the corrected normal rows n_iᵀ z_i J_i, the
      2×3 matrix A;
    - the offset is the minimum-norm δ with A δ = d̄: the displacement across C, in the
      normal plane G_q and the motion predict, that leaves that residual.

    A chunk whose σ_min(A) is below ``min_conditioning`` σ_max is a tangency, where the cones
    resolve no depth (a perfect plant's 0.005 px of polyline error reads 1 mm there): NaN,
    for the tangency-zone tests to judge."""
    out = []
    for idx in np.array_split(np.arange(len(d)), max(1, min(chunks, len(d)))):
        m = d[idx].mean(axis=0)
        se = d[idx].std(axis=0) / math.sqrt(len(idx)) if len(idx) > 1 else np.abs(m)
        m = np.sign(m) * np.maximum(np.abs(m) - 3.0 * se, 0.0)  # what zero-mean noise cannot explain
        rows = np.zeros((2, 3))
        for i in range(2):
            pred = np.einsum("kij,kj->ki", jac[idx, 2 * i : 2 * i + 2], dr[idx])  # G_q's image motion
            pc = pred[:, 0] + 1j * pred[:, 1]
            yc = dy[idx, 2 * i] + 1j * dy[idx, 2 * i + 1]
            den = float(np.sum(np.abs(pc) ** 2))
            # a chunk where the arm hardly moved (settling at an open end) measures the noise:
            # G_q's map stays uncorrected there
            moved = den > len(idx) * MIN_MOTION_PX ** 2
            z = complex(np.sum(yc * np.conj(pc)) / den) if moved else 1.0 + 0.0j
            M = np.array([[z.real, -z.imag], [z.imag, z.real]])
            rows[i] = np.mean(np.einsum("ki,ij,kjl->kl", normals[idx, i], M, jac[idx, 2 * i : 2 * i + 2]), axis=0)
        sv = np.linalg.svd(rows, compute_uv=False)
        if not sv[-1] > min_conditioning * sv[0]:
            out.append(math.nan)  # a tangency: no depth there to resolve (the zone tests judge it)
            continue
        out.append(1e3 * float(np.linalg.norm(np.linalg.pinv(rows) @ m)))
    return out


@dataclass
class FollowState:
    """What the follower carries from step to step.

    Attributes:
        heading: +1 / −1, the direction along image 1's s (image 2: heading · orientation).
        turned: an open contour's heading has turned back (or needs no turn: end approach).
        sd: the set-points' arc lengths on each image contour [px], (2,).
        feet: the tip's local foot point on each image near the frontier, (NearestPoint, unwrapped s).
        trail: the tip's recent feet (unwrapped s on each image) and pixels while within ε of
            both curves, newest last, for the contour's length per pixel at an open end
            (:meth:`Follower._length_per_px`); cleared when the heading turns.
        finish_best, finish_idle: while an open end is finished, the smallest remainder seen
            [px] and the steps since it last shrank (:meth:`Follower._end_let_go`).
        grown: chain growth [px] since the last progress.
        tracker, pairing: the correspondence tracker and its last pairing (``pairing = "epipolar"``).
        unverified_fraction: set when M(t) is exhausted (the verdict's figure).
        unverified_parts: its parts by cause, each a fraction of that image's contour (set
            with it): :data:`UNVERIFIED_CAUSES`.
        ambiguous_reason: why the verdict said AMBIGUOUS, in words (None otherwise).
        contact_epipolar_angle_deg: the contour's angle to the epipolar plane at contact.
        windows, dirs: the last step's set-point search windows and directions.
        cross_track_px: per following step, the larger of the tip's two image distances to
            the contour images (its feet); offset_px: their median, set by the verdict.
        residuals: per following step, the evidence of :func:`residual_offsets` (the tip's
            signed distances to the two contour images along their normals [px], the normals,
            G_q's Jacobian at the tip, the tip's image motion and the arm tip's motion).
        residual_offsets_mm, residual_offset_fraction: per chunk of the following, the 3-D
            offset of the tip from C that the images' residual measures [mm], and the fraction
            of the chunks above ``max_residual_offset_mm`` (set by the verdict).
        commands, reversals: following commands, and those pointing against the previous
            one (u_k · u_{k−1} < 0: the law chattering).
    """

    heading: int = 1
    turned: bool = False
    sd: np.ndarray = field(default_factory=lambda: np.zeros(2))
    feet: list | None = None
    trail: deque = field(default_factory=lambda: deque(maxlen=400))
    finish_best: float = math.inf
    finish_idle: int = 0
    grown: float = 0.0
    tracker: CorrespondenceTracker | None = None
    pairing: Pairing | None = None
    unverified_fraction: float | None = None
    unverified_parts: dict | None = None
    ambiguous_reason: str | None = None
    contact_epipolar_angle_deg: float | None = None
    windows: list | None = None
    dirs: tuple[int, int] | None = None
    cross_track_px: list = field(default_factory=list)
    offset_px: float | None = None
    residuals: list = field(default_factory=list)
    residual_offsets_mm: list | None = None
    residual_offset_fraction: float | None = None
    commands: int = 0
    reversals: int = 0
    lead_limited: int = 0


class Follower:
    """Eq. (5)–(7) on the contour pair ``geom``, with the falsifier M(t) and the stall clock."""

    def __init__(self, geom: CurveGeometry, config: ControllerConfig, falsifier: Falsifier, stall: Stall) -> None:
        self.geom = geom
        self.config = config
        self.falsifier = falsifier
        self.stall = stall
        self.state = FollowState()
        self.rig = geom.rig
        self.contours = geom.contours
        self.closed = geom.closed
        self.orientation = geom.orientation
        self.epipolar = geom.epipolar
        self.learner = None  # the controller's EpipolarLearner (controller.learn_epipolar), or None
        self.measurement_noise_px: float | None = None  # the sensor's stated noise (the controller's)
        #: The factor in (0, 1] on G_q's depth per pixel where the tip's images measure its
        #: depth off C: 1 / ρ, the loop gain measured from the images (the controller sets it).
        self.depth_scale = lambda: 1.0
        #: The arm's forward-kinematics tip [m] this step whenever the loop gives it (the
        #: controller sets it), whatever the layers: where the verdict evaluates G_q's Jacobian
        #: (:meth:`residual_offsets`); None: at G_q⁻¹(y). The depth per pixel uses it only with
        #: the ``arm_jacobian`` layer (:attr:`arm_tip`).
        self.kinematic_tip: np.ndarray | None = None
        self._last_evidence: tuple | None = None  # the previous following step's (y, arm tip)

    def contact(self, y: np.ndarray, n1: NearestPoint, n2: NearestPoint, t: float, last_u: np.ndarray) -> Status:
        """First time within ε in both images: check the pair, start the chain, pick a heading
        (``last_u``: the approach's last command, whose direction the closed contour keeps)."""
        eps = self.config.epsilon_px
        i1 = self.contours[0].interval_within(y[:2], eps, n1.s)
        i2 = self.contours[1].interval_within(y[2:], eps, n2.s)
        if not self.closed and self.config.open_approach == "end":
            # Reached at an end pair: the chain starts at the ends (the few ε between the
            # foot and the end are where the images' end points are uncertain; a tip past an
            # end by more than ε, which the approach accepts, falsifies that end's last ε).
            i1, i2 = self._end_interval(0, i1, n1.s), self._end_interval(1, i2, n2.s)
        assert i1 is not None and i2 is not None
        agree, _ = self.geom.pair_geometry(
            n1.point, self.geom.oriented_tangent(0, n1.s), n2.point, self.geom.oriented_tangent(1, n2.s)
        )
        angle = self.geom.epipolar_angle((n1.s, n2.s))
        self.state.contact_epipolar_angle_deg = angle
        if angle < self.config.min_epipolar_angle_deg and self.config.verdict:
            self.falsifier.falsify(i1, i2, extend_chain=False)
            return Status.DEGENERATE
        if agree < 0.0 and self.config.verdict:
            self.falsifier.falsify(i1, i2, extend_chain=False)
            return Status.GHOST
        self.falsifier.falsify(i1, i2, extend_chain=True)
        self.stall.t_progress = t
        if self.closed:
            # Keep moving the way the approach arrived (3-D direction of increasing s_1).
            n_1 = self.geom.tangent_plane_normal(0, n1.point, self.geom.oriented_tangent(0, n1.s))
            n_2 = self.geom.tangent_plane_normal(1, n2.point, self.geom.oriented_tangent(1, n2.s))
            T = np.cross(n_1, n_2)
            J = self.rig.jacobian(model_left_inverse(self.rig, np.concatenate([n1.point, n2.point])))
            if float((J[:2] @ T) @ self.geom.oriented_tangent(0, n1.s)) < 0:
                T = -T
            self.state.heading = 1 if float(T @ last_u) >= 0 else -1
        else:
            f1 = n1.s / self.contours[0].length
            f2 = n2.s / self.contours[1].length
            f2 = f2 if self.orientation > 0 else 1.0 - f2
            if self.config.open_approach == "end":
                # From the end reached, towards the other one: one pass, no turn.
                self.state.heading = 1 if 0.5 * (f1 + f2) < 0.5 else -1
                self.state.turned = True
            else:
                # Toward the nearer end first, then back to the other frontier.
                self.state.heading = 1 if 0.5 * (f1 + f2) >= 0.5 else -1
        if self.config.pairing == "epipolar":
            mc = matching_conditioning(self.config.min_conditioning, self.config.min_conditioning_floor,
                                       self.measurement_noise_px)
            self.state.tracker = CorrespondenceTracker(self.epipolar, min_conditioning=mc, learner=self.learner,
                                                       anchor_conditioning=self.config.min_conditioning)
            self.state.tracker.start(n1.s, n2.s, self.dirs())
            self.state.tracker.observe_tip(y, n1.s)
        return Status.FOLLOWING

    def _end_interval(self, i: int, iv: tuple[float, float] | None, s: float) -> tuple[float, float]:
        """Image i's contact interval at an open contour's end: ``iv`` (the part within ε of
        the tip) stretched to the end, or the end's last ε when no part is within ε."""
        L = self.contours[i].length
        at_start = s < 0.5 * L
        if iv is None:
            eps = self.config.epsilon_px
            return (0.0, min(eps, L)) if at_start else (max(L - eps, 0.0), L)
        return (0.0, iv[1]) if at_start else (iv[0], L)

    def dirs(self) -> tuple[int, int]:
        return self.state.heading, self.state.heading * self.orientation

    def unwrap(self, i: int, s: float, ref: float) -> float:
        c = self.contours[i]
        if not c.closed:
            return s
        return s + c.length * round((ref - s) / c.length)

    def falsify_local(self, y: np.ndarray, t: float) -> None:
        """Eq. (6) while following: the interval within ε of y_i around the tip's local foot
        point on each image contour (near the chain, so a self-crossing image cannot jump)."""
        chain = self.falsifier.chain
        assert chain is not None
        eps, W = self.config.epsilon_px, self.config.window_px
        feet = []
        for i, c in enumerate(self.contours):
            a, b = chain[i]
            # The tip is near the frontier it is heading for: search there only, so the cost
            # does not grow with how much of the contour has been followed.
            lo, hi = (b - W, b + W) if self.dirs()[i] > 0 else (a - W, a + W)
            foot = c.nearest_in_range(y[2 * i : 2 * i + 2], lo, hi)
            feet.append((foot, self.unwrap(i, foot.s, b if self.dirs()[i] > 0 else a)))
        self.state.feet = feet
        if max(feet[0][0].distance, feet[1][0].distance) < eps:  # the tip on both curves: its own rate
            self.state.trail.append((feet[0][1], feet[1][1], np.array(y, dtype=float)))
        self.state.cross_track_px.append(max(feet[0][0].distance, feet[1][0].distance))
        self._record_residual(y, feet)
        ivs = []
        for i, c in enumerate(self.contours):
            foot, s = feet[i]
            if foot.distance >= eps:
                return
            iv = c.interval_within(y[2 * i : 2 * i + 2], eps, s)
            if iv is None:
                return
            ivs.append(iv)
        # The tip may reach an admissible pair a little ahead of the frontier (the window):
        # the chain then closes the gap.
        growth = self.falsifier.falsify(ivs[0], ivs[1], extend_chain=True, gap=W)
        if growth > 0:
            self.state.grown += growth
        if self.state.grown > eps:
            self.state.grown = 0.0
            self.stall.t_progress = t
            self.stall.best_err = math.inf

    def _record_residual(self, y: np.ndarray, feet: list) -> None:
        """Keep this step's evidence for :func:`residual_offsets` (``state.residuals``): only
        while the tip is within ε of both curves (the residual it measures is a fraction of a
        pixel; an open contour's way back after its turn, or a tip searched for in the window
        at the far frontier, is millimetres off and not following)."""
        if max(feet[0][0].distance, feet[1][0].distance) >= self.config.epsilon_px:
            self._last_evidence = None  # the next step's motion starts afresh
            return
        at = self.kinematic_tip
        try:
            J = self.rig.jacobian(at if at is not None else model_left_inverse(self.rig, y))
        except ModelError:
            return  # no model point: the step gives no evidence (and counts for none)
        d, normals = np.zeros(2), np.zeros((2, 2))
        for i, c in enumerate(self.contours):
            foot = feet[i][0]
            t = c.tangent_at(foot.s)
            normals[i] = np.array([-t[1], t[0]]) / max(float(np.linalg.norm(t)), 1e-12)
            d[i] = float(normals[i] @ (y[2 * i : 2 * i + 2] - foot.point))
        prev = self._last_evidence
        y = np.array(y, dtype=float)
        if prev is not None and at is not None and prev[1] is not None:
            dy, dr = y - prev[0], at - prev[1]
        else:
            dy, dr = np.zeros(4), np.zeros(3)  # no motion measured: G_q's map uncorrected
        self._last_evidence = (y, None if at is None else np.array(at, dtype=float))
        if np.all(np.isfinite(J)) and np.all(np.isfinite(d)):
            self.state.residuals.append((d, normals, J, dy, dr))

    def residual_offsets(self) -> tuple[list[float], float]:
        """The tip's 3-D offset from C that its images' residual measures, per chunk of the
        following [mm] (NaN: a tangency), and the fraction of the other chunks above
        ``max_residual_offset_mm``: :func:`residual_offsets` on ``state.residuals``."""
        c = self.config
        res = self.state.residuals
        if not res:
            return [], 0.0
        out = residual_offsets(*(np.array([r[k] for r in res]) for k in range(5)),
                               c.residual_chunks, c.min_residual_conditioning)
        o = np.array(out)
        frac = float(np.mean(o[np.isfinite(o)] > c.max_residual_offset_mm)) if np.isfinite(o).any() else 0.0
        return out, frac

    def remaining(self, i: int, direction: int) -> float:
        """Image arc length still admissible ahead of the chain in ``direction``."""
        c = self.contours[i]
        a, b = self.falsifier.chain[i]  # type: ignore[index]
        if c.closed:
            return max(c.length - (b - a), 0.0)
        return max(c.length - b, 0.0) if direction > 0 else max(a, 0.0)

    def select(self, y: np.ndarray) -> tuple[Status, np.ndarray | None]:
        """Eq. (7): y_d from the admissible set, respecting the whole-curve correspondence.

        Why not the naive readings: with M(t) a set of *pairs*, each image's projection of M
        stays the whole contour (no pair can be falsified in advance), so per-image argmins over
        those projections return the tip's own foot points and the tip stops; a joint argmin
        over all pairs picks non-corresponding pairs (one image on the tip, the other ε away)
        whose least-squares triangulation lies off the contour, where the residual sits in J's
        left null space and the tip stops; each image independently taking its nearest
        unvisited point lets one image pull "ahead" while the other pulls "behind" (their 3-D
        components cancel) and the tip deadlocks.

        This rule: the true correspondence is monotone (orientation ``self.orientation``), and
        the falsified chain [a_1, b_1] × [a_2, b_2] contains it from contact up to the
        frontier. The pairs of M(t) consistent with that ordering lie beyond the frontier in
        both images at once, a product set, so the joint argmin of eq. (7) over it is the
        per-image nearest point in the window just beyond the frontier (same heading in both
        images). When one side of an open contour is exhausted in both images the heading
        turns back to the other frontier; when no admissible pair is left: COMPLETED.

        Returns (FOLLOWING, y_d) or (the outcome, None) when M(t) is exhausted or a ghost is seen.
        """
        chain = self.falsifier.chain
        assert chain is not None
        W = self.config.window_px
        # The order-consistent admissible set is a product (ahead in image 1) × (ahead in
        # image 2): it is empty as soon as either factor is.
        finishing: int | None = None
        for _ in range(2):
            dirs = self.dirs()
            rem = [self.remaining(i, dirs[i]) for i in range(2)]
            if min(rem) > 1e-9:
                break
            for i in range(2):
                # One image done while the other has much left: the two images were traversed
                # inconsistently, the tip followed a ghost.
                if (rem[i] <= 1e-9 and rem[1 - i] > self.config.ghost_end_fraction * self.contours[1 - i].length
                        and self.config.verdict):
                    return Status.GHOST, None
            other = 0 if rem[0] > rem[1] else 1
            if ((self.config.pairing == "epipolar" or not self.config.verdict) and rem[other] > 1e-9
                    and not self._end_let_go(y, other, rem[other])):
                # One image is done, the other is not: the rest of the contour is foreshortened
                # in the first (it runs along that camera's rays). Finish it with the done
                # image's set-point held at its end; completion needs both. (A 2ε slack on the
                # other image's remainder in pixels let an open chain whose last 5.6 mm project
                # to 0.9 px and 3.7 px end `completed` 5.6 mm short, at 95% coverage.)
                finishing = 1 - other
                break
            if self.closed or self.state.turned:
                return self.verdict(y), None
            self.state.heading = -self.state.heading
            self.state.turned = True
            self.state.trail.clear()
            self.state.finish_best, self.state.finish_idle = math.inf, 0
            self.stall.best_err = math.inf
        else:
            return self.verdict(y), None
        yd = np.empty(4)
        windows = []
        for i, c in enumerate(self.contours):
            a, b = chain[i]
            if dirs[i] > 0:
                lo, hi = b, (min(b + W, a + c.length) if c.closed else min(b + W, c.length))
            else:
                lo, hi = (max(a - W, b - c.length) if c.closed else max(a - W, 0.0)), a
            if finishing == i:
                lo = hi = (hi if dirs[i] > 0 else lo)
            npnt = c.nearest_in_range(y[2 * i : 2 * i + 2], lo, hi)
            yd[2 * i : 2 * i + 2] = npnt.point
            self.state.sd[i] = npnt.s
            windows.append((lo, hi))
        if self.state.tracker is not None and finishing is None:
            self.pair_setpoints(y, yd, windows, dirs)
        self.state.windows, self.state.dirs = windows, dirs
        return Status.FOLLOWING, yd

    def _end_let_go(self, y: np.ndarray, i: int, rem: float) -> bool:
        """Whether image i's remainder ``rem`` [px] at an open end (the other image done) may be
        let go: it holds at most :data:`END_SHORTFALL_M` of contour at the tip's own length per
        pixel, or it is within the 2ε slack and finishing has stopped shrinking it (the two
        images' ends do not quite correspond: the tip settles within ε of neither)."""
        st = self.state
        if rem < st.finish_best - FINISH_PROGRESS_PX:
            st.finish_best, st.finish_idle = rem, 0
        else:
            st.finish_idle += 1
        if rem <= 2.0 * self.config.epsilon_px and st.finish_idle >= FINISH_SETTLE_STEPS:
            return True
        return bool(rem * self._length_per_px(y, i) <= END_SHORTFALL_M)

    def _length_per_px(self, y: np.ndarray, i: int) -> float:
        """The contour's length [m] per pixel of image i's arc where the tip is: G_q's path of
        the tip's own triangulation over its last :data:`END_RATE_PX` of progress along image
        i's contour, scaled by the measured loop gain; inf where that cannot be measured."""
        trail = self.state.trail
        if not trail:
            return math.inf
        s_now = trail[-1][i]
        old = next((t for t in reversed(trail) if abs(s_now - t[i]) >= END_RATE_PX), trail[0])
        ds = abs(s_now - old[i])
        if ds < 1e-6:
            return math.inf
        try:
            path = np.linalg.norm(model_left_inverse(self.rig, y) - model_left_inverse(self.rig, old[2]))
        except ModelError:
            return math.inf
        return float(path * self.depth_scale() / ds)

    def unverified_px(self, y: np.ndarray) -> float:
        """Image-1 arc length [px] followed without the images confirming the pairing.

        ``"epipolar"`` pairing: the tangency zones that were extrapolated and never matched again, are still open, began
        at contact (entry unconfirmed), are longer than ``max_zone_fraction`` of the contour,
        meet a corner, or whose evidence (:attr:`~stereo_servo.pairing.Zone.evidence_px`,
        converted by G_q's depth per pixel of image-2 shift at the tip y) exceeds
        ``max_exit_jump_mm`` while the tip's own images put it more than
        ``max_tip_deviation_mm`` off (:meth:`_zone_causes`). ``"frontier"`` pairing has no
        evidence at all where the contour is ill-conditioned: all of image 1 below
        ``min_conditioning`` counts.

        A zone whose evidence exceeds ``max_exit_jump_mm`` (and whose tip went off) is not
        merely unconfirmed: its exit showed the pair off, so the tip was off C there, and it
        counts twice, the second time for the tip's way back to C past the exit. Near a
        tangency a depth error moves the tip's images along the contour's images, the
        components the law weights by ``tangent_weight`` (0.1), so the recovery is slow: a
        rendered circle's 28-px zone (4.7% of its image) that exited 2.5 mm off left the tip
        more than 1 mm off C over 6.5% of its length, and with the zone counted once the
        episode said ``completed`` at p95 1.16 mm."""
        c = self.config
        if self.state.tracker is None:
            cond = self.epipolar.conditioning(0, np.linspace(0.0, self.contours[0].length, 2000))
            return float(np.mean(cond < c.min_conditioning) * self.contours[0].length)
        mm_per_px = self.depth_per_px(y) * 1e3
        return float(sum(z.length_px for z in self._zones() for _ in self._zone_causes(z, mm_per_px)))

    def _zones(self) -> list:
        """The tracker's closed zones and its open one, if any."""
        zones = self.state.tracker.judged_zones()
        oz = self.state.tracker.open_zone()
        if oz is not None:
            zones.append(oz)
        return zones

    def _zone_causes(self, z, mm_per_px: float) -> list[str]:
        """Why the zone counts as unverified (:data:`UNVERIFIED_CAUSES`): its first cause in
        that order, and ``zone_recovery`` too when its exit showed the pairing off by more than
        ``max_exit_jump_mm`` (the zone counts twice: it and the tip's way back to C); empty for
        a verified zone.

        A zone whose exit showed its set-point pair off is forgiven where the tip's own images
        (:attr:`~stereo_servo.pairing.Zone.tip_samples`: its feet on both contour images, one
        point's two images, against the zone's map re-fitted with the exit match) kept the tip
        within ``max_tip_deviation_mm`` through the zone and past it: the law weights the
        pair's error along the contour's images by ``tangent_weight``, so a pair off need not
        take the tip off (9 family episodes whose tip followed within 0.5 mm said
        ``ambiguous`` for their pair's exit jump alone). Only the exit's jump and drift are
        forgiven so: a zone whose weak matches inside contradict even the map re-fitted with
        the exit's jump (:attr:`~stereo_servo.pairing.Zone.refit_inconsistency_px`) beyond
        ``max_exit_jump_mm`` stays unverified whatever the tip's samples say, for they measure
        the tip against that map (a Monte Carlo knot whose map strayed 1.5–2 px inside two
        zones, its exits within 1 px, rode a ghost of C 2.4 mm off with its samples under
        1 mm, and said ``completed``). And the tip's samples accuse a zone whatever its exit
        said: a zone whose samples put the tip more than ``max_tip_deviation_mm`` off is
        unverified and counts twice too (the rotation band's draws with pixel noise exited
        zones within 1.3 mm while the tip's images put it 2 mm off, the tip up to 3.9 mm off C,
        and said ``completed``)."""
        c = self.config
        contradicted = math.isfinite(z.evidence_px) and z.evidence_px * mm_per_px > c.max_exit_jump_mm
        # The tip's samples are measured against the map re-fitted with the exit's jump: they
        # vouch for the zone only where the zone's weak matches agree with that re-fitted map.
        # A tip that followed a map its own zone's matches contradicted is no evidence that it
        # stayed on C.
        inside = z.refit_inconsistency_px * mm_per_px > c.max_exit_jump_mm
        tip_mm = math.nan
        if z.tip_samples:
            S = np.asarray(z.tip_samples, dtype=float)
            tip_mm = float(np.max(np.where(np.isfinite(S[:, 2]), S[:, 2], S[:, 1] * mm_per_px)))
        # Off C, and the way back counted too: where the tip's own images put it more than
        # max_tip_deviation_mm off, whatever the exit said (an exit within max_exit_jump_mm is no
        # evidence that the tip stayed on C; NaN, no sample: no evidence), or where the exit
        # showed the pair off and the tip's samples cannot answer for it (none, or ``inside``).
        off = tip_mm > c.max_tip_deviation_mm or (contradicted and (inside or not z.tip_samples))
        if z.unanchored:
            key = "zone_unanchored"
        elif z.extrapolated and not math.isfinite(z.exit_jump_px):
            # Carried on with nothing ahead to aim at, and never matched again: nothing checked
            # it. One matched again has its exit jump, which for a slope carried on is the drift
            # it accumulated, and is judged by it below (a held-out spline's two zones, extrapolated
            # for want of a pair conditioned 0.4 ahead near its end, exited within 0.2 mm with the
            # tip within 0.11 mm, and the episode said ``ambiguous``).
            key = "zone_extrapolated"
        elif not math.isfinite(z.evidence_px) or off:
            key = "zone_evidence"
        elif z.judged_length_px > c.max_zone_fraction * self.contours[0].length:
            # less the stretch only G_q calls a tangency, where the learnt geometry is trusted
            # (a zone that is the union of G_q's tangency and the true one is longer than either)
            key = "zone_long"
        elif self._meets_corner(z):
            key = "zone_corner"
        else:
            return []
        return [key, "zone_recovery"] if off else [key]

    def _meets_corner(self, z) -> bool:
        """Whether a corner of image 1's contour (:func:`~stereo_servo.polyline.corners`) lies in
        the zone or within :data:`CORNER_MARGIN_PX` of its ends. A zone's pairing interpolates
        the correspondence map with the slopes of its ends' neighbourhoods; at a corner the
        map's slope jumps, so an interpolation that agrees with the matches at both ends can
        still be millimetres off in between (a hexagon's side along the epipolar lines, 4.5 mm
        off mid-side, exit jump within its limit, on the plant)."""
        cached = self.__dict__.get("_corners")
        if cached is None:
            from ...polyline import corners

            cached = self.__dict__["_corners"] = corners(self.contours[0])
        if not len(cached):
            return False
        L = self.contours[0].length
        lo, hi = sorted((z.s1_start, z.s1_end))
        lo, hi = lo - CORNER_MARGIN_PX, hi + CORNER_MARGIN_PX
        if self.contours[0].closed:
            return bool(np.any(np.mod(cached - lo, L) <= hi - lo))
        return bool(np.any((cached >= lo) & (cached <= hi)))

    def _bridged_and_skipped(self) -> tuple[float, float]:
        """The larger image's fractions of contour bridged across an occluder at t = 0 and
        never confirmed, and skipped by the falsified chain."""
        return (max(getattr(cc, "unobserved_px", 0.0) / cc.length for cc in self.contours),
                max(sk / cc.length for sk, cc in zip(self.falsifier.skipped, self.contours)))

    def unverified_parts(self, y: np.ndarray) -> dict[str, float]:
        """The verdict's unverified fraction by cause (:data:`UNVERIFIED_CAUSES`): each zone
        counted once, under the first of its causes in that order, and a contradicted one once
        more under ``zone_recovery``; ``bridged`` and ``skipped`` as the verdict adds them (the
        larger image's)."""
        L = self.contours[0].length
        parts = dict.fromkeys(UNVERIFIED_CAUSES, 0.0)
        if self.state.tracker is not None:
            mm_per_px = self.depth_per_px(y) * 1e3
            for z in self._zones():
                for key in self._zone_causes(z, mm_per_px):
                    parts[key] += z.length_px / L
        else:
            parts["ill_conditioned"] = self.unverified_px(y) / L  # "frontier" pairing
        parts["bridged"], parts["skipped"] = self._bridged_and_skipped()
        return parts

    def depth_per_px(self, y: np.ndarray) -> float:
        """How far [m] G_q's triangulation moves when image 2's point shifts 1 px along its
        epipolar line (image 1 fixed), at the tip's pixels y: the depth that a pairing error
        of 1 px costs inside a tangency zone, where the contour runs along the epipolar lines.
        Where the loop gives the arm's tip (:attr:`kinematic_tip`), whatever the layers, G_q's
        at that point instead: 1 / the image-2 speed of a step along camera 1's ray through it.
        G_q⁻¹(y) is metres off where G_q's rays nearly meet at infinity, and its depth per
        pixel several times off under a rotated G_q: the verdict read its evidence in it and
        both cried wolf (the 20°-rotated circle, 5.6 mm/px against 2.6 at the tip, a 0.70-mm
        following `ambiguous`) and passed a tip 7.7 mm off C (the rotation band: 0.2 mm/px
        with chang_adaptive's loop gain). The arm's tip is the loop's own evidence."""
        at = self.kinematic_tip
        if at is not None:
            d = at - self.rig.cameras[0].position
            m = float(np.linalg.norm(self.rig.jacobian(at)[2:] @ (d / np.linalg.norm(d))))
            return 1.0 / m if m > 0 else math.inf
        th = self.epipolar.theta_pixel
        g = np.array([th(1, y[2:] + [0.5, 0.0]) - th(1, y[2:] - [0.5, 0.0]),
                      th(1, y[2:] + [0.0, 0.5]) - th(1, y[2:] - [0.0, 0.5])])
        if not np.linalg.norm(g) > 0:
            return math.inf
        t2 = np.array([-g[1], g[0]]) / np.linalg.norm(g)
        try:
            a = model_left_inverse(self.rig, y)
            b = model_left_inverse(self.rig, np.concatenate([y[:2], y[2:] + t2]))
        except ModelError:
            return math.inf
        return float(np.linalg.norm(b - a))

    def verdict(self, y: np.ndarray) -> Status:
        """M(t) is exhausted: COMPLETED when the pairing was confirmed over enough of the
        contour, the law did not chatter (at most ``max_chatter_fraction`` of the following
        commands reversed the previous one) and the tip's images stayed on the contour's images
        while following (the median of the larger image distance below ``max_offset_eps`` ε, or
        ``OFFSET_FLOOR_PX``);
        AMBIGUOUS otherwise."""
        parts = self.unverified_parts(y)
        self.state.unverified_parts = parts
        frac = self.unverified_px(y) / self.contours[0].length
        # stretches of either contour image bridged across an occluder at t = 0 were never seen
        frac += parts["bridged"]
        # arcs the chain closed over without the tip's image passing within ε (the tip cut
        # across them): not traversed, whatever the pairing
        frac += parts["skipped"]
        self.state.unverified_fraction = frac
        ct = self.state.cross_track_px
        self.state.offset_px = float(np.median(ct)) if ct else 0.0
        chatter = self.state.reversals / self.state.commands if self.state.commands else 0.0
        c = self.config
        reasons = []
        if chatter > c.max_chatter_fraction:
            # The command reversed from step to step while following: the law overshoots every
            # step (G_q's depth gain far too high: its rays nearly parallel at the contour), and
            # the tip oscillates about C at v_max instead of following it.
            reasons.append(f"the law chattered: {100 * chatter:.0f}% of the following commands reversed the "
                           f"previous one (controller.max_chatter_fraction = {c.max_chatter_fraction:g})")
        offsets, off_frac = self.residual_offsets()
        self.state.residual_offsets_mm, self.state.residual_offset_fraction = offsets, off_frac
        if off_frac > c.max_residual_offset_fraction:
            # The tip's images rested a steady fraction of a pixel off the curves, where that
            # fraction could mean millimetres: the images do not place the tip on C.
            fin = sorted(v for v in offsets if math.isfinite(v))
            worst = float(np.median(fin[-max(1, round(off_frac * len(fin))):]))
            reasons.append(f"over {100 * off_frac:.0f}% of the following the tip's images rested off the contour's "
                           f"images by a residual that puts the tip {worst:.2f} mm off C (median of those chunks; "
                           f"limit {c.max_residual_offset_mm:g} mm over {100 * c.max_residual_offset_fraction:g}%: "
                           f"controller.max_residual_offset_mm)")
        limit = max(c.max_offset_eps * c.epsilon_px, OFFSET_FLOOR_PX)
        if self.state.offset_px > limit:
            # The tip's images stayed off the contour's images while following: the law could
            # not place it on C (G_q's depth is too wrong there), however the pairs were chosen.
            reasons.append(f"the tip's images stayed {self.state.offset_px:.2f} px (median) off the contour's "
                           f"images while following (limit {limit:.2f} px: controller.max_offset_eps)")
        if frac > c.max_unverified_fraction:
            causes = ", ".join(f"{UNVERIFIED_CAUSES[k]} {100 * v:.1f}%"
                               for k, v in sorted(parts.items(), key=lambda kv: -kv[1]) if v > 0)
            reasons.append(f"{100 * frac:.1f}% of the contour was followed without the images confirming it "
                           f"(controller.max_unverified_fraction = {100 * c.max_unverified_fraction:g}%): {causes}")
        if not c.verdict:
            reasons = []  # the paper's verdict: M(t) exhausted is completed (the figures above are kept)
        self.state.ambiguous_reason = "; ".join(reasons) if reasons else None
        if not reasons:
            return Status.COMPLETED
        return Status.AMBIGUOUS

    def pair_setpoints(self, y: np.ndarray, yd: np.ndarray, windows: list[tuple[float, float]],
                        dirs: tuple[int, int]) -> None:
        """Replace image 2's set-point by the partner of image 1's under the correspondence map
        (:mod:`stereo_servo.pairing`), so the pair corresponds through epipolar tangencies."""
        tr = self.state.tracker
        assert tr is not None
        if tr.dirs != dirs:  # an open contour turned back: anchor the new pass at the chain's far
            # frontier pair, which the tip occupied (in correspondence) when the chain began there
            ch = self.falsifier.chain
            tr.start(*(ch[i][1] if dirs[i] > 0 else ch[i][0] for i in range(2)), dirs)
        if self.state.feet is not None:
            tr.observe_tip(y, self.state.feet[0][1])
            if tr.wants_feet:  # G_q's depth per pixel only where a zone's evidence is being taken
                tr.observe_feet(self.state.feet[0][1], self.state.feet[1][1],
                                self.depth_per_px(y) * 1e3 * self.depth_scale())
        c1, c2 = self.contours
        s1 = self.unwrap(0, self.state.sd[0], windows[0][0]) if c1.closed else float(self.state.sd[0])
        pr = tr.partner(s1)
        s2 = pr.s2
        if not c2.closed:
            s2 = min(max(s2, 0.0), c2.length)
        self.state.pairing = pr
        own2 = self.unwrap(1, self.state.sd[1], s2)  # image 2's own set-point, beyond its frontier
        s1n, s2 = self._lead_limited(y, s1, s2, own2, pr)
        if s1n != s1:
            yd[:2] = c1.point_at(s1n)
            self.state.sd[0] = float(s1n % c1.length) if c1.closed else float(s1n)
        yd[2:] = c2.point_at(s2)
        self.state.sd[1] = float(s2 % c2.length) if c2.closed else float(s2)

    def _lead_limited(self, y: np.ndarray, s1: float, s2: float, own2: float, pr) -> tuple[float, float]:
        """The pair (s1, s2), or one nearer the tip when image 1 leads too far.

        Image 1's set-point sits just beyond its frontier, and its partner is where the map
        sends it. Where the contour runs nearly along camera 1's rays, image 1 shows a long
        stretch of it within a few pixels: the tip's ε-interval in image 1 spans that whole
        stretch, image 1's frontier runs ahead of the tip in 3-D, and the partner lands far
        ahead in image 2 (25 px, 30 mm along C, on a spline seen by the diagonal rig). The law
        then drives the tip straight at that pair, across the bend (4.5 mm off C), instead
        of along C. So when the partner lies more than ε beyond image 2's own set-point and
        G_q puts the pair farther from the tip than the law's proportional range v_max / k
        (beyond it the tip moves at v_max straight at the pair), image 2 leads instead: its
        own set-point, paired back in image 1 by the map read backwards
        (:meth:`~stereo_servo.pairing.CorrespondenceTracker.match_inverse`), between the
        tip's foot and image 1's set-point. Matched pairs only (inside a tangency zone the
        interpolation decides), and only when the new pair is nearer the tip."""
        if pr.mode != "matched" or self.state.feet is None:
            return s1, s2
        d2 = self.state.tracker.dirs[1]
        if d2 * (s2 - own2) <= self.config.epsilon_px:
            return s1, s2
        c1, c2 = self.contours

        def lead_m(a: float, b: float) -> float:
            """G_q's distance [m] from the tip to the pair (a, b)."""
            return float(np.linalg.norm(model_left_inverse(self.rig, np.concatenate([c1.point_at(a), c2.point_at(b)]))
                                        - x_tip))

        try:
            x_tip = model_left_inverse(self.rig, y)
            lead = lead_m(s1, s2)
        except ModelError:
            return s1, s2
        if lead <= self.config.v_max / self.config.k:
            return s1, s2
        f1, f2 = self.state.feet[0][1], self.state.feet[1][1]
        f2 = self.unwrap(1, f2, s2)
        frac = min(max((own2 - f2) / (s2 - f2), 0.0), 1.0) if s2 != f2 else 0.0
        eps = self.config.epsilon_px
        s1n = self.state.tracker.match_inverse(own2, f1 + frac * (s1 - f1), min(f1, s1) - eps, max(f1, s1) + eps)
        if s1n is None:
            return s1, s2
        try:
            lead_n = lead_m(s1n, own2)
        except ModelError:
            return s1, s2
        if lead_n >= lead:
            return s1, s2
        self.state.lead_limited += 1
        return s1n, own2

    def confidence(self, status: Status) -> float:
        if status is not Status.FOLLOWING or self.state.pairing is None:
            return math.nan
        return float(self.state.pairing.conditioning) if self.state.pairing.mode == "matched" else 0.0
