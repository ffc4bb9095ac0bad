"""``controller.kind = "chang_paper"``: Chang's law as the paper wrote it, and nothing else.

The smallest reading of eq. 3–10 (``../shared/paper``), to measure every repair of ``chang``
against:

- eq. (3), (4), the approach: each image's set-point is its contour's point nearest the tip's
  image, independently (no ghost avoidance, no end pair);
- eq. (5), (6), the falsifier: whenever the tip is within ε of both image contours, the pairs
  I_1 × I_2 of arc-length intervals within ε of it are removed from M(t); M_i(t) is what image
  i has left;
- eq. (7), following: each image's set-point is its nearest admissible point in M_i(t) on the
  side the traversal heads. The paper assumes the two images correspond as a whole, so the
  heading of image 2 follows image 1's through the whole-curve orientation (one number, found
  once under G_q); an open contour's heading turns at its end;
- eq. (10), the saturated law u = −η̂ Q J_q' e, Q = (J_q' J_q)⁻¹ at G_q⁻¹(y), γ = 1, fixed k,
  v_max and ε;
- the verdict: ``completed`` when M(t) is exhausted in both images; ``stuck`` when the error has
  not dropped for ``stuck_time_s``. Nothing learnt, no guard, no other verdict.

It fails where the paper's rule fails: where a contour runs along the epipolar planes the two
nearest points need not correspond, and the tip can follow off C while both images show it on
the curves. Those failures are what ``chang``'s layers answer.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ...camera import StereoRig
from ...errors import ControllerError, ModelError
from ...polyline import NearestPoint, Polyline
from ...status import Status
from ..inputs import check_contours, check_measurement
from ..registry import ControllerKind
from .falsifier import _Intervals
from .geometry import whole_curve_orientation
from .law import Stall, encoded_error, model_left_inverse, saturated_law

__all__ = ["ChangPaperController", "PaperStep", "KIND"]

#: The largest condition number of J_q' J_q the law inverts (an ill-posed G_q⁻¹ is an error).
MAX_CONDITION = 1e10
#: A closed contour's admissible remainder shorter than this [px] counts as exhausted: the last
#: falsified intervals meet to within the polyline's resolution.
EXHAUSTED_PX = 1e-6


class PaperStep:
    """One step's command (:class:`stereo_servo.loop.Command`): u [m/s], the status, and what
    the log and the overlay read (``info``)."""

    __slots__ = ("t", "u", "status", "_info")

    def __init__(self, t: float, u: np.ndarray, status: Status, info: dict[str, Any]) -> None:
        self.t, self.u, self.status, self._info = t, u, status, info

    @property
    def info(self) -> dict[str, Any]:
        return self._info


class ChangPaperController:
    """Eq. (3)–(10) of the paper on the model rig G_q.

    Args:
        model_rig: the approximate camera model G_q.
        k: the gain of eq. (10) [1/s], > 0.
        v_max: the saturation speed [m/s], > 0.
        epsilon_px: the falsifier's radius ε in each image [px], > 0.
        stuck_time_s: no drop of ‖e‖ by ε for this long ends ``stuck`` [s], > 0.
    """

    def __init__(self, model_rig: StereoRig, *, k: float = 20.0, v_max: float = 0.05, epsilon_px: float = 1.4545,
                 stuck_time_s: float = 2.0) -> None:
        if not isinstance(model_rig, StereoRig):
            raise ControllerError(f"model_rig must be a StereoRig, got {type(model_rig).__name__}")
        for name, v in (("k", k), ("v_max", v_max), ("epsilon_px", epsilon_px), ("stuck_time_s", stuck_time_s)):
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ControllerError(f"chang_paper parameter '{name}' = {v!r} is invalid: allowed a finite number > 0")
        self.rig = model_rig
        self.k, self.v_max, self.epsilon_px, self.stuck_time_s = float(k), float(v_max), float(epsilon_px), float(stuck_time_s)
        self.contours: tuple[Polyline, Polyline] | None = None

    # --- the episode -------------------------------------------------------------------
    def start(self, contours: tuple[Polyline, Polyline]) -> None:
        """M(0) = G_1(C) × G_2(C) (eq. 5): nothing falsified, approaching."""
        self.contours = check_contours(contours)
        self.closed = self.contours[0].closed
        self.visited = tuple(_Intervals(c.length, c.closed) for c in self.contours)
        self.orientation: int | None = None  # settled at the first measurement (an open contour needs the tip's pixels)
        self.heading: int | None = None  # +1 / −1 along image 1's arc length, from contact on
        self.phase = Status.APPROACHING
        self.stall = Stall()
        self.sd = np.zeros(2)

    def step(self, y: np.ndarray, t: float, arm_tip: np.ndarray | None = None) -> PaperStep:
        """One control step on the tip's pixels y = [u1, v1, u2, v2] at time t [s] (``arm_tip``,
        the arm's own tip, is not the paper's: unused)."""
        del arm_tip
        if self.contours is None:
            raise ControllerError("start(contours) must be called before step()")
        y = check_measurement(y)
        t = float(t)
        if not math.isfinite(t):
            raise ControllerError(f"time must be finite, got {t}")
        if self.orientation is None:
            self.orientation = whole_curve_orientation(self.rig, self.contours, y)
        self.stall.start(t)
        if self.phase.terminal:
            return self._command(t, y, np.zeros(3), self.phase, self._feet(y))
        near = self._feet(y)
        eps = self.epsilon_px
        if near[0].distance < eps and near[1].distance < eps:
            # Eq. (6): F(t) = I_1 × I_2, the pairs within ε of the tip in both images.
            before = sum(v.total() for v in self.visited)
            for c, v, yi, n in zip(self.contours, self.visited, (y[:2], y[2:]), near):
                iv = c.interval_within(yi, eps, n.s)
                if iv is not None:
                    v.add(*iv)
            if sum(v.total() for v in self.visited) > before + 1e-9 or self.phase is Status.APPROACHING:
                self.stall.progressed(t)  # M(t) shrank: progress, whatever ‖e‖ does
            self.phase = Status.FOLLOWING
        if self.phase is Status.APPROACHING:
            sp = near  # eq. (4)
        else:
            sp = self._admissible(y)  # eq. (7)
            if sp is None:
                self.phase = Status.COMPLETED
                return self._command(t, y, np.zeros(3), self.phase, near)
        yd = np.concatenate([sp[0].point, sp[1].point])
        self.sd = np.array([sp[0].s, sp[1].s])
        e = encoded_error(y, yd)
        try:
            Jq = self.rig.jacobian(model_left_inverse(self.rig, y))
        except ModelError as exc:
            raise ControllerError(f"the model G_q cannot be inverted at y = {y.tolist()}: {exc}") from exc
        u = saturated_law(e, Jq, self.k, self.v_max, MAX_CONDITION)  # eq. (10), Q = (J_q' J_q)^-1
        self.stall.update(float(np.linalg.norm(e)), t, eps)
        status = Status.STUCK if self.stall.stalled(t, self.stuck_time_s) else self.phase
        return self._command(t, y, u, status, sp)

    # --- eq. (4), (7) ------------------------------------------------------------------
    def _feet(self, y: np.ndarray) -> tuple[NearestPoint, NearestPoint]:
        return self.contours[0].nearest(y[:2]), self.contours[1].nearest(y[2:])

    def _gaps(self, i: int) -> list[tuple[float, float]]:
        """M_i(t): the arc-length intervals of image i not yet falsified."""
        c, v = self.contours[i], self.visited[i]
        items = v.items
        if not items:
            return [(0.0, c.length)]
        out = []
        if c.closed:
            for (a0, b0), (a1, _) in zip(items, items[1:] + [[items[0][0] + c.length, 0.0]]):
                if a1 - b0 > EXHAUSTED_PX:
                    out.append((b0, a1))
        else:
            edges = [0.0] + [x for ab in items for x in ab] + [c.length]
            for lo, hi in zip(edges[0::2], edges[1::2]):
                if hi - lo > EXHAUSTED_PX:
                    out.append((lo, hi))
        return out

    def _admissible(self, y: np.ndarray) -> tuple[NearestPoint, NearestPoint] | None:
        """Each image's nearest admissible point on the side the traversal heads (image 2's
        side: image 1's times the whole-curve orientation); None when M(t) is exhausted. An
        image whose own M_i is exhausted holds its tip's foot (e_i across the curve only)."""
        gaps = [self._gaps(0), self._gaps(1)]
        if not gaps[0] and not gaps[1]:
            return None
        feet = self._feet(y)
        if self.heading is None:
            # At contact: the side whose nearest admissible point image 1 sees nearer.
            self.heading = 1 if self._ahead(0, feet[0], gaps[0], 1, y)[0] <= self._ahead(0, feet[0], gaps[0], -1, y)[0] else -1
        out = []
        for i in (0, 1):
            if not gaps[i]:
                out.append(feet[i])
                continue
            h = self.heading if i == 0 else self.heading * self.orientation
            d, p = self._ahead(i, feet[i], gaps[i], h, y)
            if p is None and not self.closed:
                # An open contour's end reached: the traversal turns back (both images).
                self.heading = -self.heading
                h = -h
                d, p = self._ahead(i, feet[i], gaps[i], h, y)
            out.append(p if p is not None else feet[i])
        return out[0], out[1]

    def _ahead(self, i: int, foot: NearestPoint, gaps: list[tuple[float, float]], h: int,
               y: np.ndarray) -> tuple[float, NearestPoint | None]:
        """The nearest point to the tip's image i in the first admissible gap from its foot in
        direction ``h`` (the frontier ahead), with its distance; (inf, None) if none lies
        that way."""
        c = self.contours[i]
        yi = y[2 * i : 2 * i + 2]
        s0, L = foot.s, c.length
        best = None
        for lo, hi in gaps:
            if c.closed:
                # distance along the heading from the foot to the gap's near end
                start = (lo - s0) % L if h > 0 else (s0 - hi) % L
                if lo <= s0 % L <= hi:
                    start = 0.0
            else:
                if h > 0 and hi <= s0 or h < 0 and lo >= s0:
                    continue
                start = max(lo - s0, 0.0) if h > 0 else max(s0 - hi, 0.0)
            if best is None or start < best[0]:
                best = (start, lo, hi)
        if best is None:
            return math.inf, None
        _, lo, hi = best
        span = min(hi - lo, 4.0 * self.epsilon_px)  # the gap's near end, where eq. (7)'s argmin lies
        p = c.nearest_in_range(yi, lo, lo + span) if h > 0 else c.nearest_in_range(yi, hi - span, hi)
        return p.distance, p

    # --- the command ------------------------------------------------------------------
    def _command(self, t: float, y: np.ndarray, u: np.ndarray, status: Status,
                 sp: tuple[NearestPoint, NearestPoint]) -> PaperStep:
        yd = np.concatenate([sp[0].point, sp[1].point])
        info = {"yd": yd, "e": encoded_error(y, yd), "sd": self.sd.copy(),
                "falsified": (self.visited[0].as_tuple(), self.visited[1].as_tuple()),
                "visited_fraction": tuple(v.total() / c.length for v, c in zip(self.visited, self.contours)),
                "confidence": math.nan, "gain_factor": 1.0}
        return PaperStep(t, np.asarray(u, float), status, info)


def build(model_rig: StereoRig, c: Mapping[str, Any], epsilon_px: float) -> ChangPaperController:
    """The registry's builder: the common keys only (k, v_max, ε, stuck_time_s)."""
    return ChangPaperController(model_rig, k=c["k"], v_max=c["v_max_mm_s"] * 1e-3, epsilon_px=epsilon_px,
                           stuck_time_s=c["stuck_time_s"])


def check(c: Mapping[str, Any]):
    for key in ("k", "v_max_mm_s", "epsilon_mm", "stuck_time_s"):
        if not c[key] > 0:
            yield key, f"must be > 0, got {c[key]}"


def _kind():
    return ControllerKind(name="chang_paper",
                          description="Chang's law as the paper wrote it (eq. 3-10): nearest points, the falsifier, "
                                      "the saturated law; no repairs",
                          build=build, scene_keys={}, check=check)


KIND = _kind()
