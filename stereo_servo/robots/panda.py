"""Franka Emika Panda (example-robot-data's ``panda.urdf``): 7 arm joints, the fingers locked
closed, the tool on the hand (``panda_hand``: +z the approach axis, between the fingers)."""

from __future__ import annotations

from .base import RobotSpec, ServoSettings

ROBOT = RobotSpec(
    name="panda",
    title="Panda",
    erd_name="panda",
    urdf="panda_description/urdf/panda.urdf",
    mesh_dir="panda_description/meshes/collision",
    joint_names=tuple(f"panda_joint{i}" for i in range(1, 8)),
    # Elbow up, the arm in the x–z plane, the tool along (1, 0, -1)/√2: towards the cameras
    # of circle_panda and 45° down (the Panda's wrist, joint 6 in [-0.02, 3.75] rad, cannot hold
    # a horizontal tool low in front of it), tip ≈ (0.573, 0, 0.547) m.
    home=(0.0, -0.4, 0.0, -2.2, 0.0, 2.5854, 0.7854),
    flange="panda_hand",
    locked={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
    # At the zero configuration (arm straight up) joints 1 and 3 carry little inertia, so
    # MuJoCo's dampratio would leave them under-damped (ζ ≈ 0.3-0.4) at working postures.
    servo=ServoSettings(kp=(12000.0, 12000.0, 12000.0, 12000.0, 2400.0, 2400.0, 2400.0), armature=0.1, damping=1.0,
                        critical_at="home"),
    shoulder_joint="panda_joint2",
    reach_m=0.855,
)
