"""What a controller kind is (:class:`ControllerKind`) and the keys every kind reads
(:data:`COMMON_KEYS`): the registry's vocabulary, a leaf module the kinds import (never the
registry package itself, which imports them)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

__all__ = ["ControllerKind", "COMMON_KEYS", "DEFAULT_CONTROLLER", "Builder", "Checker"]

#: Scene keys of the ``[controller]`` table that every kind reads (type, default, meaning).
COMMON_KEYS: dict[str, tuple[str, Any, str]] = {
    "kind": ("str", "chang", "the controller, one of the registry `stereo_servo.controllers.CONTROLLERS` (built in: see below)"),
    "k": ("float", 20.0, "gain k of the saturated law (eq. 10) [1/s]"),
    "v_max_mm_s": ("float", 50.0, "maximum tip speed v_max [mm/s]"),
    "epsilon_mm": ("float", 0.02, "falsifier radius ε on the image plane [mm] (converted to px by the pixel size)"),
    "stuck_time_s": ("float", 2.0, "no progress for this long ends the episode `stuck` [s]"),
}

DEFAULT_CONTROLLER = "chang"

#: ``build(model_rig, settings, epsilon_px)`` → a controller, not yet started. ``settings`` is
#: the scene's validated ``[controller]`` table (the common keys and the kind's own, defaults
#: filled in); ``epsilon_px`` is ε converted to pixels with the model camera's pixel size.
Builder = Callable[[Any, Mapping[str, Any], float], Any]
#: ``check(settings)`` → the (key, message) pairs of the values this kind rejects (none: valid).
Checker = Callable[[Mapping[str, Any]], Iterable[tuple[str, str]]]


@dataclass(frozen=True)
class ControllerKind:
    """One registered controller kind.

    Attributes:
        name: the value of ``controller.kind``.
        description: one line for the README and ``stereo-servo list``.
        scene_keys: this kind's own ``[controller]`` keys, key → (type, default, meaning).
        build: see :data:`Builder`.
        check: see :data:`Checker` (value checks beyond the types; ``None``: none).
        layers: the kind's layer sub-tables, layer → keys (``[controller.<layer>]``).
        renamed: keys the kind no longer has → what replaced them.
    """

    name: str
    description: str
    build: Builder
    scene_keys: dict[str, tuple[str, Any, str]] = field(default_factory=dict)
    check: Checker | None = None
    #: sub-tables ``[controller.<layer>]``: layer → its keys (type, default, meaning).
    layers: Mapping[str, dict[str, tuple[str, Any, str]]] = field(default_factory=dict)
    #: keys this kind no longer has → what replaced them (named in the error).
    renamed: Mapping[str, str] = field(default_factory=dict)


