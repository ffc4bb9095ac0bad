"""The controller registry: every control law a scene can name in ``controller.kind``.

A controller kind is one module that defines its controller (an object with
``start(contours)`` and ``step(y, t)``, see :class:`stereo_servo.loop.Controller`) and one
:func:`register_controller` line here. The scene loader reads each kind's own
``[controller]`` keys from the registry (next to the keys every kind shares:
:data:`COMMON_KEYS`), names the kind in its errors, and the README's key reference is generated
from it.

Built in: ``chang`` (the paper's law with the epipolar pairing; the default), ``chang_adaptive``
(the same with the image Jacobian estimated online), ``pbvs`` (Cartesian path following on the
contour reconstructed under G_q) and ``ibvs_stereo`` (point-pair stereo IBVS on epipolar matches).
"""

from __future__ import annotations

import numpy as np
from typing import Any

from ..errors import StereoServoError
from .registry import COMMON_KEYS, DEFAULT_CONTROLLER, Builder, Checker, ControllerKind

__all__ = [
    "CONTROLLERS",
    "COMMON_KEYS",
    "DEFAULT_CONTROLLER",
    "ControllerKind",
    "register_controller",
    "unregister_controller",
    "get_controller_kind",
    "build_controller",
    "default_settings",
    "Builder",
    "Checker",
]

#: kind → its entry, in the order messages list them.
CONTROLLERS: dict[str, ControllerKind] = {}


def register_controller(kind: ControllerKind, *, replace: bool = False) -> ControllerKind:
    """Add a controller kind; its keys must not shadow :data:`COMMON_KEYS`."""
    if not replace and kind.name in CONTROLLERS:
        raise StereoServoError(f"controller kind {kind.name!r} is already registered")
    clash = set(kind.scene_keys) & set(COMMON_KEYS)
    if clash:
        raise StereoServoError(f"controller kind {kind.name!r}: keys {sorted(clash)} are common to every kind")
    CONTROLLERS[kind.name] = kind
    return kind


def unregister_controller(name: str) -> None:
    """Remove a kind (tests that register their own)."""
    CONTROLLERS.pop(name, None)


def get_controller_kind(name: str) -> ControllerKind:
    """The entry for ``name``; the error lists the registered kinds."""
    try:
        return CONTROLLERS[name]
    except (KeyError, TypeError):
        raise StereoServoError(f"unknown controller kind {name!r}; allowed: {', '.join(CONTROLLERS)}") from None


def default_settings(kind: str, **values: Any) -> dict[str, Any]:
    """A ``[controller]`` table of ``kind`` with every key at its default (each layer's sub-table
    too, a layer's given keys merged into it), then ``values``
    (for building a controller without a scene, e.g. on the kinematic plant)."""
    entry = get_controller_kind(kind)
    keys = {**COMMON_KEYS, **entry.scene_keys}
    unknown = set(values) - set(keys) - set(entry.layers)
    if unknown:
        raise StereoServoError(f"controller.kind = {kind!r} has no keys {sorted(unknown)}; allowed: {', '.join(keys)}")
    out = {k: v[1] for k, v in keys.items()}
    for layer, lkeys in entry.layers.items():
        given = values.pop(layer, None) or {}
        bad = set(given) - set(lkeys)
        if bad:
            raise StereoServoError(f"controller.{layer} has no keys {sorted(bad)}; allowed: {', '.join(lkeys)}")
        out[layer] = {**{k: v[1] for k, v in lkeys.items()}, **given}
    out.update(kind=kind, **values)
    for key, msg in (entry.check(out) if entry.check is not None else ()):
        raise StereoServoError(f"controller.{key}: {msg} (controller.kind = {kind!r})")
    return out


def build_controller(scene) -> Any:
    """The scene's controller (``controller.kind``), built on its model rig G_q, not started.
    A G_q with lens distortion: the controller is built on its pinhole and fed undistorted
    images (:class:`~stereo_servo.controllers.lens_frame.Undistorting`)."""
    c = scene.settings["controller"]
    rig = scene.model_rig
    if not any(cam.has_distortion for cam in rig.cameras):
        return get_controller_kind(c["kind"]).build(rig, c, scene.epsilon_px)
    from ..camera import StereoRig
    from .lens_frame import Undistorting

    if c.get("target_camera"):  # the target pixel is picked in the measured image: the pinhole's
        cam = rig.cameras[[x.name for x in rig.cameras].index(c["target_camera"])]
        c = {**c, "target_px": [float(v) for v in cam.undistort(np.asarray(c["target_px"], float))]}
    pinhole = StereoRig(tuple(cam.pinhole for cam in rig.cameras))
    return Undistorting(get_controller_kind(c["kind"]).build(pinhole, c, scene.epsilon_px), rig)


# --- built-in kinds (one line each) -----------------------------------------------------------
from . import chang  # noqa: E402

register_controller(chang.KIND)
from . import pbvs  # noqa: E402

register_controller(pbvs.KIND)
from . import ibvs_stereo  # noqa: E402

register_controller(ibvs_stereo.KIND)
from . import chang_adaptive  # noqa: E402

register_controller(chang_adaptive.KIND)
from .chang import paper as _chang_paper  # noqa: E402

register_controller(_chang_paper.KIND)
