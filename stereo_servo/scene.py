"""Scene files: a human-readable TOML description of one experiment.

A scene gives the camera rig, the target contour, the arm's initial configuration, the
controller's calibration errors (the approximate model G_q), the controller gains and the
episode settings. :func:`load_scene` validates every key (unknown or misspelt keys, wrong
types, bad values, a contour out of view or out of reach) and raises :class:`SceneError`
naming the file, the key and what is allowed.

Keys carry their units in their names (``_m``, ``_mm``, ``_deg``, ``_s``, ``_hz``, ``_px``);
internally everything is SI. The README has the full reference table (generated from
:data:`SCHEMA` by ``scripts/scene_reference.py``).
"""

from __future__ import annotations

import copy
import difflib
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .camera import CameraSpec, StereoRig, look_at_rotation, rotation_about
from .contour import CONTOUR_KINDS, REQUIRED, Contour
from .errors import ModelError, SceneError, StereoServoError
from .robots import DEFAULT_ROBOT, ROBOTS
from .controllers import COMMON_KEYS, CONTROLLERS, DEFAULT_CONTROLLER
from .data import scene_files, scenes_dir
from .props import PART_KEYS, PROP_KEYS
from .settings import SceneSettings, freeze_table

__all__ = ["Scene", "StartPose", "load_scene", "list_scenes", "resolve_scene_path", "resolve_start", "SCHEMA", "parse_override"]


# ---------------------------------------------------------------------------------------
# Schema: key → (type, default, description). ``REQUIRED`` marks keys without a default.
# Types: "float", "int", "str", "bool", "vec3", "vec2", "vec5", "ivec2", "vec3list", "table".
# ---------------------------------------------------------------------------------------
# REQUIRED is the contour module's marker (imported above), shared with the contour classes'
# own ``scene_keys``.

_CAMERA_KEYS: dict[str, tuple[str, Any, str]] = {
    "name": ("str", REQUIRED, "camera name (also the MuJoCo camera's name)"),
    "position_m": ("vec3", REQUIRED, "optical centre in the world frame [m]"),
    "look_at_m": ("vec3", None, "world point on the optical axis [m] (give this or direction)"),
    "direction": ("vec3", None, "optical-axis direction in world (give this or look_at_m)"),
    "up": ("vec3", [0.0, 0.0, 1.0], "world direction that appears up in the image"),
    "rotate_deg": (
        "vec3",
        [0.0, 0.0, 0.0],
        "extra rotation about the camera's own i (right), j (down), k (forward) axes, applied "
        "in that order after look_at/direction [deg]; +j pans towards the image's right",
    ),
    "focal_length_mm": ("float", None, "per-camera focal length [mm] (default: rig's)"),
    "sensor_size_mm": ("vec2", None, "per-camera sensor (width, height) [mm] (default: rig's)"),
    "distortion": ("vec5", [0.0, 0.0, 0.0, 0.0, 0.0],
                   "the lens's distortion, OpenCV's [k1, k2, p1, p2, k3] (zeros: a pinhole); the render is remapped"),
}

#: ``[render.sensor_noise]``: the camera's sensor (stereo_servo.sensors.add_sensor_noise).
_SENSOR_NOISE_KEYS: dict[str, tuple[str, Any, str]] = {
    "full_well_e": ("float", 0.0, "electrons at a pixel's full scale (the render's 255); shot noise is their Poisson noise (0: no sensor noise) [e-]"),
    "read_noise_e": ("float", 0.0, "read noise, Gaussian, per pixel and frame [e- rms]"),
    "bits": ("int", 8, "the ADC's bits: the signal is quantised to 2^bits levels (then shown as 8-bit)"),
}

_MODEL_ERROR_KEYS: dict[str, tuple[str, Any, str]] = {
    "rotation_deg": ("float", 0.0, "rotation error of the model camera [deg]"),
    "rotation_axis": ("vec3", [0.0, 1.0, 0.0], "axis of the rotation error, in the true camera's frame (i, j, k)"),
    "position_mm": ("vec3", [0.0, 0.0, 0.0], "position error of the model camera, world frame [mm]"),
    "focal_pct": ("float", 0.0, "focal-length error [%]"),
    "principal_px": ("vec2", [0.0, 0.0], "principal-point error [px]"),
    "pinhole": ("bool", False, "the model camera is the pinhole of the true one: G_q ignores the lens's distortion"),
}

class _ContourKeys(Mapping):
    """kind → that kind's scene keys, read live from the registry
    :data:`stereo_servo.contour.CONTOUR_KINDS` (each class's ``scene_keys``)."""

    def __getitem__(self, kind: str) -> dict[str, tuple[str, Any, str]]:
        return CONTOUR_KINDS[kind].scene_keys

    def __iter__(self) -> Iterator[str]:
        return iter(list(CONTOUR_KINDS))

    def __len__(self) -> int:
        return len(CONTOUR_KINDS)


_CONTOUR_KEYS: Mapping[str, dict[str, tuple[str, Any, str]]] = _ContourKeys()


class _ControllerKeys(Mapping):
    """The ``[controller]`` keys of every kind, read live from the controller registry
    (:data:`stereo_servo.controllers.CONTROLLERS`): the common keys, then each kind's own (a
    scene is checked against the common keys and its own kind's only)."""

    def _all(self) -> dict[str, tuple[str, Any, str]]:
        out = dict(COMMON_KEYS)
        for kind in CONTROLLERS.values():
            for k, v in kind.scene_keys.items():
                out.setdefault(k, v)
        return out

    def for_kind(self, kind: str) -> dict[str, tuple[str, Any, str]]:
        return {**COMMON_KEYS, **CONTROLLERS[kind].scene_keys}

    def __getitem__(self, key: str) -> tuple[str, Any, str]:
        return self._all()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())


def _contour_common() -> dict[str, tuple[str, Any, str]]:
    """The [contour] keys every kind shares (``kind`` lists the registered kinds)."""
    return {
        "kind": ("str", REQUIRED, "one of: " + ", ".join(CONTOUR_KINDS)),
        "tube_radius_m": ("float", 0.0012, "radius of the rendered tube [m]"),
    }

SCHEMA: dict[str, dict[str, tuple[str, Any, str]]] = {
    "": {
        "name": ("str", None, "scene name (default: the file's stem)"),
        "description": ("str", "", "one-line description (shown by `stereo-servo list`)"),
    },
    "rig": {
        "focal_length_mm": ("float", 12.0, "focal length of both cameras [mm]"),
        "sensor_size_mm": ("vec2", [8.8, 6.6], "sensor (width, height) [mm] (2/3-inch)"),
        "resolution": ("ivec2", [1280, 960], "image (width, height) [px]"),
        "margin_px": ("float", 8.0, "the contour and the start must be this far inside both images [px]"),
    },
    "arm": {
        "robot": ("str", DEFAULT_ROBOT, "the arm, one of: " + ", ".join(ROBOTS) + " (the registry `stereo_servo.robots.ROBOTS`)"),
        "initial_tip_m": ("vec3", None, "start tip position [m], solved by IK (or give initial_q_rad)"),
        "initial_q_rad": ("vecn", None, "start joint configuration [rad] (one value per arm joint: 6 for the UR5, 7 for the Panda)"),
        "tool_axis": ("vec3", [1.0, 0.0, 0.0], "world direction of the tool (the flange's +z) to keep"),
    },
    "controller": _ControllerKeys(),  # the common keys and the kind's own (the registry)
    "vision": {
        "noise_sigma": ("float", 0.0, "Gaussian pixel noise added to rendered images [grey levels]"),
        "stated_noise_px": ("float_auto", "auto", "the 1σ error the vision states for its tip pixels and its contour images across the curve, which the controller's epipolar matching threshold (σ / 0.25 px, in [0.1, 0.2]) and target band (2σ) follow [px]; `auto`: the pipeline's error as scripts/bench_vision.py measures it, 0.04 px with 4× anti-aliased renders, 0.07 px with fewer samples (resolved at load; stating 0.05 matches only down to the sine 0.2)"),
        "capture": ("str", "start", "where the t = 0 contour capture (M(0)) is taken: `start` (the arm at its start pose, possibly hiding part of the contour) or `survey` (the arm moved clear of both views for the capture, then back)"),
        "max_bridge_px": ("float", 80.0, "a contour image split at t = 0 by an occluder (the arm) is joined into one curve across gaps up to this long, the bridged stretches counted as unverified (0: never join; the episode then needs one whole curve per image) [px]"),
        "bridge_confirm_px": ("float", 0.5, "a bridged stretch is looked at again 0.5 s in (the wait doubling after each look that does not confirm it) once the tip is clear of it, and counts as observed when the centreline then seen runs along the whole bridge within this distance (0: never looked at again; it stays unverified) [px]"),
        "min_tip_arc_deg": ("float", 300.0, "a tip centre fitted to less than this arc of its outline (a partly hidden disk) is a weak measurement [deg]"),
        "max_weak_tip_fraction": ("float", 0.2, "more of the following steps than this with a weak tip measurement in either image turns `completed` into `ambiguous` (a persistently half-hidden tip biases the fit; brief ones, where the tube crosses in front of the tip, average out: 8% on `knot`)"),
    },
    "episode": {
        "duration_s": ("float_auto", "auto", "maximum episode length [s], or `auto`: the start tip's distance to the contour plus the contour's length, at 10 mm/s, plus 5 s (a controller that approaches and follows at 10 mm/s or faster finishes; resolved at load, the number is in metrics.json's settings)"),
        "control_rate_hz": ("float", 30.0, "camera and controller rate [Hz]"),
        "physics_dt_s": ("float", 0.002, "physics step [s]"),
        "tip_lost_timeout_s": ("float", 0.5, "how long the tip may stay unseen before `tip_lost` [s]"),
        "unseen_tip": ("str", "hold", "while the tip is unseen in an image: `hold` the arm, or `coast` on the last command (leaves an occluder that moves with the arm behind)"),
        "seed": ("int", 0, "random seed (pixel noise)"),
        "stop_at_completion": ("bool", True, "end the episode when the contour is completed (false: hold until duration_s)"),
        "plant_noise_px": ("float", 0.0, "on the kinematic plant only (`sweep --plant`, `simulate_scene`): Gaussian noise on each pixel coordinate its ideal sensor measures [px]; the rendered loop's noise comes from its images"),
    },
    "part": PART_KEYS,  # a part under the contour (stereo_servo.props)
    "model": {
        "file": ("str", "", "a camera model file written by `stereo-servo calibrate` (a path relative to the scene file; one given by `--set`, to the working directory): the controller's approximate model G_q is that model, in place of model_error's hand-set errors"),
    },
    "render": {
        "samples": ("int", 4, "multisample anti-aliasing of every frame (4: like a sensor's pixel-area integration, halves the vision's errors; 0: crisp edges, about 2× faster on CPU)"),
        "capture_samples": ("int", 4, "anti-aliasing of the one t = 0 frame the contours are captured from"),
        "shadows": ("bool", False, "shadow-casting light (about 7× slower on CPU)"),
        "clutter": ("bool", False, "a standard cell around the scene (stereo_servo.props.clutter_props): a speckled bench under the contour, a light wall behind the robot, a blue bin, a yellow box and a white can"),
        "exposure_ms": ("float", 0.0, "the cameras' exposure [ms]: each image is the average of renders at the physics sub-steps inside the exposure that ends at its capture (motion blur, trapezoid weights; 0: an instant; at most the control period; the two cameras' windows then render one after the other)"),
        "light_level": ("float", 1.0, "the lighting's level: the key light's and the camera-side headlight's intensity × this, in (0, 3] (the contour's tube glows by itself)"),
        "light_direction": ("vec3", [-0.5, 0.0, -1.0], "the key light's direction in the world frame (a directional light)"),
        "light_level_end": ("float", 0.0, "a slow change of the lighting: its level at episode.duration_s, reached linearly from light_level (0: no change; the video keeps the start's lighting)"),
        "light_direction_end": ("vec3", [0.0, 0.0, 0.0], "… and the key light's direction then, turned to uniformly from light_direction (zeros: no change)"),
        "floor": ("bool", True, "draw a floor"),
        "roi": ("bool", True, "after t = 0 each camera renders only a window around the predicted tip (a region-of-interest readout, same intrinsics), and a full frame when the tip nears the window's side or is lost; false: full frames every step"),
        "roi_px": ("int", 0, "side of the window [px], at least the tip search's window plus the tip's motion per step (0: a tenth of the image width, 128 px at 1280×960)"),
        "video_scale": ("float", 0.5, "the video's frames, rendered apart from the control path, at this fraction of the camera resolution, in (0, 1]"),
        "parallel": ("str", "auto", "render the two cameras' windows at once, each in a thread with its own GL context (the same images, sooner): `auto` (on with MUJOCO_GL=egl or osmesa and a model without flexes or plugins), `on` or `off`"),
    },
}
_CONTOUR_LENGTH_M = (5e-3, 20.0)  # [m] shortest and longest contour accepted
_MAX_TUBE_RADIUS_M = 0.05
#: ``controller.target_px`` may lie at most this fraction of the image diagonal from the
#: contour's image (32 px at 1280×960): a click on the curve is a few pixels off it, and the
#: nearest contour point to a pixel far off is ill-conditioned (700 px off the shipped circle,
#: the segmented and the true contour put it 1.2 px apart along the curve).
TARGET_MAX_OFFSET_DIAGONAL = 0.02
#: Field of view accepted on each axis [deg]: from a long telephoto to a wide angle a pinhole
#: render and OpenCV's distortion model still describe (a fisheye needs another lens model).
FOV_RANGE_DEG = (0.5, 150.0)
_MAX_RESOLUTION = 8192  # [px] per side: beyond any offscreen buffer MuJoCo gives on a CPU
_TABLES = {"rig", "arm", "controller", "vision", "episode", "render", "contour", "model_error", "model", "part", "prop"}


def _err(path: str, key: str | None, msg: str) -> SceneError:
    return SceneError(path, key, msg)


def _unknown_key(path: str, prefix: str, key: str, allowed: list[str]) -> SceneError:
    full = f"{prefix}.{key}" if prefix else key
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    return _err(path, full, f"unknown key{hint}; allowed: {', '.join(sorted(allowed))}")


def _coerce(path: str, key: str, typ: str, value: Any) -> Any:
    """Check and convert one value; raise SceneError naming the key and the expected type."""

    def bad(expect: str) -> SceneError:
        return _err(path, key, f"expected {expect}, got {value!r} ({type(value).__name__})")

    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if typ in ("float", "float_auto"):
        if typ == "float_auto" and value == "auto":
            return value
        if not number(value) or not np.isfinite(value):
            raise bad("a finite number" + (' or "auto"' if typ == "float_auto" else ""))
        return float(value)
    if typ == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            raise bad("an integer")
        return int(value)
    if typ == "str":
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if typ == "bool":
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if typ in ("vec3", "vec2", "vec5", "ivec2", "vecn"):
        n = {"vec3": 3, "vec2": 2, "vec5": 5, "ivec2": 2, "vecn": None}[typ]
        ok = isinstance(value, list) and all(number(v) for v in value)
        if not ok or (n is not None and len(value) != n):
            raise bad(f"a list of {n if n else 'some'} numbers")
        if typ == "ivec2":
            if not all(isinstance(v, int) and v > 0 for v in value):
                raise bad("a list of 2 positive integers")
            return [int(v) for v in value]
        if not all(np.isfinite(v) for v in value):
            raise bad("finite numbers")
        return [float(v) for v in value]
    if typ == "vec3list":
        if not isinstance(value, list) or not all(
            isinstance(p, list) and len(p) == 3 and all(number(v) for v in p) for p in value
        ):
            raise bad("a list of [x, y, z] points")
        if not all(np.isfinite(v) for p in value for v in p):
            raise bad("finite numbers")
        return [[float(v) for v in p] for p in value]
    raise AssertionError(f"unknown schema type {typ}")


def _check_table(path: str, prefix: str, raw: dict, keys: dict[str, tuple[str, Any, str]]) -> dict:
    if not isinstance(raw, dict):
        raise _err(path, prefix or None, f"expected a table, got {raw!r:.60} ({type(raw).__name__})")
    out: dict[str, Any] = {}
    for k, v in raw.items():
        if k not in keys:
            raise _unknown_key(path, prefix, k, list(keys))
        out[k] = _coerce(path, f"{prefix}.{k}" if prefix else k, keys[k][0], v)
    for k, (_, default, _) in keys.items():
        if k not in out:
            if default is REQUIRED:
                raise _err(path, f"{prefix}.{k}" if prefix else k, "missing required key")
            out[k] = copy.deepcopy(default)
    return out


def _read_toml(p: Path) -> dict:
    """The parsed TOML of a scene file; SceneError (naming the file and where) if it cannot be
    read, is not UTF-8 or is not TOML."""
    spath = str(p)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise _err(spath, None, f"cannot read the file: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise _err(spath, None, f"not UTF-8 text: byte {data[exc.start]:#04x} at line {line} (TOML files are UTF-8)") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _err(spath, None, f"not valid TOML: {exc}") from None


def parse_override(text: str) -> tuple[str, Any]:
    """``"controller.k=10"`` → ``("controller.k", 10)``; values are TOML (strings may be bare)."""
    if not isinstance(text, str) or "=" not in text:
        raise _err("<overrides>", str(text), "an override must look like key=value, e.g. controller.k=10")
    key, value = text.split("=", 1)
    key, value = key.strip(), value.strip()
    if "\n" in value or "\r" in value or "\n" in key or "\r" in key:
        raise _err("<overrides>", key.splitlines()[0] if key else key, "an override must be one line (key=value)")
    if not key or any(not part.strip() for part in key.split(".")):
        raise _err("<overrides>", str(text), "an override's key must be dotted names, e.g. controller.k=10")
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value  # a bare string such as contour.kind=circle
    return key, parsed


def _apply_overrides(raw: dict, overrides: dict[str, Any]) -> dict:
    """Set dotted keys in a copy of the raw table; validation then checks them like file keys.
    An array of tables is entered by an entry's ``name``: ``rig.camera.left.distortion``."""
    raw = copy.deepcopy(raw)
    for dotted, value in overrides.items():
        *tables, leaf = dotted.split(".")
        node = raw
        entering: str | None = None  # the array of tables the previous name led into
        for t in tables:
            if isinstance(node, list):
                named = [e for e in node if isinstance(e, dict) and e.get("name") == t]
                if not named:
                    names = [e.get("name") for e in node if isinstance(e, dict)]
                    raise _err("<overrides>", dotted, f"'{entering}' has no entry named '{t}'; allowed: "
                               f"{', '.join(map(str, names))}")
                node = named[0]
                continue
            node = node.setdefault(t, {})
            entering = t
            if not isinstance(node, (dict, list)) or (isinstance(node, list) and not all(isinstance(e, dict) for e in node)):
                raise _err("<overrides>", dotted, f"'{t}' is not a table")
        if isinstance(node, list):
            raise _err("<overrides>", dotted, f"'{entering}' is an array of tables: name an entry, e.g. "
                       f"{dotted.rsplit('.', 1)[0]}.<name>.{leaf}")
        node[leaf] = value
    return raw


# ---------------------------------------------------------------------------------------
@dataclass
class Scene:
    """A validated scene: the true rig, the controller's model rig G_q, the contour and the
    settings. ``settings`` is the fully resolved table (defaults filled in), as written to
    ``metrics.json``."""

    name: str
    path: Path | None
    description: str
    rig: StereoRig  # the true cameras (simulator, ground truth)
    model_rig: StereoRig  # G_q: what the controller believes
    contour: Contour
    settings: dict[str, Any] = field(repr=False)
    config: SceneSettings | None = field(default=None, repr=False)  # the typed, frozen view of settings
    check_reach: bool = field(default=True, repr=False)  # resolve_start also checks the contour's reach
    _start: StartPose | None = field(default=None, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict[str, Any]:
        # the typed view's classes are built per key set (settings.table_class) and cannot be
        # pickled by name: it is rebuilt from the resolved settings on load (a video process)
        state = dict(self.__dict__)
        state["config"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.config = _typed(self.settings)

    @property
    def start(self) -> "StartPose":
        """The start configuration, resolved once by :func:`resolve_start` (IK from
        ``arm.initial_tip_m``, the view and reach checks) the first time it is asked for."""
        if self._start is None:
            self._start = resolve_start(self, check_reach=self.check_reach)
        return self._start

    @property
    def initial_q(self) -> np.ndarray:
        """The arm's start joint configuration [rad] (:attr:`start`)."""
        return self.start.q

    @property
    def resolution(self) -> tuple[int, int]:
        return tuple(self.settings["rig"]["resolution"])  # type: ignore[return-value]

    @property
    def epsilon_px(self) -> float:
        """ε converted from image-plane mm to pixels with the model camera's pixel size."""
        px_mm = self.model_rig.cameras[0].pixel_size[0] * 1e3
        return self.settings["controller"]["epsilon_mm"] / px_mm

    @property
    def robot(self) -> str:
        """The arm's name in the robot registry (``arm.robot``)."""
        return self.settings["arm"]["robot"]

    @property
    def tool_axis(self) -> np.ndarray:
        a = np.asarray(self.settings["arm"]["tool_axis"], float)
        return a / np.linalg.norm(a)


def _make_camera(path: str, idx: int, cam: dict, rig: dict) -> CameraSpec:
    prefix = f"rig.camera[{idx}]"
    pos = np.array(cam["position_m"])
    if (cam["look_at_m"] is None) == (cam["direction"] is None):
        raise _err(path, prefix, "give exactly one of look_at_m or direction")
    target = np.array(cam["look_at_m"]) if cam["look_at_m"] is not None else pos + np.array(cam["direction"])
    try:
        R = look_at_rotation(pos, target, cam["up"])
    except ModelError as exc:
        raise _err(path, prefix, str(exc)) from None
    for axis_idx, angle in enumerate(cam["rotate_deg"]):
        if angle:
            R = rotation_about(R[:, axis_idx], np.radians(angle)) @ R
    f_mm = cam["focal_length_mm"] if cam["focal_length_mm"] is not None else rig["focal_length_mm"]
    sensor = cam["sensor_size_mm"] if cam["sensor_size_mm"] is not None else rig["sensor_size_mm"]
    if f_mm <= 0:
        raise _err(path, f"{prefix}.focal_length_mm", f"must be > 0, got {f_mm}")
    if min(sensor) <= 0:
        raise _err(path, f"{prefix}.sensor_size_mm", f"must be > 0, got {sensor}")
    fov_deg = [float(np.degrees(2.0 * np.arctan2(0.5 * side, f_mm))) for side in sensor]
    if not all(FOV_RANGE_DEG[0] <= fov <= FOV_RANGE_DEG[1] for fov in fov_deg):
        key = f"{prefix}.sensor_size_mm" if cam["sensor_size_mm"] is not None else "rig.sensor_size_mm"
        raise _err(path, key,
                   f"with focal_length_mm = {f_mm:g} the sensor {list(sensor)} gives a field of view of "
                   f"{fov_deg[0]:.3g}° × {fov_deg[1]:.3g}°; allowed: {FOV_RANGE_DEG[0]:g}° to {FOV_RANGE_DEG[1]:g}° "
                   "on each axis (check focal_length_mm and sensor_size_mm)")
    spec = CameraSpec(
        name=cam["name"],
        position=pos,
        rotation=R,
        focal_length=f_mm * 1e-3,
        sensor_size=(sensor[0] * 1e-3, sensor[1] * 1e-3),
        resolution=tuple(rig["resolution"]),
        distortion=tuple(cam["distortion"]),
    )
    if spec.has_distortion:
        from .lens import fold_reason

        why = fold_reason(spec.distortion, spec.K, spec.resolution)
        if why is not None:
            raise _err(path, f"{prefix}.distortion", f"camera '{spec.name}': {why}; allowed: coefficients whose map "
                       "stays one-to-one over the frame (for k1 alone, k1 ≥ -4/(27 r²), r the corner radius)")
    return spec


def _check_props(path: str, raw: Any) -> list[dict]:
    """The ``[[prop]]`` tables, each checked: its kind, texture, size, position, and a colour
    the vision would not take for the tip or the contour."""
    from .props import PROP_KEYS, PROP_KINDS, PROP_TEXTURES, prop_color_problem

    if not isinstance(raw, list) or not all(isinstance(p, dict) for p in raw):
        raise _err(path, "prop", "expected [[prop]] tables (an array of tables)")
    out = []
    for i, p in enumerate(raw):
        key = f"prop[{i}]"
        t = _check_table(path, key, p, PROP_KEYS)
        t["name"] = t["name"] or f"prop{i}"
        if t["position_m"] is None:
            raise _err(path, f"{key}.position_m", "missing required key")
        if t["kind"] not in PROP_KINDS:
            raise _err(path, f"{key}.kind", f"unknown kind {t['kind']!r}; allowed: {', '.join(PROP_KINDS)}")
        if t["texture"] not in PROP_TEXTURES:
            raise _err(path, f"{key}.texture", f"unknown texture {t['texture']!r}; allowed: {', '.join(PROP_TEXTURES)}")
        need = {"box": 3, "cylinder": 2, "sphere": 1}[t["kind"]]
        if not all(0 < v <= 5 for v in t["size_m"][:need]):
            raise _err(path, f"{key}.size_m", f"a {t['kind']} needs its first {need} sizes in (0, 5] m, got {t['size_m']}")
        if not all(0 <= v <= 1 for v in t["rgb"]):
            raise _err(path, f"{key}.rgb", f"each channel must be in [0, 1], got {t['rgb']}")
        why = prop_color_problem(t["rgb"])
        if why:
            raise _err(path, f"{key}.rgb", f"{t['rgb']}: {why}; allowed: any other colour (a grey, blue, yellow, …)")
        if any(q["name"] == t["name"] for q in out):
            raise _err(path, f"{key}.name", f"two props are named {t['name']!r}")
        out.append(t)
    return out


def _check_part(path: str, part: dict, contour: Contour) -> None:
    from .props import prop_color_problem

    if part["kind"] not in ("none", "flare"):
        raise _err(path, "part.kind", f"unknown kind {part['kind']!r}; allowed: none, flare")
    if part["kind"] == "none":
        return
    if not contour.closed:
        raise _err(path, "part.kind", "a flare's rim is the contour, which must be closed (a circle, an ellipse, a "
                   "closed spline)")
    if not 0 < part["depth_m"] <= 0.2:
        raise _err(path, "part.depth_m", f"must be in (0, 0.2] m, got {part['depth_m']}")
    if not 0 <= part["flare_deg"] <= 60:
        raise _err(path, "part.flare_deg", f"must be in [0, 60] deg, got {part['flare_deg']}")
    why = prop_color_problem(part["rgb"])
    if why:
        raise _err(path, "part.rgb", f"{part['rgb']}: {why}")


def _model_from_file(path: str, settings: dict, rig: StereoRig) -> StereoRig:
    """The model rig of ``model.file`` (:mod:`stereo_servo.camera_model`), which replaces
    ``model_error``: a scene that gives both is refused, naming the keys."""
    from .camera_model import read_model

    set_errors = [f"model_error.{n}.{k}" for n, me in settings["model_error"].items()
                  for k, (_, default, _) in _MODEL_ERROR_KEYS.items() if me[k] != default]
    if set_errors:
        raise _err(path, "model.file", f"replaces model_error, but the scene also sets {', '.join(set_errors)}; "
                   "give one of the two")
    f = Path(settings["model"]["file"]).expanduser()
    if not f.is_absolute():
        base = Path(path).parent if not path.startswith("<") else Path.cwd()
        f = base / f
    try:
        cams = read_model(f, rig.names, tuple(settings["rig"]["resolution"]))
    except SceneError as exc:
        raise _err(path, "model.file", str(exc)) from None
    return StereoRig(cams)


def _check_target_offset(path: str, settings: dict, camera: CameraSpec, contour: Contour) -> None:
    """``controller.target_px`` within :data:`TARGET_MAX_OFFSET_DIAGONAL` of the image diagonal
    from the contour's image in the target camera (the true one: the image the user picks in)."""
    from .polyline import Polyline

    px = np.asarray(settings["controller"]["target_px"], float)
    pts = np.asarray(contour.dense(5e-4))
    front = camera.depth(pts) > 0
    if not front.any():
        return  # behind the camera: the view checks say so
    near = Polyline(camera.project(pts[front]), closed=bool(contour.closed and front.all())).nearest(px)
    W, H = settings["rig"]["resolution"]
    limit = TARGET_MAX_OFFSET_DIAGONAL * float(np.hypot(W, H))
    if near.distance > limit:
        raise _err(path, "controller.target_px",
                   f"[{px[0]:g}, {px[1]:g}] is {near.distance:.0f} px from the contour's image in camera "
                   f"{camera.name!r}; allowed: at most {limit:.0f} px ({100 * TARGET_MAX_OFFSET_DIAGONAL:g}% of the "
                   f"image diagonal); the nearest contour pixel is [{near.point[0]:.0f}, {near.point[1]:.0f}]")


def _make_contour(path: str, c: dict) -> Contour:
    with np.errstate(over="ignore", invalid="ignore"):  # absurd sizes are refused just below
        contour = _contour_of_kind(path, c)
        length = contour.length
        finite = np.isfinite(length) and np.isfinite(contour.dense(max(length, 1e-9) / 64)).all()
    lo, hi = _CONTOUR_LENGTH_M
    if not (finite and lo <= length <= hi):
        raise _err(path, "contour", f"its length must be in [{lo * 1e3:g} mm, {hi:g} m] (a curve the arm can "
                   f"follow in the cameras' view), got {length:.3g} m")
    return contour


def _contour_of_kind(path: str, c: dict) -> Contour:
    kind = c["kind"]
    try:
        return CONTOUR_KINDS[kind].from_settings(c)
    except ModelError as exc:
        raise _err(path, "contour", str(exc)) from None
    except (ValueError, ArithmeticError) as exc:  # the curve's own maths on absurd values (scipy, numpy)
        raise _err(path, "contour", f"cannot build the {kind} from these values: {exc}") from None


#: An image of the contour shorter than this cannot be followed: the tip's own disk (22 px at
#: the shipped 1280×960) would cover it (a short contour, or a line seen end-on).
MIN_IMAGE_LENGTH_PX = 20.0
#: The image folds onto itself (the contour seen edge-on, a helix along its axis) when more
#: than this share of it lies within the tube's image width of another part of the curve: the
#: segmentation sees one tube there and the nearest points are ambiguous. A crossing (the
#: knot's) brings only a few tube widths of each strand that close.
MAX_FOLDED_FRACTION = 0.25


def _image_degeneracy(uv: np.ndarray, closed: bool, width_px: float) -> tuple[float, float]:
    """(length [px], folded fraction) of a contour's image sampled densely (~1 px apart): the
    share of its samples within ``width_px`` of a sample more than 4 widths away along it."""
    from scipy.spatial import cKDTree

    seg = np.linalg.norm(np.diff(np.vstack([uv, uv[:1]]) if closed else uv, axis=0), axis=1)
    length = float(seg.sum())
    if length < MIN_IMAGE_LENGTH_PX:
        return length, 0.0
    s = np.concatenate([[0.0], np.cumsum(seg)])[: len(uv)]
    tree = cKDTree(uv)
    window = 4.0 * width_px + 2.0
    folded = 0
    for i, near in enumerate(tree.query_ball_point(uv, r=width_px)):
        ds = np.abs(s[near] - s[i])
        if closed:
            ds = np.minimum(ds, length - ds)
        folded += bool(np.any(ds > window))
    return length, folded / len(uv)


def _check_view(path: str, scene: Scene, margin_px: float) -> None:
    """Every contour point (and the start) inside both true cameras with a margin, and the
    contour's image in each camera one that can be segmented and followed: long enough, and
    not folded onto itself."""
    pts = scene.contour.dense(2e-3)
    W, H = scene.resolution
    for cam in scene.rig.cameras:
        z = cam.depth(pts)
        if np.any(z <= 0.05):
            raise _err(path, "contour", f"part of the contour is behind camera '{cam.name}' (depth {z.min():.3f} m)")
        uv = cam.project(pts)
        lo = margin_px - 0.5
        over = np.max(np.stack([lo - uv[:, 0], uv[:, 0] - (W - 0.5 - margin_px),
                                lo - uv[:, 1], uv[:, 1] - (H - 0.5 - margin_px)]), axis=0)
        if np.any(over > 0):
            i = int(np.argmax(over))
            s = i / max(len(pts) - 1, 1)
            raise _err(
                path,
                "contour",
                f"leaves camera '{cam.name}''s view by {over[i]:.1f} px (margin {margin_px:g} px) "
                f"near {np.round(pts[i], 3).tolist()} m ({100 * s:.0f}% along the curve); "
                f"image {W}×{H}, projected at ({uv[i, 0]:.1f}, {uv[i, 1]:.1f}) px",
            )
    # after the view: a camera 1e300 m off projected the curve to values scipy's tree overflows on
    _check_image_shape(path, scene)


def _check_image_shape(path: str, scene: Scene) -> None:
    closed = bool(getattr(scene.contour, "closed", False))
    tube_m = float(scene.settings["contour"]["tube_radius_m"])
    for cam in scene.rig.cameras:
        z = cam.depth(scene.contour.dense(2e-3))
        if np.any(z <= 0.05):
            return  # behind the camera: _check_view's message says so
        width_px = 2.0 * tube_m * cam.fx / float(np.median(z))
        spacing_m = float(np.median(z)) / cam.fx  # ~1 px apart in the image
        pts = scene.contour.dense(max(spacing_m, 1e-5))
        length, folded = _image_degeneracy(cam.project(pts), closed, max(width_px, 1.0))
        if length < MIN_IMAGE_LENGTH_PX:
            raise _err(path, "contour", f"its image in camera '{cam.name}' is {length:.1f} px long, under "
                       f"{MIN_IMAGE_LENGTH_PX:g} px (a point: too small to segment and follow, or a line seen "
                       "end-on); make the contour larger or turn it across that camera's view")
        if folded > MAX_FOLDED_FRACTION:
            raise _err(path, "contour", f"its image in camera '{cam.name}' folds onto itself: {100 * folded:.0f}% "
                       f"of it lies within the tube's image width ({width_px:.1f} px) of another part of the curve "
                       f"(at most {100 * MAX_FOLDED_FRACTION:.0f}%), the contour seen nearly edge-on; tilt its plane "
                       "(contour.normal) towards that camera, or move the camera (rig.camera)")


def load_scene(
    source: "str | Path | Mapping[str, Any]",
    overrides: dict[str, Any] | list[str] | None = None,
    *,
    check_reach: bool = True,
) -> Scene:
    """Load and validate a scene: a file, a shipped scene's name, or the tables themselves.

    Args:
        source: path to a ``.toml`` file, a shipped scene's name (see :func:`list_scenes`), or
            a dict of the file's tables (``tomllib.load`` of a scene file, say); errors in a
            dict name ``<dict>`` as the file.
        overrides: ``{"controller.k": 10}`` or ``["controller.k=10", ...]`` applied on top.
        check_reach: solve IK for the start and along the contour (load-time reach check).

    Raises:
        SceneError: naming the file (or ``<dict>``), the key and what is allowed.
    """
    if isinstance(source, Mapping):
        raw, spath, stem = copy.deepcopy(dict(source)), "<dict>", "scene"
    elif isinstance(source, (str, Path)):
        p = resolve_scene_path(source)
        spath, stem = str(p), p.stem
        raw = _read_toml(p)
    else:
        raise _err("<source>", None, f"a scene is a file path, a shipped scene's name or a dict of its tables, "
                   f"got {type(source).__name__}")
    if overrides:
        if isinstance(overrides, list):
            overrides = dict(parse_override(o) for o in overrides)
        mf = overrides.get("model.file")
        if isinstance(mf, str) and mf and not Path(mf).expanduser().is_absolute():
            overrides = {**overrides, "model.file": str(Path.cwd() / Path(mf).expanduser())}
        raw = _apply_overrides(raw, overrides)
    return scene_from_dict(raw, spath, name_default=stem, check_reach=check_reach)


def _check_controller(path: str, raw: dict) -> dict:
    """The ``[controller]`` table: ``kind`` (default ``chang``) chooses which keys are allowed
    besides the common ones; an unknown key names the kind and its keys."""
    kind = raw.get("kind", DEFAULT_CONTROLLER)
    if not isinstance(kind, str) or kind not in CONTROLLERS:
        raise _err(path, "controller.kind", f"unknown controller kind {kind!r}; allowed: {', '.join(CONTROLLERS)}")
    entry = CONTROLLERS[kind]
    keys = SCHEMA["controller"].for_kind(kind)
    raw = dict(raw)
    layers = {name: raw.pop(name, {}) for name in entry.layers}
    for k in raw:
        if k not in keys:
            if k in entry.renamed:
                raise _err(path, f"controller.{k}", f"this key was replaced by {entry.renamed[k]} "
                           f"(controller.kind = {kind!r})")
            other = [n for n, c in CONTROLLERS.items() if k in c.scene_keys or k in c.layers]
            if other:
                raise _err(path, f"controller.{k}", f"not a key of controller.kind = {kind!r} "
                           f"(it belongs to {', '.join(repr(o) for o in other)}); allowed: "
                           f"{', '.join(sorted([*keys, *entry.layers]))}")
    out = _check_table(path, "controller", raw, keys)
    for name, sub in layers.items():
        if not isinstance(sub, dict) and name in entry.renamed:  # an earlier version's flat key of this name
            raise _err(path, f"controller.{name}", f"this key was replaced by {entry.renamed[name]} "
                       f"(controller.kind = {kind!r})")
        if not isinstance(sub, dict):
            raise _err(path, f"controller.{name}", f"expected a table ([controller.{name}]) with the keys "
                       f"{', '.join(entry.layers[name])}, got {sub!r:.60}")
        out[name] = _check_table(path, f"controller.{name}", sub, entry.layers[name])
    return out


def scene_from_dict(raw: dict, path: str = "<dict>", *, name_default: str = "scene", check_reach: bool = True) -> Scene:
    """Validate a scene given as a nested dict (the parsed TOML)."""
    top_keys = set(SCHEMA[""]) | _TABLES
    for k in raw:
        if k not in top_keys:
            raise _unknown_key(path, "", k, sorted(top_keys))
    settings: dict[str, Any] = _check_table(path, "", {k: v for k, v in raw.items() if k not in _TABLES}, SCHEMA[""])
    for table in ("rig", "arm", "controller", "vision", "episode", "render", "model", "part"):
        sub = raw.get(table, {})
        if not isinstance(sub, dict):
            raise _err(path, table, "expected a table")
        sub = dict(sub)
        cams = sub.pop("camera", None) if table == "rig" else None
        noise = sub.pop("sensor_noise", {}) if table == "render" else None
        if table == "controller":
            settings[table] = _check_controller(path, sub)
            continue
        settings[table] = _check_table(path, table, sub, SCHEMA[table])
        if table == "render":
            settings[table]["sensor_noise"] = _check_table(path, "render.sensor_noise", noise, _SENSOR_NOISE_KEYS)
        if table == "rig":
            if not isinstance(cams, list) or len(cams) != 2 or not all(isinstance(c, dict) for c in cams):
                raise _err(path, "rig.camera", "expected exactly two [[rig.camera]] tables")
            settings["rig"]["camera"] = [
                _check_table(path, f"rig.camera[{i}]", c, _CAMERA_KEYS) for i, c in enumerate(cams)
            ]
    names = [c["name"] for c in settings["rig"]["camera"]]
    if names[0] == names[1]:
        raise _err(path, "rig.camera[1].name", f"camera names must differ, both are '{names[0]}'")

    # contour
    craw = raw.get("contour")
    if not isinstance(craw, dict):
        raise _err(path, "contour", "missing [contour] table")
    kind = craw.get("kind")
    if not isinstance(kind, str) or kind not in _CONTOUR_KEYS:
        raise _err(path, "contour.kind", f"unknown contour kind {kind!r}; allowed: {', '.join(_CONTOUR_KEYS)}")
    settings["contour"] = _check_table(path, "contour", craw, {**_contour_common(), **_CONTOUR_KEYS[kind]})

    # model errors, one sub-table per camera name
    meraw = raw.get("model_error", {})
    if not isinstance(meraw, dict):
        raise _err(path, "model_error", "expected a table of per-camera tables")
    for k in meraw:
        if k not in names:
            raise _unknown_key(path, "model_error", k, names)
    settings["model_error"] = {
        n: _check_table(path, f"model_error.{n}", meraw.get(n, {}), _MODEL_ERROR_KEYS) for n in names
    }

    # value checks
    e = settings["episode"]
    kind = CONTROLLERS[settings["controller"]["kind"]]
    for key, msg in (kind.check(settings["controller"]) if kind.check is not None else ()):
        raise _err(path, f"controller.{key}", f"{msg} (controller.kind = {kind.name!r})")
    for key in ("duration_s", "control_rate_hz", "physics_dt_s"):
        if e[key] != "auto" and e[key] <= 0:
            raise _err(path, f"episode.{key}", f"must be > 0, got {e[key]}")
    if not 0 <= e["seed"] < 2**63:
        raise _err(path, "episode.seed", f"must be in [0, 2^63), got {e['seed']}")
    if not all(16 <= n <= _MAX_RESOLUTION for n in settings["rig"]["resolution"]):
        raise _err(path, "rig.resolution", f"width and height must be in [16, {_MAX_RESOLUTION}] px, "
                   f"got {settings['rig']['resolution']}")
    if e["tip_lost_timeout_s"] < 0:
        raise _err(path, "episode.tip_lost_timeout_s", "must be ≥ 0")
    if not 0 <= e["plant_noise_px"] <= 10:
        raise _err(path, "episode.plant_noise_px", f"must be in [0, 10] px, got {e['plant_noise_px']}")
    if e["physics_dt_s"] > 1.0 / e["control_rate_hz"]:
        raise _err(path, "episode.physics_dt_s", "must not exceed the control period 1/control_rate_hz")
    for key in ("samples", "capture_samples"):
        if settings["render"][key] not in (0, 1, 2, 4, 8, 16):
            raise _err(path, f"render.{key}", f"must be one of 0, 1, 2, 4, 8, 16, got {settings['render'][key]}")
    rr = settings["render"]
    period_ms = 1e3 / e["control_rate_hz"]
    if not 0 <= rr["exposure_ms"] <= period_ms:
        raise _err(path, "render.exposure_ms", f"must be in [0, {period_ms:g}] ms (the control period "
                   f"1/control_rate_hz), got {rr['exposure_ms']:g}")
    if 0 < rr["exposure_ms"] < 1e3 * e["physics_dt_s"]:
        raise _err(path, "render.exposure_ms", f"{rr['exposure_ms']:g} ms is shorter than one physics step "
                   f"(episode.physics_dt_s = {1e3 * e['physics_dt_s']:g} ms), the blur's time resolution; allowed: 0 "
                   "or at least one physics step")
    if not 0 < rr["light_level"] <= 3:
        raise _err(path, "render.light_level", f"must be in (0, 3], got {rr['light_level']}")
    if np.linalg.norm(rr["light_direction"]) < 1e-9:
        raise _err(path, "render.light_direction", "must not be the zero vector")
    if rr["light_level_end"] != 0 and not 0 < rr["light_level_end"] <= 3:
        raise _err(path, "render.light_level_end", f"must be 0 (no change) or in (0, 3], got {rr['light_level_end']}")
    if np.linalg.norm(rr["light_direction_end"]) > 0:
        a = np.asarray(rr["light_direction"], float) / np.linalg.norm(rr["light_direction"])
        b = np.asarray(rr["light_direction_end"], float) / np.linalg.norm(rr["light_direction_end"])
        if a @ b < -1 + 1e-6:
            raise _err(path, "render.light_direction_end", "must not be opposite to light_direction (the turn "
                       "between them is not unique)")
    sn = rr["sensor_noise"]
    if sn["full_well_e"] < 0 or (0 < sn["full_well_e"] < 10):
        raise _err(path, "render.sensor_noise.full_well_e", f"must be 0 (no sensor noise) or ≥ 10 e-, got {sn['full_well_e']}")
    if sn["read_noise_e"] < 0:
        raise _err(path, "render.sensor_noise.read_noise_e", f"must be ≥ 0, got {sn['read_noise_e']}")
    if not 1 <= sn["bits"] <= 16:
        raise _err(path, "render.sensor_noise.bits", f"must be in [1, 16], got {sn['bits']}")
    if rr["roi_px"] != 0 and not 16 <= rr["roi_px"] <= min(settings["rig"]["resolution"]):
        raise _err(path, "render.roi_px", f"must be 0 (automatic) or in [16, {min(settings['rig']['resolution'])}] "
                   f"(the image's shorter side), got {rr['roi_px']}")
    if rr["parallel"] not in ("auto", "on", "off"):
        raise _err(path, "render.parallel", f"must be 'auto', 'on' or 'off', got {rr['parallel']!r}")
    if rr["parallel"] == "on":
        from .render import resolve_parallel  # MuJoCo's GL backend, chosen at its import

        try:
            resolve_parallel("on")
        except StereoServoError as exc:
            raise _err(path, "render.parallel", str(exc)) from None
    if not 0 < rr["video_scale"] <= 1:
        raise _err(path, "render.video_scale", f"must be in (0, 1], got {rr['video_scale']}")
    if settings["episode"]["unseen_tip"] not in ("hold", "coast"):
        raise _err(path, "episode.unseen_tip", f"must be 'hold' or 'coast', got {settings['episode']['unseen_tip']!r}")
    if settings["vision"]["capture"] not in ("start", "survey"):
        raise _err(path, "vision.capture", f"must be 'start' or 'survey', got {settings['vision']['capture']!r}")
    if not settings["vision"]["max_bridge_px"] >= 0:
        raise _err(path, "vision.max_bridge_px", f"must be ≥ 0, got {settings['vision']['max_bridge_px']}")
    if not settings["vision"]["bridge_confirm_px"] >= 0:
        raise _err(path, "vision.bridge_confirm_px", f"must be ≥ 0, got {settings['vision']['bridge_confirm_px']}")
    if not 0 < settings["vision"]["min_tip_arc_deg"] <= 360:
        raise _err(path, "vision.min_tip_arc_deg", f"must be in (0, 360], got {settings['vision']['min_tip_arc_deg']}")
    if not 0 <= settings["vision"]["max_weak_tip_fraction"] < 1:
        raise _err(path, "vision.max_weak_tip_fraction", f"must be in [0, 1), got {settings['vision']['max_weak_tip_fraction']}")
    if settings["vision"]["noise_sigma"] < 0:
        raise _err(path, "vision.noise_sigma", "must be ≥ 0")
    sn = settings["vision"]["stated_noise_px"]
    if sn == "auto":
        from .vision_base import stated_noise_px  # OpenCV's module: imported where it is needed

        settings["vision"]["stated_noise_px"] = stated_noise_px(rr["samples"], rr["capture_samples"])
    elif not 0 < sn <= 10:
        raise _err(path, "vision.stated_noise_px", f"must be \"auto\" or in (0, 10] px, got {sn}")
    if not 0 < settings["contour"]["tube_radius_m"] <= _MAX_TUBE_RADIUS_M:
        raise _err(path, "contour.tube_radius_m", f"must be in (0, {_MAX_TUBE_RADIUS_M:g}] m, "
                   f"got {settings['contour']['tube_radius_m']}")
    arm = settings["arm"]
    if (arm["initial_tip_m"] is None) == (arm["initial_q_rad"] is None):
        raise _err(path, "arm", "give exactly one of initial_tip_m or initial_q_rad")
    if arm["robot"] not in ROBOTS:
        raise _err(path, "arm.robot", f"unknown robot {arm['robot']!r}; allowed: {', '.join(ROBOTS)}")
    robot = ROBOTS[arm["robot"]]
    if arm["initial_q_rad"] is not None and len(arm["initial_q_rad"]) != robot.ndof:
        raise _err(path, "arm.initial_q_rad",
                   f"expected {robot.ndof} joint angles (the {robot.title}), got {len(arm['initial_q_rad'])}")
    if np.linalg.norm(arm["tool_axis"]) < 1e-9:
        raise _err(path, "arm.tool_axis", "must be a non-zero vector")

    tc = settings["controller"].get("target_camera")
    if tc:
        if tc not in names:
            raise _err(path, "controller.target_camera", f"unknown camera {tc!r}; allowed: {', '.join(names)}")
        u, v = settings["controller"]["target_px"]
        W, H = settings["rig"]["resolution"]
        if not (0 <= u < W and 0 <= v < H):
            raise _err(path, "controller.target_px", f"[{u:g}, {v:g}] is outside camera {tc!r}'s {W}×{H} image")
    cams = [_make_camera(path, i, cam, settings["rig"]) for i, cam in enumerate(settings["rig"]["camera"])]
    rig = StereoRig(tuple(cams))
    errors = []
    for n in names:
        me = settings["model_error"][n]
        errors.append(
            dict(
                rotation_deg=me["rotation_deg"],
                rotation_axis=np.array(me["rotation_axis"]),
                position_m=np.array(me["position_mm"]) * 1e-3,
                focal_pct=me["focal_pct"],
                principal_px=tuple(me["principal_px"]),
                pinhole=me["pinhole"],
            )
        )
    if settings["model"]["file"]:
        model_rig = _model_from_file(path, settings, rig)
    else:
        try:
            model_rig = rig.with_errors(tuple(errors))
        except ModelError as exc:
            raise _err(path, "model_error", str(exc)) from None
    contour = _make_contour(path, settings["contour"])
    if e["duration_s"] == "auto":
        e["duration_s"] = auto_duration_s(contour, _start_tip(settings))
        if not e["duration_s"] < MAX_AUTO_DURATION_S:
            key = "arm.initial_tip_m" if settings["arm"]["initial_tip_m"] is not None else "arm.initial_q_rad"
            raise _err(path, key, f"the start is so far from the contour that episode.duration_s = \"auto\" would "
                       f"give {e['duration_s']:.3g} s; allowed: a start from which the auto duration is under "
                       f"{MAX_AUTO_DURATION_S:g} s, or a number for episode.duration_s")
    settings["prop"] = _check_props(path, raw.get("prop", []))
    _check_part(path, settings["part"], contour)
    if tc:
        _check_target_offset(path, settings, rig.cameras[names.index(tc)], contour)
    settings["name"] = settings["name"] or name_default
    scene = Scene(
        name=settings["name"],
        path=Path(path) if not path.startswith("<") else None,
        description=settings["description"],
        rig=rig,
        model_rig=model_rig,
        contour=contour,
        settings=settings,
    )
    _check_view(path, scene, settings["rig"]["margin_px"])
    scene.config = _typed(settings)
    scene.check_reach = check_reach
    return scene


#: ``episode.duration_s = "auto"``: the slowest approach and following a controller may take
#: and still finish (two thirds of the 15 mm/s the README claims for following) [m/s] …
AUTO_DURATION_SPEED_M_S = 0.010
#: … and the time on top: the start-up, the settling at contact, the finishing of the ends [s].
AUTO_DURATION_MARGIN_S = 5.0
#: An auto duration this long or longer is a start no arm approaches from (a day) [s].
MAX_AUTO_DURATION_S = 86400.0


def auto_duration_s(contour: Contour, start_tip_m: np.ndarray) -> float:
    """``episode.duration_s = "auto"``: (the start tip's distance to ``contour`` + its length)
    at :data:`AUTO_DURATION_SPEED_M_S`, plus :data:`AUTO_DURATION_MARGIN_S`, rounded up to
    the second. A one-image target needs less; the bound is the same, it only ends a failing
    episode later. A start too far off to measure (its squared norm overflows: 1e154 m) gives
    infinity, which the loader refuses."""
    try:
        d = float(contour.distance(np.asarray(start_tip_m, float).reshape(1, 3))[0])
    except ModelError:  # the nearest-point query refuses a point whose squared norm is not finite
        return float(np.inf)
    return float(np.ceil((d + contour.length) / AUTO_DURATION_SPEED_M_S + AUTO_DURATION_MARGIN_S))


def _start_tip(settings: dict[str, Any]) -> np.ndarray:
    """The start tip [m]: ``arm.initial_tip_m``, or the forward kinematics of ``arm.initial_q_rad``
    (the arm's model is loaded for that only)."""
    arm = settings["arm"]
    if arm["initial_tip_m"] is not None:
        return np.array(arm["initial_tip_m"], float)
    from .robot import load_pinocchio_arm

    return np.asarray(load_pinocchio_arm(robot=arm["robot"]).tip_position(np.array(arm["initial_q_rad"], float)))


def _typed_controller(c: dict[str, Any]):
    """The ``[controller]`` table, frozen; a layer's sub-table as that layer's own dataclass."""
    kind = c["kind"]
    entry = CONTROLLERS[kind]
    keys = {**SCHEMA["controller"].for_kind(kind),
            **{name: ("table", None, f"the {name} layer") for name in entry.layers}}
    values = dict(c)
    if entry.layers:
        from .controllers.chang.layers import LAYERS

        for name in entry.layers:
            values[name] = LAYERS[name].from_table(c[name]) if name in LAYERS else freeze_table(
                f"Layer_{name}", entry.layers[name], c[name])
    return freeze_table(f"ControllerSettings_{kind}", keys, values)


def _typed(settings: dict[str, Any]) -> SceneSettings:
    """The frozen, typed view of the resolved tables (built once, here)."""
    kind = settings["contour"]["kind"]
    return SceneSettings(
        name=settings["name"],
        description=settings["description"],
        rig=freeze_table("RigSettings", SCHEMA["rig"], settings["rig"]),
        cameras=tuple(freeze_table("CameraSettings", _CAMERA_KEYS, c) for c in settings["rig"]["camera"]),
        arm=freeze_table("ArmSettings", SCHEMA["arm"], settings["arm"]),
        controller=_typed_controller(settings["controller"]),
        vision=freeze_table("VisionSettings", SCHEMA["vision"], settings["vision"]),
        episode=freeze_table("EpisodeSettings", SCHEMA["episode"], settings["episode"]),
        render=freeze_table("RenderSettings", {**SCHEMA["render"], "sensor_noise": ("table", None, "the sensor")},
                            {**settings["render"], "sensor_noise": freeze_table(
                                "SensorNoiseSettings", _SENSOR_NOISE_KEYS, settings["render"]["sensor_noise"])}),
        contour=freeze_table(f"ContourSettings_{kind}", {**_contour_common(), **_CONTOUR_KEYS[kind]}, settings["contour"]),
        model_error={n: freeze_table("ModelErrorSettings", _MODEL_ERROR_KEYS, me)
                     for n, me in settings["model_error"].items()},
        model=freeze_table("ModelSettings", SCHEMA["model"], settings["model"]),
        part=freeze_table("PartSettings", SCHEMA["part"], settings["part"]),
        props=tuple(freeze_table("PropSettings", PROP_KEYS, p) for p in settings["prop"]),
    )


@dataclass(frozen=True)
class StartPose:
    """Where an episode starts: the arm's joint configuration ``q`` [rad] and its tip [m]."""

    q: np.ndarray
    tip_m: np.ndarray


def resolve_start(scene: Scene, *, check_reach: bool = True) -> StartPose:
    """The named step that turns a scene's start (``arm.initial_tip_m`` by IK, or
    ``arm.initial_q_rad``) into a configuration, checks that the start tip is in both cameras'
    views and (``check_reach``) that the arm reaches the whole contour with the tool along
    ``arm.tool_axis``. Loading a scene does not do this; the episode, the plant runs and
    :attr:`Scene.start` do, once. Raises :class:`SceneError` naming the file and the key."""
    path = str(scene.path) if scene.path is not None else "<dict>"
    return _resolve_arm(path, scene, check_reach)


def _resolve_arm(path: str, scene: Scene, check_reach: bool) -> StartPose:
    """Initial configuration (IK from the start tip) and the contour reach check."""
    from .errors import IKError
    from .robot import load_pinocchio_arm

    arm_set = scene.settings["arm"]
    arm = load_pinocchio_arm(robot=scene.robot)
    title = arm.robot.title
    axis = scene.tool_axis
    if arm_set["initial_q_rad"] is not None:
        q0 = np.array(arm_set["initial_q_rad"])
        if np.any(q0 < arm.lower) or np.any(q0 > arm.upper):
            raise _err(path, "arm.initial_q_rad", f"outside the joint ranges of the {title}")
    else:
        from .ik import solve_tip_ik

        try:
            q0 = solve_tip_ik(arm, np.array(arm_set["initial_tip_m"]), tool_axis=axis)
        except IKError as exc:
            raise _err(path, "arm.initial_tip_m", f"the {title} cannot reach it with the tool along {axis.round(3).tolist()}: {exc}") from None
    start = arm.tip_position(q0)
    W, H = scene.resolution
    margin = scene.settings["rig"]["margin_px"]
    for cam in scene.rig.cameras:
        if not cam.in_view(start, margin):
            uv = cam.project(start)
            raise _err(path, "arm", f"the start tip {start.round(3).tolist()} m is outside camera '{cam.name}''s view "
                       f"(projects to ({uv[0]:.0f}, {uv[1]:.0f}) px in a {W}×{H} image, margin {margin:g} px)")
    if check_reach:
        from .ik import reachable

        pts = scene.contour.point(np.linspace(0, scene.contour.length, 41))
        ok = reachable(arm, pts, tool_axis=axis, q0=q0)
        if not np.all(ok):
            bad = np.flatnonzero(~ok)
            raise _err(
                path,
                "contour",
                f"{len(bad)} of {len(pts)} sampled contour points are out of the {title}'s reach with the tool along "
                f"{axis.round(3).tolist()}, e.g. {pts[bad[0]].round(3).tolist()} m "
                f"({100 * bad[0] / (len(pts) - 1):.0f}% along the curve)",
            )
    return StartPose(q=q0, tip_m=start)


def resolve_scene_path(source: str | Path) -> Path:
    """A path to an existing file, or the name of a shipped scene (installed package data,
    the repository's ``scenes/``)."""
    p = Path(source)
    if p.is_file():
        return p
    shipped = scenes_dir() / f"{source}.toml"
    if shipped.is_file():
        return shipped
    names = [s.stem for s in scene_files()]
    raise SceneError(str(source), None, f"no such scene file; shipped scenes: {', '.join(names)}")


def list_scenes() -> list[tuple[str, str]]:
    """(name, description) of every shipped scene."""
    out = []
    for p in scene_files():
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
        out.append((p.stem, str(raw.get("description", ""))))
    return out


def scene_keys(scene: "Scene") -> list[tuple[str, str, Any, str]]:
    """Every key ``scene`` can set, for its contour kind and its ``controller.kind`` (a layer's
    as ``controller.<layer>.<key>``): (key, type, default, description)."""
    out: list[tuple[str, str, Any, str]] = []

    def add(prefix: str, keys: Mapping[str, tuple[str, Any, str]]) -> None:
        out.extend((f"{prefix}{k}", typ, default, desc) for k, (typ, default, desc) in keys.items())

    add("", SCHEMA[""])
    add("rig.", SCHEMA["rig"])
    add("rig.camera[i].", _CAMERA_KEYS)
    add("contour.", {**_contour_common(), **_CONTOUR_KEYS[scene.settings["contour"]["kind"]]})
    for cam in scene.rig.cameras:
        add(f"model_error.{cam.name}.", _MODEL_ERROR_KEYS)
    add("model.", SCHEMA["model"])
    add("part.", SCHEMA["part"])
    add("prop[i].", PROP_KEYS)
    add("arm.", SCHEMA["arm"])
    kind = scene.settings["controller"]["kind"]
    add("controller.", SCHEMA["controller"].for_kind(kind))
    for layer, keys in CONTROLLERS[kind].layers.items():
        add(f"controller.{layer}.", keys)
    for table in ("vision", "episode", "render"):
        add(f"{table}.", SCHEMA[table])
    add("render.sensor_noise.", _SENSOR_NOISE_KEYS)
    return out


def reference_table() -> str:
    """The scene-file reference (Markdown table) generated from the schema."""

    def fmt_default(d: Any) -> str:
        if d is REQUIRED:
            return "**required**"
        if d is None:
            return "—"
        if isinstance(d, str):
            return f'`"{d}"`' if d else '`""`'
        return f"`{str(d).lower() if isinstance(d, bool) else d}`"

    rows = ["| key | type | default | meaning |", "|---|---|---|---|"]

    def add(prefix: str, keys: dict[str, tuple[str, Any, str]]) -> None:
        for k, (typ, default, desc) in keys.items():
            rows.append(f"| `{prefix}{k}` | {typ} | {fmt_default(default)} | {desc} |")

    add("", SCHEMA[""])
    for table in ("rig",):
        add(f"{table}.", SCHEMA[table])
    add("rig.camera[i].", _CAMERA_KEYS)
    add("contour.", _contour_common())
    for kind, keys in _CONTOUR_KEYS.items():
        add(f"contour.({kind}) ", keys)
    add("model_error.CAMERA.", _MODEL_ERROR_KEYS)
    add("model.", SCHEMA["model"])
    add("part.", SCHEMA["part"])
    add("prop[i].", PROP_KEYS)
    add("arm.", SCHEMA["arm"])
    add("controller.", COMMON_KEYS)
    seen_layers: set[tuple[str, ...]] = set()
    for kind, entry in CONTROLLERS.items():
        add(f"controller.({kind}) ", entry.scene_keys)
        sig = tuple(entry.layers)
        if entry.layers and sig in seen_layers:
            rows.append(f"| `controller.({kind}) LAYER.…` | table | | the same layers as above |")
            continue
        seen_layers.add(sig)
        for layer, keys in entry.layers.items():
            add(f"controller.({kind}) {layer}.", keys)
    for table in ("vision", "episode", "render"):
        add(f"{table}.", SCHEMA[table])
    add("render.sensor_noise.", _SENSOR_NOISE_KEYS)
    return "\n".join(rows)
