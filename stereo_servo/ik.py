"""Inverse kinematics of the tool tip on an arm's Pinocchio model (any number of joints).

Two solvers share this module:

* :class:`DifferentialIK` maps the controller's Cartesian tip velocity ``u`` [m/s] to joint
  velocities ``dq`` [rad/s] once per control step. It solves a small dense QP in the shape of
  mink and pink (task terms ``JᵀWJ``, Levenberg–Marquardt damping, limits as bounds)::

      min_dq  ‖J_v dq − u‖²                               primary: tip position velocity
            + w_o ‖S (J_ω dq − k_o e_R)‖²                 keep the tool orientation
            + w_q ‖dq − k_q (q_ref − q)‖²                 comfortable posture (redundancy)
            + Σ_i λ(σ_i) (v_iᵀ dq)²                       singularity-robust (LM) damping
      s.t.  lb ≤ dq ≤ ub,
            lb = max(−v_max, g (q_min − q)/dt),  ub = min(v_max, g (q_max − q)/dt)

  ``e_R`` is the rotation vector from the current to the reference tool orientation (``S = I``
  for the full rotation, or a 2-row projection orthogonal to the tool axis when only the tool's
  +z axis is kept). ``σ_i, v_i`` are the singular values and right singular vectors of the
  kinematic task Jacobian ``[J_v; L S J_ω]``; ``λ(σ) = singular_damping · (1 − σ/ε)²`` for
  ``σ < ε = singular_threshold`` and 0 above (a C¹ variant of Nakamura/Chiaverini variable
  damping), so only near-singular joint-space directions are damped; a tiny constant
  ``damping`` and the posture term keep the Hessian positive definite everywhere. On a
  redundant arm (7 joints: one more than the 6 task rows of "full") the task leaves a
  joint-space null space with no singular value at all; the posture term alone settles it
  (there it is the only cost, so the self-motion runs at the full ``k_q`` towards ``q_ref``
  whatever ``w_q``), and the Hessian stays positive definite through ``w_q + damping``.

  With ``0 < g ≤ 1`` the next configuration ``q + dq·dt`` never leaves ``[q_min, q_max]`` and
  ``|dq| ≤ v_max``: both are bounds of the QP, which :func:`solve_box_qp` solves exactly (primal
  active set, finite), and the result is clipped to the bounds as a last guard against
  round-off. (For q in range, ``lb ≤ 0 ≤ ub`` so the box is never empty; q + dq·dt lies in
  ``[q + g(q_min − q), q + g(q_max − q)] ⊂ [q_min, q_max]``.) All costs are in (m/s)², so
  weights read as exchange rates between rad/s and m/s.

* :func:`solve_tip_ik` (and :func:`solve_tip_ik_path` / :func:`reachable` along a sampled
  contour, with continuation from the previous solution) places the tip at a point with the
  tool's +z along a given axis: damped Gauss–Newton on the 5-D residual (position, axis), joint
  limits by projection, minimum-norm steps (so a redundant arm moves as little as it can from
  the start posture). Used by the scene loader to check contours and pick the start posture.
  The start defaults to the arm's home configuration.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pinocchio as pin

from .errors import IKError
from .robot import HOME, PinocchioArm

__all__ = [
    "HOME",
    "IKResult",
    "DifferentialIK",
    "solve_box_qp",
    "solve_tip_ik",
    "PathIKResult",
    "solve_tip_ik_path",
    "reachable",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

OrientationMode = Literal["full", "axis", "none"]
_ORIENTATION_MODES = ("full", "axis", "none")


# --------------------------------------------------------------------------------------------
# Small geometry helpers
# --------------------------------------------------------------------------------------------


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(v, float).reshape(-1)
    n = float(np.linalg.norm(v)) if v.shape == (3,) else 0.0
    if v.shape != (3,) or not np.isfinite(n) or n < 1e-12:
        raise IKError(f"{what} must be a finite non-zero 3-vector, got {v.tolist()}")
    return v / n


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (``np.cross`` costs ~10 µs a call, this ~1 µs)."""
    return np.array(
        (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    )


def _axis_error(a: np.ndarray, a_ref: np.ndarray) -> np.ndarray:
    """Rotation vector [rad] (⊥ a) turning unit vector ``a`` onto unit vector ``a_ref``."""
    c = a @ a_ref
    s_vec = _cross(a, a_ref)
    s = float(np.linalg.norm(s_vec))
    angle = float(np.arctan2(s, c))
    if s < 1e-12:
        if c > 0.0:
            return np.zeros(3)
        # Antiparallel: any axis ⊥ a will do.
        perp = _cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        return np.pi * perp / np.linalg.norm(perp)
    return angle * s_vec / s


def _perp_basis(a: np.ndarray) -> np.ndarray:
    """3×2 orthonormal basis of the plane ⊥ unit vector ``a``."""
    b1 = _cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
    b1 /= np.linalg.norm(b1)
    return np.column_stack((b1, _cross(a, b1)))


def _tip_kinematics(arm: PinocchioArm, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p, R, J) of the tip at ``q``; J is 6×n LOCAL_WORLD_ALIGNED (rows v, ω)."""
    model, data = arm.model, arm.data
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, arm.tip_frame, _LWA)
    M = data.oMf[arm.tip_frame]
    return M.translation.copy(), M.rotation.copy(), np.array(J)


def _as_q(arm: PinocchioArm, q: object, what: str = "q") -> np.ndarray:
    q = np.asarray(q, float).reshape(-1)
    if q.shape != (arm.model.nq,):
        raise IKError(f"{what} must have {arm.model.nq} joint values, got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise IKError(f"{what} is not finite: {q.tolist()}")
    return q


# --------------------------------------------------------------------------------------------
# Box-constrained QP
# --------------------------------------------------------------------------------------------


def solve_box_qp(
    H: np.ndarray,
    g: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    *,
    max_iter: int = 100,
    tol: float = 1e-12,
) -> tuple[np.ndarray, int]:
    """Exact minimiser of ``½ xᵀHx + gᵀx`` subject to ``lb ≤ x ≤ ub`` (H symmetric positive
    definite, ``lb ≤ ub``), by a primal active-set method. Returns ``(x, iterations)``.

    Each iteration either adds one blocking bound or drops the bound with the most negative
    multiplier, so for a strictly convex problem it ends in finitely many steps (at most a few
    for the 6 or 7 joints here). ``x`` always lies within the bounds.
    """
    n = g.shape[0]
    x = np.linalg.solve(H, -g)
    if np.all(x >= lb) and np.all(x <= ub):
        return x, 0
    fixed = lb >= ub
    x = np.clip(x, lb, ub)
    at_lo = (x <= lb) & ~fixed
    at_hi = (x >= ub) & ~fixed
    work = at_lo | at_hi | fixed
    scale = max(1.0, float(np.max(np.abs(g))), float(np.max(np.abs(H))))
    for it in range(1, max_iter + 1):
        free = ~work
        x_new = x.copy()
        if free.any():
            rhs = -(g[free] + H[np.ix_(free, work)] @ x[work])
            x_new[free] = np.linalg.solve(H[np.ix_(free, free)], rhs)
        p = x_new - x
        # Ratio test: the first bound the step runs into.
        with np.errstate(divide="ignore", invalid="ignore"):
            t_hi = np.where(free & (p > 0.0), (ub - x) / p, np.inf)
            t_lo = np.where(free & (p < 0.0), (lb - x) / p, np.inf)
        t = np.minimum(t_hi, t_lo)
        j = int(np.argmin(t))
        if t[j] < 1.0:
            x = np.clip(x + max(t[j], 0.0) * p, lb, ub)
            if t_hi[j] <= t_lo[j]:
                x[j], at_hi[j] = ub[j], True
            else:
                x[j], at_lo[j] = lb[j], True
            work[j] = True
            continue
        x = np.clip(x_new, lb, ub)
        grad = H @ x + g
        # KKT: at a lower bound grad ≥ 0, at an upper bound grad ≤ 0.
        viol = np.where(at_lo, -grad, 0.0) + np.where(at_hi, grad, 0.0)
        j = int(np.argmax(viol))
        if viol[j] <= tol * scale:
            return x, it
        work[j] = at_lo[j] = at_hi[j] = False
    raise IKError(f"box QP did not converge in {max_iter} active-set iterations (n = {n})")


# --------------------------------------------------------------------------------------------
# Differential IK
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IKResult:
    """One differential-IK step."""

    dq: np.ndarray  # [rad/s] (n,) joint velocities; q + dq·dt stays within the joint limits
    tip_velocity: np.ndarray  # [m/s] (3,) J_v dq, the tip velocity dq gives to first order
    commanded: np.ndarray  # [m/s] (3,) the commanded tip velocity u
    tracking_error: float  # [m/s] ‖J_v dq − u‖
    orientation_error: float  # [rad] angle from the current to the reference orientation/axis
    sigma_min: float  # smallest singular value of [J_v; L S J_ω] (singularity measure) [m/rad]
    damping: float  # LM damping λ used
    at_lower: np.ndarray = field(repr=False)  # bool (n,) joints held at their lower dq bound
    at_upper: np.ndarray = field(repr=False)  # bool (n,) joints held at their upper dq bound
    out_of_range: np.ndarray = field(repr=False)  # bool (n,) joints found outside their limits
    iterations: int = 0  # active-set iterations of the QP

    @property
    def saturated(self) -> bool:
        """Some joint is held at a position or velocity bound."""
        return bool(self.at_lower.any() or self.at_upper.any())

    @property
    def relative_tracking_error(self) -> float:
        """‖J_v dq − u‖ / ‖u‖ (0 when u = 0 and it is met)."""
        n = float(np.linalg.norm(self.commanded))
        return self.tracking_error / n if n > 0.0 else self.tracking_error


class DifferentialIK:
    """Tip-velocity → joint-velocity map for an arm of n joints (see the module docstring for
    the QP); every size comes from the arm's model.

    Args:
        arm: the Pinocchio arm (:func:`stereo_servo.robot.load_pinocchio_arm`).
        dt: control period [s]; joint-position bounds keep ``q + dq·dt`` inside the limits.
        orientation: ``"full"`` keeps the tool's rotation, ``"axis"`` only its +z axis (the roll
            about it is left to the posture task), ``"none"`` leaves orientation to the posture.
        orientation_weight: ``w_o`` [(m/rad)²]; 1e-3 prices 1 rad/s of rotation error like
            32 mm/s of tip velocity error, so position wins where the two conflict (at the edge
            of the workspace) while the orientation is held exactly elsewhere.
        orientation_gain: ``k_o`` [1/s], rate at which orientation drift is corrected.
        posture_weight: ``w_q`` [(m/rad)²], small: the posture settles leftover freedom only.
        posture_gain: ``k_q`` [1/s].
        damping: constant LM damping [(m/rad)²] added to the Hessian's diagonal.
        singular_damping: extra damping reached at a singularity (σ = 0), applied only along
            the joint-space singular directions whose σ is below the threshold.
        singular_threshold: [m/rad] σ below which the extra damping starts (singular values
            of the kinematic task Jacobian ``[J_v; L S J_ω]``).
        singularity_length: ``L`` [m], the lever arm that makes rotation rows comparable with
            the position rows for the singularity measure.
        limit_gain: ``g`` in (0, 1]: the fraction of the remaining range one step may use.
        limit_margin: [rad] the limits used are ``[lower + margin, upper − margin]``.
        velocity_scale: fraction in (0, 1] of the URDF velocity limits used.
        q_ref: posture reference [rad]; default: the first ``q`` solved for (or ``reset``).
        R_ref: reference tool rotation (3×3, world); default: the tool's rotation at ``q_ref``.
        tool_axis: reference direction of the tool's +z in world (``"axis"`` mode; it replaces
            ``R_ref`` there); default: the tool's +z at ``q_ref``.
    """

    def __init__(
        self,
        arm: PinocchioArm,
        *,
        dt: float,
        orientation: OrientationMode = "full",
        orientation_weight: float = 1e-3,
        orientation_gain: float = 2.0,
        posture_weight: float = 1e-6,
        posture_gain: float = 1.0,
        damping: float = 1e-10,
        singular_damping: float = 1e-3,
        singular_threshold: float = 0.05,
        singularity_length: float = 0.2,
        limit_gain: float = 0.5,
        limit_margin: float = 0.0,
        velocity_scale: float = 1.0,
        q_ref: np.ndarray | None = None,
        R_ref: np.ndarray | None = None,
        tool_axis: np.ndarray | None = None,
    ) -> None:
        def positive(name: str, value: float, *, zero_ok: bool = False) -> float:
            value = float(value)
            if not np.isfinite(value) or value < 0.0 or (value == 0.0 and not zero_ok):
                rel = "≥ 0" if zero_ok else "> 0"
                raise IKError(f"DifferentialIK: {name} must be finite and {rel}, got {value}")
            return value

        self.arm = arm
        self.dt = positive("dt", dt)
        if orientation not in _ORIENTATION_MODES:
            raise IKError(
                f"DifferentialIK: orientation must be one of {_ORIENTATION_MODES}, "
                f"got {orientation!r}"
            )
        self.orientation = orientation
        self.orientation_weight = positive("orientation_weight", orientation_weight, zero_ok=True)
        self.orientation_gain = positive("orientation_gain", orientation_gain, zero_ok=True)
        self.posture_weight = positive("posture_weight", posture_weight)
        self.posture_gain = positive("posture_gain", posture_gain, zero_ok=True)
        self.damping = positive("damping", damping, zero_ok=True)
        self.singular_damping = positive("singular_damping", singular_damping, zero_ok=True)
        self.singular_threshold = positive("singular_threshold", singular_threshold)
        self.singularity_length = positive("singularity_length", singularity_length)
        self.limit_gain = positive("limit_gain", limit_gain)
        if self.limit_gain > 1.0:
            raise IKError(f"DifferentialIK: limit_gain must be in (0, 1], got {limit_gain}")
        self.velocity_scale = positive("velocity_scale", velocity_scale)
        if self.velocity_scale > 1.0:
            raise IKError(f"DifferentialIK: velocity_scale must be in (0, 1], got {velocity_scale}")
        margin = positive("limit_margin", limit_margin, zero_ok=True)
        self.lower = arm.lower + margin  # [rad]
        self.upper = arm.upper - margin  # [rad]
        if np.any(self.lower >= self.upper):
            raise IKError(f"DifferentialIK: limit_margin {margin} rad leaves an empty joint range")
        self.v_max = arm.velocity_limit * self.velocity_scale  # [rad/s]
        self.q_ref: np.ndarray | None = None
        self.R_ref: np.ndarray | None = None
        self.axis_ref: np.ndarray | None = None
        if q_ref is not None:
            self.reset(q_ref, R_ref=R_ref, tool_axis=tool_axis)
        elif R_ref is not None or tool_axis is not None:
            raise IKError("DifferentialIK: give q_ref with R_ref/tool_axis (or call reset)")

    # -- references ---------------------------------------------------------------------------

    def reset(
        self,
        q_ref: np.ndarray,
        *,
        R_ref: np.ndarray | None = None,
        tool_axis: np.ndarray | None = None,
    ) -> None:
        """Set the posture reference to ``q_ref`` and the orientation reference to ``R_ref`` /
        ``tool_axis`` (default: the tool's orientation at ``q_ref``)."""
        q_ref = _as_q(self.arm, q_ref, "q_ref")
        _, R, _ = _tip_kinematics(self.arm, q_ref)
        self.q_ref = q_ref.copy()
        if R_ref is not None:
            R_ref = np.asarray(R_ref, float)
            if R_ref.shape != (3, 3) or not np.allclose(R_ref @ R_ref.T, np.eye(3), atol=1e-6):
                raise IKError("DifferentialIK: R_ref must be a 3×3 rotation matrix")
            R = R_ref
        self.R_ref = R.copy()
        self.axis_ref = _unit(tool_axis, "tool_axis") if tool_axis is not None else R[:, 2].copy()

    # -- solving ------------------------------------------------------------------------------

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lb, ub, out_of_range): joint-velocity bounds [rad/s] at ``q``.

        Inside the limits ``lb ≤ 0 ≤ ub`` and ``q + dq·dt`` stays within them for any ``dq``
        in the box. A joint found outside its range gets the bounds that drive it back (at the
        most, the velocity limit) and is flagged in ``out_of_range``.
        """
        g_dt = self.limit_gain / self.dt
        lo = g_dt * (self.lower - q)
        hi = g_dt * (self.upper - q)
        lb = np.maximum(-self.v_max, lo)
        ub = np.minimum(self.v_max, hi)
        out = (q < self.lower) | (q > self.upper)
        if out.any():
            # Push back into range as fast as allowed; never further out.
            lb = np.where(q < self.lower, np.minimum(lo, self.v_max), lb)
            ub = np.where(q < self.lower, self.v_max, ub)
            ub = np.where(q > self.upper, np.maximum(hi, -self.v_max), ub)
            lb = np.where(q > self.upper, -self.v_max, lb)
        return lb, ub, out

    def solve(self, q: np.ndarray, v_tip: np.ndarray) -> np.ndarray:
        """Joint velocities [rad/s] (n,) that move the tip at ``v_tip`` [m/s] (3,) from ``q``."""
        return self.solve_detailed(q, v_tip).dq

    def solve_detailed(self, q: np.ndarray, v_tip: np.ndarray) -> IKResult:
        """Like :meth:`solve`, with the diagnostics of :class:`IKResult`."""
        q = _as_q(self.arm, q)
        u = np.asarray(v_tip, float).reshape(-1)
        if u.shape != (3,) or not np.all(np.isfinite(u)):
            raise IKError(f"v_tip must be a finite 3-vector [m/s], got {np.asarray(v_tip)}")
        if self.q_ref is None:
            self.reset(q)
        assert self.q_ref is not None and self.R_ref is not None and self.axis_ref is not None

        _, R, J = _tip_kinematics(self.arm, q)
        Jv, Jw = J[:3], J[3:]
        # Task rows: position (3), then orientation (3 "full", 2 "axis", 0 "none").
        if self.orientation == "full":
            e_R = pin.log3(self.R_ref @ R.T)  # world-frame rotation vector, current → reference
            ang = float(np.linalg.norm(e_R))
            Jo, w_ref = Jw, self.orientation_gain * e_R
        elif self.orientation == "axis":
            a = R[:, 2]
            e_a = _axis_error(a, self.axis_ref)
            ang = float(np.linalg.norm(e_a))
            S = _perp_basis(a).T  # 2×3: rotations that tilt the axis (roll is left free)
            Jo, w_ref = S @ Jw, self.orientation_gain * (S @ e_a)
        else:
            ang = float(np.linalg.norm(pin.log3(self.R_ref @ R.T)))
            Jo, w_ref = Jw[:0], np.zeros(0)
        sw = np.sqrt(self.orientation_weight)
        A = np.vstack((Jv, sw * Jo))
        b = np.concatenate((u, sw * w_ref))

        # Selective LM damping. Singular directions come from the kinematic task Jacobian with
        # the rotation rows scaled by a length (so they do not depend on the task weights);
        # only joint-space directions whose singular value is below the threshold are damped,
        # so a wrist singularity does not blunt the position task.
        _, s, Vt = np.linalg.svd(np.vstack((Jv, self.singularity_length * Jo)))
        sigma = float(s[-1])
        eps = self.singular_threshold
        wq = self.posture_weight
        H = A.T @ A
        H.flat[:: H.shape[0] + 1] += wq + self.damping
        lam = self.damping
        weak = s < eps
        if weak.any():
            lam_i = self.singular_damping * (1.0 - s[weak] / eps) ** 2  # C¹ onset at σ = ε
            V = Vt[: s.shape[0]][weak]
            H += (V.T * lam_i) @ V
            lam += float(lam_i.max())
        d_post = self.posture_gain * (self.q_ref - q)
        g = -(A.T @ b + wq * d_post)

        lb, ub, out = self.bounds(q)
        dq, iters = solve_box_qp(H, g, lb, ub)
        dq = np.clip(dq, lb, ub)
        if not np.all(np.isfinite(dq)):  # pragma: no cover - guarded by the damping
            raise IKError(f"differential IK produced a non-finite dq at q = {q.tolist()}")
        tol = 1e-12 + 1e-9 * np.abs(ub - lb)
        v = Jv @ dq
        return IKResult(
            dq=dq,
            tip_velocity=v,
            commanded=u.copy(),
            tracking_error=float(np.linalg.norm(v - u)),
            orientation_error=ang,
            sigma_min=sigma,
            damping=lam,
            at_lower=dq <= lb + tol,
            at_upper=dq >= ub - tol,
            out_of_range=out,
            iterations=iters,
        )


# --------------------------------------------------------------------------------------------
# Static IK
# --------------------------------------------------------------------------------------------


def _shoulder_distance(arm: PinocchioArm, target: np.ndarray) -> float:
    """Distance [m] from the robot's shoulder joint to ``target`` (a reach sanity figure)."""
    model, data = arm.model, arm.data
    pin.forwardKinematics(model, data, pin.neutral(model))
    jid = model.getJointId(_robot(arm).shoulder_joint)
    return float(np.linalg.norm(target - data.oMi[jid].translation))


def _robot(arm: PinocchioArm):
    from .robots import get_robot

    return arm.robot if arm.robot is not None else get_robot()


def _start(arm: PinocchioArm, q0: np.ndarray | None) -> np.ndarray:
    """``q0``, or the arm's home configuration."""
    return _as_q(arm, _robot(arm).home if q0 is None else q0, "q0")


def _tip_ik(
    arm: PinocchioArm,
    target: np.ndarray,
    axis: np.ndarray | None,
    q0: np.ndarray,
    tol: float,
    axis_tol: float,
    max_iter: int,
    damping: float,
    max_step: float,
) -> tuple[np.ndarray, bool, float, float, int]:
    """Damped Gauss–Newton: (q, converged, position error [m], axis error [rad], iters)."""
    lower, upper = arm.lower, arm.upper
    q = np.clip(q0, lower, upper)
    best = (np.inf, q, np.inf, np.inf)
    stall = 0
    for it in range(max_iter + 1):
        p, R, J = _tip_kinematics(arm, q)
        r_p = target - p
        rows, rhs = [J[:3]], [r_p]
        err_a = 0.0
        if axis is not None:
            e_a = _axis_error(R[:, 2], axis)
            err_a = float(np.linalg.norm(e_a))
            S = _perp_basis(R[:, 2]).T
            rows.append(S @ J[3:])
            rhs.append(S @ e_a)
        err_p = float(np.linalg.norm(r_p))
        if err_p <= tol and err_a <= axis_tol:
            return q, True, err_p, err_a, it
        cost = err_p**2 + err_a**2
        if cost < best[0] * (1.0 - 1e-6):
            best, stall = (cost, q, err_p, err_a), 0
        else:
            stall += 1
            if stall >= 15:
                break
        if it == max_iter:
            break
        A = np.vstack(rows)
        b = np.concatenate(rhs)
        # Levenberg–Marquardt damping growing with the error (as in pink/mink).
        lam = damping + 1e-3 * cost
        dq = A.T @ np.linalg.solve(A @ A.T + lam * np.eye(A.shape[0]), b)  # minimum-norm step
        step = float(np.max(np.abs(dq)))
        if step > max_step:
            dq *= max_step / step
        q = np.clip(q + dq, lower, upper)
    _, q, err_p, err_a = best
    return q, False, err_p, err_a, it


def solve_tip_ik(
    arm: PinocchioArm,
    target_m: np.ndarray,
    *,
    tool_axis: np.ndarray | None = (1.0, 0.0, 0.0),
    q0: np.ndarray | None = None,
    tol: float = 1e-6,
    axis_tol: float = 1e-6,
    max_iter: int = 100,
    damping: float = 1e-9,
    max_step: float = 0.5,
) -> np.ndarray:
    """Joint configuration [rad] with the tip at ``target_m`` [m] and the tool's +z along
    ``tool_axis`` (world; ``None``: any direction), within the joint limits.

    Starts from ``q0`` (default: the arm's home configuration) and takes damped minimum-norm Gauss–Newton steps (at most ``max_step``
    rad per joint), so the solution stays on ``q0``'s branch and the roll about the tool axis
    stays near ``q0``'s. Converged when the position error ≤ ``tol`` [m] and the axis error
    ≤ ``axis_tol`` [rad].

    Raises:
        IKError: not converged; the message gives the residual in mm and degrees.
    """
    target = np.asarray(target_m, float).reshape(-1)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise IKError(f"solve_tip_ik: target must be a finite 3-vector [m], got {target.tolist()}")
    axis = None if tool_axis is None else _unit(tool_axis, "tool_axis")
    q0 = _start(arm, q0)
    q, ok, err_p, err_a, it = _tip_ik(
        arm, target, axis, q0, tol, axis_tol, max_iter, damping, max_step
    )
    if not ok:
        axis_txt = "" if axis is None else f" with the tool +z along {np.round(axis, 4).tolist()}"
        raise IKError(
            f"solve_tip_ik: cannot place the tip at {np.round(target, 4).tolist()} m{axis_txt}: "
            f"best position residual {err_p * 1e3:.3f} mm (tolerance {tol * 1e3:.3g} mm), "
            f"tool-axis error {np.degrees(err_a):.3f}° after {it} iterations; the target is "
            f"{_shoulder_distance(arm, target):.3f} m from the shoulder "
            f"(the {_robot(arm).title} reaches about {_robot(arm).reach_m:g} m plus the tool)"
        )
    return q


@dataclass(frozen=True)
class PathIKResult:
    """Static IK along a sampled curve (one row per point)."""

    q: np.ndarray  # [rad] (N, n) solution, or the best attempt where not ok
    ok: np.ndarray  # bool (N,) reached within tolerance
    position_error: np.ndarray  # [m] (N,)
    axis_error: np.ndarray  # [rad] (N,)

    @property
    def all_ok(self) -> bool:
        return bool(self.ok.all())


def solve_tip_ik_path(
    arm: PinocchioArm,
    points: np.ndarray,
    *,
    tool_axis: np.ndarray | None = (1.0, 0.0, 0.0),
    q0: np.ndarray | None = None,
    tol: float = 1e-6,
    axis_tol: float = 1e-6,
    max_iter: int = 100,
) -> PathIKResult:
    """Static IK for each of ``points`` (N, 3) [m] in order, each started from the previous
    point's solution (continuation), falling back to ``q0`` where that fails."""
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise IKError(f"points must be a finite (N, 3) array [m], got shape {pts.shape}")
    axis = None if tool_axis is None else _unit(tool_axis, "tool_axis")
    q0 = _start(arm, q0)
    n = pts.shape[0]
    Q = np.empty((n, arm.model.nq))
    ok = np.zeros(n, bool)
    ep = np.empty(n)
    ea = np.empty(n)
    q_prev = q0
    for i, target in enumerate(pts):
        res = _tip_ik(arm, target, axis, q_prev, tol, axis_tol, max_iter, 1e-9, 0.5)
        if not res[1] and q_prev is not q0:
            res = _tip_ik(arm, target, axis, q0, tol, axis_tol, max_iter, 1e-9, 0.5)
        Q[i], ok[i], ep[i], ea[i] = res[0], res[1], res[2], res[3]
        q_prev = res[0] if res[1] else q0
    return PathIKResult(Q, ok, ep, ea)


def reachable(
    arm: PinocchioArm,
    points: np.ndarray,
    tool_axis: np.ndarray | None = (1.0, 0.0, 0.0),
    q0: np.ndarray | None = None,
    *,
    tol: float = 1e-6,
    axis_tol: float = 1e-6,
) -> np.ndarray:
    """Bool mask (N,): which of ``points`` (N, 3) [m] the tip can reach with the tool's +z
    along ``tool_axis`` within the joint limits (see :func:`solve_tip_ik_path`)."""
    return solve_tip_ik_path(arm, points, tool_axis=tool_axis, q0=q0, tol=tol, axis_tol=axis_tol).ok
