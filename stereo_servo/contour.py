"""Target contours C ⊂ R³: analytic curves parametrised by arc length.

Every curve gives ``point(s)`` for arc length ``s`` ∈ [0, length] [m], a dense ordered
sampling for rendering and ground truth, and the 3-D distance from points to the curve.
Kinds: ``line`` (segment), ``circle``, ``ellipse``, ``helix`` and ``points`` (a smooth
cubic spline through listed points, open or closed).

The registry :data:`CONTOUR_KINDS` maps a scene's ``contour.kind`` to its class. Each class
declares its scene keys (``scene_keys``: key → (type, default, description), the same
tuples as :mod:`stereo_servo.scene`'s schema) and builds itself from its validated settings
(:meth:`Contour.from_settings`); :func:`register_contour` adds a kind, and the scene loader,
its errors and the README's key reference follow the registry.

Imports numpy and scipy only.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from .errors import ModelError

__all__ = [
    "Contour",
    "Line",
    "Circle",
    "Ellipse",
    "Helix",
    "Spline",
    "CONTOUR_KINDS",
    "REQUIRED",
    "register_contour",
    "unregister_contour",
]

REQUIRED = object()
"""Marks a scene key without a default (the scene schema's ``REQUIRED``)."""


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(3)
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise ModelError(f"{what} must be a non-zero vector")
    return v / n


def _plane_basis(normal: np.ndarray, major: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal (a, b) spanning the plane ⟂ normal; ``a`` along ``major`` projected."""
    n = _unit(normal, "normal")
    if major is None:
        ref = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    else:
        ref = np.asarray(major, dtype=float)
    a = ref - n * (ref @ n)
    if np.linalg.norm(a) < 1e-9:
        raise ModelError("major axis must not be parallel to the normal")
    a = a / np.linalg.norm(a)
    b = np.cross(n, a)
    return a, b


class Contour(ABC):
    """A smooth curve in R³ parametrised by arc length [m]."""

    kind: str = ""
    closed: bool = False
    #: the kind's scene keys: key → (type, default or REQUIRED, description); the types are
    #: the scene schema's ("float", "int", "str", "bool", "vec3", "vec2", "vecn", "vec3list").
    scene_keys: dict[str, tuple[str, Any, str]] = {}

    @classmethod
    def from_settings(cls, settings: dict[str, Any]) -> "Contour":
        """The contour from its validated ``[contour]`` settings (every key of
        :attr:`scene_keys` present, defaults filled; ``kind`` and ``tube_radius_m`` too).
        Raise :class:`ModelError` (or ValueError) on values the curve cannot take."""
        raise NotImplementedError(f"{cls.__name__} does not say how it is built from a scene")

    def __init__(self) -> None:
        # Dense parameter table t ↔ s for curves without closed-form arc length.
        self._t_table, self._s_table = self._arc_table()

    # --- subclasses implement a raw parametrisation t ∈ [0, 1] -------------------
    @abstractmethod
    def _raw(self, t: np.ndarray) -> np.ndarray:
        """Points (n, 3) at raw parameters t ∈ [0, 1]."""

    def _arc_table(self, n: int = 20001) -> tuple[np.ndarray, np.ndarray]:
        t = np.linspace(0.0, 1.0, n)
        p = self._raw(t)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        return t, s

    @property
    def length(self) -> float:
        """Arc length [m]."""
        return float(self._s_table[-1])

    def point(self, s: float | np.ndarray) -> np.ndarray:
        """Point(s) at arc length ``s`` [m]; (3,) for a scalar, (n, 3) for an array."""
        s_arr = np.atleast_1d(np.asarray(s, dtype=float))
        if self.closed:
            s_arr = np.mod(s_arr, self.length)
        else:
            s_arr = np.clip(s_arr, 0.0, self.length)
        t = np.interp(s_arr, self._s_table, self._t_table)
        p = self._raw(t)
        return p[0] if np.ndim(s) == 0 else p

    def dense(self, spacing: float = 5e-4) -> np.ndarray:
        """Ordered points about ``spacing`` [m] apart, (n, 3). For a closed curve the first
        point is not repeated at the end."""
        n = max(int(np.ceil(self.length / spacing)), 2)
        if self.closed:
            s = np.linspace(0.0, self.length, n, endpoint=False)
        else:
            s = np.linspace(0.0, self.length, n + 1)
        return self.point(s)

    def nearest(self, points: np.ndarray, spacing: float = 2e-4) -> tuple[np.ndarray, np.ndarray]:
        """Arc length of the nearest curve point and the distance [m], for points (..., 3).

        Exact to the chord error of a ``spacing``-sampled polyline (≪ 1 µm at 0.2 mm)."""
        P = np.asarray(points, dtype=float)
        flat = P.reshape(-1, 3)
        poly = self.polyline(spacing)
        res = [poly.nearest(p) for p in flat]
        s = np.array([r.s for r in res]).reshape(P.shape[:-1])
        d = np.array([r.distance for r in res]).reshape(P.shape[:-1])
        return s, d

    def distance(self, points: np.ndarray) -> np.ndarray:
        """3-D distance [m] from points (..., 3) to the curve."""
        return self.nearest(points)[1]

    def polyline(self, spacing: float = 2e-4):
        """The curve as a dense 3-D :class:`~stereo_servo.polyline.Polyline` (cached)."""
        from .polyline import Polyline

        cache = self.__dict__.setdefault("_polyline_by_spacing", {})
        if spacing not in cache:
            cache[spacing] = Polyline(self.dense(spacing), closed=self.closed)
        return cache[spacing]


class Line(Contour):
    """Straight segment from ``start`` to ``end`` [m]."""

    kind = "line"
    closed = False
    scene_keys = {
        "start_m": ("vec3", REQUIRED, "first end [m]"),
        "end_m": ("vec3", REQUIRED, "second end [m]"),
    }

    @classmethod
    def from_settings(cls, settings: dict[str, Any]) -> "Line":
        return cls(settings["start_m"], settings["end_m"])

    def __init__(self, start: np.ndarray, end: np.ndarray) -> None:
        self.start = np.asarray(start, dtype=float).reshape(3)
        self.end = np.asarray(end, dtype=float).reshape(3)
        if np.linalg.norm(self.end - self.start) < 1e-6:
            raise ModelError("line start and end coincide")
        super().__init__()

    def _raw(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)[:, None]
        return self.start + t * (self.end - self.start)

    @property
    def direction(self) -> np.ndarray:
        return _unit(self.end - self.start, "line direction")


class Ellipse(Contour):
    """Ellipse with ``center``, semi-axes ``semi_axes`` = (a, b) [m] in the plane ⟂ ``normal``,
    ``a`` along ``major_axis`` (projected into the plane)."""

    kind = "ellipse"
    closed = True
    scene_keys = {
        "center_m": ("vec3", REQUIRED, "centre [m]"),
        "semi_axes_m": ("vec2", REQUIRED, "semi-axes (a, b) [m]"),
        "normal": ("vec3", REQUIRED, "normal of the ellipse's plane"),
        "major_axis": ("vec3", None, "direction of the a semi-axis (projected into the plane)"),
    }

    @classmethod
    def from_settings(cls, settings: dict[str, Any]) -> "Ellipse":
        return cls(settings["center_m"], settings["semi_axes_m"], settings["normal"], settings["major_axis"])

    def __init__(
        self,
        center: np.ndarray,
        semi_axes: tuple[float, float],
        normal: np.ndarray,
        major_axis: np.ndarray | None = None,
    ) -> None:
        self.center = np.asarray(center, dtype=float).reshape(3)
        self.semi_axes = (float(semi_axes[0]), float(semi_axes[1]))
        if min(self.semi_axes) <= 0:
            raise ModelError("ellipse semi-axes must be > 0")
        self.normal = _unit(normal, "normal")
        self._a, self._b = _plane_basis(self.normal, major_axis)
        super().__init__()

    def _raw(self, t: np.ndarray) -> np.ndarray:
        th = 2.0 * np.pi * np.asarray(t, dtype=float)[:, None]
        a, b = self.semi_axes
        return self.center + a * np.cos(th) * self._a + b * np.sin(th) * self._b


class Circle(Ellipse):
    """Circle of ``radius`` [m] about ``center`` in the plane ⟂ ``normal``."""

    kind = "circle"
    scene_keys = {
        "center_m": ("vec3", REQUIRED, "centre [m]"),
        "radius_m": ("float", REQUIRED, "radius [m]"),
        "normal": ("vec3", REQUIRED, "normal of the circle's plane"),
    }

    @classmethod
    def from_settings(cls, settings: dict[str, Any]) -> "Circle":
        return cls(settings["center_m"], settings["radius_m"], settings["normal"])

    def __init__(self, center: np.ndarray, radius: float, normal: np.ndarray) -> None:
        if radius <= 0:
            raise ModelError("circle radius must be > 0")
        self.radius = float(radius)
        super().__init__(center, (radius, radius), normal)


class Helix(Contour):
    """Helix about ``axis`` through ``center`` (the middle of the helix): ``radius`` [m],
    ``pitch`` [m per turn], ``turns`` (may be fractional)."""

    kind = "helix"
    closed = False
    scene_keys = {
        "center_m": ("vec3", REQUIRED, "middle of the helix [m]"),
        "radius_m": ("float", REQUIRED, "radius [m]"),
        "pitch_m": ("float", REQUIRED, "rise per turn [m]"),
        "turns": ("float", REQUIRED, "number of turns"),
        "axis": ("vec3", [0.0, 0.0, 1.0], "helix axis"),
    }

    @classmethod
    def from_settings(cls, settings: dict[str, Any]) -> "Helix":
        return cls(settings["center_m"], settings["radius_m"], settings["pitch_m"], settings["turns"], settings["axis"])

    def __init__(
        self,
        center: np.ndarray,
        radius: float,
        pitch: float,
        turns: float,
        axis: np.ndarray = (0.0, 0.0, 1.0),
    ) -> None:
        if radius <= 0 or turns <= 0:
            raise ModelError("helix radius and turns must be > 0")
        self.center = np.asarray(center, dtype=float).reshape(3)
        self.radius, self.pitch, self.turns = float(radius), float(pitch), float(turns)
        self.axis = _unit(axis, "axis")
        self._a, self._b = _plane_basis(self.axis)
        super().__init__()

    def _raw(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)[:, None]
        th = 2.0 * np.pi * self.turns * t
        h = self.pitch * self.turns * (t - 0.5)
        return (
            self.center + self.radius * (np.cos(th) * self._a + np.sin(th) * self._b) + h * self.axis
        )


class Spline(Contour):
    """Smooth cubic spline through ``points`` (n, 3) [m], open (natural ends) or closed
    (periodic), parametrised by chord length between the points."""

    kind = "points"
    scene_keys = {
        "points_m": ("vec3list", REQUIRED, "points the curve passes through [m]"),
        "closed": ("bool", False, "close the curve (periodic spline, or a closed polygon)"),
        "interpolation": ("str", "cubic", "`cubic`: a smooth spline through the points; `linear`: straight segments "
                          "between them, a polyline with corners"),
    }

    @classmethod
    def from_settings(cls, settings: dict[str, Any]) -> "Spline":
        return cls(np.array(settings["points_m"]), closed=settings["closed"],
                   interpolation=settings.get("interpolation", "cubic"))

    def __init__(self, points: np.ndarray, closed: bool = False, interpolation: str = "cubic") -> None:
        from scipy.interpolate import CubicSpline, interp1d

        if interpolation not in ("cubic", "linear"):
            raise ModelError(f"interpolation must be 'cubic' or 'linear', got {interpolation!r}")
        self.interpolation = interpolation
        P = np.asarray(points, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3:
            raise ModelError(f"spline points must have shape (n, 3), got {P.shape}")
        min_pts = 3 if closed else 2
        if len(P) < min_pts:
            raise ModelError(f"a {'closed' if closed else 'open'} spline needs ≥ {min_pts} points")
        self.points = P
        self.closed = bool(closed)
        if self.closed:
            P = np.vstack([P, P[:1]])
        chord = np.linalg.norm(np.diff(P, axis=0), axis=1)
        if np.any(chord < 1e-9):
            raise ModelError("spline points must be distinct (consecutive points coincide)")
        u = np.concatenate([[0.0], np.cumsum(chord)])
        u /= u[-1]
        self.knots = u  # the points' parameters (a polyline's corners)
        if interpolation == "linear":
            self._cs = interp1d(u, P, axis=0, assume_sorted=True)
        else:
            self._cs = CubicSpline(u, P, bc_type="periodic" if self.closed else "natural")
        super().__init__()

    def _raw(self, t: np.ndarray) -> np.ndarray:
        return self._cs(np.asarray(t, dtype=float))


# ---------------------------------------------------------------------------------------
# The registry: contour.kind → class. Its order is the order of the README's key reference
# and of the "allowed:" lists in the scene errors.
# ---------------------------------------------------------------------------------------
CONTOUR_KINDS: dict[str, type[Contour]] = {}

_RESERVED_KEYS = ("kind", "tube_radius_m")  # the [contour] keys every kind shares (scene.py)


def register_contour(cls: type[Contour]) -> type[Contour]:
    """Add a contour class to :data:`CONTOUR_KINDS` under its ``kind``; usable as a class
    decorator. The class must set ``kind``, ``scene_keys`` and ``from_settings``."""
    kind = getattr(cls, "kind", "")
    if not (isinstance(cls, type) and issubclass(cls, Contour)):
        raise TypeError(f"a contour kind must be a Contour subclass, got {cls!r}")
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"{cls.__name__} has no kind name")
    if kind in CONTOUR_KINDS and CONTOUR_KINDS[kind] is not cls:
        raise ValueError(f"contour kind {kind!r} is already registered ({CONTOUR_KINDS[kind].__name__})")
    if "from_settings" not in vars(cls):
        raise ValueError(f"{cls.__name__} must define from_settings (how it is built from a scene)")
    keys = vars(cls).get("scene_keys")
    if not isinstance(keys, dict):
        raise ValueError(f"{cls.__name__} must declare its own scene_keys")
    for k, spec in keys.items():
        if k in _RESERVED_KEYS:
            raise ValueError(f"{cls.__name__}.scene_keys must not redefine the shared key {k!r}")
        if not (isinstance(spec, tuple) and len(spec) == 3 and isinstance(spec[0], str) and isinstance(spec[2], str)):
            raise ValueError(f"{cls.__name__}.scene_keys[{k!r}] must be (type, default, description)")
    CONTOUR_KINDS[kind] = cls
    return cls


def unregister_contour(kind: str) -> None:
    """Remove a kind from :data:`CONTOUR_KINDS` (tests, plugins)."""
    CONTOUR_KINDS.pop(kind, None)


for _cls in (Line, Circle, Ellipse, Helix, Spline):
    register_contour(_cls)
del _cls
