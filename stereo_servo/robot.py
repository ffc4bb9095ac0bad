"""The UR5 and its tool: file locations, tool geometry, and the Pinocchio model.

The arm comes from example-robot-data's ``ur5_robot.urdf``. MuJoCo reads the robot file
``models/ur5.xml`` (generated from the URDF by ``scripts/make_ur5_model.py``) with its mesh
directory pointed at the installed package; Pinocchio reads the URDF itself through
``example_robot_data``. Both get the same ``tip`` frame from :data:`TOOL`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from . import data as _data

__all__ = [
    "REPO_ROOT",
    "MODELS_DIR",
    "SCENES_DIR",
    "ROBOT_XML",
    "JOINT_NAMES",
    "HOME",
    "TOOL",
    "ToolGeometry",
    "ur5_urdf_path",
    "ur5_mesh_dir",
    "PinocchioArm",
    "load_pinocchio_arm",
]

#: The source checkout's root (README, scripts/, docs/): meaningful in a checkout only.
REPO_ROOT = Path(__file__).resolve().parents[1]
#: Shipped data, wherever the package is installed (aliases of :mod:`stereo_servo.data`).
MODELS_DIR = _data.models_dir()
SCENES_DIR = _data.scenes_dir()
ROBOT_XML = _data.model_path("ur5.xml")

JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)

#: Home configuration [rad]: elbow up, tool0's +z along world +x (towards the cameras of the
#: shipped scenes), tip ≈ (0.463, 0.109, 0.397) m. The robot file's ``home`` keyframe.
HOME = np.array([0.0, -1.9, 1.9, 0.0, 1.5708, 0.0])
HOME.setflags(write=False)


@dataclass(frozen=True)
class ToolGeometry:
    """A slim rod along tool0's +z ending in a coloured sphere whose centre is the tip."""

    rod_length: float = 0.12  # [m] from the flange to the rod's end
    rod_radius: float = 0.004  # [m]
    tip_radius: float = 0.006  # [m] sphere radius
    tip_rgb: tuple[float, float, float] = (1.0, 0.1, 0.1)  # saturated red, found nowhere else
    rod_rgb: tuple[float, float, float] = (0.35, 0.35, 0.38)

    @property
    def tip_offset(self) -> float:
        """Distance [m] from tool0 to the tip (sphere centre) along tool0's +z."""
        return self.rod_length + self.tip_radius


TOOL = ToolGeometry()


def _erd_robots_dir() -> Path:
    import example_robot_data

    return Path(example_robot_data.getModelPath("ur_description/urdf/ur5_robot.urdf"))


def ur5_urdf_path() -> Path:
    """Path of the installed ``ur5_robot.urdf``."""
    return _erd_robots_dir() / "ur_description" / "urdf" / "ur5_robot.urdf"


def ur5_mesh_dir() -> Path:
    """Directory of the UR5 collision meshes (.stl) in the installed package."""
    return _erd_robots_dir() / "ur_description" / "meshes" / "ur5" / "collision"


@dataclass
class PinocchioArm:
    """Pinocchio model of the UR5 with the ``tip`` frame added."""

    model: object  # pinocchio.Model
    data: object  # pinocchio.Data
    tip_frame: int
    tool0_frame: int

    def forward(self, q: np.ndarray) -> None:
        import pinocchio as pin

        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        pin.updateFramePlacements(self.model, self.data)

    def tip_position(self, q: np.ndarray) -> np.ndarray:
        """World position [m] of the tip at configuration ``q``."""
        self.forward(q)
        return self.data.oMf[self.tip_frame].translation.copy()

    def tip_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(position, rotation) of the tip frame in world at ``q``."""
        self.forward(q)
        M = self.data.oMf[self.tip_frame]
        return M.translation.copy(), M.rotation.copy()

    def tip_jacobian(self, q: np.ndarray) -> np.ndarray:
        """6×6 Jacobian of the tip frame, LOCAL_WORLD_ALIGNED (rows: v, ω in world axes)."""
        import pinocchio as pin

        q = np.asarray(q, float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(
            self.model, self.data, self.tip_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        ).copy()

    @property
    def lower(self) -> np.ndarray:
        return np.asarray(self.model.lowerPositionLimit, float).copy()

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.model.upperPositionLimit, float).copy()

    @property
    def velocity_limit(self) -> np.ndarray:
        return np.asarray(self.model.velocityLimit, float).copy()


@lru_cache(maxsize=None)
def _load_pin_model(tip_offset: float):
    import example_robot_data
    import pinocchio as pin

    robot = example_robot_data.load("ur5")
    model = robot.model.copy()
    tool0 = model.getFrameId("tool0")
    f0 = model.frames[tool0]
    placement = f0.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, tip_offset]))
    model.addFrame(pin.Frame("tip", f0.parentJoint, tool0, placement, pin.FrameType.OP_FRAME))
    return model


def load_pinocchio_arm(tool: ToolGeometry = TOOL) -> PinocchioArm:
    """The UR5's Pinocchio model (from example-robot-data) with a ``tip`` frame."""
    model = _load_pin_model(tool.tip_offset).copy()
    data = model.createData()
    return PinocchioArm(model, data, model.getFrameId("tip"), model.getFrameId("tool0"))
