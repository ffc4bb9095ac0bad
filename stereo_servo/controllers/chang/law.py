"""The law: eq. (3)/(7)'s encoded error, eq. (10)'s saturated law at G_q⁻¹(y), the weight
of the along-contour error components, the cross-track integral, the depth-gain guard, and the
stall detection both phases share."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...camera import StereoRig
from ...errors import ControllerError, ModelError

__all__ = ["encoded_error", "saturated_law", "model_left_inverse", "model_offset", "along_contour_weight",
           "CrossTrackIntegral", "contour_normals", "DepthGainGuard", "Stall"]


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
    if not _well_conditioned(A, max_condition):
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


def _well_conditioned(A: np.ndarray, max_condition: float) -> bool:
    """True when the 3×3 ``A`` certainly has a 2-norm condition number far below
    ``max_condition``, without an SVD: cond = σ1/σ3 = σ1² σ2 / |det A| ≤ ‖A‖_F³ / |det A|.
    False means "not certain" (the caller then computes the condition number itself); the
    margin of 1e-3 dwarfs the rounding of the determinant and of the SVD's own estimate, so the
    verdict is the SVD's wherever this says True."""
    if A.shape != (3, 3):
        return False
    (a, b, c), (d, e, f), (g, h, i) = A.tolist()
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    fro2 = a * a + b * b + c * c + d * d + e * e + f * f + g * g + h * h + i * i
    bound = fro2 * math.sqrt(fro2) / abs(det) if det != 0.0 else math.inf
    return bound <= 1e-3 * max_condition  # NaN and inf compare False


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


def model_offset(e: np.ndarray, Jq: np.ndarray) -> float:
    """‖Q J_q' e‖ [m]: how far G_q, to first order, puts the tip from the set-points whose
    encoded error is e (the step eq. (10) takes, unsaturated, for k = 1 s⁻¹)."""
    try:
        return float(np.linalg.norm(np.linalg.solve(Jq.T @ Jq, Jq.T @ e)))
    except np.linalg.LinAlgError:
        return math.inf


def along_contour_weight(contours, sd: np.ndarray, gamma: float) -> np.ndarray | None:
    """W (4×4) of the law u = −η̂ Q J_q' W e: per image, weight 1 across the contour's image
    and ``gamma`` along it, at the set-points' arc lengths ``sd``; None for γ = 1 (the paper's law)."""
    if gamma == 1.0:
        return None
    W = np.zeros((4, 4))
    for i, c in enumerate(contours):
        tx, ty = c.tangent_at(float(sd[i])).tolist()
        # np.outer(n, n) + γ np.outer(t, t) with n = (-t_y, t_x), entry by entry (same arithmetic).
        off = (-ty) * tx + gamma * (tx * ty)
        W[2 * i, 2 * i] = (-ty) * (-ty) + gamma * (tx * tx)
        W[2 * i, 2 * i + 1] = off
        W[2 * i + 1, 2 * i] = tx * (-ty) + gamma * (ty * tx)
        W[2 * i + 1, 2 * i + 1] = tx * tx + gamma * (ty * ty)
    return W


#: The cross-track integral's correction is capped at this many ε per image.
INTEGRAL_LIMIT_EPS = 0.25


@dataclass
class CrossTrackIntegral:
    """Integral action on the tip's cross-track error in each image while following.

    Eq. (10) is a proportional law. While following, e carries the lead along the contour (the
    set-point ahead of the tip), and the law maps it through G_q's Jacobian. With an exact model
    that motion runs along C; with a wrong one (the 20°-rotated model, 1.3–1.66× too much depth
    gain) part of it leaves C, and the proportional law settles where its pull back balances
    that push: the tip's images held 0.1–0.2 px off both contour images, 0.3–0.5 mm of depth on
    the plant with ideal measurements. No proportional gain removes a steady offset; an integral
    does, whatever the model error. So per image the component of e across the contour's image
    (along its normal n_i at the set-point) is integrated, and ``gain`` times the integral is
    added to e along n_i before the law: e'_i = e_i + gain · (∫ n_i·e_i dt) n_i. The along-
    contour components (the lead) are untouched, so the falsifier and the set-points are too.

    With the law's rate k (1/s) the kinematic cross-track loop is s² + k s + k·gain: ``gain`` =
    k/2 damps it at ζ ≈ 0.7. The integral learns only where the set-points are a matched pair
    (inside a tangency zone the cross-track errors carry the pairing's error, not the model's
    bias: it is held there), and its correction is capped at ``limit_px`` per image
    (``INTEGRAL_LIMIT_EPS`` ε), so contradicting images cannot wind it up. It starts at zero at
    contact and acts while following only. ``gain = 0`` is the paper's law, and the default.

    Measured (``controller.integral_gain``): on the kinematic plant with the 20° model, the
    family's first 20 ellipses, median p95 0.244 mm → 0.215 (gain 3) and 0.191 mm (gain 10);
    exact model 0.021 → 0.024 mm; with 0.05 px of tip noise 0.63 → 0.59 mm (gain 3). On
    rendered images with the dynamic arm the servo lag leaves less phase: gain 10 made the
    shipped 20° scenes worse (circle 0.54 → 0.62 mm, measured with a first form that learnt on
    every step, capped at ε/2), gain 3 mostly better (helix 0.44 → 0.38, line 0.21 → 0.17,
    tilted ellipse 0.54 → 0.50, circle 0.54 → 0.56 mm), but on the rendered family's 20
    contours × 2 models (the first form, gain 3) the medians did not move (20°: 0.568 →
    0.568 mm). So it
    stays off by default.
    """

    gain: float = 0.0  # [1/s]
    limit_px: float = math.inf  # cap of gain × integral per image [px]
    integral: np.ndarray | None = None  # per image, ∫ n_i·e_i dt [px s]
    _t: float | None = None

    def correct(self, e: np.ndarray, normals: np.ndarray, t: float, learn: bool = True) -> np.ndarray:
        """e' from this step's encoded error e (4,) [px], the contour images' unit normals at the
        set-points ``normals`` (2, 2) and the time t [s]; e itself when ``gain`` is 0. With
        ``learn`` False the integral is held (applied, not updated)."""
        if self.gain <= 0.0:
            return e
        if self.integral is None:
            self.integral = np.zeros(2)
        dt = 0.0 if self._t is None or not learn else max(t - self._t, 0.0)
        self._t = t
        cap = self.limit_px / self.gain
        out = np.array(e, dtype=float)
        for i in range(2):
            n = normals[i]
            err = float(n[0] * e[2 * i] + n[1] * e[2 * i + 1])
            self.integral[i] = min(max(self.integral[i] + err * dt, -cap), cap)
            out[2 * i : 2 * i + 2] += (self.gain * self.integral[i]) * n
        return out


def contour_normals(contours, sd: np.ndarray) -> np.ndarray:
    """(2, 2): each contour image's unit normal (−t_y, t_x) at the arc length ``sd[i]`` [px]."""
    out = np.empty((2, 2))
    for i, c in enumerate(contours):
        tx, ty = c.tangent_at(float(sd[i])).tolist()
        out[i] = (-ty, tx)
    return out


#: Time constant [s] of the loop-gain estimate's exponential window.
LOOP_GAIN_WINDOW_S = 1.0
#: The estimate acts once its window holds this much predicted image motion, Σ‖Δŷ‖² [px²]
#: (about 10 steps at following speed, against 0.05 px of measurement noise a sample).
LOOP_GAIN_MIN_EVIDENCE_PX2 = 10.0
#: The largest loop-gain ratio the estimate corrects (a larger one is G_q badly wrong: the
#: depth-gain guard and the verdict's chatter and offset tests handle that).
LOOP_GAIN_MAX = 3.0


@dataclass
class LoopGain:
    """ρ, how much farther the tip's images move than G_q predicts for the commands, and the
    factor 1 / max(ρ, 1) on eq. (10)'s gain k while following.

    The law designs the loop in the images: each step should move the tip's images by
    k Δt of the error (0.67 at k = 20 and 30 Hz). They actually move by J u Δt, J the true
    Jacobian, against G_q's prediction J_q u Δt. With the 20°-rotated model G_q's depth per
    pixel is 1.3–1.66× the true one, so its commands are that much too large: the tip follows
    at 23–29 mm/s instead of the exact model's 16–18 (on the shipped scenes), and the dynamic
    arm's servo lag, at that loop gain, rings (the rendered 20° circle: p95 0.54 mm; with k
    lowered to 14 by hand, 0.45 mm). The ratio is measured from the images alone: the least-
    squares scalar ρ = Σ Δy·Δŷ / Σ ‖Δŷ‖² over an exponential window of
    ``LOOP_GAIN_WINDOW_S``, Δy the tip's measured image motion from one step to the next and
    Δŷ = J_q u Δt what G_q predicted for the command in between. An exact model measures 1
    (the servo lag delays the motion, it does not shrink it), so the law is the paper's; a
    too-high loop gain is divided out, which also brings the following speed back to the
    design's. Only ever lowered (ρ < 1 would raise k, and a sampled loop's stability margin
    lies that way); ρ above ``LOOP_GAIN_MAX`` is not corrected further. ``floor`` < 1 lets it
    raise k too, by 1 / ρ for ρ down to ``floor``: the ``arm_jacobian`` layer's, where J_q at the
    arm's tip is right in scale and G_q's remaining error rotates it against J, so the images
    move by about the cosine of that rotation of what G_q predicts (ρ = 0.71 with both cameras
    30° off), and the raised k brings the loop gain back to the design's, not above it.
    """

    enabled: bool = True
    floor: float = 1.0  # the least ρ corrected for (1: k only ever lowered)
    rho: float = 1.0
    _num: float = 0.0
    _den: float = 0.0
    _y: np.ndarray | None = None  # the tip's pixels at the last command
    _pred: np.ndarray | None = None  # J_q u there [px/s]
    _t: float | None = None
    _dt: float | None = None  # the last sample's interval [s]

    def observe(self, y: np.ndarray, t: float) -> None:
        """Take this step's measured pixels y (4,) at t [s] against the last command's prediction."""
        if not self.enabled or self._y is None or self._t is None or not t > self._t:
            return
        dt = t - self._t
        if self._dt is not None and dt > 1.5 * self._dt:
            return  # steps without a command in between (the tip unseen): the arm was held
        self._dt = dt
        pred = self._pred * dt
        lam = math.exp(-dt / LOOP_GAIN_WINDOW_S)
        self._num = lam * self._num + float((y - self._y) @ pred)
        self._den = lam * self._den + float(pred @ pred)
        if self._den >= LOOP_GAIN_MIN_EVIDENCE_PX2:
            self.rho = self._num / self._den

    def commanded(self, y: np.ndarray, Jq: np.ndarray, u: np.ndarray, t: float) -> None:
        """Remember the command u [m/s] sent at pixels y with G_q's Jacobian J_q there."""
        if not self.enabled:
            return
        self._y, self._pred, self._t = np.array(y, float), Jq @ u, t

    @property
    def factor(self) -> float:
        """The factor on k: 1 / ρ with ρ clipped to [floor, LOOP_GAIN_MAX] (1 when disabled)."""
        if not self.enabled or not math.isfinite(self.rho):
            return 1.0
        return 1.0 / min(max(self.rho, self.floor), LOOP_GAIN_MAX)


#: After a back-off the guard's gain factor grows back by a factor e in this time [s].
GAIN_RECOVERY_S = 0.7
#: The least gain factor the guard backs off to.
MIN_GAIN_FACTOR = 0.05
#: A reversal of the depth error by less than this [px] does not count as an overshoot: four
#: times the step-to-step noise of the measured tip (0.03-0.05 px a sample and image), well
#: below the 0.7-1.2 px swings of the overshooting loops measured on the plant.
DEPTH_PX = 0.3
#: With a sensor that states its noise σ [px], a reversal must also exceed this many σ: two
#: samples' difference has spread σ√2. Pure noise then backs off about once per 2-3 s (4 times
#: in 300 simulated steps), each recovered within a second: k stays above 0.85 on average.
#: Without it a 0.25 px sensor's noise reversed the depth error every few steps and the guard
#: held k at a tenth: the tip crawled at 2 mm/s (the Monte Carlo's stalled `timeout`s).
DEPTH_NOISE_SIGMAS = 2.0 * math.sqrt(2.0)


@dataclass
class DepthGainGuard:
    """Backs eq. (10)'s gain k off while the error along the depth alternates.

    The loop is sampled: each step moves the tip by k Δt Q J_q' J of the error (J the true
    Jacobian), 0.67 along every direction with an exact model at k = 20 and 30 Hz. Along the
    depth, the direction J_q resolves worst, G_q's error is largest: with the true cameras
    verged inwards while G_q assumes parallel axes, G_q⁻¹(y) lies far too deep and its depth per
    pixel is several times the true one. The per-step gain along depth then exceeds 1: each step
    overshoots, and the depth error changes sign from one step to the next. Beyond a gain of 2
    the overshoot grows until the saturation v_max holds it, a limit cycle of about
    ±v_max Δt / 2 (±0.8 mm at 50 mm/s and 30 Hz: a 20° family ellipse's approach hovered 0.8 mm
    off C for 2 s, ``|u|`` at v_max, and never made contact).

    The alternation is the images' own evidence that the gain is too high, whatever G_q: a
    contour's depth turns back now and then, an overshoot turns it back every step. The depth
    error is e's component along J_q d (d: J_q's weakest right-singular vector, the image motion
    of a depth step), in pixels. When it changes sign on two consecutive steps, each time
    swinging by more than ``DEPTH_PX`` and ``DEPTH_NOISE_SIGMAS`` times the sensor's stated noise
    (``noise_px``: above the measurement noise), the gain factor is multiplied by
    ``backoff``; it grows back by e per ``GAIN_RECOVERY_S``, up to 1. With an exact model the
    depth error never alternates and the law is the paper's. ``backoff = 1`` turns it off.
    """

    backoff: float = 0.5
    noise_px: float = 0.0  # the sensor's stated 1σ noise [px] (0: not stated)
    factor: float = 1.0
    backoffs: int = 0  # how many times it backed off
    _dir: np.ndarray | None = None  # last step's depth direction in the images (its sense kept)
    _c: float | None = None  # last step's depth error [px]
    _flipped: bool = False  # it changed sign by more than DEPTH_PX at the last step
    _t: float | None = None  # last step's time [s]

    def observe(self, e: np.ndarray, Jq: np.ndarray, t: float) -> bool:
        """Take this step's encoded error e [px] at J_q and time t [s]; True when the factor
        changed (the caller computes u with the new one)."""
        if self.backoff >= 1.0:
            return False
        before = self.factor
        if self._t is not None and t > self._t:
            self.factor = min(1.0, self.factor * math.exp((t - self._t) / GAIN_RECOVERY_S))
        self._t = t
        m = Jq @ np.linalg.svd(Jq)[2][-1]  # image motion of a unit depth step (sign arbitrary)
        m /= float(np.linalg.norm(m))
        if self._dir is not None and float(m @ self._dir) < 0.0:
            m = -m  # keep one sense from step to step
        self._dir = m
        c = float(e @ m)
        swing = max(DEPTH_PX, DEPTH_NOISE_SIGMAS * self.noise_px)
        flipped = self._c is not None and c * self._c < 0.0 and abs(c - self._c) > swing
        self._c = c
        if flipped and self._flipped:
            self.factor = max(self.factor * self.backoff, MIN_GAIN_FACTOR)
            self.backoffs += 1
        self._flipped = flipped
        return self.factor != before


@dataclass
class Stall:
    """No progress for ``stuck_time_s`` means STUCK: progress is the error dropping by more
    than ε below its best (or the chain growing, :meth:`progressed`)."""

    t_progress: float | None = None  # [s] last progress
    best_err: float = math.inf  # [px] smallest ‖e‖ since then

    def start(self, t: float) -> None:
        if self.t_progress is None:
            self.t_progress = t

    def update(self, err: float, t: float, eps: float) -> None:
        if err < self.best_err - eps:
            self.best_err = err
            self.t_progress = t

    def progressed(self, t: float) -> None:
        """Progress made otherwise (the falsified chain grew): restart the clock and the best error."""
        self.t_progress = t
        self.best_err = math.inf

    def stalled(self, t: float, stuck_time_s: float) -> bool:
        return self.t_progress is not None and t - self.t_progress > stuck_time_s
