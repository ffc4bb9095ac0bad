"""``controller.kind = "chang_adaptive"``: Chang's law with the image Jacobian estimated online.

Chang's controller (:class:`~stereo_servo.controllers.chang.controller.StereoServoController`: encoded error,
falsifier, epipolar pairing, eq. 10's saturated law) with the law's Jacobian learnt from how
the tip's images actually move under the commands sent: Δy ≈ Ĵ Σ u dt.

The estimate is a 3×3 correction A on the right of G_q's own Jacobian,

    Ĵ(y) = J_q(G_q⁻¹(y)) · A,

and A, not Ĵ, is what is adapted. Why this structure: let ψ = G_q⁻¹ ∘ G be the model's
triangulation error (true tip → where G_q puts it). Wherever the measured pixels are consistent
with G_q's epipolar geometry, G = G_q ∘ ψ, so the true Jacobian is exactly

    J(r) = J_q(ψ(r)) · Dψ(r):

A is the Jacobian of the model's triangulation error. J_q(r̂) carries the part that changes
fast as the tip moves (the 1/depth scaling, the projective structure at the tip) and is
re-evaluated every step; Dψ varies only on the scale of the workspace (it is constant when
G_q is off by a similarity of the truth, e.g. both cameras shifted by the same offset), so a
correction learnt at one place stays valid as the tip moves on. A full 4×3 estimate of Ĵ
would have to re-learn the depth dependence as the tip moves. What A cannot represent is
the part of J outside the range of J_q (the epipolar inconsistency of rotated cameras):
on the shipped rigs that floor is 0 for focal-length and position errors, 2-4 % of ‖J‖
at 30° rotation errors, 4-7 % at 40°.

Estimators (``estimator``): ``"broyden"``, the rank-one secant update of A with gain β, or
``"rls"``, recursive least squares on vec(A) with forgetting (the covariance bounded so it does
not wind up in directions the motion leaves unexcited). Either way the update uses the
secant over a window of steps: the tip's measured pixel motion Δy since the window began
against the commanded displacement v = Σ u_k dt, with J_q averaged over the window's ends.

Guards (every one a scene key):

- small motion (``min_motion_px``): a window closes only once the tip moved that far in the
  images (measured, and predicted by G_q); a stalled robot or a zero command says nothing
  about the cameras and never updates. A window that stays short too long, a time gap (the
  tip was not seen, the plant held) or time going backwards restarts it. The threshold also
  bounds the closed-loop bias of the estimate: the command sent at a window's start reacts
  to that sample's noise, which Δy contains too, and the bias falls with the square of the
  window's motion (kinematic plant, circle, exact G_q, 0.1 px noise: Ĵ drifts 37 % off the
  true J with the default 0.5 px windows, 5 % with 1 px). The default is 0.5 px all the same:
  it followed better where it mattered (the rendered circle with a 40° rotation error: p95
  0.92 mm, 97 % covered; with 1 px windows 1.44 mm and 88 %, a false completion), and the law
  tolerates a Jacobian off by that much; raise it for a noisier sensor.
- bound (``max_update``): each update's ‖ΔA‖_F is scaled down to at most this.
- outliers (``outlier_factor``): an innovation ρ = Δy − Ĵ v larger than this many times its
  running scale (an EMA of accepted innovations, at least 5 % of the motion) is rejected; the
  window is kept so the next step's secant still spans the jump, and the scale widens a
  little at each rejection so a real change of regime is eventually accepted.
- conditioning (``max_correction``): A's singular values are clamped to [1/c, c] and to at
  least 1/c of the largest, so Ĵ stays within that factor of G_q's in every direction, A's
  condition number is at most c and ĴᵀWĴ stays invertible; an update that
  would flip the sign of det A (a reflection: the command would push the tip away) is
  rejected; anything non-finite is rejected, so the command is never NaN.

A deliberately bad initial guess (for tests): A₀ = ``initial_scale`` · R_z(``initial_rotation_deg``),
R_z a rotation about the world's vertical axis; the defaults (1, 0) start from G_q's J_q.

What is *not* adapted: the set-point pairing (the epipolar coordinate of
:mod:`stereo_servo.pairing`, the whole-curve orientation, the degeneracy and ghost checks)
still uses G_q; only the law's Jacobian is learnt.

Each step's ``info`` adds ``jacobian`` (Ĵ, 4×3 px/m), ``correction`` (A), ``jacobian_update_norm``
(‖ΔA‖_F of this step's update, 0 if none), ``updates`` and ``rejected`` (counts this episode).
The controller never sees the true rig; the error of Ĵ against it is for tests and scripts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Iterable, Literal, Mapping

import numpy as np

from . import chang
from .chang.controller import ControlStep, StereoServoController
from .registry import ControllerKind

__all__ = [
    "KIND",
    "SCENE_KEYS",
    "ADAPTIVE_KEYS",
    "AdaptiveConfig",
    "AdaptiveStep",
    "AdaptiveChangController",
    "check",
    "adaptive_config_from_settings",
    "build",
]

#: The adaptive part's own ``[controller]`` keys (on top of Chang's).
ADAPTIVE_KEYS: dict[str, tuple[str, Any, str]] = {
    "estimator": ("str", "rls", "how the correction A of Ĵ = J_q·A is learnt: `broyden` (rank-one secant updates) or `rls` (recursive least squares with forgetting)"),
    "update_gain": ("float", 0.5, "Broyden's gain β ∈ [0, 1] of each secant update (0: no adaptation, Chang's law exactly; `rls` ignores it unless 0)"),
    "forgetting": ("float", 0.98, "`rls`: forgetting factor λ ∈ (0, 1] per update"),
    "min_motion_px": ("float", 0.5, "an update waits until the tip has moved this far in the images since the last one, measured and as G_q predicts [px]"),
    "max_update": ("float", 0.25, "largest change ‖ΔA‖_F of one update (A is dimensionless: I is G_q's own Jacobian)"),
    "max_correction": ("float", 100.0, "A's singular values are clamped to [1/c, c] and to ≥ 1/c of the largest: Ĵ stays within this factor of G_q's Jacobian in every direction, cond(A) ≤ c"),
    "outlier_factor": ("float", 6.0, "an innovation larger than this many times its running scale is an outlier, rejected"),
    "initial_scale": ("float", 1.0, "initial guess A₀ = s·R_z(θ): the scale s (1 with θ = 0: G_q's own J_q; anything else: a deliberately bad start)"),
    "initial_rotation_deg": ("float", 0.0, "initial guess A₀ = s·R_z(θ): the rotation θ about the world's vertical axis [deg]"),
}

#: Every own key of this kind: Chang's and the adaptive ones.
SCENE_KEYS: dict[str, tuple[str, Any, str]] = {**chang.SCENE_KEYS, **ADAPTIVE_KEYS}

#: A secant window that has not reached ``min_motion_px`` after this many steps is restarted
#: (its reference is stale: the tip has been near-still, J_q at its start no longer applies).
_MAX_WINDOW_STEPS = 150
#: A step longer than this many times the nominal period is a gap (the plant held): restart.
_GAP_FACTOR = 1.5
#: EMA weight of the innovation scale, its floor as a fraction of the motion, its widening
#: after a rejection.
_SCALE_ALPHA = 0.2
_SCALE_FLOOR = 0.05
_SCALE_WIDEN = 1.5
#: RLS: prior variance of each entry of A, and the bound on the covariance's eigenvalues.
_RLS_P0 = 1.0
_RLS_PMAX = 10.0


@dataclass(frozen=True)
class AdaptiveConfig:
    """The adaptive part's parameters (see :data:`ADAPTIVE_KEYS`)."""

    estimator: Literal["broyden", "rls"] = "rls"
    update_gain: float = 0.5
    forgetting: float = 0.98
    min_motion_px: float = 0.5
    max_update: float = 0.25
    max_correction: float = 100.0
    outlier_factor: float = 6.0
    initial_scale: float = 1.0
    initial_rotation_deg: float = 0.0

    def __post_init__(self) -> None:
        from ..errors import ControllerError

        for key, msg in _check_adaptive(self.__dict__):
            raise ControllerError(f"controller parameter '{key}' = {getattr(self, key)!r} is invalid: {msg}")

    def initial_correction(self) -> np.ndarray:
        """A₀ = s · R_z(θ)."""
        a = math.radians(self.initial_rotation_deg)
        c, s = math.cos(a), math.sin(a)
        return self.initial_scale * np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_adaptive(c: Mapping[str, Any]) -> Iterable[tuple[str, str]]:
    if c["estimator"] not in ("broyden", "rls"):
        yield "estimator", f"must be 'broyden' or 'rls', got {c['estimator']!r}"
    if not (_finite(c["update_gain"]) and 0 <= c["update_gain"] <= 1):
        yield "update_gain", f"must be in [0, 1], got {c['update_gain']}"
    if not (_finite(c["forgetting"]) and 0 < c["forgetting"] <= 1):
        yield "forgetting", f"must be in (0, 1], got {c['forgetting']}"
    for key in ("min_motion_px", "max_update", "outlier_factor"):
        if not (_finite(c[key]) and c[key] > 0):
            yield key, f"must be a finite number > 0, got {c[key]}"
    if not (_finite(c["max_correction"]) and c["max_correction"] >= 1):
        yield "max_correction", f"must be a finite number ≥ 1, got {c['max_correction']}"
    if not (_finite(c["initial_scale"]) and c["initial_scale"] > 0):
        yield "initial_scale", f"must be a finite number > 0, got {c['initial_scale']}"
    elif _finite(c.get("max_correction", 1.0)) and not (
            1 / c["max_correction"] <= c["initial_scale"] <= c["max_correction"]):
        yield "initial_scale", f"must be within [1/max_correction, max_correction], got {c['initial_scale']}"
    if not (_finite(c["initial_rotation_deg"]) and abs(c["initial_rotation_deg"]) < 90):
        yield "initial_rotation_deg", f"must be in (-90, 90) degrees, got {c['initial_rotation_deg']}"


def check(c: Mapping[str, Any]) -> Iterable[tuple[str, str]]:
    """The (key, message) of each value this kind rejects: Chang's checks, then its own."""
    yield from chang.check(c)
    yield from _check_adaptive(c)


def adaptive_config_from_settings(c: Mapping[str, Any]) -> AdaptiveConfig:
    """The :class:`AdaptiveConfig` of a scene's ``[controller]`` table."""
    return AdaptiveConfig(**{k: c[k] for k in ADAPTIVE_KEYS})


class _AdaptiveMixin:
    """The adaptive part, on top of :class:`~stereo_servo.controllers.chang.controller.StereoServoController`
    (see :data:`AdaptiveChangController`)."""

    def __init__(self, model_rig, contour_images=None, config=None, adaptive: AdaptiveConfig | None = None) -> None:
        from ..errors import ControllerError

        self.adaptive = adaptive if adaptive is not None else AdaptiveConfig()
        if not isinstance(self.adaptive, AdaptiveConfig):
            raise ControllerError(f"adaptive must be an AdaptiveConfig, got {type(self.adaptive).__name__}")
        self._reset_estimate()
        super().__init__(model_rig, contour_images, config)  # type: ignore[call-arg]

    # --- state ----------------------------------------------------------------------------
    def _reset_estimate(self) -> None:
        self.A = self.adaptive.initial_correction()
        self.updates = 0
        self.rejected = 0
        self._P = _RLS_P0 * np.eye(9)
        self._scale: float | None = None  # running innovation scale [px]
        self._win: tuple[np.ndarray, np.ndarray] | None = None  # (y, J_q) at the window's start
        self._v = np.zeros(3)  # commanded displacement since then [m]
        self._win_steps = 0
        self._prev: tuple[float, np.ndarray] | None = None  # (t, u) of the last step
        self._dt_nominal: float | None = None
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (y, r̂, J_q)
        self._last_update_norm = 0.0

    def reset(self) -> None:
        """Forget the episode, the learnt correction included (A = A₀)."""
        super().reset()
        self._reset_estimate()

    @property
    def jacobian(self) -> np.ndarray | None:
        """Ĵ at the last step's pixels (None before the first step)."""
        return None if self._cache is None else self._cache[2] @ self.A

    # --- the law's Jacobian -----------------------------------------------------------------
    def _model_terms(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(G_q⁻¹(y), J_q there): Chang's, cached for this step's y."""
        if self._cache is not None and np.array_equal(self._cache[0], y):
            return self._cache[1], self._cache[2]
        r, Jq = super()._model_jacobian(y)
        self._cache = (np.array(y, dtype=float), r, Jq)
        return r, Jq

    def _model_jacobian(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, Jq = self._model_terms(y)
        return r, Jq @ self.A

    # --- the step ---------------------------------------------------------------------------
    def step(self, y: np.ndarray, t: float, arm_tip: np.ndarray | None = None):
        yv = np.asarray(y, dtype=float)
        self._last_update_norm = 0.0
        ok = (self.contours is not None and yv.shape == (4,) and bool(np.all(np.isfinite(yv)))
              and isinstance(t, (int, float, np.floating)) and math.isfinite(float(t)))
        if ok:
            self._observe(yv, float(t))
        st = super().step(y, t, arm_tip)  # raises on bad input, like Chang's
        self._prev = (float(t), np.array(st.u, dtype=float))
        r, Jq = self._model_terms(yv)
        base = {f.name: getattr(st, f.name) for f in fields(st)}
        return AdaptiveStep(**base, jacobian=Jq @ self.A, correction=self.A.copy(),
                            jacobian_update_norm=self._last_update_norm, updates=self.updates,
                            rejected=self.rejected)

    def _restart_window(self, y: np.ndarray, Jq: np.ndarray) -> None:
        self._win = (y.copy(), Jq)
        self._v = np.zeros(3)
        self._win_steps = 0

    def _observe(self, y: np.ndarray, t: float) -> None:
        """Integrate the last command into the window; update A when the window is long enough."""
        from ..errors import ControllerError

        try:
            _, Jq = self._model_terms(y)
        except ControllerError:
            self._win = None  # Chang's step raises the same error next
            return
        prev = self._prev
        if self._win is None or prev is None:
            self._restart_window(y, Jq)
            return
        dt = t - prev[0]
        if not dt > 0:
            self._restart_window(y, Jq)
            return
        if self._dt_nominal is None or dt < self._dt_nominal:
            self._dt_nominal = dt
        if dt > _GAP_FACTOR * self._dt_nominal:  # a gap: the plant may have held
            self._restart_window(y, Jq)
            return
        self._v = self._v + prev[1] * dt
        self._win_steps += 1
        if self.adaptive.update_gain == 0:
            return
        y0, J0 = self._win
        dy = y - y0
        Jm = 0.5 * (J0 + Jq)
        m = self.adaptive.min_motion_px
        if float(np.linalg.norm(dy)) < m or float(np.linalg.norm(Jm @ self._v)) < m:
            if self._win_steps >= _MAX_WINDOW_STEPS:
                self._restart_window(y, Jq)
            return
        if self._update(dy, self._v, Jm):
            self._restart_window(y, Jq)
        elif self._win_steps >= _MAX_WINDOW_STEPS:
            self._restart_window(y, Jq)

    def _update(self, dy: np.ndarray, v: np.ndarray, Jm: np.ndarray) -> bool:
        """One secant update of A from Δy ≈ J_m A v; False if rejected."""
        cfg = self.adaptive
        rho = dy - Jm @ (self.A @ v)
        n_rho, n_dy = float(np.linalg.norm(rho)), float(np.linalg.norm(dy))
        if not math.isfinite(n_rho):
            self.rejected += 1
            return False
        # The first innovation: a scale no innovation can exceed (|ρ| ≤ |Δy| + |Ĵv|).
        scale = self._scale if self._scale is not None else n_dy + float(np.linalg.norm(Jm @ (self.A @ v)))
        if n_rho > cfg.outlier_factor * max(scale, _SCALE_FLOOR * n_dy):
            self.rejected += 1
            self._scale = _SCALE_WIDEN * scale
            return False
        if cfg.estimator == "broyden":
            w, *_ = np.linalg.lstsq(Jm, rho, rcond=None)  # the innovation in model space [m]
            dA = cfg.update_gain * np.outer(w, v) / float(v @ v)
            P = None
        else:
            # vec(A) column-major: J_m A v = (vᵀ ⊗ J_m) vec(A). Normalised by the motion so
            # that the prior variance is in A's own (dimensionless) units.
            s = float(np.linalg.norm(Jm @ v))
            Phi = np.kron(v[None, :], Jm) / s
            lam = cfg.forgetting
            S = lam * np.eye(4) + Phi @ self._P @ Phi.T
            K = np.linalg.solve(S, Phi @ self._P).T  # 9×4
            dA = (K @ (rho / s)).reshape(3, 3, order="F")
            P = (self._P - K @ Phi @ self._P) / lam
            P = 0.5 * (P + P.T)
            ev, U = np.linalg.eigh(P)
            P = (U * np.clip(ev, 1e-9, _RLS_PMAX)) @ U.T  # no wind-up, no loss of definiteness
        nd = float(np.linalg.norm(dA))
        if not math.isfinite(nd):
            self.rejected += 1
            return False
        if nd > cfg.max_update:
            dA *= cfg.max_update / nd
            nd = cfg.max_update
        A = self.A + dA
        U_, S_, Vt = np.linalg.svd(A)
        c = cfg.max_correction
        S_ = np.clip(S_, 1.0 / c, c)
        A = (U_ * np.maximum(S_, S_.max() / c)) @ Vt  # and cond(A) ≤ c
        if not (np.all(np.isfinite(A)) and np.linalg.det(A) > 0):
            self.rejected += 1
            return False
        self.A = A
        if P is not None:
            self._P = P
        self._scale = n_rho if self._scale is None else (1 - _SCALE_ALPHA) * self._scale + _SCALE_ALPHA * n_rho
        self.updates += 1
        self._last_update_norm = nd
        return True


@dataclass(frozen=True)
class AdaptiveStep(ControlStep):
    """Chang's :class:`~stereo_servo.controllers.chang.controller.ControlStep` and the estimate's state.

    Attributes (besides Chang's):
        jacobian: Ĵ = J_q·A the law inverted at this step [px/m], (4, 3).
        correction: A, (3, 3).
        jacobian_update_norm: ‖ΔA‖_F of this step's update (0: none).
        updates: accepted updates this episode; rejected: rejected ones (outliers,
            reflections, non-finite).
    """

    jacobian: np.ndarray = field(default_factory=lambda: np.full((4, 3), np.nan))
    correction: np.ndarray = field(default_factory=lambda: np.eye(3))
    jacobian_update_norm: float = 0.0
    updates: int = 0
    rejected: int = 0

    @property
    def info(self) -> dict[str, object]:
        out = dict(ControlStep.info.fget(self))  # type: ignore[attr-defined]
        out.update(jacobian=self.jacobian, correction=self.correction,
                   jacobian_update_norm=self.jacobian_update_norm, updates=self.updates,
                   rejected=self.rejected)
        return out


class AdaptiveChangController(_AdaptiveMixin, StereoServoController):
    """Chang's controller whose law uses Ĵ = J_q(G_q⁻¹(y)) · A, A learnt online.

    Args:
        model_rig: G_q. contour_images: as Chang's. config: Chang's
            :class:`~stereo_servo.controllers.chang.config.ControllerConfig`. adaptive: :class:`AdaptiveConfig`.
    """

def build(model_rig, c: Mapping[str, Any], epsilon_px: float):
    names = tuple(cam.name for cam in model_rig.cameras)  # controller.target_camera → index
    return AdaptiveChangController(model_rig, config=chang.config_from_settings(c, epsilon_px, names),
                                   adaptive=adaptive_config_from_settings(c))


KIND = ControllerKind(
    name="chang_adaptive",
    description="Chang's controller with the law's Jacobian learnt online: Ĵ = J_q·A, A from the tip's observed image motion (Broyden or RLS)",
    build=build,
    scene_keys=SCENE_KEYS,
    check=check,
    layers=chang.LAYER_KEYS,
    renamed=chang.RENAMED,
)
