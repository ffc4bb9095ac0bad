"""Chang's correspondence-free stereo servo: encoded error, falsifier, saturated law, status.

Pure numpy. The controller sees only the *model* rig G_q (never the true cameras) and the two
image contours G_1(C), G_2(C) as independent :class:`~stereo_servo.polyline.Polyline` s, each
with its own vertices and arc-length parametrisation s_i. Nothing links vertex j of one image to
vertex j of the other.

Where each equation of the paper lives:

- eq. (3), (4), (7), the encoded error e = y - y_d: :func:`encoded_error`
  (:mod:`stereo_servo.controllers.chang.law`); the approach's set-points (eq. 4):
  :class:`~stereo_servo.controllers.chang.approach.Approach`; the selection of y_d from the
  admissible set while following: :meth:`Follower.select
  <stereo_servo.controllers.chang.follow.Follower.select>`, with image 2's set-point paired to
  image 1's through epipolar tangencies by :mod:`stereo_servo.pairing`
  (:meth:`Follower.pair_setpoints <stereo_servo.controllers.chang.follow.Follower.pair_setpoints>`).
- eq. (5), (6), the falsifier M(t_j+1) = M(t_j) - F(t_j) ∩ M(t_j): :class:`Falsifier`
  (:mod:`stereo_servo.controllers.chang.falsifier`; F(t_j) is the rectangle I_1 × I_2 of
  arc-length intervals within ε of the tip in each image).
- eq. (10), the saturated law u = -η̂ Q J_q' e, Q = (J_q' J_q)^-1 at G_q^-1(y):
  :func:`saturated_law` (:mod:`stereo_servo.controllers.chang.law`).
- the contour pair's geometry under G_q (whole-curve orientation, orientation-consistent pairs,
  the angle to the epipolar plane): :mod:`stereo_servo.controllers.chang.geometry`.

This module composes them into :class:`StereoServoController` (the phases, the stall clock, the
command) and re-exports the public names. Experiment variants (the naive rule, rate-matched
leads) are in :mod:`stereo_servo.controllers.chang.variants`.

The set-point selection rule (why the naive readings deadlock and what this one does) is
described in :meth:`Follower.select <stereo_servo.controllers.chang.follow.Follower.select>`; in short: the paper assumes the two
images' curves correspond *as a whole*, so the true correspondence is a monotone map s_1 → s_2
(orientation found once from the whole curves, under G_q). Following the contour falsifies the
pairs along that map, so the falsified pairs form a chain [a_1, b_1] × [a_2, b_2] around it, and
the admissible pairs that respect the whole-curve ordering are those beyond the chain's frontier
in *both* images. The set-point is the joint argmin of eq. (7) over that product subset of M(t),
searched locally (a window along each image curve), which is the per-image nearest admissible
point ahead of the frontier, heading the same way in both images.

Which pair of that product set, though? Equal pixel leads past both frontiers correspond in
3-D only for contours symmetric about the plane bisecting the baseline. Where the contour
crosses the epipolar planes steeply that does not matter (the normal part of e pins the tip
onto C); near an epipolar tangency it does: a depth offset moves both tip images along the
contour images, the along-curve part of e carries the leads, and non-corresponding leads put
the tip mm off C while both images show it on the contour. So (``pairing = "epipolar"``) image
1's set-point comes from its frontier and image 2's is its partner under the correspondence
map of :mod:`stereo_servo.pairing`: G_q's epipolar coordinate θ, corrected by the epipolar
error δ that the tip's own two (always corresponding) pixels measure for free, matched where
the contour crosses the epipolar lines well, smoothed over neighbouring matches, and
interpolated across tangency zones. The pair stays in M(t) (image 1's set-point lies beyond
its frontier, so no falsified rectangle holds it), so this is still eq. (7)'s argmin over an
order-consistent subset of M(t), now the one along the correspondence map. The controller
keeps the evidence of each zone (how far the pairing jumped or drifted) and refuses to call a
traversal ``completed`` on evidence the images did not give (:attr:`Status.AMBIGUOUS`).
"""


from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np

from ...camera import StereoRig
from .approach import Approach, TargetEvidence, target_band_px
from .config import PAPER_EPSILON_M, ControllerConfig, epsilon_px_from_sensor
from .falsifier import Falsifier
from .follow import Follower
from .geometry import CurveGeometry, whole_curve_orientation
from ..inputs import check_contours, check_measurement
from .law import (INTEGRAL_LIMIT_EPS, CrossTrackIntegral, DepthGainGuard, LoopGain, Stall,
                   along_contour_weight, contour_normals, encoded_error, model_left_inverse,
                   model_offset, saturated_law)
from ...errors import ControllerError, ModelError
from ...fundamental import EpipolarLearner
from ...polyline import Polyline
from ...status import Status

__all__ = [
    "Status",
    "ControllerConfig",
    "ControlStep",
    "Falsifier",
    "StereoServoController",
    "encoded_error",
    "saturated_law",
    "model_left_inverse",
    "epsilon_px_from_sensor",
    "PAPER_EPSILON_M",
]


@dataclass(frozen=True)
class ControlStep:
    """The result of one control step.

    Attributes:
        t: time [s].
        u: commanded tip velocity [m/s], (3,), never NaN.
        e: encoded error y - y_d [px], (4,).
        yd: selected set-points ``[u1, v1, u2, v2]`` [px], (4,).
        sd: their arc lengths on each image contour [px], (2,) (wrapped to [0, L_i)).
        status: see :class:`Status`.
        r_model: G_q^-1(y), the model's estimate of the tip [m], (3,).
        falsified: per image, the falsified arc-length intervals [(lo, hi), ...] (merged,
            wrapped into [0, L_i] for closed curves), for an overlay.
        visited_fraction: per image, the fraction of the contour's length falsified.
        confidence: how far the images confirm the pairing of the two set-points at this step,
            in [0, 1]: the conditioning (sine of the contour-to-epipolar-line angle) of a
            matched pair, 0 for one interpolated or extrapolated across a tangency zone, NaN
            while no pair is formed (approaching, a terminal status, ``pairing = "frontier"``).
        gain_factor: the depth-gain guard's factor on k after this step, in (0, 1]
            (:class:`~stereo_servo.controllers.chang.law.DepthGainGuard`; 1: the paper's k).
    """

    t: float
    u: np.ndarray
    e: np.ndarray
    yd: np.ndarray
    sd: np.ndarray
    status: Status
    r_model: np.ndarray
    falsified: tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]]
    visited_fraction: tuple[float, float]
    confidence: float = math.nan
    gain_factor: float = 1.0

    @property
    def info(self) -> dict[str, object]:
        """What the log and the overlay read, by key (:class:`stereo_servo.loop.Command`)."""
        return {"yd": self.yd, "e": self.e, "sd": self.sd, "r_model": self.r_model, "falsified": self.falsified,
                "visited_fraction": self.visited_fraction, "confidence": self.confidence,
                "gain_factor": self.gain_factor}


class StereoServoController:
    """Correspondence-free stereo trajectory following (Chang), one :meth:`step` per sample.

    Args:
        model_rig: the approximate camera model G_q (the controller never sees the true one).
        contour_images: the contour's image in camera 1 and camera 2, as independent
            polylines [px] (or (N, 2) arrays); both open or both closed.
        config: parameters (defaults: the paper's).

    Attributes:
        measurement_noise_px: the sensor's stated 1σ measurement noise [px], or None (not
            stated). :func:`stereo_servo.loop.run_loop` sets it from the sensor's
            ``measurement_noise_px`` before :meth:`start`; it sets how far into an
            ill-conditioned stretch the epipolar match is trusted
            (:func:`stereo_servo.pairing.matching_conditioning`) from the next contact on (a
            tracker already following keeps its threshold).
    """

    def __init__(
        self,
        model_rig: StereoRig,
        contour_images: tuple[Polyline, Polyline] | None = None,
        config: ControllerConfig | None = None,
    ) -> None:
        if not isinstance(model_rig, StereoRig):
            raise ControllerError(f"model_rig must be a StereoRig, got {type(model_rig).__name__}")
        self.rig = model_rig
        self._noise_px: float | None = None
        self._arm_tip: np.ndarray | None = None  # this step's arm tip, for the arm_jacobian layer
        self.config = config if config is not None else ControllerConfig()
        if not isinstance(self.config, ControllerConfig):
            raise ControllerError(f"config must be a ControllerConfig, got {type(self.config).__name__}")
        self.contours: tuple[Polyline, Polyline] | None = None
        if contour_images is not None:
            self.start(contour_images)

    def start(self, contour_images: tuple[Polyline, Polyline]) -> None:
        """Begin an episode on the contour's two t = 0 images (M(0) = G_1(C) × G_2(C))."""
        polys = check_contours(contour_images)
        self.contours: tuple[Polyline, Polyline] = (polys[0], polys[1])
        self.closed = polys[0].closed
        if self.config.target_camera is not None and self.config.open_approach != "nearest":
            # From a target inside an open contour: to the nearer end, then back (no end pair).
            self.config = dataclasses.replace(self.config, open_approach="nearest")
        self._build(None)
        self.reset()

    def _build(self, tip_px: np.ndarray | None) -> None:
        self.geometry = CurveGeometry(self.rig, self.contours, self.config, tip_px)
        self.orientation = self.geometry.orientation
        self.epipolar = self.geometry.epipolar
        self.approach = Approach(self.geometry, self.config)

    @property
    def measurement_noise_px(self) -> float | None:
        return self._noise_px

    @measurement_noise_px.setter
    def measurement_noise_px(self, value: float | None) -> None:
        if value is not None and (isinstance(value, bool) or not isinstance(value, numbers.Real)
                                  or not (math.isfinite(value) and value >= 0)):
            raise ControllerError(f"measurement_noise_px must be None or a finite number ≥ 0 [px], got {value!r}")
        self._noise_px = None if value is None else float(value)
        if getattr(self, "follower", None) is not None:
            self.follower.measurement_noise_px = self._noise_px
        if getattr(self, "gain_guard", None) is not None:
            self.gain_guard.noise_px = self._noise_px or 0.0

    def reset(self) -> None:
        """Forget the episode: M(0) = G_1(C) × G_2(C), approaching."""
        self.falsifier = Falsifier(self.contours)
        self.stall = Stall()
        self.gain_guard = DepthGainGuard(self.config.gain_backoff, noise_px=self._noise_px or 0.0)
        self.loop_gain = LoopGain(self.config.normalise_gain, floor=self.config.loop_gain_floor)
        self.integral = CrossTrackIntegral(self.config.integral_gain, INTEGRAL_LIMIT_EPS * self.config.epsilon_px)
        self.follower = self._make_follower(self.geometry, self.falsifier, self.stall)
        self.follower.measurement_noise_px = self._noise_px
        # the images' measure of G_q's scale (1 / ρ, or 1 with the loop_gain layer off): a
        # depth G_q makes too long by ρ is that much shorter on the plant
        self.follower.depth_scale = lambda: self.loop_gain.factor
        self.follower.learner = (EpipolarLearner(self.rig, self.contours)
                                 if self.config.learn_epipolar and self.config.pairing == "epipolar" else None)
        self._phase = Status.APPROACHING
        self._learnt_from: float | None = None  # when the learnt epipolar geometry was first trusted [s]
        self._last_u = np.zeros(3)
        self._last_t = -math.inf
        self._terminal_yd: np.ndarray | None = None
        #: At a target held (``after_target = "hold"``): how far the images pin the tip there.
        self.target_evidence: TargetEvidence | None = None
        # An open contour's end-to-end orientation is settled at the first measurement, with
        # G_q's residual at the tip taken off (:func:`whole_curve_orientation`).
        self._orient_pending = not self.closed

    def _make_follower(self, geom: CurveGeometry, falsifier: Falsifier, stall: Stall) -> Follower:
        """The following phase's rule (a variant overrides this one method)."""
        return Follower(geom, self.config, falsifier, stall)

    # --- what the episode and the tests read -------------------------------------------------
    @property
    def tracker(self):
        """The correspondence tracker (``pairing = "epipolar"``, after contact), or None."""
        return self.follower.state.tracker

    @property
    def pairing(self):
        """The last step's pairing of the two set-points (:class:`~stereo_servo.pairing.Pairing`)."""
        return self.follower.state.pairing

    @property
    def unverified_fraction(self) -> float | None:
        """The share of the contour followed without the images confirming the pairing (set
        when M(t) is exhausted)."""
        return self.follower.state.unverified_fraction

    @property
    def unverified_parts(self) -> dict[str, float] | None:
        """:attr:`unverified_fraction` by cause (``follow.UNVERIFIED_CAUSES``), set with it."""
        return self.follower.state.unverified_parts

    @property
    def ambiguous_reason(self) -> str | None:
        """Why the verdict said ``ambiguous``, in words (None otherwise)."""
        return self.follower.state.ambiguous_reason

    @property
    def offset_px(self) -> float | None:
        """The median cross-contour image distance of the tip while following [px] (set when
        M(t) is exhausted; AMBIGUOUS above ``max_offset_eps`` ε and ``OFFSET_FLOOR_PX``)."""
        return self.follower.state.offset_px

    @property
    def gain_backoffs(self) -> int:
        """How many times the depth-gain guard lowered k this episode."""
        return self.gain_guard.backoffs

    @property
    def loop_gain_ratio(self) -> float | None:
        """ρ, the measured loop gain: how much farther the tip's images moved than G_q predicted
        for the commands (1 for an exact model; None with ``normalise_gain`` off)."""
        return float(self.loop_gain.rho) if self.loop_gain.enabled else None

    @property
    def epipolar_learning(self) -> dict | None:
        """The learnt epipolar geometry's record (``learn_epipolar``; None when off): how many
        refits, how many skipped the fits (G_q already predicted the held-out stretch: its
        last check then has only G_q's residual), how many it was trusted after, from when [s],
        and its last check (its held-out, fit and G_q residuals [px] and null ratio)."""
        lr = self.follower.learner
        if lr is None:
            return None
        return {"refits": lr.refits, "unfitted_refits": lr.unfitted, "trusted_refits": lr.adopted,
                "trusted_from_s": self._learnt_from, "trusted_now": lr.coordinate is not None, "last_check": lr.check}

    @property
    def chatter_fraction(self) -> float | None:
        """The share of the following commands that reversed the previous one (None before
        following)."""
        st = self.follower.state
        return st.reversals / st.commands if st.commands else None

    @property
    def residual_offset_mm(self) -> dict | None:
        """The verdict's residual evidence (set when M(t) is exhausted): per chunk of the
        following, the offset from C [mm] the tip's images' residual measures (None: a
        tangency), and the fraction of the other chunks above ``max_residual_offset_mm``."""
        st = self.follower.state
        if st.residual_offsets_mm is None:
            return None
        return {"chunks_mm": [v if math.isfinite(v) else None for v in st.residual_offsets_mm],
                "fraction_above": st.residual_offset_fraction}

    @property
    def contact_epipolar_angle_deg(self) -> float | None:
        return self.follower.state.contact_epipolar_angle_deg

    def unverified_px(self, y: np.ndarray) -> float:
        return self.follower.unverified_px(y)

    # --- the step ----------------------------------------------------------------------
    def step(self, y: np.ndarray, t: float, arm_tip: np.ndarray | None = None) -> ControlStep:
        """One control step: measured tip pixels y = [u1, v1, u2, v2] at time t [s]; ``arm_tip``
        the arm's forward-kinematics tip [m] (base frame), which the ``arm_jacobian`` layer uses, and
        the verdict's residual evidence (where it places G_q's Jacobian)."""
        if self.contours is None:
            raise ControllerError("start(contour_images) must be called before step()")
        tip = _finite_tip(arm_tip)
        self._arm_tip = self._check_arm_tip(tip)
        y = check_measurement(y)
        t = float(t)
        if not math.isfinite(t):
            raise ControllerError(f"time must be finite, got {t}")
        if self._orient_pending:
            if whole_curve_orientation(self.rig, self.contours, y) != self.orientation:
                self._build(y)
                self.reset()
            self._orient_pending = False
        self.follower.kinematic_tip = tip  # after a rebuild: the new follower's
        r_model, Jq = self._model_jacobian(y)
        self.stall.start(t)
        if self._phase.terminal:
            return self._result(t, y, self._terminal_yd, np.zeros(3), self._phase, r_model)
        self.loop_gain.observe(y, t)
        learner = self.follower.learner
        if learner is not None:
            learner.add(y)  # the tip's two pixels: a correspondence
            if learner.coordinate is not None and self._learnt_from is None:
                self._learnt_from = t
        if self._phase is Status.APPROACHING:
            done = self._approach_step(y, t, Jq, r_model)
            if done is not None:
                return done
        return self._follow_step(y, t, Jq, r_model)

    def _approach_step(self, y: np.ndarray, t: float, Jq: np.ndarray, r_model: np.ndarray) -> ControlStep | None:
        """Eq. (3), (4) towards the approach pair; at contact (the tip on both image curves)
        the falsifier starts the chain and None hands the step over to following."""
        cfg, st = self.config, self.follower.state
        eps = cfg.epsilon_px
        r_c = cfg.contact_px if cfg.contact_px is not None else min(eps, max(0.25 * eps, 0.35))
        target = self.approach.target is not None  # a set-point chosen in one image
        if target and self.approach.target_strand_px is not None and cfg.verdict:
            # The pixel is about as near two strands of its contour's image: no one point is meant.
            m = cfg.target_camera
            st.ambiguous_reason = (f"controller.target_px is {self.approach.target.distance:.1f} px and "
                                   f"{self.approach.target_strand_px:.1f} px from two strands of the contour's "
                                   f"image in camera {m + 1} (where it crosses itself): which point is meant "
                                   "cannot be told; pick a pixel nearer one strand")
            self._phase = Status.AMBIGUOUS
            yd = np.concatenate([self.approach.target.point, self.contours[1 - m].nearest(y[2 * (1 - m):][:2]).point])
            if m == 1:
                yd = np.concatenate([yd[2:], yd[:2]])
            self._terminal_yd = yd
            return self._result(t, y, yd, np.zeros(3), self._phase, r_model)
        if target:
            n1, n2 = f1, f2 = self.approach.target_pair(y)
        else:
            n1, n2 = self.approach.setpoints(y)
            f1, f2 = self.approach.feet(y, n1, n2)
            if self.closed and self.stall.stalled(t, cfg.stuck_time_s):
                # Settled on both image curves short of the chosen pair: under an inexact G_q
                # the pair (partner of one image's point through the tip's own epipolar error)
                # can move with the tip and never be reached. The tip within ε of both curves is
                # eq. (5)'s contact; the follower's checks (orientation, degeneracy) and the
                # verdict judge that pair as any other.
                m1, m2 = self.contours[0].nearest(y[:2]), self.contours[1].nearest(y[2:])
                if m1.distance < eps and m2.distance < eps:
                    n1, n2 = f1, f2 = m1, m2
                    r_c = eps
        yd = np.concatenate([n1.point, n2.point])
        # A target is a point, not a curve to follow: it is reached when G_q also puts the tip
        # within target_tolerance_m of it (a fraction of a pixel along an epipolar line is mm).
        if f1.distance < r_c and f2.distance < r_c and (
                not target or model_offset(encoded_error(y, yd), Jq) < cfg.target_tolerance_m):
            if self.approach.target is not None and cfg.after_target == "hold":
                # Reached only where both images place the tip: at an epipolar tangency the
                # other image's contour runs along the target's epipolar line and the tip can
                # sit mm along the target's ray with both images on their curves.
                ev = self.approach.target_evidence(y, (n1, n2), target_band_px(self._noise_px))
                self.target_evidence = ev
                ok = ev.reason is None or not cfg.verdict  # without the verdict layer: the paper's reached
                self._phase = Status.REACHED if ok else Status.AMBIGUOUS
                st.ambiguous_reason = None if ok else ev.reason
            else:
                self._phase = self.follower.contact(y, f1, f2, t, self._last_u)
            if not self._phase.terminal:
                return None
            self._terminal_yd = yd
            st.sd = np.array([n1.s, n2.s])
            return self._result(t, y, yd, np.zeros(3), self._phase, r_model)
        st.sd = np.array([n1.s, n2.s])
        e = encoded_error(y, yd)
        self.stall.update(float(np.linalg.norm(e)), t, eps)
        u = self._law(e, Jq, t)
        status = Status.STUCK if self.stall.stalled(t, cfg.stuck_time_s) else Status.APPROACHING
        return self._command(t, y, yd, u, status, r_model, Jq)

    def _follow_step(self, y: np.ndarray, t: float, Jq: np.ndarray, r_model: np.ndarray) -> ControlStep:
        """Eq. (6) on what the tip reaches, eq. (7)'s set-points, eq. (10) with the along-contour weight."""
        cfg, st = self.config, self.follower.state
        eps = cfg.epsilon_px
        self.follower.falsify_local(y, t)
        outcome, yd = self.follower.select(y)
        if yd is None:
            self._phase = outcome
            yd = np.concatenate([self.contours[0].point_at(st.sd[0]), self.contours[1].point_at(st.sd[1])])
            self._terminal_yd = yd
            return self._result(t, y, yd, np.zeros(3), outcome, r_model)
        e = encoded_error(y, yd)
        W = along_contour_weight(self.contours, st.sd, cfg.tangent_weight)
        if cfg.integral_gain > 0:
            # learn the offset only where the set-points are a matched pair (inside a tangency
            # zone the cross-track errors carry the pairing's error, not the model's bias)
            learn = st.pairing is None or st.pairing.mode == "matched"
            e_law = self.integral.correct(e, contour_normals(self.contours, st.sd), t, learn)
        else:
            e_law = e
        u = self._law(e_law, Jq, t, W, following=True)
        self.stall.update(float(np.linalg.norm(e)), t, eps)  # closing in on a distant frontier is progress too
        stuck = self.stall.stalled(t, cfg.stuck_time_s) and float(np.max(np.abs(e))) > 0.5 * eps
        st.commands += 1
        st.reversals += int(float(u @ self._last_u) < 0.0)
        return self._command(t, y, yd, u, Status.STUCK if stuck else Status.FOLLOWING, r_model, Jq)

    def _law(self, e: np.ndarray, Jq: np.ndarray, t: float, W: np.ndarray | None = None,
             following: bool = False) -> np.ndarray:
        """Eq. (10) with the gain k times the depth-gain guard's factor (:class:`DepthGainGuard`)
        and, while following, the measured loop gain's (:class:`LoopGain`)."""
        cfg, guard = self.config, self.gain_guard
        guard.observe(e, Jq, t)
        k = cfg.k * guard.factor * (self.loop_gain.factor if following else 1.0)
        return saturated_law(e, Jq, k, cfg.v_max, cfg.max_condition, W)

    def _command(self, t: float, y: np.ndarray, yd: np.ndarray, u: np.ndarray, status: Status,
                 r_model: np.ndarray, Jq: np.ndarray) -> ControlStep:
        """Send u (computed with G_q's Jacobian Jq at y): the result, and what the loop-gain
        estimate compares the next measurement with."""
        self._last_u = u
        self._last_t = t
        self.loop_gain.commanded(y, Jq, u, t)
        return self._result(t, y, yd, u, status, r_model)

    def _check_arm_tip(self, tip: np.ndarray | None) -> np.ndarray | None:
        """The arm tip (checked by :func:`_finite_tip`) the ``arm_jacobian`` layer needs (None
        with the layer off)."""
        if not self.config.jacobian_at_arm:
            return None
        if tip is None:
            raise ControllerError("controller.arm_jacobian is enabled, but the loop gave no arm_tip (the arm's "
                                  "forward-kinematics tip): run it where the plant has joint sensors, or disable the layer")
        return tip

    def _model_jacobian(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(G_q^-1(y) [m], J_q (4×3) [px/m]): the model the law inverts (eq. 10), J_q at G_q⁻¹(y),
        or with the ``arm_jacobian`` layer at the arm's own tip. A controller that estimates
        J_q online (``chang_adaptive``) overrides this one method."""
        try:
            r_model = model_left_inverse(self.rig, y)
            at = self._arm_tip if self._arm_tip is not None else r_model
            return r_model, self.rig.jacobian(at)
        except ModelError as exc:
            raise ControllerError(f"the model G_q cannot be inverted at y = {y.tolist()}: {exc}") from exc

    def _result(self, t: float, y: np.ndarray, yd: np.ndarray | None, u: np.ndarray, status: Status, r_model: np.ndarray) -> ControlStep:
        if yd is None:
            yd = y.copy()
        f = self.falsifier
        return ControlStep(
            t=t,
            u=u,
            e=encoded_error(y, yd),
            yd=yd,
            sd=self.follower.state.sd.copy(),
            status=status,
            r_model=r_model,
            falsified=(f.projections[0].as_tuple(), f.projections[1].as_tuple()),
            visited_fraction=f.visited_fraction(),
            confidence=self.follower.confidence(status),
            gain_factor=self.gain_guard.factor,
        )


def _finite_tip(arm_tip) -> np.ndarray | None:
    """The loop's arm tip [m], checked (3 finite numbers, else ControllerError); None when the
    loop gives none."""
    if arm_tip is None:
        return None
    a = np.asarray(arm_tip, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ControllerError(f"arm_tip must be 3 finite numbers [m], got {arm_tip!r}")
    return a
