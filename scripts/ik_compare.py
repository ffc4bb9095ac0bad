"""Differential IK, ours (:class:`stereo_servo.ik.DifferentialIK`) against pink (issue 9).

Both IKs get the same commanded tip velocities ``u`` [m/s] at the scene's control rate (30 Hz)
and the configuration is integrated kinematically, ``q ← q + dq·dt`` (no MuJoCo), on both arms
(``ur5`` with scene ``circle``, ``panda`` with ``circle_panda``), q_ref the scene's start
configuration as in :func:`stereo_servo.episode.run_episode`:

* ``lap15`` / ``lap50``: one lap of the scene's contour at 15 and 50 mm/s, from the static-IK
  solution at the contour point nearest the scene's start tip, with
  ``u = v·tangent + k·(closest point − tip)``, k = 2/s (the same law for both; closed loop, so
  the sequences differ only as much as the two IKs' motions do);
* ``push_out`` / ``push_in``: a constant 0.1 m/s along the shoulder → wrist line, out / in, for
  8 s from the scene's start configuration: past the reach boundary (elbow singularity) and
  through the folded elbow (the Panda meets joint limits);
* ``push_side``: a constant 0.1 m/s along +y for 8 s (the base turns, near-singular wrists);
* ``spin``: 0.3 m/s round the base's vertical axis for 24 s: the base joint runs into its limit
  (±2π UR5 after ~8 s, ±2.9 Panda after ~6 s), then the others.

pink's problem, ``pink/<backend>``, is built the way its users write it: a ``FrameTask`` on the
``tip`` frame (position cost 1, orientation cost √w_o; in ``axis`` mode [√w_o, √w_o, 0]: the
frame's local x/y rotations tilt the tool axis, the roll about its z is free, which is what our
``axis`` mode keeps), a ``PostureTask`` towards q_ref (cost √w_q, gain k_q·dt),
``ConfigurationLimit`` (gain 0.5, ours' ``limit_gain``) and ``VelocityLimit`` with the arm's
limits, ``pink.solve_ik(..., damping=ours' damping)``. Each step the FrameTask's target is the
current tip pose moved by ``u·dt`` and rotated by ``k_o·dt`` times the orientation error, with
task gain 1, so its velocity command is ours to first order; pink's ``lm_damping`` is 1 as in its
arm examples. The weights are ours' defaults, so both minimise the same cost up to two things:
our singular-direction damping (pink has only its Levenberg–Marquardt term), and the FrameTask's
SE(3) error, log(T_tip⁻¹ T_target) and its Jacobian Jlog6, which couple the translation with
the rotation made in the same step (a second-order difference, ~½‖ω‖dt relative).
``pink-velocity/<backend>`` is pink with our rows as a custom task (``J_v Δq = u·dt``,
``(S) J_ω Δq = k_o (S) e·dt``): the same QP as ours without the singular damping, solved by pink.

Metrics per arm, mode (``full``: the tool's rotation, as the episode builds the IK; ``axis``:
its +z axis only), case and IK: the tip-velocity tracking error ``‖J_v dq − u‖/‖u‖`` (median,
p95, max), the distance of the tip to the contour (laps), the drift ``‖p_k − p_0 − Σ u dt‖`` (how
far the tip ends up from where the commands say), the tool-axis deviation from the scene's
tool axis (max), joint-position and joint-velocity limit violations (steps beyond 1e-9, worst
overshoot), σ_min of J_v (how near a singularity the run went) and the cost of one step in µs
(median, p95): ours ``DifferentialIK.solve``, pink ``configuration.update`` + the target +
``pink.solve_ik``, i.e. from q to dq in both; each IK timed on the same states (ours' run),
the calls interleaved step by step in a random order so that the machine's load (and the
caches) fall on all alike.

    pip install .[ik-compare]
    python scripts/ik_compare.py                       # docs/results/ik.json + Markdown tables
    python scripts/ik_compare.py --arms ur5 --backends daqp --out /tmp/ik.json

The metric functions (:func:`run_case`, :func:`case_metrics`, ...) need neither pink nor
qpsolvers; only :class:`PinkIK` imports them.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from typing import Callable

import numpy as np
import pinocchio as pin

from stereo_servo.ik import DifferentialIK, solve_tip_ik
from stereo_servo.robot import REPO_ROOT, PinocchioArm, load_pinocchio_arm

ARM_SCENES = {"ur5": "circle", "panda": "circle_panda"}
MODES = ("full", "axis")  # "full": as stereo_servo.episode builds it (the default)
BACKENDS = ("daqp", "quadprog", "proxqp", "osqp")  # the first is the tables' (and pink-velocity's)
CONTOUR_GAIN = 2.0  # [1/s] k of u = v·tangent + k·(closest − tip)
PUSH_SPEED = 0.1  # [m/s]
SPIN_SPEED = 0.3  # [m/s] about the base (the base joint meets its limit: ±2π UR5, ±2.9 Panda)
LIMIT_TOL = 1e-9  # [rad], [rad/s]: below this an overshoot is round-off, not a violation

# Ours' defaults, shared by pink's problem (see the module docstring).
_DEFAULTS = DifferentialIK.__init__.__kwdefaults__
W_O = _DEFAULTS["orientation_weight"]
K_O = _DEFAULTS["orientation_gain"]
W_Q = _DEFAULTS["posture_weight"]
K_Q = _DEFAULTS["posture_gain"]
DAMPING = _DEFAULTS["damping"]
LIMIT_GAIN = _DEFAULTS["limit_gain"]


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------


def axis_error(a: np.ndarray, a_ref: np.ndarray) -> np.ndarray:
    """Rotation vector [rad] (world) turning unit vector ``a`` onto unit vector ``a_ref``."""
    s_vec = np.cross(a, a_ref)
    s = float(np.linalg.norm(s_vec))
    if s < 1e-12:
        return np.zeros(3)  # parallel (antiparallel does not occur here)
    return float(np.arctan2(s, float(a @ a_ref))) * s_vec / s


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle [deg] between unit vectors (rows of ``a``) and ``b``."""
    c = np.clip(np.asarray(a) @ np.asarray(b), -1.0, 1.0)
    return np.degrees(np.arccos(c))


#: The joint whose origin's distance to the shoulder joint's only the elbow changes.
WRIST_JOINT = {"ur5": "wrist_1_joint", "panda": "panda_joint6"}


def joint_position(arm: PinocchioArm, q: np.ndarray, joint: str) -> np.ndarray:
    """World position [m] of ``joint``'s origin at ``q``."""
    pin.forwardKinematics(arm.model, arm.data, np.asarray(q, float))
    return arm.data.oMi[arm.model.getJointId(joint)].translation.copy()


# --------------------------------------------------------------------------------------------
# The two IKs behind one interface: step(q, u) -> (dq [rad/s], seconds of the call)
# --------------------------------------------------------------------------------------------


class OursIK:
    """:class:`stereo_servo.ik.DifferentialIK` as the episode builds it (plus ``orientation``)."""

    name = "ours"

    def __init__(self, arm: PinocchioArm, dt: float, q_ref: np.ndarray, tool_axis: np.ndarray,
                 orientation: str = "full") -> None:
        self.ik = DifferentialIK(arm, dt=dt, q_ref=q_ref, tool_axis=tool_axis, orientation=orientation)

    def step(self, q: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float]:
        t0 = time.perf_counter()
        dq = self.ik.solve(q, u)
        return dq, time.perf_counter() - t0


def _tip_velocity_task(pink, arm: PinocchioArm, orientation: str):
    """A pink task (a :class:`pink.tasks.Task` subclass) whose rows are ours: J_v dq = u and,
    for the orientation, (S) J_ω dq = k_o (S) e with S the two tilt rows in ``axis`` mode."""
    from pink.tasks import Task

    c_o = float(np.sqrt(W_O))

    class TipVelocityTask(Task):
        def __init__(self) -> None:
            super().__init__(cost=np.array([1.0, 1.0, 1.0, c_o, c_o] + ([] if orientation == "axis" else [c_o])))
            self.rhs = np.zeros(len(self.cost))  # [m], [rad]: the wanted displacement in dt
            self.S = np.eye(3)

        def set_command(self, u_dt: np.ndarray, w_dt: np.ndarray, S: np.ndarray) -> None:
            self.rhs = np.concatenate((u_dt, S @ w_dt))
            self.S = S

        def compute_error(self, configuration) -> np.ndarray:
            return -self.rhs  # pink drives J Δq towards −gain·error

        def compute_jacobian(self, configuration) -> np.ndarray:
            J = pin.getFrameJacobian(configuration.model, configuration.data, arm.tip_frame,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            return np.vstack((J[:3], self.S @ J[3:]))

        def __repr__(self) -> str:
            return f"TipVelocityTask(orientation={orientation!r})"

    return TipVelocityTask()


class PinkIK:
    """pink: ``task="frame"``, a FrameTask whose target moves by u·dt each step (module
    docstring); ``task="velocity"``, :func:`_tip_velocity_task`, our rows as a custom pink task.
    Both with a PostureTask, ConfigurationLimit and VelocityLimit, solved by ``pink.solve_ik``."""

    def __init__(self, arm: PinocchioArm, dt: float, q_ref: np.ndarray, tool_axis: np.ndarray,
                 orientation: str = "full", backend: str = "quadprog", task: str = "frame") -> None:
        import pink
        from pink.limits import ConfigurationLimit, VelocityLimit
        from pink.tasks import FrameTask, PostureTask

        self.pink = pink
        self.kind = task
        self.name = f"{'pink' if task == 'frame' else 'pink-velocity'}/{backend}"
        self.backend = backend
        self.dt = dt
        self.orientation = orientation
        model = arm.model
        self.frame = model.frames[arm.tip_frame].name
        self.config = pink.Configuration(model, model.createData(), np.asarray(q_ref, float))
        c_o = float(np.sqrt(W_O))
        if task == "frame":
            self.task = FrameTask(
                self.frame,
                position_cost=1.0,
                orientation_cost=[c_o, c_o, 0.0] if orientation == "axis" else c_o,
                lm_damping=1.0,
                gain=1.0,
            )
        else:
            self.task = _tip_velocity_task(pink, arm, orientation)
        self.posture = PostureTask(cost=float(np.sqrt(W_Q)), gain=K_Q * dt)
        self.posture.set_target(np.asarray(q_ref, float))
        self.limits = [ConfigurationLimit(model, config_limit_gain=LIMIT_GAIN), VelocityLimit(model)]
        self.R_ref = self.config.get_transform_frame_to_world(self.frame).rotation.copy()
        self.axis_ref = np.asarray(tool_axis, float) / np.linalg.norm(tool_axis)

    def step(self, q: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float]:
        t0 = time.perf_counter()
        self.config.update(q)
        T = self.config.get_transform_frame_to_world(self.frame)
        R = T.rotation
        if self.orientation == "axis":
            e = axis_error(R[:, 2], self.axis_ref)
        else:
            e = pin.log3(self.R_ref @ R.T)
        if self.kind == "frame":
            self.task.set_target(pin.SE3(pin.exp3(K_O * self.dt * e) @ R, T.translation + u * self.dt))
        else:
            S = _perp_basis(R[:, 2]) if self.orientation == "axis" else np.eye(3)
            self.task.set_command(u * self.dt, K_O * self.dt * e, S)
        dq = self.pink.solve_ik(self.config, [self.task, self.posture], self.dt, solver=self.backend,
                                damping=DAMPING, limits=self.limits, safety_break=False)
        return dq, time.perf_counter() - t0


def _perp_basis(a: np.ndarray) -> np.ndarray:
    """2×3: the rows span the plane ⊥ unit vector ``a`` (rotations that tilt it)."""
    b1 = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
    b1 /= np.linalg.norm(b1)
    return np.vstack((b1, np.cross(a, b1)))


# --------------------------------------------------------------------------------------------
# Commands and runs
# --------------------------------------------------------------------------------------------

Command = Callable[[int, np.ndarray], np.ndarray]  # (step, tip position) -> u [m/s]


def contour_command(contour, speed: float, gain: float = CONTOUR_GAIN) -> Command:
    """u = speed·tangent + gain·(closest point − tip), along the contour's arc length."""
    poly = contour.polyline()
    h = 1e-4

    def command(k: int, p: np.ndarray) -> np.ndarray:
        near = poly.nearest(p)
        t = contour.point(near.s + h) - contour.point(near.s - h)
        return speed * t / np.linalg.norm(t) + gain * (near.point - p)

    return command


def spin_command(centre: np.ndarray, speed: float, gain: float = CONTOUR_GAIN) -> Command:
    """u = speed·(ẑ × r̂) + gain·(r_0 − r)·r̂, r the tip's horizontal offset from ``centre``
    (the base's vertical axis): circles about the base, so the base joint turns on and on
    until it meets its limit."""
    centre = np.asarray(centre, float)
    r0: list[float] = []

    def command(k: int, p: np.ndarray) -> np.ndarray:
        d = p - centre
        d[2] = 0.0
        r = float(np.linalg.norm(d))
        if not r0:
            r0.append(r)
        e = d / r
        return speed * np.array([-e[1], e[0], 0.0]) + gain * (r0[0] - r) * e

    return command


def constant_command(u: np.ndarray) -> Command:
    u = np.asarray(u, float).copy()
    return lambda k, p: u


@dataclass
class Run:
    """One kinematic run: per step k, q_k, the command u_k, dq_k, the tip p_k (before the step),
    J_v(q_k) dq_k, the tool axis, σ_min(J_v) and the solve time; ``p`` and ``q`` have one more
    row (the final state)."""

    q: np.ndarray
    u: np.ndarray
    dq: np.ndarray
    p: np.ndarray
    v: np.ndarray
    axis: np.ndarray
    sigma: np.ndarray
    seconds: np.ndarray
    dt: float
    errors: list[str] = field(default_factory=list)


def run_case(arm: PinocchioArm, ik, q0: np.ndarray, command: Command, steps: int, dt: float) -> Run:
    """Drive ``ik`` (``step(q, u) -> (dq, s)``) for ``steps`` steps from ``q0``, integrating
    ``q ← q + dq·dt``. A solver failure ends the run (recorded in ``errors``)."""
    n = arm.model.nq
    Q = np.empty((steps + 1, n))
    P = np.empty((steps + 1, 3))
    A = np.empty((steps + 1, 3))
    U, DQ, V = np.empty((steps, 3)), np.empty((steps, n)), np.empty((steps, 3))
    sig, sec = np.empty(steps), np.empty(steps)
    q = np.asarray(q0, float).copy()
    errors: list[str] = []
    k = 0
    for k in range(steps + 1):
        J = arm.tip_jacobian(q)
        M = arm.data.oMf[arm.tip_frame]
        Q[k], P[k], A[k] = q, M.translation, M.rotation[:, 2]
        if k == steps:
            break
        u = command(k, P[k])
        try:
            dq, s = ik.step(q, u)
        except Exception as exc:  # noqa: BLE001 - a failing solver is a result
            errors.append(f"step {k}: {type(exc).__name__}: {exc}")
            break
        Jv = J[:3]
        U[k], DQ[k], V[k], sec[k] = u, dq, Jv @ dq, s
        sig[k] = np.linalg.svd(Jv, compute_uv=False)[-1]
        q = q + dq * dt
    m = k  # completed steps
    return Run(Q[: m + 1], U[:m], DQ[:m], P[: m + 1], V[:m], A[: m + 1], sig[:m], sec[:m], dt, errors)


def time_interleaved(iks: dict, q: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
    """Seconds of one ``step`` of each IK on the same states (q_k, u_k), the calls interleaved
    step by step in a random order, so the machine's load falls on all of them alike. NaN
    where a solver raised."""
    names = list(iks)
    out = {n: np.full(len(u), np.nan) for n in names}
    rng = np.random.default_rng(0)
    for k in range(len(u)):
        # A new random order each step: with a fixed cycle, whichever IK came right after
        # ours measured ~15 µs slower (caches), so the predecessor is drawn too.
        for n in (names[i] for i in rng.permutation(len(names))):
            try:
                out[n][k] = iks[n].step(q[k], u[k])[1]
            except Exception:  # noqa: BLE001 - recorded as NaN
                pass
    return out


# --------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------


def tracking_error(v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """‖v − u‖ / ‖u‖ per row (‖v − u‖ where u = 0)."""
    err = np.linalg.norm(np.asarray(v) - np.asarray(u), axis=-1)
    nu = np.linalg.norm(u, axis=-1)
    return np.where(nu > 0.0, err / np.where(nu > 0.0, nu, 1.0), err)


def limit_violations(values: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                     tol: float = LIMIT_TOL) -> tuple[int, float]:
    """(rows with some entry outside [lower − tol, upper + tol], worst overshoot ≥ 0)."""
    over = np.maximum(np.asarray(values) - upper, lower - np.asarray(values))
    worst = float(max(over.max(initial=0.0), 0.0))
    return int(np.any(over > tol, axis=-1).sum()), worst


def drift(run: Run) -> np.ndarray:
    """‖p_k − p_0 − Σ_{j<k} u_j dt‖ [m]: the tip against where the commands say it should be."""
    target = run.p[0] + np.vstack((np.zeros(3), np.cumsum(run.u * run.dt, axis=0)))
    return np.linalg.norm(run.p - target, axis=1)


def _sig(x: float, digits: int = 4) -> float:
    """``x`` to ``digits`` significant figures."""
    return float(f"{x:.{digits - 1}e}") if np.isfinite(x) and x != 0.0 else float(x)


def _stats(x: np.ndarray, scale: float = 1.0, digits: int = 4) -> dict[str, float | None]:
    if len(x) == 0:
        return {"median": None, "p95": None, "max": None}
    x = np.asarray(x, float) * scale
    return {k: _sig(float(f(x)), digits) for k, f in
            (("median", np.median), ("p95", lambda a: np.percentile(a, 95)), ("max", np.max))}


def case_metrics(run: Run, arm: PinocchioArm, tool_axis: np.ndarray, contour=None) -> dict:
    """The metrics of one run (module docstring); ``contour``: also the distance to it."""
    axis = np.asarray(tool_axis, float) / np.linalg.norm(tool_axis)
    jl, jw = limit_violations(run.q, arm.lower, arm.upper)
    vmax = arm.velocity_limit
    vl, vw = limit_violations(run.dq, -vmax, vmax) if len(run.dq) else (0, 0.0)
    out = {
        "steps": int(len(run.u)),
        "errors": run.errors,
        "tracking_rel": _stats(tracking_error(run.v, run.u)),
        "drift_mm": _stats(drift(run), 1e3, 3),
        "final_drift_mm": round(float(drift(run)[-1]) * 1e3, 3),
        "axis_deviation_deg_max": round(float(angle_deg(run.axis, axis).max()), 4),
        "joint_limit_violations": jl,
        "joint_limit_worst_rad": jw,
        "velocity_limit_violations": vl,
        "velocity_limit_worst_rad_s": vw,
        "sigma_min_Jv": round(float(run.sigma.min()), 5) if len(run.sigma) else None,
        "solve_us_in_run": {k: (None if v is None else round(v, 1))
                     for k, v in _stats(run.seconds, 1e6, 1).items()},
        "tip_travel_mm": round(float(np.linalg.norm(np.diff(run.p, axis=0), axis=1).sum()) * 1e3, 2),
    }
    if contour is not None:
        out["contour_error_mm"] = _stats(contour.distance(run.p), 1e3, 4)
    return out


# --------------------------------------------------------------------------------------------
# The cases of one arm
# --------------------------------------------------------------------------------------------


@dataclass
class Setup:
    name: str
    scene: object
    arm: PinocchioArm
    dt: float
    q_ref: np.ndarray  # the scene's start configuration (the episode's q_ref)
    q_contour: np.ndarray  # static IK at the contour point nearest the start tip

    @classmethod
    def load(cls, name: str) -> "Setup":
        from stereo_servo.scene import load_scene

        scene = load_scene(ARM_SCENES[name])
        arm = load_pinocchio_arm(robot=scene.robot)
        dt = 1.0 / float(scene.settings["episode"]["control_rate_hz"])
        q0 = np.asarray(scene.initial_q, float)
        near = scene.contour.polyline().nearest(arm.tip_position(q0))
        q_c = solve_tip_ik(arm, near.point, tool_axis=scene.tool_axis, q0=q0)
        return cls(name, scene, arm, dt, q0, q_c)


def push_directions(setup: Setup) -> dict[str, np.ndarray]:
    """Unit directions of the pushes from the start configuration: ``out``/``in`` along the
    shoulder → wrist line (with the tool's orientation held, the wrist moves with the tip, so
    the elbow straightens / folds), ``side`` along world +y."""
    arm, q = setup.arm, setup.q_ref
    d = joint_position(arm, q, WRIST_JOINT[setup.name]) - joint_position(arm, q, arm.robot.shoulder_joint)
    d /= np.linalg.norm(d)
    return {"out": d, "in": -d, "side": np.array([0.0, 1.0, 0.0])}


def cases(setup: Setup, push_s: float = 8.0, spin_s: float = 24.0, laps: float = 1.0) -> dict:
    """name -> (start q, command, steps, contour or None)."""
    c = setup.scene.contour
    dt = setup.dt
    res = {}
    for v in (0.015, 0.05):
        steps = int(np.ceil(laps * c.length / v / dt))
        res[f"lap{round(v * 1e3)}"] = (setup.q_contour, contour_command(c, v), steps, c)
    n_push = int(round(push_s / dt))
    for name, d in push_directions(setup).items():
        res[f"push_{name}"] = (setup.q_ref, constant_command(PUSH_SPEED * d), n_push, None)
    base = joint_position(setup.arm, setup.q_ref, setup.arm.robot.joint_names[0])
    res["spin"] = (setup.q_ref, spin_command(base, SPIN_SPEED), int(round(spin_s / dt)), None)
    return res


def make_ik(setup: Setup, solver: str, mode: str):
    args = (setup.arm, setup.dt, setup.q_ref, setup.scene.tool_axis)
    if solver == "ours":
        return OursIK(*args, orientation=mode)
    kind, backend = solver.split("/", 1)
    return PinkIK(*args, orientation=mode, backend=backend, task="frame" if kind == "pink" else "velocity")


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for dist in ("stereo_servo", "pin", "pin-pink", "qpsolvers", "daqp", "quadprog", "proxsuite", "osqp",
                 "numpy", "scipy"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def _fmt(x, fmt: str) -> str:
    return "—" if x is None else format(x, fmt)


def markdown_table(results: list[dict], mode: str, solvers: list[str]) -> str:
    rows = [
        "| arm | case | IK | ‖J dq − u‖/‖u‖ median / p95 / max | contour error max [mm] | drift max [mm] "
        "| tool axis max [°] | q-limit violations (worst [rad]) | v-limit violations | σ_min(J_v) "
        "| step [µs] median / p95 |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        if r["mode"] != mode or r["solver"] not in solvers:
            continue
        m = r["metrics"]
        t = m["tracking_rel"]
        ce = m.get("contour_error_mm", {}).get("max")
        err = " (failed: " + m["errors"][0][:40] + ")" if m["errors"] else ""
        rows.append(
            f"| {r['arm']} | {r['case']} | {r['solver']}{err} | {_fmt(t['median'], '.2e')} / "
            f"{_fmt(t['p95'], '.2e')} / {_fmt(t['max'], '.2e')} | {_fmt(ce, '.3f')} | "
            f"{_fmt(m['drift_mm']['max'], '.2f')} | {m['axis_deviation_deg_max']:.3f} | "
            f"{m['joint_limit_violations']} ({m['joint_limit_worst_rad']:.1e}) | "
            f"{m['velocity_limit_violations']} | {_fmt(m['sigma_min_Jv'], '.3f')} | "
            f"{_fmt(m['step_us']['median'], '.0f')} / {_fmt(m['step_us']['p95'], '.0f')} |"
        )
    return "\n".join(rows)


def summary_table(results: list[dict], mode: str = "full") -> str:
    """One row per arm and IK (``mode``): the laps' tracking and accuracy, limit violations
    over every case, failed runs, the cost of a step (median over the cases' medians)."""
    rows = [
        "| arm | IK | ‖J dq − u‖/‖u‖ p95, laps at 15 / 50 mm/s | contour error max [mm], 15 / 50 "
        "| tool axis max on the laps [°] | q-limit / v-limit violations, all cases (worst [rad]) "
        "| failed runs | step [µs], median |",
        "|---|---|---|---|---|---|---|---|",
    ]
    keys = list(dict.fromkeys((r["arm"], r["solver"]) for r in results if r["mode"] == mode))
    for arm, solver in keys:
        rs = {r["case"]: r["metrics"] for r in results if r["mode"] == mode and r["arm"] == arm
              and r["solver"] == solver}
        laps = [rs.get("lap15"), rs.get("lap50")]
        tr = " / ".join(_fmt(m["tracking_rel"]["p95"] if m else None, ".1e") for m in laps)
        ce = " / ".join(_fmt(m["contour_error_mm"]["max"] if m else None, ".3f") for m in laps)
        ax = max((m["axis_deviation_deg_max"] for m in laps if m), default=None)
        jl = sum(m["joint_limit_violations"] for m in rs.values())
        vl = sum(m["velocity_limit_violations"] for m in rs.values())
        worst = max(max(m["joint_limit_worst_rad"] for m in rs.values()),
                    max(m["velocity_limit_worst_rad_s"] for m in rs.values()))
        worst_txt = f" ({worst:.1e})" if jl + vl else ""
        failed = sum(bool(m["errors"]) for m in rs.values())
        med = [m["step_us"]["median"] for m in rs.values() if m.get("step_us", {}).get("median") is not None]
        rows.append(f"| {arm} | {solver} | {tr} | {ce} | {_fmt(ax, '.3f')} | {jl} / {vl}{worst_txt} | {failed} | "
                    f"{_fmt(float(np.median(med)) if med else None, '.0f')} |")
    return "\n".join(rows)


def backend_table(results: list[dict]) -> str:
    """One row per (mode, solver): worst figures over every case and arm."""
    rows = [
        "| mode | IK | worst p95 ‖J dq − u‖/‖u‖ on the laps | q-limit violations | v-limit violations "
        "| failed runs | step [µs] median (ur5 / panda) |",
        "|---|---|---|---|---|---|---|",
    ]
    keys = list(dict.fromkeys((r["mode"], r["solver"]) for r in results))
    for mode, solver in keys:
        rs = [r for r in results if r["mode"] == mode and r["solver"] == solver]
        laps = [r["metrics"]["tracking_rel"]["p95"] for r in rs if r["case"].startswith("lap")]
        laps = [x for x in laps if x is not None]
        jl = sum(r["metrics"]["joint_limit_violations"] for r in rs)
        vl = sum(r["metrics"]["velocity_limit_violations"] for r in rs)
        failed = sum(bool(r["metrics"]["errors"]) for r in rs)
        med = []
        for arm in ARM_SCENES:
            x = [r["metrics"]["step_us"]["median"] for r in rs if r["arm"] == arm]
            x = [v for v in x if v is not None]
            med.append(_fmt(float(np.median(x)) if x else None, ".0f"))
        rows.append(f"| {mode} | {solver} | {_fmt(max(laps) if laps else None, '.2e')} | {jl} | {vl} | "
                    f"{failed} | {' / '.join(med)} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arms", nargs="+", default=list(ARM_SCENES), choices=list(ARM_SCENES))
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    ap.add_argument("--backends", nargs="+", default=list(BACKENDS),
                    help="qpsolvers backends for pink (the first is the table's)")
    ap.add_argument("--out", default=str(REPO_ROOT / "docs" / "results" / "ik.json"))
    args = ap.parse_args(argv)
    from stereo_servo.provenance import provenance

    # the tree as it is when the run starts (a recorded result's provenance)
    prov = provenance("python scripts/ik_compare.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))

    import logging
    import warnings

    from stereo_servo.bench import machine_info
    from stereo_servo.records import write_json

    # pink logs every out-of-limit configuration it is handed (safety_break=False; the runs
    # count them), qpsolvers warns that it converts dense matrices for OSQP on every call.
    logging.getLogger().setLevel(logging.ERROR)
    warnings.filterwarnings("ignore", module="qpsolvers")

    solvers = ["ours"] + [f"pink/{b}" for b in args.backends] + [f"pink-velocity/{args.backends[0]}"]
    t_start = time.time()
    info = machine_info()
    results = []
    rates = {}
    for name in args.arms:
        setup = Setup.load(name)
        rates[name] = 1.0 / setup.dt
        for case, (q0, command, steps, contour) in cases(setup).items():
            for mode in args.modes:
                runs = {}
                for solver in solvers:
                    run = run_case(setup.arm, make_ik(setup, solver, mode), q0, command, steps, setup.dt)
                    runs[solver] = run
                    m = case_metrics(run, setup.arm, setup.scene.tool_axis, contour)
                    results.append({"arm": name, "scene": setup.scene.name, "mode": mode, "case": case,
                                    "solver": solver, "metrics": m})
                # The cost figures: every IK on ours' states, interleaved (time_interleaved).
                ref = runs["ours"]
                times = time_interleaved({s: make_ik(setup, s, mode) for s in solvers}, ref.q, ref.u)
                for r in results[-len(solvers):]:
                    t = times[r["solver"]]
                    r["metrics"]["step_us"] = {k: (None if v is None else round(v, 1))
                                               for k, v in _stats(t[np.isfinite(t)], 1e6).items()}
                    m = r["metrics"]
                    tr = m["tracking_rel"]
                    print(f"{name:5s} {mode:4s} {case:9s} {r['solver']:14s} track p95 {_fmt(tr['p95'], '.2e')} "
                          f"max {_fmt(tr['max'], '.2e')} qlim {m['joint_limit_violations']} "
                          f"vlim {m['velocity_limit_violations']} axis {m['axis_deviation_deg_max']:.3f}° "
                          f"step {m['step_us']['median']} µs {'ERR ' + m['errors'][0] if m['errors'] else ''}",
                          file=sys.stderr, flush=True)
    report = {
        "command": " ".join(["python", "scripts/ik_compare.py", *(argv if argv is not None else sys.argv[1:])]),
        "machine": info,
        "load_average_end": list(__import__("os").getloadavg()),
        "wall_s": round(time.time() - t_start, 1),
        "versions": _versions(),
        "python": platform.python_version(),
        "settings": {
            "control_rate_hz": rates,
            "contour_gain_per_s": CONTOUR_GAIN, "push_speed_m_s": PUSH_SPEED, "push_s": 8.0,
            "spin_speed_m_s": SPIN_SPEED, "spin_s": 24.0, "main_backend": args.backends[0],
            "orientation_weight": W_O, "orientation_gain": K_O, "posture_weight": W_Q, "posture_gain": K_Q,
            "damping": DAMPING, "limit_gain": LIMIT_GAIN, "pink_lm_damping": 1.0,
            "limit_tolerance": LIMIT_TOL,
        },
        "results": results,
    }
    write_json(args.out, {"provenance": prov, **report})
    main_solvers = ["ours", solvers[1], solvers[-1]]
    for mode in args.modes:
        print(f"\nsummary, mode `{mode}`\n")
        print(summary_table(results, mode))
    for mode in args.modes:
        print(f"\nmode `{mode}`\n")
        print(markdown_table(results, mode, main_solvers))
    print("\nall solvers\n")
    print(backend_table(results))
    print(f"\nwrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
