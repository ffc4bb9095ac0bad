"""Registered controllers as policies of the Gymnasium environment (:mod:`stereo_servo.gym_env`).

A policy is called with the environment's observation and info and answers the action, the
tip velocity [m/s]::

    policy = ChangPolicy(env.unwrapped.scene)
    obs, info = env.reset()
    policy.reset(obs, info)
    action = policy(obs, info)

:class:`ControllerPolicy` wraps any ``controller.kind`` of the registry
(:mod:`stereo_servo.controllers`), built on the scene's model rig G_q as an episode builds it:
it is started on the environment's t = 0 contour images (``info["contours"]``) and stepped with
the measured tip (``obs["tip_px"]``, exact in float64) at the environment's time
(``info["t"]``). While the tip is unseen in an image the controller is not stepped (the
environment does not apply an action then) and the policy answers zeros. Driven this way the
scene's own controller reproduces :func:`stereo_servo.run_episode` bit for bit.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .controllers import COMMON_KEYS, build_controller, default_settings, get_controller_kind
from .errors import StereoServoError
from .loop import takes_arm_tip
from .scene import Scene
from .status import Status

__all__ = ["ControllerPolicy", "ChangPolicy"]


class ControllerPolicy:
    """A registered controller as a policy.

    Args:
        scene: the environment's scene (``env.unwrapped.scene``): its model rig G_q, ε and
            ``[controller]`` table.
        kind: a registered ``controller.kind``; None: the scene's own, with its settings. Another
            kind is built with its defaults and the scene's common keys (k, v_max, ...).
    """

    kind: str | None = None

    def __init__(self, scene: Scene, kind: str | None = None) -> None:
        kind = kind if kind is not None else self.kind
        self.scene = scene
        table = scene.settings["controller"]
        if kind is None or kind == table["kind"]:
            self.controller = build_controller(scene)
        else:
            settings = default_settings(kind, **{k: table[k] for k in COMMON_KEYS if k in table})
            self.controller = get_controller_kind(kind).build(scene.model_rig, settings, scene.epsilon_px)
        self.last_command = None
        self._started = False

    def reset(self, obs: Any, info: Mapping[str, Any]) -> None:
        """Start the controller on the episode's t = 0 contour images (after ``env.reset``)."""
        if hasattr(self.controller, "measurement_noise_px"):
            self.controller.measurement_noise_px = info.get("measurement_noise_px")
        self.controller.start(info["contours"])
        self._takes_arm = takes_arm_tip(self.controller)
        self.last_command = None
        self._started = True

    def __call__(self, obs: Mapping[str, Any], info: Mapping[str, Any]) -> np.ndarray:
        """The tip velocity [m/s] (3,) for this step."""
        if not self._started:
            raise StereoServoError("call policy.reset(obs, info) after env.reset() first")
        if not isinstance(obs, Mapping) or "tip_px" not in obs:
            raise StereoServoError("a controller policy needs observation='features' (the measured tip pixels)")
        if not np.all(np.asarray(obs["visible"], bool)):
            return np.zeros(3)
        y, t = np.asarray(obs["tip_px"], dtype=float), float(info["t"])
        if self._takes_arm:  # the arm's forward-kinematics tip, for a law that uses it (arm_jacobian)
            self.last_command = self.controller.step(y, t, arm_tip=info.get("arm_tip"))
        else:
            self.last_command = self.controller.step(y, t)
        return np.asarray(self.last_command.u, dtype=float)

    @property
    def status(self) -> Status | None:
        """The controller's last outcome (None before its first step)."""
        return self.last_command.status if self.last_command is not None else None

    @property
    def done(self) -> bool:
        """The controller's outcome ends an episode (completed, stuck, ...)."""
        return self.status is not None and self.status.ends_episode


class ChangPolicy(ControllerPolicy):
    """Chang's controller (``controller.kind = "chang"``, the paper's law with its layers) as a
    policy; the scene's own settings where the scene's kind is ``chang``."""

    kind = "chang"
