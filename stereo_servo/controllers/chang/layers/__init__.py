"""Chang's repairs, each a named layer on top of the paper's law (``chang_paper``).

``chang`` is ``chang_paper`` plus these layers, in this order; each is one module here whose
frozen dataclass is its schema (every setting declared once: type, default, unit, one-line
description and value check) and whose docstring says which failure of the paper's law it
answers and cites its row of the ablation (``docs/results/ablation.json``,
``scripts/ablation.py``). A scene switches a layer in its own sub-table,
``[controller.<layer>] enabled = false``, or ``--set controller.<layer>.enabled=false``.

A layer says how it changes the controller (:meth:`Layer.overrides`: fields of
:class:`~stereo_servo.controllers.chang.config.ControllerConfig`), so the code that implements
it stays where its equation is (``approach``, ``follow``, ``law``, ``stereo_servo.pairing``,
``stereo_servo.fundamental``); the layer is the one place its settings and its switch live.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Iterable, Mapping

__all__ = ["Layer", "setting", "LAYERS", "layer_keys", "layers_from_settings", "config_overrides", "layer_tables"]


def setting(default: Any, typ: str, description: str, *, unit: str = "", check=None, allowed: str = "") -> Any:
    """A layer's setting: its default, its scene type (``"float"``, ``"bool"``, …), its unit and
    one-line description, and its value check (``check(value) -> bool``, ``allowed`` in words)."""
    return dataclasses.field(default=default, metadata={"type": typ, "unit": unit, "description": description,
                                                        "check": check, "allowed": allowed})


@dataclass(frozen=True)
class Layer:
    """One of ``chang``'s layers: ``enabled`` and the layer's own settings.

    Subclasses set :attr:`name` (the scene sub-table ``[controller.<name>]``) and
    :attr:`default_enabled`, declare their settings with :func:`setting`, and say how they change
    the paper's controller in :meth:`overrides`."""

    name: ClassVar[str] = ""
    #: whether ``chang`` runs the layer unless the scene says otherwise.
    default_enabled: ClassVar[bool] = True
    enabled: bool = True

    @classmethod
    def keys(cls) -> dict[str, tuple[str, Any, str]]:
        """The layer's scene keys: key → (type, default, description [unit])."""
        out = {"enabled": ("bool", cls.default_enabled, f"run the {cls.name} layer (false: the paper's behaviour)")}
        for f in dataclasses.fields(cls):
            if f.name == "enabled":
                continue
            unit = f" [{f.metadata['unit']}]" if f.metadata.get("unit") else ""
            out[f.name] = (f.metadata["type"], f.default, f.metadata["description"] + unit)
        return out

    @classmethod
    def problems(cls, values: Mapping[str, Any]) -> Iterable[tuple[str, str]]:
        """The (key, message) of each value the layer rejects."""
        for f in dataclasses.fields(cls):
            check = f.metadata.get("check")
            if check is not None and f.name in values and not check(values[f.name]):
                yield f.name, f"must be {f.metadata['allowed']}, got {values[f.name]!r}"

    @classmethod
    def from_table(cls, values: Mapping[str, Any]) -> "Layer":
        for key, msg in cls.problems(values):
            from ....errors import ControllerError

            raise ControllerError(f"controller.{cls.name}.{key}: {msg}")
        return cls(**{k: values[k] for k in cls.keys()})

    def overrides(self) -> dict[str, Any]:
        """ControllerConfig fields this layer sets (enabled or not: disabled, the paper's values)."""
        raise NotImplementedError


def finite_in(lo: float, hi: float, *, lo_open: bool = True, hi_open: bool = False):
    """A check: a finite number in the interval (lo, hi] (the ends as given)."""
    def ok(v: Any) -> bool:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return False
        return (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    return ok


from .approach import Approach  # noqa: E402
from .pairing import Pairing  # noqa: E402
from .learning import Learning  # noqa: E402
from .tangent_weight import TangentWeight  # noqa: E402
from .loop_gain import LoopGain  # noqa: E402
from .gain_guard import GainGuard  # noqa: E402
from .arm_jacobian import ArmJacobian  # noqa: E402
from .integral import Integral  # noqa: E402
from .verdict import Verdict  # noqa: E402

#: The layers, in the order ``chang`` stacks them (and the ablation lists them).
LAYERS: dict[str, type[Layer]] = {cls.name: cls for cls in
                                  (Approach, Pairing, Learning, TangentWeight, LoopGain, GainGuard, ArmJacobian, Integral,
                                   Verdict)}


def layer_keys() -> dict[str, dict[str, tuple[str, Any, str]]]:
    """Each layer's scene keys, by layer name."""
    return {name: cls.keys() for name, cls in LAYERS.items()}


def layer_tables() -> dict[str, dict[str, Any]]:
    """Each layer's sub-table at its defaults."""
    return {name: {k: v[1] for k, v in cls.keys().items()} for name, cls in LAYERS.items()}


def layers_from_settings(c: Mapping[str, Any]) -> dict[str, Layer]:
    """The layers of a resolved ``[controller]`` table (each sub-table filled with its defaults)."""
    return {name: cls.from_table({**{k: v[1] for k, v in cls.keys().items()}, **dict(c.get(name) or {})})
            for name, cls in LAYERS.items()}


def config_overrides(layers: Mapping[str, Layer]) -> dict[str, Any]:
    """The ControllerConfig fields the layers set, applied in order."""
    out: dict[str, Any] = {}
    for layer in layers.values():
        out.update(layer.overrides())
    return out
