"""Chang's correspondence-free stereo servo: encoded error, falsifier, saturated law, status.

Pure numpy. The controller sees only the *model* rig G_q (never the true cameras) and the two
image contours G_1(C), G_2(C) as independent :class:`~stereo_servo.polyline.Polyline` s, each
with its own vertices and arc-length parametrisation s_i. Nothing links vertex j of one image to
vertex j of the other.

Where each equation of the paper lives:

- eq. (3), (4), (7), the encoded error e = y - y_d: :func:`encoded_error`; the selection of
  y_d from the admissible set: :meth:`StereoServoController._select`, with image 2's set-point
  paired to image 1's through epipolar tangencies by :mod:`stereo_servo.pairing`
  (:meth:`StereoServoController._pair_setpoints`).
- eq. (5), (6), the falsifier M(t_j+1) = M(t_j) - F(t_j) ∩ M(t_j): :class:`Falsifier`
  (F(t_j) is the rectangle I_1 × I_2 of arc-length intervals within ε of the tip in each image).
- eq. (10), the saturated law u = -η̂ Q J_q' e, Q = (J_q' J_q)^-1 at G_q^-1(y):
  :func:`saturated_law`.

The set-point selection rule (why the naive readings deadlock and what this one does) is
described in :meth:`StereoServoController._select`; in short: the paper assumes the two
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

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Literal

import numpy as np

from .camera import StereoRig
from .errors import ControllerError, ModelError
from .pairing import CorrespondenceTracker, EpipolarCoordinate, Pairing
from .polyline import NearestPoint, Polyline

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
]

#: The paper's ε: 0.02 mm on the image plane (at f = 12 mm) [m].
PAPER_EPSILON_M = 2e-5


def epsilon_px_from_sensor(pixel_size_m: float, epsilon_m: float = PAPER_EPSILON_M) -> float:
    """ε in pixels from an image-plane ε [m] and the sensor's pixel size [m]."""
    if not pixel_size_m > 0 or not epsilon_m > 0:
        raise ControllerError(
            f"pixel size and ε must be > 0 [m], got pixel_size_m={pixel_size_m}, epsilon_m={epsilon_m}"
        )
    return float(epsilon_m / pixel_size_m)


class Status(str, Enum):
    """What the controller is doing at a step.

    APPROACHING: driving the tip onto the contour (eq. 4, no contact yet).
    FOLLOWING: in contact, falsifying reached set-points and moving on (eq. 5-7).
    COMPLETED: the whole contour has been visited (M(t) exhausted along the contour); u = 0.
    STUCK: no progress for ``stuck_time_s`` while the error is not small (the law keeps
        running; the episode should end).
    GHOST: the tip reached a point whose two images lie on the contour's images with
        inconsistent orientation (a false stereo match, off the contour); u = 0.
    DEGENERATE: at contact the contour lies (locally) in an epipolar plane: the two views
        cannot locate it; u = 0.
    AMBIGUOUS: M(t) was exhausted, but over more than ``max_unverified_fraction`` of the
        contour the images could not confirm the pairing of the two set-points (epipolar
        tangency zones that the map crossed without a conditioned match, or whose observed
        pairing uncertainty exceeded ``max_exit_jump_mm``): the traversal may have left the contour
        there, so it is not reported as ``completed``; u = 0.
    """

    APPROACHING = "approaching"
    FOLLOWING = "following"
    COMPLETED = "completed"
    STUCK = "stuck"
    GHOST = "ghost"
    DEGENERATE = "degenerate"
    AMBIGUOUS = "ambiguous"

    @property
    def terminal(self) -> bool:
        """The controller's last word (u = 0 from here on)."""
        return self in (Status.COMPLETED, Status.GHOST, Status.DEGENERATE, Status.AMBIGUOUS)

    @property
    def ends_episode(self) -> bool:
        """An episode stops here: every terminal status, and STUCK."""
        return self.terminal or self is Status.STUCK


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
        rule: ``"frontier"`` (this module's rule) or ``"naive"`` (each image independently
            takes its nearest unvisited point; kept to show that it deadlocks).
        open_approach: for an open contour, ``"end"`` approaches the nearer end pair (the
            images' end points correspond by the whole-curve assumption, so the tip reaches a
            true point of C and then follows it in one pass); ``"nearest"`` is eq. (4)'s nearest
            point, after which the tip follows to the nearer end and travels back to the other
            frontier.
        tangent_weight: γ in (0, 1]: while following, the law weights each image's error
            component along the contour's image by γ and the component across it by 1
            (u = −η̂ Q J_q' W e, Q = (J_q' W J_q)^-1). The along-curve components only carry the
            lead that drives the tip forwards; they are also the ones a non-corresponding
            pair of set-points (unequal leads) puts into J_q's depth direction. γ = 1 is the
            paper's law exactly.
        rate_span_m: while following, the two set-points lead their feet by amounts in the
            ratio of the images' arc-length rates ρ_i = |J_q,i T| along the direction T the tip
            has moved over this distance (G_q's estimates of the tip, a quadratic fit) [m],
            ≥ 0; 0 (the default) leads both by their frontiers alone. Corresponding leads
            triangulate onto the contour: with perfect measurements (the kinematic plant) 12 mm
            halves the error of the 20°-miscalibrated circle; with measured images the noise
            in G_q's depth estimates makes it worse, hence off by default.
        max_condition: largest condition number of J_q' J_q accepted, > 1.
        pairing: how image 2's set-point is paired with image 1's while following.
            ``"epipolar"`` (default): the partner under the correspondence map of
            :mod:`stereo_servo.pairing` (G_q's epipolar coordinate corrected by the tip's own
            epipolar error, interpolated across tangency zones), so the pair corresponds in
            3-D through epipolar tangencies. ``"frontier"``: each image's own nearest point past
            its frontier (equal pixel leads; exact only for contours symmetric about the
            plane bisecting the baseline; kept for comparison).
        min_conditioning: sine of the smallest angle between an image contour and the epipolar
            lines at which the epipolar match is trusted, in (0, 1).
        max_exit_jump_mm: a tangency zone counts as verified when its observed pairing
            uncertainty stays below this [mm], > 0: the largest of the exit jump (the matched
            pairing on leaving it against where the interpolation was heading), the drift (how
            wrong the interpolation's far anchor was while the tip crossed, weighted by its
            share in each set-point) and the inconsistency with the weak in-zone matches
            (:class:`~stereo_servo.pairing.Zone`), converted with G_q's depth per pixel at the tip.
        max_unverified_fraction: the largest fraction of image 1's contour followed through
            unverified zones that still ends ``completed`` (beyond it: AMBIGUOUS), in [0, 1).
        max_zone_fraction: a tangency zone longer than this fraction of image 1's contour is
            unverified whatever its exit evidence: over such a stretch the interpolated
            correspondence is a guess the images cannot check (an 87 × 44 mm ellipse at 55° hugs
            the epipolar planes over 23% of its image and ends 1.5 mm off with a clean exit),
            in (0, 1].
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
    rule: Literal["frontier", "naive"] = "frontier"
    open_approach: Literal["end", "nearest"] = "end"
    tangent_weight: float = 0.1
    rate_span_m: float = 0.0  # [m]
    max_condition: float = 1e10
    pairing: Literal["epipolar", "frontier"] = "epipolar"
    min_conditioning: float = 0.2
    max_exit_jump_mm: float = 1.5  # [mm]
    max_unverified_fraction: float = 0.05
    max_zone_fraction: float = 0.15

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
        need("rule", self.rule in ("frontier", "naive"), "'frontier' or 'naive'")
        need("open_approach", self.open_approach in ("end", "nearest"), "'end' or 'nearest'")
        need("rate_span_m", isinstance(self.rate_span_m, (int, float)) and math.isfinite(self.rate_span_m)
             and self.rate_span_m >= 0, "a finite number ≥ 0")
        need("tangent_weight", isinstance(self.tangent_weight, (int, float)) and 0 < self.tangent_weight <= 1,
             "a number in (0, 1]")
        need("max_condition", self.max_condition > 1, "a number > 1")
        need("pairing", self.pairing in ("epipolar", "frontier"), "'epipolar' or 'frontier'")
        need("max_exit_jump_mm", isinstance(self.max_exit_jump_mm, (int, float)) and self.max_exit_jump_mm > 0,
             "a number > 0 [mm]")
        need("max_unverified_fraction", isinstance(self.max_unverified_fraction, (int, float))
             and 0 <= self.max_unverified_fraction < 1, "a number in [0, 1)")
        need("max_zone_fraction", isinstance(self.max_zone_fraction, (int, float)) and 0 < self.max_zone_fraction <= 1,
             "a number in (0, 1]")
        need("min_conditioning", isinstance(self.min_conditioning, (int, float)) and 0 < self.min_conditioning < 1,
             "a number in (0, 1)")

    @classmethod
    def for_camera(cls, pixel_size_m: float, epsilon_m: float = PAPER_EPSILON_M, **overrides) -> "ControllerConfig":
        """The paper's settings with ε converted to pixels for a sensor's pixel size [m]."""
        return cls(epsilon_px=epsilon_px_from_sensor(pixel_size_m, epsilon_m), **overrides)


@dataclass(frozen=True)
class ControlStep:
    """The result of one control step.

    Attributes:
        t: time [s].
        u: commanded tip velocity [m/s], (3,), never NaN.
        e: encoded error y - y_d [px], (4,).
        yd: selected set-points [u1, v1, u2, v2] [px], (4,).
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

    @property
    def info(self) -> dict[str, object]:
        """What the log and the overlay read, by key (:class:`stereo_servo.loop.Command`)."""
        return {"yd": self.yd, "e": self.e, "sd": self.sd, "r_model": self.r_model, "falsified": self.falsified,
                "visited_fraction": self.visited_fraction, "confidence": self.confidence}


# --- eq. (3), (4), (7) ----------------------------------------------------------------
def encoded_error(y: np.ndarray, yd: np.ndarray) -> np.ndarray:
    """Eq. (3)/(7): e = [y1 - yd1; y2 - yd2] [px], (4,)."""
    return np.asarray(y, dtype=float) - np.asarray(yd, dtype=float)


# --- eq. (10) ----------------------------------------------------------------------------
def saturated_law(
    e: np.ndarray, Jq: np.ndarray, k: float, v_max: float, max_condition: float = 1e10, W: np.ndarray | None = None
) -> np.ndarray:
    """Eq. (10): u = -η̂ Q J_q' e with Q = (J_q' J_q)^-1 and
    η̂ = v_max / max(‖Q J_q' e‖, v_max / k), so ‖u‖ ≤ v_max and u = -k Q J_q' e near e = 0.

    ``Jq`` is J_q evaluated at G_q^-1(y) (4×3, px/m). With a weight ``W`` (4×4, symmetric
    positive semi-definite) the law is u = -η̂ Q J_q' W e with Q = (J_q' W J_q)^-1 (see
    ``ControllerConfig.tangent_weight``); ``W = None`` is the paper's law. Raises
    :class:`ControllerError` when J_q' W J_q is singular (the tip on the baseline, or a camera
    looking along its ray).
    """
    JW = Jq.T if W is None else Jq.T @ W
    A = JW @ Jq
    cond = np.linalg.cond(A)
    if not np.isfinite(cond) or cond > max_condition:
        raise ControllerError(f"J_q'J_q is singular (condition number {cond:.3g}): cannot invert it")
    w = np.linalg.solve(A, JW @ e)  # Q J_q' e [m]
    n = float(np.linalg.norm(w))
    eta = v_max / max(n, v_max / k)
    u = -eta * w
    if not np.all(np.isfinite(u)):
        raise ControllerError("the law produced a non-finite command")
    return u


def model_left_inverse(rig: StereoRig, y: np.ndarray) -> np.ndarray:
    """G_q^-1(y): the model's estimate of the tip [m], a left inverse of G_q in front of the
    cameras.

    It is the least-squares triangulation (:meth:`StereoRig.triangulate`, the midpoint of the
    rays' common perpendicular) whenever that point lies in front of both model cameras, which
    is the only place a left inverse of G_q is pinned down. A poor model can put the
    measurements' triangulation *behind* the cameras (true cameras verged 20° inwards while
    G_q assumes parallel axes, with the contour beyond the vergence point: the measured
    disparity has the wrong sign for G_q). J_q there has the wrong sign and the law would push
    the tip away, so the estimate is then taken at the mirrored ray parameters,
    (c_1 + |λ_1| d_1 + c_2 + |λ_2| d_2) / 2, in front of both cameras at the same distances.
    Raises :class:`ModelError` when the rays are parallel (the point is at infinity, or on
    the baseline).
    """
    c1, c2 = rig.cameras
    d1, d2 = c1.ray(y[:2]), c2.ray(y[2:])
    w = c1.position - c2.position
    b = float(d1 @ d2)
    den = 1.0 - b * b
    if den < 1e-12:
        raise ModelError("triangulation is singular: the two rays are parallel")
    p, q = float(d1 @ w), float(d2 @ w)
    lam1 = (b * q - p) / den
    lam2 = (q - b * p) / den
    if lam1 > 0 and lam2 > 0:
        return 0.5 * (c1.position + lam1 * d1 + c2.position + lam2 * d2)
    return 0.5 * (c1.position + abs(lam1) * d1 + c2.position + abs(lam2) * d2)


# --- eq. (5), (6) ----------------------------------------------------------------------
@dataclass
class _Intervals:
    """A sorted union of disjoint intervals on [0, L] (wrapping handled by the caller)."""

    length: float
    closed: bool
    items: list[list[float]] = field(default_factory=list)

    def add(self, lo: float, hi: float) -> None:
        L = self.length
        if self.closed:
            if hi - lo >= L:
                self.items = [[0.0, L]]
                return
            k = math.floor(lo / L)
            lo, hi = lo - k * L, hi - k * L
            if hi > L:
                self._add(lo, L)
                self._add(0.0, hi - L)
                return
        self._add(max(lo, 0.0), min(hi, L))

    def _add(self, lo: float, hi: float) -> None:
        out: list[list[float]] = []
        placed = False
        for a, b in self.items:
            if b < lo or a > hi:
                if a > hi and not placed:
                    out.append([lo, hi])
                    placed = True
                out.append([a, b])
            else:
                lo, hi = min(lo, a), max(hi, b)
        if not placed:
            out.append([lo, hi])
        out.sort()
        self.items = out

    def total(self) -> float:
        return float(sum(b - a for a, b in self.items))

    def as_tuple(self) -> tuple[tuple[float, float], ...]:
        return tuple((float(a), float(b)) for a, b in self.items)


class Falsifier:
    """The admissible set M(t) of set-point pairs (eq. 5, 6), in arc-length coordinates.

    M(0) = G_1(C) × G_2(C) = [0, L_1] × [0, L_2]. Each falsification at t_j removes the
    rectangle F(t_j) = I_1 × I_2, I_i the interval of image contour i within ε of the tip
    y_i(t_j). Rectangles are stored as they come (an append, O(1)); the per-image projections
    (for overlays and coverage) are kept merged, and ``chain`` is the connected run of
    rectangles the tip has traced while following: per image an unwrapped interval [a_i, b_i]
    (for a closed curve b_i - a_i ≤ L_i).
    """

    def __init__(self, contours: tuple[Polyline, Polyline]) -> None:
        self.contours = contours
        self.rectangles: list[tuple[float, float, float, float]] = []
        self.projections = tuple(_Intervals(c.length, c.closed) for c in contours)
        self.chain: list[list[float]] | None = None

    def falsify(self, i1: tuple[float, float], i2: tuple[float, float], extend_chain: bool, gap: float = 0.0) -> float:
        """Remove I_1 × I_2 from M (eq. 6). With ``extend_chain`` grow the chain by it if it
        touches the chain within ``gap`` in both images (or start the chain). Returns the chain's growth (sum over both
        images of its length increase, px)."""
        self.rectangles.append((i1[0], i1[1], i2[0], i2[1]))
        for proj, iv in zip(self.projections, (i1, i2)):
            proj.add(*iv)
        if not extend_chain:
            return 0.0
        if self.chain is None:
            self.chain = [list(i1), list(i2)]
            return float((i1[1] - i1[0]) + (i2[1] - i2[0]))
        growth = 0.0
        touching = all(
            iv[0] <= ch[1] + gap + 1e-9 and iv[1] >= ch[0] - gap - 1e-9 for iv, ch in zip((i1, i2), self.chain)
        )
        if not touching:
            return 0.0
        for c, (iv, ch) in zip(self.contours, zip((i1, i2), self.chain)):
            lo, hi = min(ch[0], iv[0]), max(ch[1], iv[1])
            if c.closed and hi - lo > c.length:
                # Closing the loop: cap the chain at one full turn.
                if iv[1] > ch[1]:
                    hi = lo + c.length
                else:
                    lo = hi - c.length
            growth += (ch[0] - lo) + (hi - ch[1])
            ch[0], ch[1] = lo, hi
        return float(growth)

    def visited_fraction(self) -> tuple[float, float]:
        return tuple(p.total() / c.length for p, c in zip(self.projections, self.contours))  # type: ignore[return-value]


def _signed_area(V: np.ndarray) -> float:
    x, y = V[:, 0], V[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


class StereoServoController:
    """Correspondence-free stereo trajectory following (Chang), one :meth:`step` per sample.

    Args:
        model_rig: the approximate camera model G_q (the controller never sees the true one).
        contour_images: the contour's image in camera 1 and camera 2, as independent
            polylines [px] (or (N, 2) arrays); both open or both closed.
        config: parameters (defaults: the paper's).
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
        self.config = config if config is not None else ControllerConfig()
        if not isinstance(self.config, ControllerConfig):
            raise ControllerError(f"config must be a ControllerConfig, got {type(self.config).__name__}")
        self.contours: tuple[Polyline, Polyline] | None = None
        if contour_images is not None:
            self.start(contour_images)

    def start(self, contour_images: tuple[Polyline, Polyline]) -> None:
        """Begin an episode on the contour's two t = 0 images (M(0) = G_1(C) × G_2(C))."""
        if contour_images is None or len(contour_images) != 2:
            raise ControllerError(f"need exactly 2 contour images, got {contour_images!r:.80}")
        polys = []
        for n, c in enumerate(contour_images, start=1):
            if not isinstance(c, Polyline):
                arr = np.asarray(c, dtype=float) if c is not None else np.empty((0, 2))
                if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 2:
                    raise ControllerError(
                        f"contour image {n} is empty or malformed: need an (N ≥ 2, 2) polyline, got shape {arr.shape}"
                    )
                try:
                    c = Polyline(arr)
                except ModelError as exc:
                    raise ControllerError(f"contour image {n}: {exc}") from exc
            if c.dim != 2:
                raise ControllerError(f"contour image {n} must be 2-D (pixels), got D = {c.dim}")
            polys.append(c)
        if polys[0].closed != polys[1].closed:
            raise ControllerError("the two contour images must be both closed or both open")
        self.contours: tuple[Polyline, Polyline] = (polys[0], polys[1])
        self.closed = polys[0].closed
        self.orientation = self._whole_curve_orientation()
        self.epipolar = EpipolarCoordinate(self.rig, self.contours)
        self.reset()

    # --- whole-curve correspondence ------------------------------------------------------
    def _whole_curve_orientation(self) -> int:
        """+1 if increasing s_1 corresponds to increasing s_2 along the curve, else -1.

        Closed: the two images of one loop have the same winding (signed area) when both
        cameras see it from the same side, which holds for any stereo pair whose baseline does
        not pierce the loop's surface. Open: the end-to-end pairing (start↔start, end↔end or
        start↔end) whose triangulations under G_q reproject better.
        """
        c1, c2 = self.contours
        if self.closed:
            a1, a2 = _signed_area(c1.vertices), _signed_area(c2.vertices)
            return 1 if a1 * a2 >= 0 else -1

        def res(p1: np.ndarray, p2: np.ndarray) -> float:
            y = np.concatenate([p1, p2])
            try:
                return float(np.linalg.norm(self.rig.project(self.rig.triangulate(y)) - y))
            except ModelError:
                return math.inf

        s1, e1, s2, e2 = c1.vertices[0], c1.vertices[-1], c2.vertices[0], c2.vertices[-1]
        same = res(s1, s2) + res(e1, e2)
        crossed = res(s1, e2) + res(e1, s2)
        return 1 if same <= crossed else -1

    def reset(self) -> None:
        """Forget the episode: M(0) = G_1(C) × G_2(C), approaching."""
        self.falsifier = Falsifier(self.contours)
        self._phase = Status.APPROACHING
        self._turned = False
        self._heading = 1  # along image 1's s while following; image 2 uses heading * orientation
        self._t_progress: float | None = None
        self._best_err = math.inf
        self._last_u = np.zeros(3)
        self._last_t = -math.inf
        self._sd = np.zeros(2)
        self._terminal_yd: np.ndarray | None = None
        self._feet = None
        self._track: list[np.ndarray] = []
        self._grown = 0.0
        self.contact_epipolar_angle_deg: float | None = None
        self.tracker: CorrespondenceTracker | None = None
        self.pairing: Pairing | None = None
        self.unverified_fraction: float | None = None

    # --- geometry under G_q --------------------------------------------------------------
    def _tangent_plane_normal(self, cam_index: int, p: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Unit normal of the plane through camera i's centre containing the image line
        through ``p`` along ``direction`` (back-projected under G_q)."""
        cam = self.rig.cameras[cam_index]
        n = np.cross(cam.ray(p), cam.ray(p + direction))
        nn = np.linalg.norm(n)
        return n / nn if nn > 0 else n

    def _pair_geometry(self, p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray) -> tuple[float, float]:
        """For image points p_i with oriented image directions d_i (same sense along the
        curve): (orientation agreement a ∈ [-1, 1] (> 0: consistent), angle [deg] of the 3-D
        direction they define to the epipolar plane through the triangulated point)."""
        n1 = self._tangent_plane_normal(0, p1, d1)
        n2 = self._tangent_plane_normal(1, p2, d2)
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

    def _oriented_tangent(self, i: int, s: float) -> np.ndarray:
        """Image i's tangent at s, in the direction that corresponds to increasing s_1."""
        t = self.contours[i].tangent_at(s)
        return t if (i == 0 or self.orientation > 0) else -t

    def _epipolar_angle(self, s: tuple[float, float]) -> float:
        """The contour's angle to the epipolar plane near the pair s [deg], from the tangent and
        forward/backward chords in both images (the largest: a curved contour touching an
        epipolar plane at one point is not degenerate)."""
        span = self.config.degeneracy_span_px
        best = 0.0
        p = [self.contours[i].point_at(s[i]) for i in range(2)]
        cands = [(self._oriented_tangent(0, s[0]), self._oriented_tangent(1, s[1]))]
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
            best = max(best, self._pair_geometry(p[0], d1, p[1], d2)[1])
        return best

    # --- approach: eq. (4), with ghost avoidance ----------------------------------------------
    def _candidates(self, i: int, y_i: np.ndarray, k: int = 4) -> list[NearestPoint]:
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

    def _end_pair(self, y: np.ndarray) -> tuple[NearestPoint, NearestPoint]:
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
        return min(pairs, key=lambda ab: ab[0].distance ** 2 + ab[1].distance ** 2)

    def _approach_setpoints(self, y: np.ndarray) -> tuple[NearestPoint, NearestPoint]:
        c1, c2 = self.contours
        if not self.closed and self.config.open_approach == "end":
            return self._end_pair(y)
        n1, n2 = c1.nearest(y[:2]), c2.nearest(y[2:])
        if not self.config.avoid_ghosts:  # the plain eq. (4)
            return n1, n2
        if self.closed and self.config.pairing == "epipolar":
            return self._epipolar_partner(y, n1, n2)
        if self._consistent(n1, n2):
            return n1, n2
        pairs = sorted(
            ((a, b) for a in self._candidates(0, y[:2]) for b in self._candidates(1, y[2:])),
            key=lambda ab: ab[0].distance ** 2 + ab[1].distance ** 2,
        )
        for a, b in pairs:
            if self._consistent(a, b):
                return a, b
        return n1, n2

    def _epipolar_partner(self, y: np.ndarray, n1: NearestPoint, n2: NearestPoint) -> tuple[NearestPoint, NearestPoint]:
        """Approach pair under G_q's epipolar coordinate (closed contours, ``pairing =
        "epipolar"``): keep the better-conditioned image's nearest point and pair it with the
        root of θ_other = θ_master ± δ (δ: the tip's own epipolar error) whose slope agrees with
        the whole-curve orientation and that lies nearest the tip's image there. Eq. (4)'s two
        independent nearest points can be a ghost pair (non-corresponding points on one
        epipolar plane); this pair is, to G_q's accuracy corrected at the tip, a point of C."""
        ec, mc = self.epipolar, self.config.min_conditioning
        c = (float(ec.conditioning(0, n1.s)), float(ec.conditioning(1, n2.s)))
        m = 0 if c[0] >= c[1] else 1
        if c[m] < mc:
            return n1, n2
        o = 1 - m
        nm = (n1, n2)[m]
        delta = ec.epipolar_error(y)
        target = float(ec.theta(m, nm.s)) + (delta if m == 0 else -delta)
        sm = float(ec.slope(m, nm.s))
        best = None
        y_o = y[2 * o : 2 * o + 2]
        for r, sl in ec.roots(o, target, 0.0, self.contours[o].length):
            if sl * sm * self.orientation <= 0 or float(ec.conditioning(o, r)) < mc:
                continue
            npnt = self.contours[o].nearest_in_range(y_o, r, r)
            if best is None or npnt.distance < best.distance:
                best = npnt
        if best is None:
            return n1, n2
        return (nm, best) if m == 0 else (best, nm)

    def _approach_feet(self, y: np.ndarray, n1: NearestPoint, n2: NearestPoint) -> tuple[NearestPoint, NearestPoint]:
        """Where the tip is on each image curve near the approached set-points. For eq. (4)'s
        nearest points that is the set-points themselves; for an end pair it is the nearest
        point within a few ε of the end: the two images locate a tube's ends only to a
        fraction of a pixel along it, so an end pair is a correspondence only to that
        accuracy, and contact is the tip on both curves at the ends."""
        if self.closed or self.config.open_approach != "end":
            return n1, n2
        reach = 4.0 * self.config.epsilon_px
        out = []
        for c, n, yi in zip(self.contours, (n1, n2), (y[:2], y[2:])):
            lo, hi = (0.0, reach) if n.s <= 0.0 else (c.length - reach, c.length)
            out.append(c.nearest_in_range(yi, lo, hi))
        return out[0], out[1]

    def _consistent(self, a: NearestPoint, b: NearestPoint) -> bool:
        agree, _ = self._pair_geometry(a.point, self._oriented_tangent(0, a.s), b.point, self._oriented_tangent(1, b.s))
        return agree >= 0.0

    # --- the step ----------------------------------------------------------------------
    def step(self, y: np.ndarray, t: float) -> ControlStep:
        """One control step: measured tip pixels y = [u1, v1, u2, v2] at time t [s]."""
        if self.contours is None:
            raise ControllerError("start(contour_images) must be called before step()")
        y = np.asarray(y, dtype=float)
        if y.shape != (4,) or not np.all(np.isfinite(y)):
            raise ControllerError(f"tip pixels y must be 4 finite numbers [u1, v1, u2, v2], got {y!r}")
        t = float(t)
        if not math.isfinite(t):
            raise ControllerError(f"time must be finite, got {t}")
        r_model, Jq = self._model_jacobian(y)
        if self._t_progress is None:
            self._t_progress = t

        if self._phase.terminal:
            return self._result(t, y, self._terminal_yd, np.zeros(3), self._phase, r_model)

        eps = self.config.epsilon_px
        if self._phase is Status.APPROACHING:
            n1, n2 = self._approach_setpoints(y)
            f1, f2 = self._approach_feet(y, n1, n2)
            # Falsifier (eq. 6) on the pair the tip has reached, if any: the tip on both image
            # curves, at the approached pair.
            r_c = self.config.contact_px if self.config.contact_px is not None else min(eps, max(0.25 * eps, 0.35))
            if f1.distance < r_c and f2.distance < r_c:
                status = self._contact(y, f1, f2, t)
                if status.terminal:
                    yd = np.concatenate([n1.point, n2.point])
                    self._terminal_yd = yd
                    self._sd = np.array([n1.s, n2.s])
                    return self._result(t, y, yd, np.zeros(3), status, r_model)
            else:
                yd = np.concatenate([n1.point, n2.point])
                self._sd = np.array([n1.s, n2.s])
                e = encoded_error(y, yd)
                err = float(np.linalg.norm(e))
                if err < self._best_err - eps:
                    self._best_err = err
                    self._t_progress = t
                u = saturated_law(e, Jq, self.config.k, self.config.v_max, self.config.max_condition)
                status = Status.APPROACHING
                if t - self._t_progress > self.config.stuck_time_s:
                    status = Status.STUCK
                self._last_u = u
                self._last_t = t
                return self._result(t, y, yd, u, status, r_model)

        # Following: falsify what the tip reaches (eq. 6), then select y_d (eq. 7).
        self._falsify_local(y, t)
        if self.config.rate_span_m > 0:
            self._track.append(r_model)
            if len(self._track) > 600:
                del self._track[:300]
        sel = self._select(y)
        if isinstance(sel, Status):
            self._phase = sel
            yd = np.concatenate([self.contours[0].point_at(self._sd[0]), self.contours[1].point_at(self._sd[1])])
            self._terminal_yd = yd
            return self._result(t, y, yd, np.zeros(3), sel, r_model)
        yd = sel
        e = encoded_error(y, yd)
        W = None
        g = self.config.tangent_weight
        if g != 1.0:
            W = np.zeros((4, 4))
            for i, c in enumerate(self.contours):
                t_i = c.tangent_at(self._sd[i])
                n_i = np.array([-t_i[1], t_i[0]])
                W[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = np.outer(n_i, n_i) + g * np.outer(t_i, t_i)
        u = saturated_law(e, Jq, self.config.k, self.config.v_max, self.config.max_condition, W)
        status = Status.FOLLOWING
        err = float(np.linalg.norm(e))
        if err < self._best_err - eps:  # closing in on a distant frontier is progress too
            self._best_err = err
            self._t_progress = t
        if t - self._t_progress > self.config.stuck_time_s and float(np.max(np.abs(e))) > 0.5 * eps:
            status = Status.STUCK
        self._last_u = u
        self._last_t = t
        return self._result(t, y, yd, u, status, r_model)

    def _model_jacobian(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(G_q^-1(y) [m], J_q there (4×3) [px/m]): the model the law inverts (eq. 10). A
        controller that estimates J_q online (``chang_adaptive``) overrides this one method."""
        try:
            r_model = model_left_inverse(self.rig, y)
            return r_model, self.rig.jacobian(r_model)
        except ModelError as exc:
            raise ControllerError(f"the model G_q cannot be inverted at y = {y.tolist()}: {exc}") from exc

    def _contact(self, y: np.ndarray, n1: NearestPoint, n2: NearestPoint, t: float) -> Status:
        """First time within ε in both images: check the pair, start the chain, pick a heading."""
        eps = self.config.epsilon_px
        i1 = self.contours[0].interval_within(y[:2], eps, n1.s)
        i2 = self.contours[1].interval_within(y[2:], eps, n2.s)
        assert i1 is not None and i2 is not None
        if not self.closed and self.config.open_approach == "end":
            # Reached at an end pair: the chain starts at the ends (the few ε between the
            # foot and the end are where the images' end points are uncertain).
            i1 = (0.0, i1[1]) if n1.s < 0.5 * self.contours[0].length else (i1[0], self.contours[0].length)
            i2 = (0.0, i2[1]) if n2.s < 0.5 * self.contours[1].length else (i2[0], self.contours[1].length)
        agree, _ = self._pair_geometry(
            n1.point, self._oriented_tangent(0, n1.s), n2.point, self._oriented_tangent(1, n2.s)
        )
        angle = self._epipolar_angle((n1.s, n2.s))
        self.contact_epipolar_angle_deg = angle
        if angle < self.config.min_epipolar_angle_deg:
            self.falsifier.falsify(i1, i2, extend_chain=False)
            self._phase = Status.DEGENERATE
            return self._phase
        if agree < 0.0:
            self.falsifier.falsify(i1, i2, extend_chain=False)
            self._phase = Status.GHOST
            return self._phase
        self.falsifier.falsify(i1, i2, extend_chain=True)
        self._t_progress = t
        self._phase = Status.FOLLOWING
        if self.closed:
            # Keep moving the way the approach arrived (3-D direction of increasing s_1).
            n_1 = self._tangent_plane_normal(0, n1.point, self._oriented_tangent(0, n1.s))
            n_2 = self._tangent_plane_normal(1, n2.point, self._oriented_tangent(1, n2.s))
            T = np.cross(n_1, n_2)
            J = self.rig.jacobian(model_left_inverse(self.rig, np.concatenate([n1.point, n2.point])))
            if float((J[:2] @ T) @ self._oriented_tangent(0, n1.s)) < 0:
                T = -T
            self._heading = 1 if float(T @ self._last_u) >= 0 else -1
        else:
            f1 = n1.s / self.contours[0].length
            f2 = n2.s / self.contours[1].length
            f2 = f2 if self.orientation > 0 else 1.0 - f2
            if self.config.open_approach == "end":
                # From the end reached, towards the other one: one pass, no turn.
                self._heading = 1 if 0.5 * (f1 + f2) < 0.5 else -1
                self._turned = True
            else:
                # Toward the nearer end first, then back to the other frontier.
                self._heading = 1 if 0.5 * (f1 + f2) >= 0.5 else -1
        if self.config.pairing == "epipolar":
            self.tracker = CorrespondenceTracker(self.epipolar, min_conditioning=self.config.min_conditioning)
            self.tracker.start(n1.s, n2.s, self._dirs())
            self.tracker.observe_tip(y, n1.s)
        return self._phase

    def _dirs(self) -> tuple[int, int]:
        return self._heading, self._heading * self.orientation

    def _unwrap(self, i: int, s: float, ref: float) -> float:
        c = self.contours[i]
        if not c.closed:
            return s
        return s + c.length * round((ref - s) / c.length)

    def _falsify_local(self, y: np.ndarray, t: float) -> None:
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
            lo, hi = (b - W, b + W) if self._dirs()[i] > 0 else (a - W, a + W)
            foot = c.nearest_in_range(y[2 * i : 2 * i + 2], lo, hi)
            feet.append((foot, self._unwrap(i, foot.s, b if self._dirs()[i] > 0 else a)))
        self._feet = feet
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
            self._grown += growth
        if self._grown > eps:
            self._grown = 0.0
            self._t_progress = t
            self._best_err = math.inf

    def _remaining(self, i: int, direction: int) -> float:
        """Image arc length still admissible ahead of the chain in ``direction``."""
        c = self.contours[i]
        a, b = self.falsifier.chain[i]  # type: ignore[index]
        if c.closed:
            return max(c.length - (b - a), 0.0)
        return max(c.length - b, 0.0) if direction > 0 else max(a, 0.0)

    def _select(self, y: np.ndarray) -> np.ndarray | Status:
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
        """
        chain = self.falsifier.chain
        assert chain is not None
        W = self.config.window_px
        if self.config.rule == "naive":
            return self._select_naive(y)
        # The order-consistent admissible set is a product (ahead in image 1) × (ahead in
        # image 2): it is empty as soon as either factor is.
        finishing: int | None = None
        for _ in range(2):
            dirs = self._dirs()
            rem = [self._remaining(i, dirs[i]) for i in range(2)]
            if min(rem) > 1e-9:
                break
            for i in range(2):
                # One image done while the other has much left: the two images were traversed
                # inconsistently, the tip followed a ghost.
                if rem[i] <= 1e-9 and rem[1 - i] > self.config.ghost_end_fraction * self.contours[1 - i].length:
                    return Status.GHOST
            if self.config.pairing == "epipolar" and max(rem) > 2.0 * self.config.epsilon_px:
                # One image is done, the other is not quite: the rest of the contour is
                # foreshortened in the first (it runs along that camera's rays). Finish it with
                # the done image's set-point held at its end; completion needs both.
                finishing = 0 if rem[0] <= 1e-9 else 1
                break
            if self.closed or self._turned:
                return self._verdict(y)
            self._heading = -self._heading
            self._turned = True
            self._best_err = math.inf
        else:
            return self._verdict(y)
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
            self._sd[i] = npnt.s
            windows.append((lo, hi))
        if self.tracker is not None and finishing is None:
            self._pair_setpoints(y, yd, windows, dirs)
        rho = self._image_rates()
        if rho is not None and self._feet is not None:
            feet_s = [self._feet[i][1] for i in range(2)]
            front = [windows[i][0] if dirs[i] > 0 else windows[i][1] for i in range(2)]
            need = [max(dirs[i] * (front[i] - feet_s[i]), 0.0) for i in range(2)]
            L = max(need[0] / rho[0], need[1] / rho[1])
            for i, c in enumerate(self.contours):
                lo, hi = windows[i]
                s_i = min(max(feet_s[i] + dirs[i] * L * rho[i], lo), hi)
                yd[2 * i : 2 * i + 2] = c.point_at(s_i)
                self._sd[i] = float(s_i % c.length) if c.closed else float(s_i)
        return yd

    def unverified_px(self, y: np.ndarray) -> float:
        """Image-1 arc length [px] followed without the images confirming the pairing.

        ``"epipolar"`` pairing: the tangency zones that were extrapolated, are still open, began
        at contact (entry unconfirmed), are longer than ``max_zone_fraction`` of the contour, or
        whose evidence (:attr:`~stereo_servo.pairing.Zone.evidence_px`, converted by G_q's depth
        per pixel of image-2 shift at the tip y) exceeds ``max_exit_jump_mm``. ``"frontier"``
        pairing has no evidence at all where the contour is ill-conditioned: all of image 1
        below ``min_conditioning`` counts."""
        c = self.config
        if self.tracker is None:
            cond = self.epipolar.conditioning(0, np.linspace(0.0, self.contours[0].length, 2000))
            return float(np.mean(cond < c.min_conditioning) * self.contours[0].length)
        mm_per_px = self._depth_per_px(y) * 1e3
        total = 0.0
        zones = list(self.tracker.zones)
        oz = self.tracker.open_zone()
        if oz is not None:
            zones.append(oz)
        for z in zones:
            if (z.extrapolated or z.unanchored or not math.isfinite(z.evidence_px)
                    or z.evidence_px * mm_per_px > c.max_exit_jump_mm
                    or z.length_px > c.max_zone_fraction * self.contours[0].length):
                total += z.length_px
        return total

    def _depth_per_px(self, y: np.ndarray) -> float:
        """How far [m] G_q's triangulation moves when image 2's point shifts 1 px along its
        epipolar line (image 1 fixed), at the tip's pixels y: the depth that a pairing error
        of 1 px costs inside a tangency zone, where the contour runs along the epipolar lines."""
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

    def _verdict(self, y: np.ndarray) -> Status:
        """M(t) is exhausted: COMPLETED when the pairing was confirmed over enough of the
        contour, AMBIGUOUS otherwise."""
        frac = self.unverified_px(y) / self.contours[0].length
        self.unverified_fraction = frac
        return Status.COMPLETED if frac <= self.config.max_unverified_fraction else Status.AMBIGUOUS

    def _pair_setpoints(self, y: np.ndarray, yd: np.ndarray, windows: list[tuple[float, float]],
                        dirs: tuple[int, int]) -> None:
        """Replace image 2's set-point by the partner of image 1's under the correspondence map
        (:mod:`stereo_servo.pairing`), so the pair corresponds through epipolar tangencies."""
        tr = self.tracker
        assert tr is not None
        if tr.dirs != dirs and self._feet is not None:  # an open contour turned back
            tr.start(self._feet[0][1], self._feet[1][1], dirs)
        if self._feet is not None:
            tr.observe_tip(y, self._feet[0][1])
        c1, c2 = self.contours
        s1 = self._unwrap(0, self._sd[0], windows[0][0]) if c1.closed else float(self._sd[0])
        pr = tr.partner(s1)
        s2 = pr.s2
        if not c2.closed:
            s2 = min(max(s2, 0.0), c2.length)
        self.pairing = pr
        yd[2:] = c2.point_at(s2)
        self._sd[1] = float(s2 % c2.length) if c2.closed else float(s2)

    def _image_rates(self) -> tuple[float, float] | None:
        """(ρ_1, ρ_2): image arc length per metre along the contour at the tip, from the
        direction the tip is moving in, mapped through J_q; None until the tip has followed
        ``rate_span_m`` (or when that is 0).

        The direction is the derivative, at the latest sample, of a least-squares quadratic
        fit in time to G_q's estimates of the tip over the last ``rate_span_m`` of travel."""
        span = self.config.rate_span_m
        track = self._track
        if span <= 0 or len(track) < 5:
            return None
        r = track[-1]
        n = 0
        for p in reversed(track[:-1]):
            n += 1
            if float(np.linalg.norm(r - p)) >= span:
                break
        else:
            return None
        if n < 4:
            return None
        tau = np.arange(-n, 1, dtype=float)
        coef, *_ = np.linalg.lstsq(np.vander(tau, 3), np.asarray(track[-(n + 1):]), rcond=None)
        d = coef[1]  # derivative at τ = 0
        nd = float(np.linalg.norm(d))
        if nd < 1e-12:
            return None
        J = self.rig.jacobian(r)
        r1, r2 = float(np.linalg.norm(J[:2] @ d)) / nd, float(np.linalg.norm(J[2:] @ d)) / nd
        return (r1, r2) if min(r1, r2) > 1e-9 else None

    def _select_naive(self, y: np.ndarray) -> np.ndarray | Status:
        """The naive reading (for comparison): each image independently takes its nearest
        point outside its own visited interval, on either side."""
        chain = self.falsifier.chain
        assert chain is not None
        W = self.config.window_px
        yd = np.empty(4)
        done = 0
        for i, c in enumerate(self.contours):
            a, b = chain[i]
            yi = y[2 * i : 2 * i + 2]
            opts = []
            if c.closed:
                if b - a < c.length - 1e-9:
                    opts.append(c.nearest_in_range(yi, b, min(b + W, a + c.length)))
                    opts.append(c.nearest_in_range(yi, max(a - W, b - c.length), a))
            else:
                if b < c.length - 1e-9:
                    opts.append(c.nearest_in_range(yi, b, b + W))
                if a > 1e-9:
                    opts.append(c.nearest_in_range(yi, a - W, a))
            if not opts:
                done += 1
                yd[2 * i : 2 * i + 2] = c.point_at(self._sd[i])
                continue
            best = min(opts, key=lambda n: n.distance)
            yd[2 * i : 2 * i + 2] = best.point
            self._sd[i] = best.s
        if done == 2:
            return Status.COMPLETED
        return yd

    def _confidence(self, status: Status) -> float:
        if status is not Status.FOLLOWING or self.pairing is None:
            return math.nan
        return float(self.pairing.conditioning) if self.pairing.mode == "matched" else 0.0

    def _result(self, t: float, y: np.ndarray, yd: np.ndarray | None, u: np.ndarray, status: Status, r_model: np.ndarray) -> ControlStep:
        if yd is None:
            yd = y.copy()
        f = self.falsifier
        return ControlStep(
            t=t,
            u=u,
            e=encoded_error(y, yd),
            yd=yd,
            sd=self._sd.copy(),
            status=status,
            r_model=r_model,
            falsified=(f.projections[0].as_tuple(), f.projections[1].as_tuple()),
            visited_fraction=f.visited_fraction(),
            confidence=self._confidence(status),
        )
