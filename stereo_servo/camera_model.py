"""The camera model file: what ``stereo-servo calibrate`` writes and ``model.file`` loads.

A TOML file with one ``[[camera]]`` table per camera, named as the scene's rig names them::

    format = "stereo_servo.camera_model/1"

    [[camera]]
    name = "left"
    resolution = [1280, 960]          # [px], must be the scene's
    fx_px = 1745.4                    # focal lengths [px]
    fy_px = 1745.5
    pixel_size_um = 6.875             # the sensor's pixel pitch (datasheet), for ε in image-plane mm
    cx_px = 639.6                     # principal point [px] (pixel centres at integers)
    cy_px = 479.4
    distortion = [k1, k2, p1, p2, k3] # OpenCV's model (zeros: a pinhole)
    position_m = [1.45, -0.2, 0.4]    # optical centre in the robot's base frame [m]
    rotation = [[...], [...], [...]]  # 3×3, columns = the camera's i (right), j (down), k (forward)

Other tables (``[calibration]``, ``[camera.error]``, ``[provenance]``) are a record of how the
model was made and what it is worth; loading reads only the keys above. Errors are
:class:`~stereo_servo.errors.SceneError` naming the model file and the key.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .camera import CameraSpec
from .errors import ModelError, SceneError

__all__ = ["FORMAT", "CAMERA_KEYS", "read_model", "dumps_toml", "camera_table"]

FORMAT = "stereo_servo.camera_model/1"

#: The keys of a ``[[camera]]`` table that a model is made of, with their meaning.
CAMERA_KEYS: dict[str, str] = {
    "name": "the rig camera this model is of (as the scene names it)",
    "resolution": "image (width, height) [px]; must be the scene's",
    "fx_px": "focal length along the image's u axis [px]",
    "fy_px": "focal length along the image's v axis [px]",
    "pixel_size_um": "the sensor's pixel pitch along x [µm], from its datasheet (not estimated): converts ε from image-plane mm to pixels",
    "cx_px": "principal point, column [px] (pixel centres at integers)",
    "cy_px": "principal point, row [px]",
    "distortion": "OpenCV's lens distortion [k1, k2, p1, p2, k3] (zeros: a pinhole)",
    "position_m": "optical centre in the robot's base (world) frame [m]",
    "rotation": "3×3 rotation, rows of the matrix whose columns are the camera's i, j, k in the world",
}


def camera_table(cam: CameraSpec) -> dict[str, Any]:
    """The ``[[camera]]`` table of ``cam`` (the keys :data:`CAMERA_KEYS`)."""
    return {
        "name": cam.name,
        "resolution": [int(cam.resolution[0]), int(cam.resolution[1])],
        "fx_px": float(cam.fx),
        "fy_px": float(cam.fy),
        "pixel_size_um": float(cam.pixel_size[0] * 1e6),
        "cx_px": float(cam.cx),
        "cy_px": float(cam.cy),
        "distortion": [float(v) for v in cam.distortion],
        "position_m": [float(v) for v in cam.position],
        "rotation": [[float(v) for v in row] for row in cam.rotation],
    }


# --- writing -------------------------------------------------------------------------------


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        x = float(v)
        if not math.isfinite(x):
            raise ValueError(f"a model file holds finite numbers only, got {x}")
        return repr(x)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a valid TOML basic string
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _is_table(v: Any) -> bool:
    return isinstance(v, dict)


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _emit(lines: list[str], prefix: str, table: dict[str, Any], comments: dict[str, str]) -> None:
    for k, v in table.items():
        if not (_is_table(v) or _is_table_array(v)):
            note = comments.get(f"{prefix}{k}")
            lines.append(f"{k} = {_value(v)}" + (f"  # {note}" if note else ""))
    for k, v in table.items():
        if _is_table(v):
            lines.append("")
            if comments.get(f"{prefix}{k}"):
                lines.append(f"# {comments[f'{prefix}{k}']}")
            lines.append(f"[{prefix}{k}]")
            _emit(lines, f"{prefix}{k}.", v, comments)
        elif _is_table_array(v):
            for item in v:
                lines.append("")
                lines.append(f"[[{prefix}{k}]]")
                _emit(lines, f"{prefix}{k}.", item, comments)


def dumps_toml(data: dict[str, Any], header: Sequence[str] = (), comments: dict[str, str] | None = None) -> str:
    """``data`` (tables, arrays of tables, numbers, strings, lists) as TOML, ``header`` as
    leading comment lines, ``comments`` (dotted key → text) after values or above tables.
    Round-trips through :mod:`tomllib` (tested)."""
    lines = [f"# {h}" if h else "#" for h in header]
    if lines:
        lines.append("")
    _emit(lines, "", data, comments or {})
    return "\n".join(lines).strip("\n") + "\n"


# --- reading -------------------------------------------------------------------------------


def _num(path: str, key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SceneError(path, key, f"expected a finite number, got {v!r:.60}")
    return float(v)


def _vec(path: str, key: str, v: Any, n: int) -> np.ndarray:
    if not isinstance(v, list) or len(v) != n:
        raise SceneError(path, key, f"expected a list of {n} numbers, got {v!r:.60}")
    return np.array([_num(path, key, x) for x in v])


def read_model(path: str | Path, names: Sequence[str], resolution: tuple[int, int]) -> tuple[CameraSpec, CameraSpec]:
    """The model cameras of the file at ``path``, in the order of ``names`` (the scene rig's),
    each checked: the scene's ``resolution``, positive focal lengths, a proper rotation, a lens
    that does not fold the frame.

    Raises:
        SceneError: naming the file and the key (``camera[i].<key>``) and what is allowed.
    """
    p = Path(path)
    src = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(src, None, "camera model file not found (write one with `stereo-servo calibrate SCENE -o FILE`)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(src, None, f"cannot read the camera model file: {exc}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(src, None, f"not valid TOML: {exc}") from None
    fmt = raw.get("format")
    if fmt != FORMAT:
        raise SceneError(src, "format", f"expected {FORMAT!r} (a file written by `stereo-servo calibrate`), got {fmt!r:.60}")
    cams = raw.get("camera")
    if not isinstance(cams, list) or not all(isinstance(c, dict) for c in cams):
        raise SceneError(src, "camera", "expected [[camera]] tables, one per rig camera")
    have = [c.get("name") for c in cams]
    out = []
    for want in names:
        if have.count(want) != 1:
            raise SceneError(src, "camera", f"needs exactly one [[camera]] named {want!r} (the scene's rig has "
                             f"{', '.join(map(repr, names))}); the file has {', '.join(map(repr, have)) or 'none'}")
        i = have.index(want)
        c = cams[i]
        key = f"camera[{i}]"
        missing = [k for k in CAMERA_KEYS if k not in c]
        if missing:
            raise SceneError(src, f"{key}.{missing[0]}", f"missing; a [[camera]] holds {', '.join(CAMERA_KEYS)}")
        res = c["resolution"]
        if res != list(resolution):
            raise SceneError(src, f"{key}.resolution", f"{res!r:.40} is not the scene's resolution {list(resolution)}: "
                             "calibrate at the resolution the scene renders")
        fx, fy = _num(src, f"{key}.fx_px", c["fx_px"]), _num(src, f"{key}.fy_px", c["fy_px"])
        for k, f in (("fx_px", fx), ("fy_px", fy)):
            if f <= 0:
                raise SceneError(src, f"{key}.{k}", f"must be > 0, got {f:g}")
        K = np.array([[fx, 0.0, _num(src, f"{key}.cx_px", c["cx_px"])],
                      [0.0, fy, _num(src, f"{key}.cy_px", c["cy_px"])], [0.0, 0.0, 1.0]])
        pitch = _num(src, f"{key}.pixel_size_um", c["pixel_size_um"])
        if not 0.5 <= pitch <= 100:
            raise SceneError(src, f"{key}.pixel_size_um", f"must be in [0.5, 100] µm (a sensor's pixel pitch), got {pitch:g}")
        dist = _vec(src, f"{key}.distortion", c["distortion"], 5)
        pos = _vec(src, f"{key}.position_m", c["position_m"], 3)
        rows = c["rotation"]
        if not isinstance(rows, list) or len(rows) != 3:
            raise SceneError(src, f"{key}.rotation", "expected 3 rows of 3 numbers")
        R = np.vstack([_vec(src, f"{key}.rotation", r, 3) for r in rows])
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise SceneError(src, f"{key}.rotation", "is not a proper rotation matrix (orthonormal, det +1) "
                             "to 1e-6")
        U, _, Vt = np.linalg.svd(R)  # the nearest rotation: the file's digits are rounded
        try:
            cam = CameraSpec.from_intrinsics(want, K, dist, U @ Vt, pos, resolution, pitch * 1e-6)
        except ModelError as exc:
            raise SceneError(src, key, str(exc)) from None
        if cam.has_distortion:
            from .lens import fold_reason

            why = fold_reason(cam.distortion, cam.K, cam.resolution)
            if why is not None:
                raise SceneError(src, f"{key}.distortion", f"camera {want!r}: {why}; allowed: coefficients whose map "
                                 "stays one-to-one over the frame")
        out.append(cam)
    return out[0], out[1]
