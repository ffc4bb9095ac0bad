"""Experiment variants of Chang's controller, kept out of the production class: the naive
set-point rule (to show that it deadlocks) and leads matched to the images' arc-length rates.

Each is a :class:`~stereo_servo.controllers.chang.follow.Follower` subclass plugged into a
:class:`~stereo_servo.controller.StereoServoController` subclass; neither is registered as a
``controller.kind``.
"""

from __future__ import annotations

import numpy as np

from .controller import StereoServoController
from ...status import Status
from .follow import Follower
from .law import model_left_inverse

__all__ = ["NaiveRuleController", "RateMatchedController"]


class NaiveFollower(Follower):
    """Each image independently takes its nearest point outside its own visited interval."""

    def select(self, y: np.ndarray) -> tuple[Status, np.ndarray | None]:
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
                yd[2 * i : 2 * i + 2] = c.point_at(self.state.sd[i])
                continue
            best = min(opts, key=lambda n: n.distance)
            yd[2 * i : 2 * i + 2] = best.point
            self.state.sd[i] = best.s
        if done == 2:
            return Status.COMPLETED, None
        return Status.FOLLOWING, yd


class RateFollower(Follower):
    """The two set-points lead their feet by amounts in the ratio of the images' arc-length
    rates ρ_i = |J_q,i T| along the direction T the tip has moved over the last
    ``rate_span_m`` [m] (G_q's estimates of the tip, a quadratic fit). Corresponding leads
    triangulate onto the contour: with perfect measurements (the kinematic plant) 12 mm halves
    the error of the 20°-miscalibrated circle; with measured images the noise in G_q's depth
    estimates makes it worse, hence not the default."""

    def __init__(self, *a, rate_span_m: float, **k) -> None:
        super().__init__(*a, **k)
        if not (np.isfinite(rate_span_m) and rate_span_m > 0):
            raise ValueError(f"rate_span_m must be a finite number > 0 [m], got {rate_span_m}")
        self.rate_span_m = float(rate_span_m)
        self.track: list[np.ndarray] = []

    def image_rates(self) -> tuple[float, float] | None:
        """(ρ_1, ρ_2): image arc length per metre along the contour at the tip, from the
        direction the tip is moving in, mapped through J_q; None until the tip has followed
        ``rate_span_m``.

        The direction is the derivative, at the latest sample, of a least-squares quadratic
        fit in time to G_q's estimates of the tip over the last ``rate_span_m`` of travel."""
        span = self.rate_span_m
        track = self.track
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

    def select(self, y: np.ndarray) -> tuple[Status, np.ndarray | None]:
        self.track.append(model_left_inverse(self.rig, y))
        if len(self.track) > 600:
            del self.track[:300]
        status, yd = super().select(y)
        if yd is None:
            return status, yd
        windows, dirs = self.state.windows, self.state.dirs
        rho = self.image_rates()
        if rho is not None and self.state.feet is not None:
            feet_s = [self.state.feet[i][1] for i in range(2)]
            front = [windows[i][0] if dirs[i] > 0 else windows[i][1] for i in range(2)]
            need = [max(dirs[i] * (front[i] - feet_s[i]), 0.0) for i in range(2)]
            L = max(need[0] / rho[0], need[1] / rho[1])
            for i, c in enumerate(self.contours):
                lo, hi = windows[i]
                s_i = min(max(feet_s[i] + dirs[i] * L * rho[i], lo), hi)
                yd[2 * i : 2 * i + 2] = c.point_at(s_i)
                self.state.sd[i] = float(s_i % c.length) if c.closed else float(s_i)
        return status, yd


class NaiveRuleController(StereoServoController):
    """Chang's controller with the naive set-point rule (it deadlocks: for comparison)."""

    def _make_follower(self, geom, falsifier, stall) -> Follower:
        return NaiveFollower(geom, self.config, falsifier, stall)


class RateMatchedController(StereoServoController):
    """Chang's controller with set-point leads in the ratio of the images' arc-length rates."""

    def __init__(self, model_rig, contour_images=None, config=None, *, rate_span_m: float = 0.012) -> None:
        self.rate_span_m = rate_span_m
        super().__init__(model_rig, contour_images, config)

    def _make_follower(self, geom, falsifier, stall) -> Follower:
        return RateFollower(geom, self.config, falsifier, stall, rate_span_m=self.rate_span_m)
