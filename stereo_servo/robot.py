"""File locations, the tool geometry, and the default arm (the UR5).

The arms themselves are described in :mod:`stereo_servo.robots` (one module per robot, the
registry ``ROBOTS``); this module keeps the UR5's names (``JOINT_NAMES``, ``HOME``, ...) and
:func:`load_pinocchio_arm`, which takes the robot's name. MuJoCo reads the robot file
``models/<name>.xml`` (generated from the URDF by ``scripts/make_robot_model.py``) with its mesh
directory pointed at the installed package; Pinocchio reads the URDF itself through
``example_robot_data``. Both get the same ``tip`` frame from :data:`TOOL`.
"""

from __future__ import annotations

from pathlib import Path

from . import data as _data
from . import robots as _robots
from .robots.base import TOOL, PinocchioArm, RobotSpec, ToolGeometry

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
    "RobotSpec",
    "PinocchioArm",
    "load_pinocchio_arm",
]

#: The source checkout's root (README, scripts/, docs/): meaningful in a checkout only.
REPO_ROOT = Path(__file__).resolve().parents[1]
#: Shipped data, wherever the package is installed (aliases of :mod:`stereo_servo.data`).
MODELS_DIR = _data.models_dir()
SCENES_DIR = _data.scenes_dir()
ROBOT_XML = _data.model_path("ur5.xml")

_UR5 = _robots.UR5

#: The UR5's joints (the default robot's; others: ``stereo_servo.robots.ROBOTS[name].joint_names``).
JOINT_NAMES = _UR5.joint_names

#: Home configuration [rad]: elbow up, tool0's +z along world +x (towards the cameras of the
#: shipped scenes), tip ≈ (0.463, 0.109, 0.397) m. The robot file's ``home`` keyframe.
HOME = _UR5.home


def ur5_urdf_path() -> Path:
    """Path of the installed ``ur5_robot.urdf``."""
    return _UR5.urdf_path()


def ur5_mesh_dir() -> Path:
    """Directory of the UR5 collision meshes (.stl) in the installed package."""
    return _UR5.mesh_path()


def load_pinocchio_arm(tool: ToolGeometry = TOOL, *, robot: str | RobotSpec = "ur5") -> PinocchioArm:
    """The Pinocchio model of ``robot`` (a name in :data:`stereo_servo.robots.ROBOTS`, default
    the UR5) from example-robot-data, with a ``tip`` frame."""
    return _robots.load_arm(_robots.get_robot(robot), tool)
