"""Fuzzed scene input (hypothesis): random and mutated scene TOML and ``--set`` strings either
load or raise SceneError naming the file (and, for a bad value, the key), never another
exception type."""

from __future__ import annotations

import copy
import datetime as dt
import json
import math
import tomllib

import pytest
from hypothesis import assume, event, given, strategies as st

from stereo_servo.data import scene_files
from stereo_servo.errors import SceneError
from stereo_servo.scene import SCHEMA, load_scene, parse_override

SCENES = {p.stem: p.read_text() for p in scene_files()}
RAW = {name: tomllib.loads(text) for name, text in SCENES.items()}
KEYS = sorted({f"{t}.{k}" if t else k for t, keys in SCHEMA.items() for k in keys}
              | {"contour.kind", "contour.center_m", "contour.radius_m", "contour.start_m", "rig.camera",
                 "model_error.left.rotation_deg", "model_error.right.focal_pct"})


# ---------------------------------------------------------------------------------------
# A small TOML writer (tomllib only reads), enough for the scenes and the junk below.
# ---------------------------------------------------------------------------------------
def _key(k: str) -> str:
    return _string(k)


def _string(s: str) -> str:
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (dt.datetime, dt.date, dt.time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(d: dict, prefix: str = "") -> str:
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v, False))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v, True))
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v, many in tables:
        name = f"{prefix}.{_key(k)}" if prefix else _key(k)
        for sub in (v if many else [v]):
            out += f"\n[[{name}]]\n" if many else f"\n[{name}]\n"
            out += to_toml(sub, name)
    return out


# ---------------------------------------------------------------------------------------
# Junk values and mutations
# ---------------------------------------------------------------------------------------
scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.sampled_from([0, -1, 1, 2**63 - 1, -(2**63)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0]),
    st.text(max_size=20),
    st.text(min_size=1000, max_size=5000, alphabet=st.characters(codec="utf-8")),
    st.sampled_from(["", "line", "circle", "spiral", "ur5", "pånda", "end", "epipolar", "🙂" * 50]),
    st.dates(),
    st.datetimes(),
)
junk = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=3)),
    max_leaves=6,
) | st.just([]) | st.just({}) | st.lists(st.floats(allow_nan=True), min_size=2, max_size=4)


numbers = st.one_of(
    st.floats(-10, 10), st.floats(-1e3, 1e3), st.integers(-5, 5),
    st.sampled_from([0.0, -0.0, 1e-12, -1e-12, 1e-300, 1e300, -1e300, 1e18, 2**53 + 1, -1.0, 0.5]),
)


def _tweak(draw, v):
    """A value of the same shape with extreme numbers: the type checks pass, the value checks
    and the geometry (cameras, contour, IK) are reached."""
    if isinstance(v, bool) or not isinstance(v, (int, float, list)):
        return draw(junk)
    if isinstance(v, list):
        if not v or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return draw(junk)
        v = list(v)
        for i in draw(st.lists(st.integers(0, len(v) - 1), min_size=1, max_size=len(v))):
            x = draw(numbers)
            v[i] = int(x) if isinstance(v[i], int) and abs(x) < 2**62 else x
        return v
    x = draw(numbers)
    return int(x) if isinstance(v, int) and abs(x) < 2**62 else x


def _paths(d, prefix=()):
    """Every (path, value) in a nested dict/list structure."""
    for k, v in (d.items() if isinstance(d, dict) else enumerate(d)):
        yield prefix + (k,), v
        if isinstance(v, (dict, list)):
            yield from _paths(v, prefix + (k,))


def _node(d, path):
    for k in path:
        d = d[k]
    return d


@st.composite
def mutated_scene(draw):
    name = draw(st.sampled_from(sorted(RAW)))
    raw = copy.deepcopy(RAW[name])
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p, _ in _paths(raw)]
        what = draw(st.sampled_from(["replace", "tweak", "tweak", "tweak", "delete", "insert", "kind"]))
        if what == "kind" and isinstance(raw.get("contour"), dict):
            raw["contour"]["kind"] = draw(st.sampled_from(["line", "circle", "ellipse", "helix", "points", "spline", ""]))
            continue
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = _node(raw, path[:-1])
        if what == "replace":
            parent[path[-1]] = draw(junk)
        elif what == "tweak":
            parent[path[-1]] = _tweak(draw, parent[path[-1]])
        elif what == "delete":
            del parent[path[-1]]
        else:
            target = parent if isinstance(parent, dict) else raw
            target[draw(st.text(min_size=1, max_size=30) | st.sampled_from(["ké", "名前", "k" * 300]))] = draw(junk)
    return name, raw


def check_error(exc: SceneError, path: str, key_required: bool) -> None:
    assert exc.path == path and str(exc).startswith(path)
    if key_required:
        assert exc.key, f"no key named in {exc}"
    assert "\n" not in str(exc).split(": ", 1)[0]


@given(mutated_scene())
def test_mutated_scene_loads_or_names_file_and_key(tmp_path_factory, case):
    name, raw = case
    text = to_toml(raw)
    try:
        reparsed = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        assume(False)  # a structure TOML cannot say (e.g. a table inside an inline array of numbers)
    p = tmp_path_factory.mktemp("scene") / f"{name}.toml"
    p.write_text(text, encoding="utf-8")
    try:
        load_scene(p)
        event("loaded")
    except SceneError as exc:
        event(f"SceneError at {exc.key}")
        check_error(exc, str(p), key_required=bool(reparsed))


@given(st.sampled_from(sorted(SCENES)), st.data())
def test_corrupted_scene_text_loads_or_names_the_file(tmp_path_factory, name, data):
    b = bytearray(SCENES[name].encode())
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(b) - 1))
        op = data.draw(st.sampled_from(["flip", "delete", "insert", "truncate"]))
        if op == "flip":
            b[i] = data.draw(st.integers(0, 255))
        elif op == "delete":
            del b[i : i + data.draw(st.integers(1, 40))]
        elif op == "insert":
            b[i:i] = data.draw(st.binary(max_size=12) | st.sampled_from([b"\xff\xfe", b"nan", b"[", b"\x00", "é".encode()]))
        else:
            del b[i:]
        if not b:
            break
    p = tmp_path_factory.mktemp("scene") / f"{name}.toml"
    p.write_bytes(bytes(b))
    try:
        load_scene(p)
    except SceneError as exc:
        check_error(exc, str(p), key_required=False)


override_text = st.one_of(
    st.text(max_size=60),
    st.builds(lambda k, v: f"{k}={v}", st.sampled_from(KEYS) | st.text(max_size=20), st.text(max_size=30)),
    st.builds(lambda k, v: f"{k}={_value(v)}", st.sampled_from(KEYS), junk),
    st.builds(lambda k, v: f"{k}.{v}=1", st.sampled_from(KEYS), st.text(max_size=10)),
)


@given(st.lists(override_text, min_size=1, max_size=3))
def test_set_strings_load_or_name_the_override(overrides):
    try:
        load_scene("line", overrides)
    except SceneError as exc:
        assert exc.path.endswith("line.toml") or exc.path == "<overrides>", exc
        if exc.path == "<overrides>":  # a malformed override: the error quotes it
            assert exc.key is not None and any(exc.key in o for o in overrides), (exc.key, overrides)
        else:  # a bad value or an unknown key: the error names it, in a table the user set
            tops = {o.split("=", 1)[0].strip().split(".")[0] for o in overrides if "=" in o}
            assert exc.key and exc.key.split(".")[0] in tops, (exc.key, overrides)
            assert exc.key in str(exc), exc


@pytest.mark.parametrize(
    "text,key",
    [
        ("episode.seed=-1", "episode.seed"),
        ("rig.resolution=[100000, 100000]", "rig.resolution"),
        ("rig.camera.name=x", "rig.camera.name"),
        ("description.x=1", "description.x"),
        ("vision=3", "vision"),
        ("contour.kind=\"spiral\"", "contour.kind"),
        # found by the fuzzers and fixed (README, "Reliability"): each raised another exception
        ("contour.kind=[\"circle\"]", "contour.kind"),  # a list as the kind: TypeError
        ("model_error.left=3", "model_error.left"),  # a non-table sub-table: AttributeError
        ("rig.resolution=[8193, 960]", "rig.resolution"),  # over 8192 px
        ("=1", "=1"),  # an empty key
        ("a..b=1", "a..b=1"),  # an empty dotted part
    ],
)
def test_examples_of_bad_overrides(text, key):
    with pytest.raises(SceneError) as info:
        load_scene("line", [text])
    assert info.value.key == key, info.value


@pytest.mark.parametrize("radius_m", [1e9, 1e-6])
def test_a_contour_of_absurd_size_is_refused_with_its_length(radius_m):
    """Found by the fuzzer: numpy and scipy raised ValueError/OverflowError on such curves."""
    with pytest.raises(SceneError, match=r"length must be in \[5 mm, 20 m\]") as info:
        load_scene("circle", [f"contour.radius_m={radius_m}"])
    assert info.value.key == "contour", info.value


def test_non_finite_spline_points_are_refused(tmp_path):
    """Found by the fuzzer: a NaN among the points went on into the spline fit."""
    text = SCENES["line"].split("[contour]")[0] + (
        "[contour]\nkind = \"points\"\n"
        "points_m = [[0.47, -0.07, 0.30], [0.5, nan, 0.4], [0.53, 0.06, 0.50], [0.5, 0.1, 0.45]]\n"
        + "[arm]" + SCENES["line"].split("[arm]", 1)[1])
    p = tmp_path / "nan_points.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(SceneError) as info:
        load_scene(p)
    assert info.value.key == "contour.points_m" and "nan_points.toml" in info.value.path, info.value


def test_a_start_far_beyond_any_arm_is_refused_for_its_auto_duration():
    """Found by the fuzzer: arm.initial_tip_m with 1.3e154 made the auto duration's distance to
    the contour overflow in the polyline's nearest point (ModelError, not a SceneError)."""
    with pytest.raises(SceneError, match=r"auto") as info:
        load_scene("circle_rotated", ["arm.initial_tip_m=[1.34e154, 0.12, 0.42]"])
    assert info.value.key == "arm.initial_tip_m", info.value
    assert load_scene("circle_rotated", ["arm.initial_tip_m=[1.34e154, 0.12, 0.42]", "episode.duration_s=30"])


def test_a_camera_1e300_m_off_is_refused_as_out_of_view():
    """Found by the fuzzer: a camera at z = 1e300 m projected the contour to values that
    overflowed scipy's tree in the image-shape check (ValueError); the view check comes first."""
    with pytest.raises(SceneError, match=r"leaves camera 'right'") as info:
        load_scene("circle_rotated", ["rig.camera.right.position_m=[1.45, 0.2, 1e300]"])
    assert info.value.key == "contour", info.value


def test_invalid_utf8_names_the_file_and_the_line(tmp_path):
    """Found by the fuzzer: invalid UTF-8 raised UnicodeDecodeError."""
    p = tmp_path / "bad.toml"
    p.write_bytes(SCENES["line"].encode("utf-8").replace(b"[contour]", b"[cont\xffour]", 1))
    line = SCENES["line"].split("[contour]")[0].count("\n") + 1
    with pytest.raises(SceneError, match=rf"not UTF-8 text: byte 0xff at line {line}") as info:
        load_scene(p)
    assert info.value.path.endswith("bad.toml")


def test_override_value_with_a_newline_is_refused():
    with pytest.raises(SceneError, match="one line"):
        parse_override("controller.k=1\nepisode.seed = 3")
