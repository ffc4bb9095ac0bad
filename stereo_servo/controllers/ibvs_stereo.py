"""``controller.kind = "ibvs_stereo"``: correspondence-based stereo IBVS.

At ``start`` the two contour images are matched along G_q's epipolar lines into an ordered
sequence of pixel pairs y*_j = [p1_j, p2_j] (:mod:`.stereo_match`, the matching ``pbvs`` uses;
samples every ``pair_spacing_px`` px of image 1's contour; across tangency zones the pair is
G_q's projection of the interpolated 3-D point). The law is Chang's saturated law
(:func:`stereo_servo.controllers.chang.law.saturated_law`, eq. 10) on the stacked 4×3 image Jacobian J_q of
both model cameras at the triangulated tip G_q⁻¹(y), but on the error to a *matched* set-point,
e = y − y*_j: the classic point-to-point stereo IBVS.

The set-point advances with the tip's progress along the pairs (issue 28: an ε test on both
images stalls wherever G_q's epipolar error exceeds ε). Approaching, the set-point is the pair
nearest the tip in the 4-D image space (closed contour) or the nearer end pair (open contour);
contact (approach → follow) is the tip within ε + δ of that pair in both images, where δ is the
tip's own distance from G_q's epipolar line (:func:`stereo_servo.fundamental.epipolar_distances`
of the tip's pixel pair): no tip position comes nearer a pair that satisfies G_q's epipolar
constraint than that. Following, the tip's *foot* is its nearest pair in a window around the
last one, and the set-point is ``lead_px`` of image 1's contour ahead of the foot: the
set-point moves as the tip advances, whatever the residual. Closed: ``completed`` once the foot
has gone one lap; open: once it reaches the last pair. ``stuck`` when the foot has not advanced
(approaching: the error has not shrunk) for ``stuck_time_s``. Like ``pbvs``, ``completed``
needs the tip's own images on both contour images (:class:`~.image_evidence.OnContourEvidence`),
else ``ambiguous`` with the reason.

The pairs are images of one 3-D point only as far as G_q's epipolar geometry is the true one. With
a model error a pair is off the true epipolar constraint by G_q's epipolar error (a few px for a
10° pan of one camera): no tip position reaches it within ε in both images, and the tip stops
at the least-squares compromise (``stuck``). Chang's law never forms pairs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np

from .registry import ControllerKind
from ..camera import StereoRig
from ..errors import ControllerError, ModelError
from ..status import Status
from .chang.law import model_left_inverse, saturated_law
from .inputs import check_measurement
from ..fundamental import epipolar_distances, rig_fundamental
from .image_evidence import OnContourEvidence
from .pbvs import Command
from .stereo_match import StereoMatch, check_match_settings, match_contours

__all__ = ["KIND", "SCENE_KEYS", "IBVSStereoController", "IBVSConfig", "check"]

#: ibvs_stereo's own ``[controller]`` keys (the common ones are in :data:`..COMMON_KEYS`).
SCENE_KEYS: dict[str, tuple[str, Any, str]] = {
    "pair_spacing_px": ("float", 0.5, "spacing of the matched set-point pairs along image 1's contour [px]"),
    "lead_px": ("float", 1.5, "how far ahead of the tip's nearest pair the set-point is, along image 1's contour [px]: the set-point advances with the tip"),
    "min_conditioning": ("float", 0.2, "sine of the smallest contour-to-epipolar-line angle at which a pair is matched (below it the pair is interpolated), in (0, 1)"),
    "min_matched_fraction": ("float", 0.5, "matching fails (a controller error) when fewer of image 1's samples than this find a conditioned epipolar partner, in (0, 1]"),
}


def check(c: Mapping[str, Any]) -> Iterable[tuple[str, str]]:
    """The (key, message) of each value ibvs_stereo rejects."""
    for key in ("k", "v_max_mm_s", "epsilon_mm", "stuck_time_s", "pair_spacing_px", "lead_px"):
        if not c[key] > 0:
            yield key, f"must be > 0, got {c[key]}"
    yield from check_match_settings(c)


@dataclass(frozen=True)
class IBVSConfig:
    """ibvs_stereo parameters (see :data:`SCENE_KEYS`)."""

    k: float = 20.0  # [1/s]
    v_max: float = 0.05  # [m/s]
    epsilon_px: float = 0.73  # [px]
    stuck_time_s: float = 2.0  # [s]
    pair_spacing_px: float = 0.5
    lead_px: float = 1.5  # [px] of image 1's contour
    min_conditioning: float = 0.2
    min_matched_fraction: float = 0.5

    def __post_init__(self) -> None:
        for name in ("k", "v_max", "epsilon_px", "stuck_time_s", "pair_spacing_px", "lead_px"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ControllerError(f"ibvs_stereo parameter '{name}' = {v!r} is invalid: allowed a finite number > 0")


class IBVSStereoController:
    """Stereo IBVS on matched pairs (module docstring). ``start(contours)`` then ``step(y, t)``."""

    def __init__(self, model_rig: StereoRig, config: IBVSConfig | None = None) -> None:
        if not isinstance(model_rig, StereoRig):
            raise ControllerError(f"model_rig must be a StereoRig, got {type(model_rig).__name__}")
        self.rig = model_rig
        self.config = config if config is not None else IBVSConfig()
        self.match: StereoMatch | None = None

    def start(self, contours) -> None:
        c = self.config
        self.match = match_contours(self.rig, contours, spacing_px=c.pair_spacing_px,
                                    min_conditioning=c.min_conditioning, min_matched_fraction=c.min_matched_fraction)
        self.pairs = self.match.image_pairs
        self._contours = tuple(contours)
        self._F = rig_fundamental(self.rig)
        self._lead = max(1, int(math.ceil(c.lead_px / c.pair_spacing_px)))
        self.reset()

    def reset(self) -> None:
        self._phase = Status.APPROACHING
        self._j = 0  # the set-point's pair
        self._foot = 0  # the tip's nearest pair (following)
        self._dir = 1
        self._passed = 0  # how far the foot has advanced [pairs]
        self._t_progress: float | None = None
        self._best = math.inf
        self._last_info: dict | None = None
        self.evidence = OnContourEvidence(self._contours, self.config.epsilon_px, self.match.orientation,
                                          rig_fundamental(self.rig))
        self.ambiguous_reason: str | None = None

    @property
    def visited_fraction(self) -> float:
        return 0.0 if self.match is None else min(self._passed / max(len(self.pairs) - 1, 1), 1.0)

    def _epipolar_px(self, y: np.ndarray) -> float:
        """The tip's own pair's distance from G_q's epipolar line [px] (image 2)."""
        return abs(float(epipolar_distances(self._F, y[None, :2], y[None, 2:4])[0]))

    def _in_contact(self, y: np.ndarray, j: int) -> bool:
        d = y - self.pairs[j]
        band = self.config.epsilon_px + self._epipolar_px(y)
        return bool(math.hypot(d[0], d[1]) < band and math.hypot(d[2], d[3]) < band)

    def _info(self, y: np.ndarray, j: int, r_hat) -> dict:
        yd = self.pairs[j].copy()
        return {"yd": yd, "e": y - yd, "r_model": r_hat, "falsified": ((), ()),
                "confidence": 1.0 if self.match.matched[j] else 0.0, "pair": j,
                "visited_fraction": (self.visited_fraction,) * 2}

    def _advance_foot(self, y: np.ndarray) -> None:
        """The foot moves to the tip's nearest pair in a window around it; progress counts only
        in the direction of travel."""
        n, closed = len(self.pairs), self.match.closed
        w = 4 * self._lead + 20
        offs = np.arange(-w, w + 1)
        idx = (self._foot + offs) % n if closed else np.clip(self._foot + offs, 0, n - 1)
        d2 = np.einsum("ij,ij->i", self.pairs[idx] - y, self.pairs[idx] - y)
        step = int(offs[int(np.argmin(d2))]) if closed else int(idx[int(np.argmin(d2))]) - self._foot
        if step * self._dir > 0:
            self._passed += abs(step)
        self._foot = int((self._foot + step) % n) if closed else self._foot + step

    def step(self, y, t: float, arm_tip: np.ndarray | None = None) -> Command:
        del arm_tip  # the arm's own tip: this law does not use it
        if self.match is None:
            raise ControllerError("ibvs_stereo: step() before start(contours)")
        y = check_measurement(y)
        t = float(t)
        c = self.config
        if self._phase.terminal:
            return Command(t, np.zeros(3), self._phase, dict(self._last_info or {}))
        n = len(self.pairs)
        closed = self.match.closed
        if self._t_progress is None:
            self._t_progress = t
        if self._phase is Status.APPROACHING:
            if closed:
                d2 = np.einsum("ij,ij->i", self.pairs - y, self.pairs - y)
                self._j = int(np.argmin(d2))
            else:
                d0, d1 = (float(np.sum((self.pairs[j] - y) ** 2)) for j in (0, n - 1))
                self._j, self._dir = (0, 1) if d0 <= d1 else (n - 1, -1)
            err = float(np.linalg.norm(y - self.pairs[self._j]))
            if err < self._best - 1e-3:
                self._best, self._t_progress = err, t
            if self._in_contact(y, self._j):
                self._phase = Status.FOLLOWING
                self._foot = self._j
                self._t_progress = t
        if self._phase is Status.FOLLOWING:
            before = self._passed
            self._advance_foot(y)
            if self._passed > before:
                self._t_progress = t
            self.evidence.observe(y)
            done = self._passed >= n if closed else self._foot == (n - 1 if self._dir > 0 else 0)
            if done:
                self.ambiguous_reason = self.evidence.reason()
                self._phase = Status.COMPLETED if self.ambiguous_reason is None else Status.AMBIGUOUS
                self._last_info = self._info(y, self._foot, None)
                return Command(t, np.zeros(3), self._phase, dict(self._last_info))
            ahead = self._foot + self._dir * self._lead
            self._j = ahead % n if closed else int(np.clip(ahead, 0, n - 1))
        try:
            r_hat = model_left_inverse(self.rig, y)
            Jq = self.rig.jacobian(r_hat)
        except ModelError as exc:
            raise ControllerError(f"ibvs_stereo: no image Jacobian of G_q at the tip: {exc}") from exc
        info = self._info(y, self._j, r_hat)
        u = saturated_law(info["e"], Jq, c.k, c.v_max)
        status = self._phase
        if t - self._t_progress > c.stuck_time_s:
            status = Status.STUCK
        self._last_info = info
        return Command(t, u, status, dict(info))


def config_from_settings(c: Mapping[str, Any], epsilon_px: float) -> IBVSConfig:
    return IBVSConfig(k=c["k"], v_max=c["v_max_mm_s"] * 1e-3, epsilon_px=epsilon_px, stuck_time_s=c["stuck_time_s"],
                      pair_spacing_px=c["pair_spacing_px"], lead_px=c["lead_px"], min_conditioning=c["min_conditioning"],
                      min_matched_fraction=c["min_matched_fraction"])


def build(model_rig, c: Mapping[str, Any], epsilon_px: float) -> IBVSStereoController:
    return IBVSStereoController(model_rig, config_from_settings(c, epsilon_px))


KIND = ControllerKind(
    name="ibvs_stereo",
    description="Stereo IBVS with correspondences: pixel pairs matched along G_q's epipolar lines, the stacked 4×3 "
                "image Jacobian and Chang's saturated law, the set-point a lead ahead of the tip's nearest pair; "
                "completed only where the tip's images stayed on both contour images",
    build=build,
    scene_keys=SCENE_KEYS,
    check=check,
)
