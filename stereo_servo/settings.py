"""Typed, frozen settings: one dataclass per scene table, built once by the scene loader.

The classes are generated from the scene schema (:data:`stereo_servo.scene.SCHEMA`, the
contour and controller registries' keys), so a key is declared once, with its type, default
and meaning; the loader validates the TOML against the schema and then builds a
:class:`SceneSettings` from the resolved tables. Read ``scene.config.episode.duration_s``
instead of ``scene.settings["episode"]["duration_s"]``: a misspelt name is an AttributeError,
and nothing can change a setting after loading (vectors are tuples). ``scene.settings`` stays the
resolved plain dict, as written to ``metrics.json``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

__all__ = ["SceneSettings", "table_class", "freeze_table"]

_TYPES = {"float": float, "float_auto": float, "int": int, "str": str, "bool": bool, "vec3": tuple, "vec2": tuple, "ivec2": tuple,
          "vecn": tuple, "vec3list": tuple}
_CLASSES: dict[tuple[str, tuple[tuple[str, str], ...]], type] = {}


def _frozen(v: Any) -> Any:
    if isinstance(v, list):
        return tuple(_frozen(x) for x in v)
    if isinstance(v, dict):
        return {k: _frozen(x) for k, x in v.items()}
    return v


def table_class(name: str, keys: Mapping[str, tuple[str, Any, str]]) -> type:
    """The frozen dataclass of one table's ``keys`` (key → (type, default, meaning)), cached
    per name and key set (a controller or contour kind has its own)."""
    sig = (name, tuple((k, v[0]) for k, v in keys.items()))
    cls = _CLASSES.get(sig)
    if cls is None:
        fields = [(k, _TYPES.get(v[0], Any) | None) for k, v in keys.items()]
        doc = "\n".join(f"{k} ({v[0]}): {v[2]}" for k, v in keys.items())
        cls = dataclasses.make_dataclass(name, fields, frozen=True, namespace={"__doc__": doc})
        _CLASSES[sig] = cls
    return cls


def freeze_table(name: str, keys: Mapping[str, tuple[str, Any, str]], values: Mapping[str, Any]):
    """An instance of :func:`table_class` from a validated table (lists become tuples)."""
    return table_class(name, keys)(**{k: _frozen(values[k]) for k in keys})


@dataclasses.dataclass(frozen=True)
class SceneSettings:
    """The validated scene, one frozen dataclass per table (``model_error`` per camera name,
    ``rig.camera`` a tuple of two)."""

    name: str
    description: str
    rig: Any
    cameras: tuple
    arm: Any
    controller: Any
    vision: Any
    episode: Any
    render: Any
    contour: Any
    model_error: Mapping[str, Any]
    model: Any  # [model]: file, a calibrated camera model in place of model_error
    part: Any  # [part]: the contour as a feature of a part (stereo_servo.props)
    props: tuple  # [[prop]]: the other objects in the cell
