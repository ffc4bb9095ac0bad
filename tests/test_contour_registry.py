"""The contour registry: a kind defined outside the package (here, in the test) registers
itself and the scene loader, its errors and the key reference follow."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

from stereo_servo import contour as contour_mod
from stereo_servo.contour import CONTOUR_KINDS, REQUIRED, Contour, Line, register_contour, unregister_contour
from stereo_servo.data import scenes_dir
from stereo_servo.errors import ModelError, SceneError
from stereo_servo.scene import _CONTOUR_KEYS, reference_table, scene_from_dict

BUILTIN = ["line", "circle", "ellipse", "helix", "points"]


class Segment2(Contour):
    """A straight segment given by its midpoint and half-vector (a toy second line kind)."""

    kind = "segment2"
    closed = False
    scene_keys = {
        "midpoint_m": ("vec3", REQUIRED, "middle of the segment [m]"),
        "half_m": ("vec3", [0.0, 0.0, 0.05], "from the middle to the second end [m]"),
    }

    @classmethod
    def from_settings(cls, settings: dict) -> "Segment2":
        return cls(settings["midpoint_m"], settings["half_m"])

    def __init__(self, midpoint, half) -> None:
        self.midpoint = np.asarray(midpoint, dtype=float)
        self.half = np.asarray(half, dtype=float)
        if np.linalg.norm(self.half) < 1e-6:
            raise ModelError("segment2 half-vector must be non-zero")
        super().__init__()

    def _raw(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)[:, None]
        return self.midpoint - self.half + 2.0 * t * self.half


@pytest.fixture
def segment2():
    register_contour(Segment2)
    try:
        yield Segment2
    finally:
        unregister_contour("segment2")
    assert "segment2" not in CONTOUR_KINDS


def _line_scene_raw() -> dict:
    return tomllib.loads((scenes_dir() / "line.toml").read_text())


def _segment2_raw() -> dict:
    raw = _line_scene_raw()
    a, b = np.array(raw["contour"]["start_m"]), np.array(raw["contour"]["end_m"])
    raw["contour"] = {"kind": "segment2", "midpoint_m": list((a + b) / 2), "half_m": list((b - a) / 2)}
    return raw


def test_builtin_registry_order_and_keys():
    assert list(CONTOUR_KINDS) == BUILTIN
    assert list(_CONTOUR_KEYS) == BUILTIN
    for kind, cls in CONTOUR_KINDS.items():
        assert cls.kind == kind and _CONTOUR_KEYS[kind] is cls.scene_keys


def test_registered_kind_loads_and_matches_the_line(segment2):
    raw = _segment2_raw()
    scene = scene_from_dict(copy.deepcopy(raw), name_default="seg")  # with the reach check
    assert isinstance(scene.contour, Segment2)
    line = scene_from_dict(_line_scene_raw(), name_default="line", check_reach=False).contour
    assert isinstance(line, Line)
    assert scene.contour.length == pytest.approx(line.length, rel=1e-9)
    np.testing.assert_allclose(scene.contour.dense(1e-3), line.dense(1e-3), atol=1e-12)

    # the default of half_m is filled in
    raw["contour"].pop("half_m")
    raw["contour"]["midpoint_m"] = [0.5, 0.0, 0.4]
    s2 = scene_from_dict(raw, check_reach=False)
    np.testing.assert_allclose(s2.contour.point(0.0), [0.5, 0.0, 0.35])


def test_schema_and_errors_list_the_new_kind(segment2):
    ref = reference_table()
    assert "| `contour.(segment2) midpoint_m` | vec3 | **required** | middle of the segment [m] |" in ref
    assert "| `contour.(segment2) half_m` | vec3 | `[0.0, 0.0, 0.05]` |" in ref
    assert "line, circle, ellipse, helix, points, segment2" in ref
    assert _CONTOUR_KEYS["segment2"] is Segment2.scene_keys

    raw = _segment2_raw()
    raw["contour"]["midpoint"] = raw["contour"].pop("midpoint_m")
    with pytest.raises(SceneError, match=r"contour\.midpoint.*did you mean 'midpoint_m'.*allowed: half_m, kind, midpoint_m, tube_radius_m"):
        scene_from_dict(raw, check_reach=False)

    raw = _segment2_raw()
    raw["contour"]["half_m"] = [0.0, 0.0, 0.0]
    with pytest.raises(SceneError, match="segment2 half-vector must be non-zero"):
        scene_from_dict(raw, check_reach=False)

    raw = _line_scene_raw()
    raw["contour"]["kind"] = "nope"
    with pytest.raises(SceneError, match="allowed: line, circle, ellipse, helix, points, segment2"):
        scene_from_dict(raw, check_reach=False)


def test_unregistered_kind_is_refused():
    assert "segment2" not in CONTOUR_KINDS
    with pytest.raises(SceneError, match=r"unknown contour kind 'segment2'; allowed: line, circle, ellipse, helix, points$"):
        scene_from_dict(_segment2_raw(), check_reach=False)
    assert "segment2" not in reference_table()


def test_register_contour_checks_the_class():
    class NoKeys(Line):
        kind = "nokeys"

    with pytest.raises(ValueError, match="from_settings"):
        register_contour(NoKeys)
    with pytest.raises(ValueError, match="already registered"):
        register_contour(type("Other", (Line,), {"kind": "line", "scene_keys": {}, "from_settings": classmethod(lambda c, s: None)}))
    with pytest.raises(TypeError):
        register_contour(dict)  # type: ignore[arg-type]
    assert list(contour_mod.CONTOUR_KINDS) == BUILTIN


def test_points_with_linear_interpolation_is_a_polyline_with_corners():
    from stereo_servo.contour import Spline

    pts = [[0.45, -0.05, 0.35], [0.45, 0.05, 0.35], [0.45, 0.05, 0.45], [0.45, -0.05, 0.45]]
    sq = Spline(np.array(pts), closed=True, interpolation="linear")
    assert sq.length == pytest.approx(0.4, abs=1e-6)
    assert np.allclose(sq.point(0.05), [0.45, 0.0, 0.35])  # on the straight side, not a spline's bulge
    raw = tomllib.loads((scenes_dir() / "circle.toml").read_text())
    raw["contour"] = {"kind": "points", "points_m": pts, "closed": True, "interpolation": "quadratic"}
    with pytest.raises(SceneError, match=r"contour.*interpolation must be 'cubic' or 'linear'"):
        scene_from_dict(raw)
