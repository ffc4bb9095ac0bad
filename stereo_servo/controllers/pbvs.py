"""``controller.kind = "pbvs"``: the Cartesian baseline a practitioner would write *with*
correspondences.

At ``start`` the contour is reconstructed in 3-D under the model rig G_q from its two t = 0
images (epipolar matching and triangulation, :mod:`.stereo_match`): an ordered 3-D polyline.
Each step the tip is triangulated under G_q (:func:`stereo_servo.controllers.chang.law.model_left_inverse`,
the same G_q⁻¹ that built the curve), and the law is a Cartesian path follower::

    approaching:  u = sat(k (p − r̂))
    following:    u = sat(v_f T(p) d + k (p − r̂))

with r̂ = G_q⁻¹(y), p the nearest point of the reconstructed curve to r̂ (searched near the
previous one while following), T its unit tangent, d = ±1 the direction of travel, v_f =
``follow_speed_mm_s`` and sat the saturation at v_max. Contact (approach → follow) is r̂ within
``contact_mm`` of the curve. ``completed`` once the foot p has swept the whole curve (closed: one
lap; open: from the contact point to the nearer end, then back to the other), ``stuck`` when it
has not advanced (or, approaching, the distance has not shrunk) for ``stuck_time_s``.

Under an exact G_q the reconstruction and the tip estimate are exact and this follows C. With a
model error, the tip estimate and the curve are both distorted by the same G_q⁻¹, which alone
would cancel on C; what does not cancel is the correspondence: G_q's epipolar lines are not the
true ones, so the matched pairs are not images of one point of C, and the tip is driven onto the
triangulation of wrong pairs. Chang's law needs no pairs and is not affected that way.

The same help Chang's law gets (issue 28's fair baseline):
- **the depth-gain guard** (:class:`~stereo_servo.controllers.chang.law.DepthGainGuard`, Chang's
  ``gain_guard`` layer): the image error to the set-point, e = y − G_q(p), is watched along
  J_q's weakest direction at r̂, and k is halved while it alternates from step to step (G_q's
  depth gain too high: the verged-rig band);
- **a verdict from both images** (:class:`~.image_evidence.OnContourEvidence`): ``completed``
  becomes ``ambiguous``, with the reason in :attr:`PBVSController.ambiguous_reason`, when the tip's own
  images lay farther than ε from either contour image on more than 5% of the following (the
  tip's pixel pair is a true correspondence; G_q's matched pairs are not, where its epipolar
  geometry is off).

``info``: ``yd`` the current Cartesian set-point p projected through G_q into both images (the
overlay draws it), ``e = y − yd``, ``confidence`` (1 at a matched sample, 0 where the depth was
interpolated across a tangency zone), ``falsified`` (none), ``r_model`` r̂, ``visited_fraction``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

from .registry import ControllerKind
from ..camera import StereoRig
from ..errors import ControllerError, ModelError
from ..polyline import Polyline
from ..status import Status
from .chang.law import DepthGainGuard, model_left_inverse
from .chang.layers.gain_guard import BACKOFF
from ..fundamental import rig_fundamental
from .image_evidence import OnContourEvidence
from .inputs import check_measurement
from .stereo_match import StereoMatch, check_match_settings, match_contours

__all__ = ["KIND", "SCENE_KEYS", "PBVSController", "PBVSConfig", "check", "Command"]

#: pbvs's own ``[controller]`` keys (the common ones are in :data:`..COMMON_KEYS`).
SCENE_KEYS: dict[str, tuple[str, Any, str]] = {
    "follow_speed_mm_s": ("float", 15.0, "speed v_f along the reconstructed curve's tangent while following (Chang's law follows at about 15 mm/s) [mm/s]"),
    "contact_mm": ("float", 0.5, "the approach hands over to following once G_q's tip estimate is this close to the reconstructed curve [mm]"),
    "match_spacing_px": ("float", 1.0, "spacing of the epipolar matches along image 1's contour [px]"),
    "min_conditioning": ("float", 0.2, "sine of the smallest contour-to-epipolar-line angle at which a match is made (below it the depth is interpolated), in (0, 1)"),
    "min_matched_fraction": ("float", 0.5, "the reconstruction fails (a controller error) when fewer of image 1's samples than this find a conditioned epipolar partner, in (0, 1]"),
}


def check(c: Mapping[str, Any]) -> Iterable[tuple[str, str]]:
    """The (key, message) of each value pbvs rejects."""
    for key in ("k", "v_max_mm_s", "epsilon_mm", "stuck_time_s", "follow_speed_mm_s", "contact_mm", "match_spacing_px"):
        if not c[key] > 0:
            yield key, f"must be > 0, got {c[key]}"
    if c["follow_speed_mm_s"] > c["v_max_mm_s"]:
        yield "follow_speed_mm_s", f"must be ≤ v_max_mm_s = {c['v_max_mm_s']}, got {c['follow_speed_mm_s']}"
    yield from check_match_settings(c)


@dataclass(frozen=True)
class Command:
    """One step of a baseline controller (:class:`stereo_servo.loop.Command`)."""

    t: float
    u: np.ndarray
    status: Status
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class PBVSConfig:
    """pbvs parameters in SI (see :data:`SCENE_KEYS`; the scene gives mm)."""

    k: float = 20.0  # [1/s]
    v_max: float = 0.05  # [m/s]
    follow_speed: float = 0.015  # [m/s]
    contact_m: float = 5e-4  # [m]
    stuck_time_s: float = 2.0  # [s]
    match_spacing_px: float = 1.0
    min_conditioning: float = 0.2
    min_matched_fraction: float = 0.5
    epsilon_px: float = 0.73  # [px] the scene's ε: how near both contour images the tip must stay
    gain_backoff: float = BACKOFF  # the depth-gain guard's factor (1: the guard off)

    def __post_init__(self) -> None:
        if not (0 < self.gain_backoff <= 1):
            raise ControllerError(f"pbvs parameter 'gain_backoff' = {self.gain_backoff!r} is invalid: allowed (0, 1]")
        for name in ("k", "v_max", "follow_speed", "contact_m", "stuck_time_s", "match_spacing_px", "epsilon_px"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ControllerError(f"pbvs parameter '{name}' = {v!r} is invalid: allowed a finite number > 0")
        if self.follow_speed > self.v_max:
            raise ControllerError(f"pbvs follow_speed {self.follow_speed} m/s exceeds v_max {self.v_max} m/s")


class PBVSController:
    """Position-based stereo path following on G_q's reconstruction of the contour (module
    docstring). ``start(contours)`` then ``step(y, t)``."""

    def __init__(self, model_rig: StereoRig, config: PBVSConfig | None = None) -> None:
        if not isinstance(model_rig, StereoRig):
            raise ControllerError(f"model_rig must be a StereoRig, got {type(model_rig).__name__}")
        self.rig = model_rig
        self.config = config if config is not None else PBVSConfig()
        self.match: StereoMatch | None = None
        self.curve: Polyline | None = None
        self.measurement_noise_px: float | None = None  # the sensor's stated noise (run_loop sets it)
        self.ambiguous_reason: str | None = None

    # --- start --------------------------------------------------------------------------
    def start(self, contours) -> None:
        c = self.config
        self.match = match_contours(self.rig, contours, spacing_px=c.match_spacing_px,
                                    min_conditioning=c.min_conditioning, min_matched_fraction=c.min_matched_fraction)
        self.curve = self.match.curve()
        self._contours = tuple(contours)
        self._s_samples = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.match.points, axis=0), axis=1))])
        self.reset()

    def reset(self) -> None:
        self._phase = Status.APPROACHING
        self._sigma: float | None = None  # foot's arc length on the curve (unwrapped while following)
        self._lo = self._hi = 0.0  # swept interval (unwrapped)
        self._dir = 1
        self._t_progress: float | None = None
        self._best = math.inf
        self._last_info: dict | None = None
        self.gain_guard = DepthGainGuard(self.config.gain_backoff, noise_px=self.measurement_noise_px or 0.0)
        self.evidence = OnContourEvidence(self._contours, self.config.epsilon_px, self.match.orientation,
                                          rig_fundamental(self.rig))
        self.ambiguous_reason = None

    # --- helpers ------------------------------------------------------------------------
    def _confidence(self, s: float) -> float:
        L = self.curve.length
        s = s % L if self.curve.closed else min(max(s, 0.0), L)
        j = int(np.clip(np.searchsorted(self._s_samples, s), 0, len(self.match.matched) - 1))
        return 1.0 if self.match.matched[j] else 0.0

    def _info(self, y, p, r_hat) -> dict:
        yd = self.rig.project(p)
        return {"yd": yd, "e": y - yd, "r_model": r_hat, "falsified": ((), ()),
                "confidence": self._confidence(self._sigma if self._sigma is not None else 0.0),
                "visited_fraction": (self.visited_fraction,) * 2}

    @property
    def visited_fraction(self) -> float:
        if self.curve is None:
            return 0.0
        return float(min((self._hi - self._lo) / self.curve.length, 1.0))

    def _done(self) -> bool:
        L = self.curve.length
        tol = max(1e-4, 0.002 * L)
        if self.curve.closed:
            return self._hi - self._lo >= L - tol
        return self._lo <= tol and self._hi >= L - tol

    def _guarded_gain(self, y: np.ndarray, p: np.ndarray, r_hat: np.ndarray, t: float) -> float:
        """The depth-gain guard's factor of k this step, from the image error to the set-point."""
        try:
            Jq = self.rig.jacobian(r_hat)
        except ModelError as exc:
            raise ControllerError(f"pbvs: no image Jacobian of G_q at the tip: {exc}") from exc
        self.gain_guard.observe(y - self.rig.project(p), Jq, t)
        return self.gain_guard.factor

    # --- step ---------------------------------------------------------------------------
    def step(self, y, t: float, arm_tip: np.ndarray | None = None) -> Command:
        del arm_tip  # the arm's own tip: this law does not use it
        if self.curve is None:
            raise ControllerError("pbvs: step() before start(contours)")
        y = check_measurement(y)
        t = float(t)
        c = self.config
        if self._phase.terminal:
            return Command(t, np.zeros(3), self._phase, dict(self._last_info or {}))
        try:
            r_hat = model_left_inverse(self.rig, y)
        except ModelError as exc:
            raise ControllerError(f"pbvs: cannot triangulate the tip under G_q: {exc}") from exc
        L = self.curve.length
        if self._t_progress is None:
            self._t_progress = t
        if self._phase is Status.APPROACHING:
            near = self.curve.nearest(r_hat)
            p = near.point
            if near.distance < self._best - 1e-5:
                self._best, self._t_progress = near.distance, t
            if near.distance <= c.contact_m:
                self._phase = Status.FOLLOWING
                self._sigma = self._lo = self._hi = float(near.s)
                self._t_progress = t
                if not self.curve.closed:  # the nearer end first, then back to the other
                    self._dir = -1 if near.s < L / 2 else 1
            else:
                self._sigma = float(near.s)
        if self._phase is Status.FOLLOWING:
            win = 5e-3 + 2 * c.v_max / 30.0
            near = self.curve.nearest_in_range(r_hat, self._sigma - win, self._sigma + win)
            ds = float(near.s) - (self._sigma % L if self.curve.closed else self._sigma)
            if self.curve.closed:
                ds = (ds + L / 2) % L - L / 2
            self._sigma += ds
            grown = max(self._sigma - self._hi, 0.0) + max(self._lo - self._sigma, 0.0)
            self._lo, self._hi = min(self._lo, self._sigma), max(self._hi, self._sigma)
            if self.curve.closed:
                self._hi = min(self._hi, self._lo + L)
            if grown > 1e-5 or ds * self._dir > 1e-5:  # sweeping new curve, or travelling back to it
                self._t_progress = t
            if not self.curve.closed:
                if self._dir < 0 and self._sigma <= 1e-4:
                    self._dir = 1
                elif self._dir > 0 and self._sigma >= L - 1e-4:
                    self._dir = -1
            p = near.point
            self.evidence.observe(y)
            if self._done():
                self.ambiguous_reason = self.evidence.reason()
                self._phase = Status.COMPLETED if self.ambiguous_reason is None else Status.AMBIGUOUS
                self._last_info = self._info(y, p, r_hat)
                return Command(t, np.zeros(3), self._phase, dict(self._last_info))
        k = c.k * self._guarded_gain(y, p, r_hat, t)
        if self._phase is Status.FOLLOWING:
            T = self.curve.tangent_at(self._sigma % L if self.curve.closed else self._sigma)
            u = c.follow_speed * self._dir * T + k * (p - r_hat)
        else:
            u = k * (p - r_hat)
        n = float(np.linalg.norm(u))
        if n > c.v_max:
            u = u * (c.v_max / n)
        if not np.all(np.isfinite(u)):
            raise ControllerError("pbvs: the law produced a non-finite command")
        status = self._phase
        if t - self._t_progress > c.stuck_time_s:
            status = Status.STUCK
        self._last_info = self._info(y, p, r_hat)
        return Command(t, u, status, dict(self._last_info))


def config_from_settings(c: Mapping[str, Any], epsilon_px: float = 0.73) -> PBVSConfig:
    return PBVSConfig(k=c["k"], v_max=c["v_max_mm_s"] * 1e-3, follow_speed=c["follow_speed_mm_s"] * 1e-3,
                      contact_m=c["contact_mm"] * 1e-3, stuck_time_s=c["stuck_time_s"],
                      match_spacing_px=c["match_spacing_px"], min_conditioning=c["min_conditioning"],
                      min_matched_fraction=c["min_matched_fraction"], epsilon_px=epsilon_px)


def build(model_rig, c: Mapping[str, Any], epsilon_px: float) -> PBVSController:
    return PBVSController(model_rig, config_from_settings(c, epsilon_px))


KIND = ControllerKind(
    name="pbvs",
    description="Cartesian baseline with correspondences: the contour triangulated under G_q from epipolar matches, "
                "the tip triangulated each step, a saturated path-following law with the depth-gain guard; "
                "completed only where the tip's images stayed on both contour images",
    build=build,
    scene_keys=SCENE_KEYS,
    check=check,
)
