"""The robot registry: every arm a scene can name in ``arm.robot``.

One module per robot defines its :class:`~stereo_servo.robots.base.RobotSpec` (``ROBOT``);
:data:`ROBOTS` maps the names to them. Adding a robot: write ``robots/<name>.py``, list it
here, run ``python scripts/make_robot_model.py <name>`` (writes ``models/<name>.xml``).
"""

from __future__ import annotations

from ..errors import StereoServoError
from .base import TOOL, PinocchioArm, RobotSpec, ServoSettings, ToolGeometry, load_arm
from .panda import ROBOT as PANDA
from .ur5 import ROBOT as UR5

__all__ = [
    "ROBOTS",
    "DEFAULT_ROBOT",
    "get_robot",
    "load_arm",
    "RobotSpec",
    "ServoSettings",
    "PinocchioArm",
    "ToolGeometry",
    "TOOL",
    "UR5",
    "PANDA",
]

#: name → robot, in the order messages list them.
ROBOTS: dict[str, RobotSpec] = {r.name: r for r in (UR5, PANDA)}
DEFAULT_ROBOT = "ur5"


def get_robot(robot: str | RobotSpec = DEFAULT_ROBOT) -> RobotSpec:
    """The registry's robot called ``robot`` (a :class:`RobotSpec` is returned as is).

    Raises:
        StereoServoError: no such robot; the message lists the registry's names.
    """
    if isinstance(robot, RobotSpec):
        return robot
    try:
        return ROBOTS[robot]
    except (KeyError, TypeError):
        raise StereoServoError(f"unknown robot {robot!r}; allowed: {', '.join(ROBOTS)}") from None
