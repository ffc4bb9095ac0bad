"""The loop's plants (:class:`stereo_servo.loop.Plant`): what moves the tip.

- :class:`ArmPlant`: the arm in MuJoCo. The differential IK maps the tip velocity u to joint
  velocities; the joint targets are integrated from them and the position servos track them
  through the physics substeps, with a velocity feed-forward that removes the servos' lag.
- :class:`KinematicPlant`: the paper's ṙ = u, with the command held over the step.
"""

from __future__ import annotations

import numpy as np

from .errors import PhysicsError

__all__ = ["ArmPlant", "KinematicPlant"]


class ArmPlant:
    """The world's arm driven by the differential IK ``ik`` and its position servos.

    Args:
        world: the MuJoCo world (its servos, ``physics_dt_s`` substeps).
        ik: a :class:`~stereo_servo.ik.DifferentialIK` of the same arm.
        dt: the control period [s]; ``substeps`` physics steps per control step.
    """

    def __init__(self, world, ik, dt: float, substeps: int) -> None:
        self.world = world
        self.ik = ik
        self.dt = float(dt)
        self.substeps = int(substeps)
        import mujoco  # the world built it; the kinematic plant needs none

        self._mj = mujoco
        m = world.model
        # Velocity feed-forward folded into the servo target: force = kp (ctrl − q) − kv q̇, so a
        # target q_cmd + (kv/kp) q̇_cmd removes the servos' steady lag at constant joint speed.
        kp = m.actuator_gainprm[:, 0].copy()
        kv = -m.actuator_biasprm[:, 2].copy()
        self._lead = kv / kp
        self.q_cmd = world.q
        self.dq_cmd = np.zeros(len(self.q_cmd))

    @classmethod
    def for_scene(cls, scene, world) -> "ArmPlant":
        """The scene's arm in ``world`` as an episode drives it: the control period
        1/``control_rate_hz``, the physics substeps per period, and the differential IK of the
        scene's robot and tool axis from the world's start configuration."""
        from .ik import DifferentialIK  # Pinocchio: the kinematic plant needs none
        from .robot import load_pinocchio_arm

        ep = scene.config.episode
        dt = 1.0 / ep.control_rate_hz
        substeps = max(1, int(round(dt / ep.physics_dt_s)))
        arm = load_pinocchio_arm(robot=scene.robot)
        return cls(world, DifferentialIK(arm, dt=dt, q_ref=world.q, tool_axis=scene.tool_axis), dt, substeps)

    @property
    def tip_position(self) -> np.ndarray:
        return self.world.tip_position

    @property
    def kinematic_tip(self) -> np.ndarray:
        """The tip by the robot model's forward kinematics at the measured joint positions
        (Pinocchio, the IK's own model) [m]: what a real arm's controller knows of it."""
        return self.ik.arm.tip_position(self.world.q)

    @property
    def q(self) -> np.ndarray:
        return self.world.q

    @property
    def dq(self) -> np.ndarray:
        return self.world.dq

    def command(self, u: np.ndarray) -> None:
        self.dq_cmd = self.ik.solve(self.q_cmd, u)

    def hold(self) -> None:
        self.dq_cmd = np.zeros(len(self.q_cmd))

    def advance(self, dt: float) -> None:
        """Joint targets integrated over ``dt`` [s]; the servos track them during the substeps.
        Raises :class:`PhysicsError` when MuJoCo raised a warning."""
        mujoco, m, d = self._mj, self.world.model, self.world.data
        q_next = self.q_cmd + self.dq_cmd * dt
        n = self.substeps
        for i in range(n):
            a = (i + 1) / n
            d.ctrl[:] = (1 - a) * self.q_cmd + a * q_next + self._lead * self.dq_cmd
            mujoco.mj_step(m, d)
            if self.world.qpos_history is not None:  # the cameras' exposure (stereo_servo.exposure)
                self.world.qpos_history.push(d.qpos)
        self.q_cmd = q_next
        if np.any(d.warning.number):
            bad = [mujoco.mjtWarning(i).name for i in np.flatnonzero(d.warning.number)]
            raise PhysicsError(f"MuJoCo warnings during the episode at t = {d.time:.3f} s: {bad}")


class KinematicPlant:
    """ṙ = u (paper §2): r_{k+1} = r_k + u_k dt (zero-order hold), from ``r0`` [m]."""

    def __init__(self, r0: np.ndarray) -> None:
        self.r = np.asarray(r0, dtype=float).copy()
        self.u = np.zeros(3)

    @property
    def tip_position(self) -> np.ndarray:
        return self.r

    @property
    def kinematic_tip(self) -> np.ndarray:
        """ṙ = u's arm has exact kinematics: the tip itself [m]."""
        return self.r.copy()

    def command(self, u: np.ndarray) -> None:
        self.u = np.asarray(u, dtype=float)

    def hold(self) -> None:
        self.u = np.zeros(3)

    def advance(self, dt: float) -> None:
        self.r = self.r + self.u * dt
