"""``controller.kind = "chang"``: the paper's law (``chang_paper``) plus its layers (the default).

The implementation is :class:`stereo_servo.controllers.chang.controller.StereoServoController`; this module is its
registry entry: its scene keys (the target's, flat; every repair's in its layer's sub-table,
:mod:`stereo_servo.controllers.chang.layers`), their value checks and the scene →
:class:`ControllerConfig` conversion (mm → m, ε mm → px, the layers' overrides).
"""

from __future__ import annotations

import math

from typing import Any, Iterable, Mapping

from ..registry import ControllerKind

__all__ = ["KIND", "SCENE_KEYS", "LAYER_KEYS", "RENAMED", "config_from_settings", "check"]

#: Chang's own flat ``[controller]`` keys (the common ones are in :data:`..COMMON_KEYS`): the
#: target chosen in one image. Everything else is a layer's (:data:`LAYER_KEYS`).
SCENE_KEYS: dict[str, tuple[str, Any, str]] = {
    "target_camera": ("str", "", "a set-point chosen in one image: the camera (its name) whose pixel `target_px` picks the contour point the tip goes to (the contour point whose image there is nearest); that camera's error is taken to the fixed pixel, the other keeps the encoded error (`\"\"`: the paper's approach)"),
    "target_px": ("vec2", None, "the target pixel [u, v] in `target_camera` [px], at most 2% of the image diagonal from the contour's image there (farther is refused at load)"),
    "after_target": ("str", "follow", "at the target: `follow` the contour from there, or `hold` (the episode ends `reached` where the other image confirms the tip's place along the target's viewing ray, else `ambiguous`)"),
}


def _layer_keys() -> dict[str, dict[str, tuple[str, Any, str]]]:
    from .layers import layer_keys

    return layer_keys()


#: Each layer's sub-table ``[controller.<layer>]``: its keys (``enabled`` and its own settings).
LAYER_KEYS: dict[str, dict[str, tuple[str, Any, str]]] = _layer_keys()

_CONST = "stereo_servo.controllers.chang.layers"
#: The flat keys of earlier versions → what replaced them (a scene that sets one is refused with this).
RENAMED: dict[str, str] = {
    "avoid_ghosts": "controller.approach.enabled",
    "open_approach": "controller.approach.enabled (false: eq. 4's nearest point, then both ways along an open contour)",
    "pairing": "controller.pairing.enabled (false: the frontier pairing, equal pixel leads)",
    "min_conditioning": "controller.pairing.min_conditioning",
    "min_conditioning_floor": f"the constant {_CONST}.pairing.MIN_CONDITIONING_FLOOR",
    "window_px": f"the constant {_CONST}.pairing.WINDOW_PX",
    "learn_epipolar": "controller.learning.enabled",
    "tangent_weight": "controller.tangent_weight.weight (controller.tangent_weight.enabled = false: γ = 1)",
    "normalise_gain": "controller.loop_gain.enabled",
    "gain_backoff": "controller.gain_guard.enabled (its factor is the constant " + _CONST + ".gain_guard.BACKOFF)",
    "integral_gain": "controller.integral.enabled and controller.integral.gain_per_s",
    "max_unverified_fraction": "controller.verdict.max_unverified_fraction",
    "min_epipolar_angle_deg": f"the constant {_CONST}.verdict.MIN_EPIPOLAR_ANGLE_DEG (controller.verdict.enabled switches the tests)",
    "max_exit_jump_mm": f"the constant {_CONST}.verdict.MAX_EXIT_JUMP_MM (controller.verdict.enabled switches the tests)",
    "max_tip_deviation_mm": f"the constant {_CONST}.verdict.MAX_TIP_DEVIATION_MM (controller.verdict.enabled switches the tests)",
    "max_zone_fraction": f"the constant {_CONST}.verdict.MAX_ZONE_FRACTION (controller.verdict.enabled switches the tests)",
    "max_offset_eps": f"the constant {_CONST}.verdict.MAX_OFFSET_EPS (controller.verdict.enabled switches the tests)",
    "max_chatter_fraction": f"the constant {_CONST}.verdict.MAX_CHATTER_FRACTION (controller.verdict.enabled switches the tests)",
    "max_residual_offset_mm": f"the constant {_CONST}.verdict.MAX_RESIDUAL_OFFSET_MM (controller.verdict.enabled switches the tests)",
    "max_residual_offset_fraction": f"the constant {_CONST}.verdict.MAX_RESIDUAL_OFFSET_FRACTION (controller.verdict.enabled switches the tests)",
    "residual_chunks": f"the constant {_CONST}.verdict.RESIDUAL_CHUNKS (controller.verdict.enabled switches the tests)",
    "min_residual_conditioning": f"the constant {_CONST}.verdict.MIN_RESIDUAL_CONDITIONING (controller.verdict.enabled switches the tests)",
}


def check(c: Mapping[str, Any]) -> Iterable[tuple[str, str]]:
    """The (key, message) of each value Chang's controller rejects (a layer's: ``layer.key``)."""
    from .layers import LAYERS

    for key in ("k", "v_max_mm_s", "epsilon_mm", "stuck_time_s"):
        if not c[key] > 0:
            yield key, f"must be > 0, got {c[key]}"
    for name, cls in LAYERS.items():
        for key, msg in cls.problems(c.get(name) or {}):
            yield f"{name}.{key}", msg
    if c["after_target"] not in ("follow", "hold"):
        yield "after_target", f"must be 'follow' or 'hold', got {c['after_target']!r}"
    if bool(c["target_camera"]) != (c["target_px"] is not None):
        yield ("target_px" if c["target_camera"] else "target_camera",
               "target_camera and target_px go together: give both (a camera name and [u, v]) or neither")


def config_from_settings(c: Mapping[str, Any], epsilon_px: float, camera_names: tuple[str, ...] = ()):
    """The :class:`~stereo_servo.controllers.chang.config.ControllerConfig` of a scene's ``[controller]`` table
    (``camera_names``: the rig's, in order, to turn ``target_camera`` into an index)."""
    from .config import ControllerConfig
    from ...errors import ControllerError

    target = None
    if c.get("target_camera"):
        if c["target_camera"] not in camera_names:
            raise ControllerError(f"controller.target_camera {c['target_camera']!r} is not a camera of the rig; "
                                  f"allowed: {', '.join(camera_names)}")
        target = list(camera_names).index(c["target_camera"])

    from .layers import config_overrides, layers_from_settings
    from .layers.pairing import WINDOW_PX

    return ControllerConfig(
        k=c["k"],
        v_max=c["v_max_mm_s"] * 1e-3,
        epsilon_px=epsilon_px,
        window_px=max(WINDOW_PX, 2.0 * epsilon_px),
        stuck_time_s=c["stuck_time_s"],
        target_camera=target,
        target_px=tuple(c["target_px"]) if target is not None else None,
        after_target=c["after_target"],
        **config_overrides(layers_from_settings(c)),
    )


def build(model_rig, c: Mapping[str, Any], epsilon_px: float):
    from .controller import StereoServoController

    names = tuple(cam.name for cam in model_rig.cameras)
    return StereoServoController(model_rig, config=config_from_settings(c, epsilon_px, names))


KIND = ControllerKind(
    name="chang",
    description="chang_paper plus its layers (approach, pairing, learning, tangent_weight, loop_gain, gain_guard, verdict; integral off)",
    build=build,
    scene_keys=SCENE_KEYS,
    check=check,
    layers=LAYER_KEYS,
    renamed=RENAMED,
)
