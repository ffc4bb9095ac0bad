"""Chang's controller parameters (:class:`ControllerConfig`) and the paper's ε."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from ...errors import ControllerError

__all__ = ["ControllerConfig", "OFFSET_FLOOR_PX", "PAPER_EPSILON_M", "epsilon_px_from_sensor"]

#: The paper's ε: 0.02 mm on the image plane (at f = 12 mm) [m].
PAPER_EPSILON_M = 2e-5

#: The smallest median image offset [px] that makes a traversal AMBIGUOUS (``max_offset_eps``):
#: above the rendered images' sub-pixel following noise at any resolution.
OFFSET_FLOOR_PX = 0.25


def epsilon_px_from_sensor(pixel_size_m: float, epsilon_m: float = PAPER_EPSILON_M) -> float:
    """ε in pixels from an image-plane ε [m] and the sensor's pixel size [m]."""
    if not pixel_size_m > 0 or not epsilon_m > 0:
        raise ControllerError(
            f"pixel size and ε must be > 0 [m], got pixel_size_m={pixel_size_m}, epsilon_m={epsilon_m}"
        )
    return float(epsilon_m / pixel_size_m)


@dataclass(frozen=True)
class ControllerConfig:
    """Controller parameters (paper defaults: k = 20, v_max = 50 mm/s, ε = 0.02 mm on the
    image plane, here ≈ 1.45 px for 13.75 µm pixels).

    Attributes:
        k: gain of the law (eq. 10) [1/s], > 0.
        v_max: speed limit of the saturated law [m/s], > 0.
        epsilon_px: falsification radius ε in each image [px], > 0.
        window_px: length of the local set-point search window along each image contour
            while following [px], ≥ 2 ε. Keeps y_d on the loop the tip is on.
        min_epipolar_angle_deg: at contact, the contour's estimated angle to the epipolar plane
            (from the two back-projected tangent planes under G_q) below which the contact is
            DEGENERATE [deg], in [0, 90).
        degeneracy_span_px: image arc length of the chords used for that estimate [px], > 0.
        contact_px: the approach (eq. 3, 4: positioning) hands over to following (eq. 5-7)
            once the tip is this close to the contour in both images [px], in (0, ε]; None
            means ε / 4 but at least 0.35 px (above the sub-pixel noise of measured images)
            and at most ε. Falsifying from the very first ε-contact would mark as visited the
            part of the contour the tip passes while its depth is still settling.
        stuck_time_s: no progress for this long means STUCK [s], > 0.
        avoid_ghosts: during the approach, prefer the nearest pair of image points whose
            orientations are consistent with the whole-curve correspondence (so the tip does
            not settle on a ghost). With False the approach is the plain eq. (4).
        ghost_end_fraction: following an open curve, one image reaching its end while the
            other still has more than this fraction of its length ahead means a GHOST, in (0, 1].
        open_approach: for an open contour, ``"end"`` approaches the nearer end pair (the
            images' end points correspond by the whole-curve assumption, so the tip reaches a
            true point of C and then follows it in one pass), or the farther one where only
            the nearer end runs within ``min_epipolar_angle_deg`` of an epipolar plane (contact
            there would be DEGENERATE); ``"nearest"`` is eq. (4)'s nearest
            point, after which the tip follows to the nearer end and travels back to the other
            frontier.
        tangent_weight: γ in (0, 1]: while following, the law weights each image's error
            component along the contour's image by γ and the component across it by 1
            (u = −η̂ Q J_q' W e, Q = (J_q' W J_q)^-1). The along-curve components only carry the
            lead that drives the tip forwards; they are also the ones a non-corresponding
            pair of set-points (unequal leads) puts into J_q's depth direction. γ = 1 is the
            paper's law exactly.
        max_condition: largest condition number of J_q' J_q accepted, > 1.
        pairing: how image 2's set-point is paired with image 1's while following.
            ``"epipolar"`` (default): the partner under the correspondence map of
            :mod:`stereo_servo.pairing` (G_q's epipolar coordinate corrected by the tip's own
            epipolar error, interpolated across tangency zones), so the pair corresponds in
            3-D through epipolar tangencies. ``"frontier"``: each image's own nearest point past
            its frontier (equal pixel leads; exact only for contours symmetric about the
            plane bisecting the baseline; kept for comparison).
        min_conditioning: sine of the smallest angle between an image contour and the epipolar
            lines at which the epipolar match is trusted, in (0, 1), where the sensor does not
            state its measurement noise (or states 0.05 px or more). Whatever the sensor
            states, it stays the approach's threshold and the base of the 2× that a zone's exit
            pair and the contact anchor need.
        min_conditioning_floor: where the sensor states its measurement noise σ [px]
            (:attr:`stereo_servo.loop.Sensor.measurement_noise_px`), the match is trusted down
            to the sine σ / MATCH_TOLERANCE_PX, but not below this nor above
            ``min_conditioning``, in (0, 1)
            (:func:`~stereo_servo.pairing.matching_conditioning`). At or above
            ``min_conditioning``: the threshold is fixed.
        max_exit_jump_mm: a tangency zone whose observed pairing uncertainty exceeds this [mm],
            > 0 (the largest of the exit jump, the drift and the inconsistency with the weak
            in-zone matches, :class:`~stereo_servo.pairing.Zone`, converted with G_q's depth per
            pixel at the tip) showed its map off: it counts twice (the zone and the tip's way
            back) unless the tip's own images kept it within ``max_tip_deviation_mm``.
        max_tip_deviation_mm: a zone whose exit showed its pair off is verified all the same
            where the tip's own two images (its feet on both contour images, against the zone's
            map re-fitted with its exit match, :attr:`~stereo_servo.pairing.Zone.tip_samples`)
            kept the tip within this [mm], > 0, in depth (G_q's depth per pixel of image-2
            shift at the tip) through the zone and past it.
        max_unverified_fraction: the largest fraction of image 1's contour followed through
            unverified zones, plus the largest fraction of either image skipped (arcs the chain
            closed over without the tip's image within ε), that still ends ``completed``
            (beyond it: AMBIGUOUS), in [0, 1).
        max_zone_fraction: a tangency zone longer than this fraction of image 1's contour is
            unverified whatever its exit evidence: over such a stretch the interpolated
            correspondence is a guess the images cannot check (an 87 × 44 mm ellipse at 55° hugs
            the epipolar planes over 23% of its image and ends 1.5 mm off with a clean exit),
            in (0, 1].
        target_camera: a set-point chosen in one image: the index (0, 1) of the camera whose
            fixed pixel ``target_px`` [u, v] chooses it, or None (the paper's approach). The tip
            goes to the contour point whose image in that camera is nearest ``target_px``: that
            camera's error is taken to the fixed contour pixel, the other camera keeps the
            encoded error, restricted to the crossing of the pixel's epipolar line (under G_q,
            corrected by the tip's own epipolar error) with its contour whose orientation agrees
            with the whole-curve correspondence (the other crossing is the ghost). An open
            contour is then followed as with ``open_approach = "nearest"``.
        target_px: the target pixel [px] in ``target_camera`` (needed with it).
        after_target: ``"follow"``: follow the contour from the target (the default);
            ``"hold"``: stop there (status REACHED).
        max_offset_eps: a traversal whose tip stayed off the contour's images while following
            (the median over the following steps of the larger of its two image distances to
            the contours) by more than this many ε, and by more than ``OFFSET_FLOOR_PX``, is
            AMBIGUOUS, not COMPLETED, > 0. Healthy following keeps it near the vision's noise
            (the law drives the cross-contour error at full weight): the shipped scenes, rendered,
            at most 0.15 px at 640×480 and 0.17 px at 1280×960. Where G_q's depth is badly wrong
            the tip follows off C with both images a fraction of a pixel off the curves (10°
            vergence error, 1.3 mm off in 3-D: 0.37 px at 640×480, 0.46 px at 1280×960). The
            floor is in pixels because that noise is: ε in pixels doubles with the resolution.
        max_residual_offset_mm, max_residual_offset_fraction, residual_chunks: a traversal
            is AMBIGUOUS when, in more than ``max_residual_offset_fraction`` of
            ``residual_chunks`` equal chunks of the following, the tip's mean residual off the
            two curves (less three standard errors) puts it more than ``max_residual_offset_mm``
            off C (:func:`~stereo_servo.controllers.chang.follow.residual_offsets`: G_q's
            Jacobian at the arm's tip, each image's map corrected by the rotation and scale the
            chunk's motion measured). ``min_residual_conditioning``: a chunk whose rows have
            σ_min below this fraction of σ_max is a tangency and counts for neither.
        max_chatter_fraction: a traversal in which more than this fraction of the following
            commands pointed against the previous one (u_k · u_{k−1} < 0) is AMBIGUOUS, in
            (0, 1]. Where G_q puts the contour near its rays' crossing at infinity (true cameras
            verged 7–17° while G_q assumes parallel axes) its depth gain is ~40× too high and the
            law overshoots every step: the tip oscillates about C at v_max, 1.2 mm off (every
            command reverses, on the ideal plant too); healthy following reverses at most 15%.
        gain_backoff: the depth-gain guard's factor in (0, 1]: k is multiplied by it each time the
            error along the depth (e along the image motion of J_q's weakest direction) swings
            sign by more than 0.3 px on two consecutive steps (the sampled loop overshooting
            along the depth G_q resolves worst: its depth gain too high), and
            grows back by e per 0.7 s, up to k (:class:`~stereo_servo.controllers.chang.law.DepthGainGuard`).
            1 is the paper's fixed k.
        jacobian_at_arm: evaluate J_q at the arm's forward-kinematics tip (the loop's
            ``arm_tip``: joint sensors and the robot model, in the base frame G_q's cameras are
            given in) instead of at G_q⁻¹(y), whose depth is G_q's worst-resolved coordinate
            (:mod:`~stereo_servo.controllers.chang.layers.arm_jacobian`). False is the paper's law.
        loop_gain_floor: the least loop gain ρ that ``normalise_gain`` corrects for, in (0, 1]: 1
            only ever lowers k; below 1 it also raises k by 1 / ρ (the ``arm_jacobian`` layer's).
        integral_gain: integral action on each image's cross-track error while following
            [1/s] (:class:`~stereo_servo.controllers.chang.law.CrossTrackIntegral`); 0 is the
            paper's law.
        normalise_gain: while following, divide k by the loop-gain ratio ρ ≥ 1 the images
            measure (:class:`~stereo_servo.controllers.chang.law.LoopGain`: how much farther
            the tip's images move than G_q predicts for the commands). An exact model measures
            1 (the paper's law); a model whose depth per pixel is too large (20° rotated
            cameras: 1.3–1.66×) gets its loop gain, and with it the following speed, back to
            the design's. False: the paper's fixed k.
        learn_epipolar: fit the true epipolar geometry to the tip's own pixel pairs and take
            the tangency pair and the pair past a tangency zone from it while it predicts the
            contour ahead and G_q measurably does not
            (:class:`~stereo_servo.fundamental.EpipolarLearner`); False: G_q's epipolar
            coordinate with δ extrapolated only.
        verdict: the ``verdict`` layer's tests (``degenerate``, ``ghost``, ``ambiguous``; the
            target's evidence). False: the paper's verdict, M(t) exhausted is ``completed``.
        target_tolerance_m: the target is reached when the tip is within the contact radius of
            the set-points in both images and G_q's first-order 3-D offset ‖Q J_q' e‖ is below
            this [m], > 0.
    """

    k: float = 20.0  # [1/s]
    v_max: float = 0.05  # [m/s]
    epsilon_px: float = 1.4545  # [px]
    window_px: float = 30.0  # [px]
    min_epipolar_angle_deg: float = 5.0  # [deg]
    degeneracy_span_px: float = 40.0  # [px]
    contact_px: float | None = None  # [px]; None: ε / 4, at least 0.35 px (at most ε)
    stuck_time_s: float = 2.0  # [s]
    avoid_ghosts: bool = True
    ghost_end_fraction: float = 0.2
    open_approach: Literal["end", "nearest"] = "end"
    tangent_weight: float = 0.1
    max_condition: float = 1e10
    pairing: Literal["epipolar", "frontier"] = "epipolar"
    min_conditioning: float = 0.2
    min_conditioning_floor: float = 0.1
    max_exit_jump_mm: float = 1.5  # [mm]
    max_tip_deviation_mm: float = 1.0  # [mm]
    max_unverified_fraction: float = 0.05
    max_zone_fraction: float = 0.15
    target_camera: int | None = None
    target_px: tuple[float, float] | None = None
    after_target: Literal["follow", "hold"] = "follow"
    target_tolerance_m: float = 1e-4  # [m]
    max_offset_eps: float = 0.25
    max_chatter_fraction: float = 0.4
    max_residual_offset_mm: float = 0.5  # [mm]
    max_residual_offset_fraction: float = 0.2
    residual_chunks: int = 16
    min_residual_conditioning: float = 0.02
    gain_backoff: float = 0.5
    integral_gain: float = 0.0  # [1/s]
    jacobian_at_arm: bool = False
    loop_gain_floor: float = 1.0
    normalise_gain: bool = True
    learn_epipolar: bool = True
    verdict: bool = True

    def __post_init__(self) -> None:
        def need(name: str, ok: bool, allowed: str) -> None:
            if not ok:
                raise ControllerError(
                    f"controller parameter '{name}' = {getattr(self, name)!r} is invalid: "
                    f"allowed {allowed}"
                )

        def pos(name: str) -> None:
            v = getattr(self, name)
            need(name, isinstance(v, (int, float)) and math.isfinite(v) and v > 0, "a finite number > 0")

        for name in ("k", "v_max", "epsilon_px", "degeneracy_span_px", "stuck_time_s"):
            pos(name)
        need("window_px", math.isfinite(self.window_px) and self.window_px >= 2 * self.epsilon_px,
             f"a finite number ≥ 2 ε = {2 * self.epsilon_px:.4g} px")
        if self.contact_px is not None:
            need("contact_px", math.isfinite(self.contact_px) and 0 < self.contact_px <= self.epsilon_px,
                 f"None or a number in (0, ε = {self.epsilon_px:.4g}] px")
        need("min_epipolar_angle_deg", 0 <= self.min_epipolar_angle_deg < 90, "[0, 90) degrees")
        need("ghost_end_fraction", 0 < self.ghost_end_fraction <= 1, "(0, 1]")
        need("open_approach", self.open_approach in ("end", "nearest"), "'end' or 'nearest'")
        need("tangent_weight", isinstance(self.tangent_weight, (int, float)) and 0 < self.tangent_weight <= 1,
             "a number in (0, 1]")
        need("max_condition", self.max_condition > 1, "a number > 1")
        need("pairing", self.pairing in ("epipolar", "frontier"), "'epipolar' or 'frontier'")
        need("max_exit_jump_mm", isinstance(self.max_exit_jump_mm, (int, float)) and self.max_exit_jump_mm > 0,
             "a number > 0 [mm]")
        need("max_tip_deviation_mm", isinstance(self.max_tip_deviation_mm, (int, float))
             and self.max_tip_deviation_mm > 0, "a number > 0 [mm]")
        need("max_unverified_fraction", isinstance(self.max_unverified_fraction, (int, float))
             and 0 <= self.max_unverified_fraction < 1, "a number in [0, 1)")
        need("max_zone_fraction", isinstance(self.max_zone_fraction, (int, float)) and 0 < self.max_zone_fraction <= 1,
             "a number in (0, 1]")
        need("min_conditioning", isinstance(self.min_conditioning, (int, float)) and 0 < self.min_conditioning < 1,
             "a number in (0, 1)")
        need("min_conditioning_floor", isinstance(self.min_conditioning_floor, (int, float))
             and 0 < self.min_conditioning_floor < 1, "a number in (0, 1)")
        need("target_camera", self.target_camera in (None, 0, 1), "None, 0 or 1 (the camera's index)")
        if self.target_camera is not None:
            px = self.target_px
            need("target_px", px is not None and len(px) == 2 and all(math.isfinite(float(v)) for v in px),
                 "two finite pixel coordinates [u, v] when target_camera is set")
        need("after_target", self.after_target in ("follow", "hold"), "'follow' or 'hold'")
        pos("target_tolerance_m")
        pos("max_offset_eps")
        need("max_chatter_fraction", 0 < self.max_chatter_fraction <= 1, "a number in (0, 1]")
        pos("max_residual_offset_mm")
        need("max_residual_offset_fraction", 0 <= self.max_residual_offset_fraction < 1, "a number in [0, 1)")
        need("min_residual_conditioning", 0 <= self.min_residual_conditioning < 1, "a number in [0, 1)")
        need("residual_chunks", isinstance(self.residual_chunks, int) and not isinstance(self.residual_chunks, bool)
             and self.residual_chunks >= 1, "an integer ≥ 1")
        need("gain_backoff", isinstance(self.gain_backoff, (int, float)) and 0 < self.gain_backoff <= 1,
             "a number in (0, 1] (1: the paper's fixed k)")
        need("integral_gain", isinstance(self.integral_gain, (int, float)) and math.isfinite(self.integral_gain)
             and self.integral_gain >= 0, "a finite number ≥ 0 [1/s] (0: the paper's law)")
        need("loop_gain_floor", isinstance(self.loop_gain_floor, (int, float)) and 0 < self.loop_gain_floor <= 1,
             "a number in (0, 1] (1: k only ever lowered)")

    @classmethod
    def for_camera(cls, pixel_size_m: float, epsilon_m: float = PAPER_EPSILON_M, **overrides) -> "ControllerConfig":
        """The paper's settings with ε converted to pixels for a sensor's pixel size [m]."""
        return cls(epsilon_px=epsilon_px_from_sensor(pixel_size_m, epsilon_m), **overrides)
