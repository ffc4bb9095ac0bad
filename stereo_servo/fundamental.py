"""The cameras' epipolar geometry learnt from the tip's own pixel pairs (issue 10).

The tip's two measured pixels always correspond, on the contour or off it, so every control
step adds one true correspondence (y_1, y_2). The pairing (:mod:`stereo_servo.pairing`) uses
them one by one, as G_q's local epipolar error δ, fitted over the last few tens of pixels of
travel and extrapolated ahead: to the pair past a tangency zone (30–200 px ahead) and to the
tangency pair itself. With the 20°-rotated model δ swings by ±1.6 px around a 70-mm circle and
changes fastest at the tangencies, which is where the extrapolation errs (0.2–0.5 px along
image 2 at the tangency pair, 0.5–1 mm in depth).

All of them together determine the true epipolar geometry: a fundamental matrix F̂ (7 degrees
of freedom) fitted to hundreds of correspondences spread over the approach and the contour
followed so far (the normalised 8-point algorithm, then a Levenberg–Marquardt minimisation of
the Sampson distances, started from the last fit). Where F̂
is good, the tangency pair is the pair of points where F̂'s epipolar lines touch the two contour
images, and the pair past a zone is F̂'s epipolar match there: neither needs δ's extrapolation.

F̂ is trusted only where it predicts: :class:`EpipolarLearner` refits F̂ without the samples
of the last ``validate_px`` of travel and checks it on them, the stretch of contour it had not
seen. Before the first tangency a contour's tip samples lie on the approach and a quarter of a
planar curve, near a critical configuration (a conic, and a line that meets it, lie on one
ruled quadric with the two camera centres): F̂ then fits its samples to the noise and errs by
tenths of a pixel on the stretch ahead (measured on the shipped 20° circle with 0.03 px of tip
noise, the 8-point algorithm alone: 0.27 px rms on the true contour pairs after a quarter turn,
0.002 px after half a turn), and the forward check refuses it. Where G_q's own epipolar geometry
predicts the stretch about as well (an exact or nearly exact model), F̂ is not used either, and
the pairing is the one without it.

numpy, and scipy's least-squares minimiser.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import StereoRig
from .pairing import EpipolarCoordinate
from .polyline import Polyline

__all__ = ["FundamentalFit", "fit_fundamental", "epipolar_distances", "rig_fundamental", "FundamentalCoordinate", "EpipolarLearner", "robust_scale"]


def _hartley(x: np.ndarray) -> np.ndarray:
    """The similarity that moves points x (n, 2) to their centroid and mean distance √2."""
    c = x.mean(axis=0)
    d = float(np.mean(np.hypot(*(x - c).T)))
    s = math.sqrt(2.0) / max(d, 1e-12)
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def _rank2(F: np.ndarray) -> np.ndarray:
    u, s, vt = np.linalg.svd(F)
    return (u * np.array([s[0], s[1], 0.0])) @ vt


def epipolar_distances(F: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Signed distances [px] of the points x2 (n, 2) from the epipolar lines F x̃1 of x1 (n, 2)."""
    X1 = np.c_[x1, np.ones(len(x1))]
    lines = X1 @ F.T
    return (np.sum(lines[:, :2] * x2, axis=1) + lines[:, 2]) / np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-300)


@dataclass(frozen=True)
class FundamentalFit:
    """A fitted fundamental matrix.

    Attributes:
        F: (3, 3), rank 2, ‖F‖ = 1, x̃2ᵀ F x̃1 = 0 for corresponding pixels.
        null_ratio: the second-smallest over the smallest singular value of the 8-point
            algorithm's (normalised) design matrix: near 1 where the points do not fix F (all
            on one plane with the camera centres off it, e.g. the tip's path along a straight
            line and its approach: 1.1–1.5 measured with 0.03 px of noise), 4–6 on the shipped
            20° circle after half a turn, tens to hundreds on a helix.
    """

    F: np.ndarray
    null_ratio: float


def fit_fundamental(x1: np.ndarray, x2: np.ndarray, *, start: np.ndarray | None = None) -> FundamentalFit | None:
    """The fundamental matrix of the correspondences x1, x2 (n, 2) [px] that minimises their
    Sampson distances (the first-order distances to the epipolar lines); None for fewer than 8
    or an exactly degenerate set.

    Hartley's normalised 8-point algorithm (the least-squares algebraic solution in
    normalised coordinates) starts a Levenberg–Marquardt minimisation of the Sampson distances
    (from ``start`` instead, e.g. the last fit, where given). The algebraic solution alone is
    not enough on an episode's samples, which lie near a critical configuration (a planar curve
    and the approach reaching it): on a rendered 20° ellipse it fitted them to 0.20 px where
    the true geometry fits them to 0.047 px; the minimisation reaches 0.043 px from it, from
    G_q's or from the true matrix alike."""
    from scipy.optimize import least_squares  # (the optional-dependency pattern: imported when used)

    x1 = np.asarray(x1, float)
    x2 = np.asarray(x2, float)
    if len(x1) < 8 or len(x1) != len(x2):
        return None
    T1, T2 = _hartley(x1), _hartley(x2)
    p = np.c_[x1, np.ones(len(x1))] @ T1.T
    q = np.c_[x2, np.ones(len(x2))] @ T2.T
    A = (q[:, :, None] * p[:, None, :]).reshape(len(p), 9)  # row i: vec(q_i p_iᵀ)
    _, sv, vt = np.linalg.svd(A, full_matrices=False)
    if sv[-2] <= 1e-12 * sv[0]:  # a two-dimensional null space: the points do not fix F
        return None
    ratio = float(sv[-2] / max(sv[-1], 1e-300))
    if start is None:
        g0 = _rank2(vt[-1].reshape(3, 3)).ravel()
    else:
        G = np.linalg.inv(T2).T @ np.asarray(start, float) @ np.linalg.inv(T1)
        g0 = G.ravel()
    g0 = g0 / np.linalg.norm(g0)
    sol = least_squares(_sampson, g0, jac=_sampson_jacobian, args=(p, q), method="lm", xtol=1e-12, ftol=1e-12,
                        max_nfev=200)
    if not np.all(np.isfinite(sol.x)):
        return None
    F = T2.T @ _rank2(sol.x.reshape(3, 3)) @ T1
    return FundamentalFit(F / np.linalg.norm(F), ratio)


#: Weight of the rank-2 and unit-norm constraints in the Sampson minimisation.
_PENALTY = 1e3


def _sampson(g: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The Sampson distances of the homogeneous pairs p, q (n, 3) under G = g (9,) reshaped,
    then the rank-2 and unit-norm constraints' penalties (n + 2,)."""
    G = g.reshape(3, 3)
    l2, l1 = p @ G.T, q @ G
    S = l2[:, 0] ** 2 + l2[:, 1] ** 2 + l1[:, 0] ** 2 + l1[:, 1] ** 2
    return np.r_[np.sum(q * l2, axis=1) / np.sqrt(S), _PENALTY * np.linalg.det(G), _PENALTY * (g @ g - 1.0)]


def _sampson_jacobian(g: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """d :func:`_sampson` / dg, (n + 2, 9)."""
    G = g.reshape(3, 3)
    l2, l1 = p @ G.T, q @ G
    a, b, c, d = l2[:, 0], l2[:, 1], l1[:, 0], l1[:, 1]
    S = a * a + b * b + c * c + d * d
    e = np.sum(q * l2, axis=1)
    de = np.repeat(q, 3, axis=1) * np.tile(p, 3)  # d e / d G_jk = q_j p_k, at column 3j + k
    dS = np.zeros_like(de)
    dS[:, 0:3] += 2.0 * a[:, None] * p
    dS[:, 3:6] += 2.0 * b[:, None] * p
    dS[:, 0::3] += 2.0 * c[:, None] * q
    dS[:, 1::3] += 2.0 * d[:, None] * q
    rs = np.sqrt(S)
    J = de / rs[:, None] - (e / (2.0 * S * rs))[:, None] * dS
    return np.vstack([J, _PENALTY * _cofactor(G).ravel(), _PENALTY * 2.0 * g])


def _cofactor(G: np.ndarray) -> np.ndarray:
    """The cofactor matrix of G (3, 3): the gradient of det(G) (also where G is singular)."""
    return np.array([[G[1, 1] * G[2, 2] - G[1, 2] * G[2, 1], G[1, 2] * G[2, 0] - G[1, 0] * G[2, 2], G[1, 0] * G[2, 1] - G[1, 1] * G[2, 0]],
                     [G[0, 2] * G[2, 1] - G[0, 1] * G[2, 2], G[0, 0] * G[2, 2] - G[0, 2] * G[2, 0], G[0, 1] * G[2, 0] - G[0, 0] * G[2, 1]],
                     [G[0, 1] * G[1, 2] - G[0, 2] * G[1, 1], G[0, 2] * G[1, 0] - G[0, 0] * G[1, 2], G[0, 0] * G[1, 1] - G[0, 1] * G[1, 0]]])


def robust_scale(x: np.ndarray) -> float:
    """1.4826 × the median |x|: the standard deviation of zero-mean normal errors, unmoved by a
    minority of large ones (and by none a bias would hide: not centred)."""
    return 1.4826 * float(np.median(np.abs(x))) if len(x) else math.inf


def rig_fundamental(rig: StereoRig) -> np.ndarray:
    """The fundamental matrix of a (model) rig, ‖F‖ = 1: x̃2ᵀ F x̃1 = 0 for rig.project."""
    c1, c2 = rig.cameras

    def projection(cam) -> np.ndarray:
        R = cam.rotation.T  # world → camera (cam.rotation's columns: the camera axes in the world)
        return cam.K @ np.c_[R, -R @ cam.position]

    P1, P2 = projection(c1), projection(c2)
    e2 = P2 @ np.r_[c1.position, 1.0]
    ex = np.array([[0.0, -e2[2], e2[1]], [e2[2], 0.0, -e2[0]], [-e2[1], e2[0], 0.0]])
    F = ex @ P2 @ np.linalg.pinv(P1)
    return F / np.linalg.norm(F)


class FundamentalCoordinate(EpipolarCoordinate):
    """An epipolar coordinate θ̂ along both image contours from a fundamental matrix F: the
    same for the two images of one 3-D point (for the geometry F describes), so its tables
    (θ̂, slope, conditioning, roots) answer what G_q's do, without G_q's epipolar error.

    θ̂ of a pixel x1 of camera 1 is where its epipolar line (through x1 and the epipole e1)
    crosses a reference line of image 1 [px along it]: the line through the image's centre
    perpendicular to the direction of e1 (so the epipolar lines cross it steeply, for any
    baseline). θ̂ of a pixel x2 of camera 2 is the same for its epipolar line in image 1, F̂ᵀx̃2.
    """

    def __init__(self, F: np.ndarray, contours: tuple[Polyline, Polyline], centre_px: np.ndarray, *,
                 grid_px: float = 1.0, slope_span_px: float = 3.0) -> None:
        self.F = np.asarray(F, float)
        self.contours = contours
        e1 = np.linalg.svd(self.F)[2][-1]  # F e1 = 0: camera 2's centre seen by camera 1
        c = np.asarray(centre_px, float)
        d = e1[:2] / e1[2] - c if abs(e1[2]) > 1e-12 * np.linalg.norm(e1[:2]) else e1[:2] * np.sign(e1[2] or 1.0)
        d = d / max(np.linalg.norm(d), 1e-300)
        n = np.array([-d[1], d[0]])  # along the reference line
        self._c = np.array([c[0], c[1], 1.0])
        self._n = np.array([n[0], n[1], 0.0])
        self._e1 = e1
        self.h = float(grid_px)
        self._tables = [self._table(i, slope_span_px) for i in range(2)]

    def _line_coordinate(self, lines: np.ndarray) -> np.ndarray:
        """Where lines (n, 3) of image 1 cross the reference line [px from the centre]."""
        den = lines @ self._n
        return -(lines @ self._c) / np.where(np.abs(den) > 1e-300, den, 1e-300)

    def theta_pixels(self, i: int, pixels: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(np.asarray(pixels, float))
        X = np.c_[p, np.ones(len(p))]
        lines = np.cross(self._e1, X) if i == 0 else X @ self.F  # image 1's epipolar line of each pixel
        return self._line_coordinate(lines)

    def theta_pixel(self, i: int, pixel: np.ndarray) -> float:
        return float(self.theta_pixels(i, np.asarray(pixel, float).reshape(1, 2))[0])


class EpipolarLearner:
    """F̂ from the tip's pixel pairs, and the :class:`FundamentalCoordinate` on the contours
    while F̂ predicts the contour ahead better than G_q does (see the module docstring).

    Args:
        model_rig: G_q (its fundamental matrix is the comparison, its camera 1's principal
            point the coordinate's centre).
        contours: the two image contours [px].
        refit_every: refit F̂ after this many new samples (steps).
        min_samples: the fewest samples behind the validation stretch.
        validate_px: the stretch of the tip's newest travel in image 1 held out of the check
            fit [px].
        max_samples: the most samples kept (the newest).
        fit_ratio: F̂ is trusted when its error on the held-out stretch is at most this times
            its own fit's residual (plus ``noise_floor_px``): it extrapolates as well as it fits.
        max_fit_px: ... and its own fit's residual is at most this [px] (the tip's
            measurement noise is a few hundredths: samples that no one geometry holds better
            than this are biased, or the fit did not converge).
        gq_ratio: ... and G_q's error there is more than this times F̂'s and more than
            ``min_gq_px`` (G_q measurably wrong: with ideal measurements and an exact model both
            are ~1e-10 px, and nothing is to be gained).
        min_gq_px: see ``gq_ratio`` [px].
        noise_floor_px: see ``fit_ratio`` [px].
        confirm: F̂ is adopted after this many consecutive passed checks (one may pass by
            chance while the samples are still nearly degenerate); one failed check drops it.
        min_null_ratio: F̂ is not used where its fit's :attr:`FundamentalFit.null_ratio` is
            below this (the samples nearly degenerate: the held-out stretch lies in the same
            degenerate set and cannot tell).
    """

    def __init__(self, model_rig: StereoRig, contours: tuple[Polyline, Polyline], *, refit_every: int = 15,
                 min_samples: int = 60, validate_px: float = 60.0, max_samples: int = 3000,
                 fit_ratio: float = 1.5, gq_ratio: float = 3.0, noise_floor_px: float = 0.01,
                 confirm: int = 2, min_null_ratio: float = 2.0, max_fit_px: float = 0.1,
                 min_gq_px: float = 0.05) -> None:
        self.contours = contours
        self.Fq = rig_fundamental(model_rig)
        cam = model_rig.cameras[0]
        self._centre = np.array([cam.cx, cam.cy])
        self.refit_every = int(refit_every)
        self.min_samples = int(min_samples)
        self.validate_px = float(validate_px)
        self.max_samples = int(max_samples)
        self.fit_ratio = float(fit_ratio)
        self.gq_ratio = float(gq_ratio)
        self.noise_floor_px = float(noise_floor_px)
        self.confirm = int(confirm)
        self.min_null_ratio = float(min_null_ratio)
        self.max_fit_px = float(max_fit_px)
        self.min_gq_px = float(min_gq_px)
        self._passes = 0  # consecutive passed checks
        self._y = np.empty((2 * self.max_samples, 4))
        self._n = 0
        self._since = 0
        self.coordinate: FundamentalCoordinate | None = None
        self.F: np.ndarray | None = None
        self.check: dict[str, float] | None = None  # the last check's figures [px]
        self.refits = 0
        self.adopted = 0  # refits whose F̂ passed the check
        self.unfitted = 0  # refits that skipped the fits: G_q already predicted the held-out stretch
        self._starts: dict[str, np.ndarray] = {}  # the last fits, where the next ones start
        import scipy.optimize  # noqa: F401  (the fits' minimiser, loaded before the first step: 0.8 s)

    def add(self, y: np.ndarray) -> None:
        """One step's measured tip pixels y = [u1, v1, u2, v2] (a correspondence)."""
        y = np.asarray(y, float)
        if not np.all(np.isfinite(y)):
            return
        if self._n == len(self._y):
            self._y[: self.max_samples] = self._y[self._n - self.max_samples : self._n].copy()
            self._n = self.max_samples
        self._y[self._n] = y
        self._n += 1
        self._since += 1
        if self._since >= self.refit_every:
            self._since = 0
            self._refit()

    def _refit(self) -> None:
        Y = self._y[max(self._n - self.max_samples, 0) : self._n]
        self.refits += 1
        self.F, self.coordinate = None, None
        passed = self._check(Y)
        self._passes = self._passes + 1 if passed is not None else 0
        if passed is not None and self._passes >= self.confirm:
            self.F = passed
            self.coordinate = FundamentalCoordinate(passed, self.contours, self._centre)
            self.adopted += 1

    def _check(self, Y: np.ndarray) -> np.ndarray | None:
        """F̂ fitted to all samples Y (n, 4) if it passes this refit's checks, else None."""
        travel = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(Y[:, :2], axis=0).T))])
        held = travel > travel[-1] - self.validate_px
        if np.count_nonzero(~held) < self.min_samples or travel[-1] < self.validate_px:
            return None
        gq = robust_scale(epipolar_distances(self.Fq, Y[held, :2], Y[held, 2:]))
        if not gq > self.min_gq_px:
            # G_q already predicts the newest stretch: no F̂ can pass (it must beat G_q there by
            # gq_ratio and min_gq_px), so its two fits would be wasted. With an exact model that
            # is nearly every refit: 25 ms of LM over all the samples every 15 steps on a 28-s
            # rendered circle, a mean of 1.7 ms a step.
            self.check = {"forward_px": None, "fit_px": None, "gq_px": gq, "null_ratio": None}
            self.unfitted += 1
            return None
        old = fit_fundamental(Y[~held, :2], Y[~held, 2:], start=self._starts.get("old"))
        full = fit_fundamental(Y[:, :2], Y[:, 2:], start=self._starts.get("full"))
        if old is None or full is None:
            return None
        self._starts = {"old": old.F, "full": full.F}
        fwd = robust_scale(epipolar_distances(old.F, Y[held, :2], Y[held, 2:]))
        fit = robust_scale(epipolar_distances(full.F, Y[:, :2], Y[:, 2:]))
        self.check = {"forward_px": fwd, "fit_px": fit, "gq_px": gq, "null_ratio": full.null_ratio}
        good = (fit <= self.max_fit_px and fwd <= self.fit_ratio * fit + self.noise_floor_px
                and gq > max(self.gq_ratio * fwd, self.min_gq_px)
                and min(old.null_ratio, full.null_ratio) >= self.min_null_ratio)
        return full.F if good else None
