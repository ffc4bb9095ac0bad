"""Universal Robots UR5 (example-robot-data's ``ur5_robot.urdf``), the tool on ``tool0``."""

from __future__ import annotations

from .base import RobotSpec, ServoSettings

ROBOT = RobotSpec(
    name="ur5",
    title="UR5",
    erd_name="ur5",
    urdf="ur_description/urdf/ur5_robot.urdf",
    mesh_dir="ur_description/meshes/ur5/collision",
    joint_names=(
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ),
    # Elbow up, tool0's +z along world +x (towards the cameras of the shipped scenes),
    # tip ≈ (0.463, 0.109, 0.397) m.
    home=(0.0, -1.9, 1.9, 0.0, 1.5708, 0.0),
    flange="tool0",
    # Stiffness per joint; armature: the UR5's harmonic drives, steadies 2 ms steps.
    servo=ServoSettings(kp=(8000.0, 8000.0, 6000.0, 1600.0, 1600.0, 1200.0), armature=0.1, damping=1.0),
    shoulder_joint="shoulder_lift_joint",
    reach_m=0.85,
)
