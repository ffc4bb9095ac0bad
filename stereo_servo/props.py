"""What else is in the cell: a part under the contour, a bench, a wall, bins and boxes.

- ``[part]``: the contour as a feature of a part. ``kind = "flare"``: a sheet-metal duct whose
  rim is the (closed) contour, its wall flaring away from the cameras at ``flare_deg`` from the
  rim's axis for ``depth_m``; the rendered contour tube is then the rim's paint. The wall leaves
  the rim backwards, so it never hides the tip sitting on the rim, nor the rim.
- ``[[prop]]``: any number of boxes, cylinders and spheres, each with its colour and an optional
  texture (``checker``, ``speckle``, ``gradient``).
- ``render.clutter = true``: a standard cell around any scene (:func:`clutter_props`): a
  speckled bench under the contour, a light wall behind the robot (the background is no longer
  black), a blue bin, a yellow box and a white cylinder (the contour is no longer the only
  bright thing), placed from the contour's and the cameras' geometry.

:func:`check_unhidden` (run when the world is built) refuses props that hide any of the contour
from a camera, naming the prop and the camera. The tip's and the contour's colours stay the
vision's own: a prop's hue must stay out of the tip's red and the contour's green (checked).
"""

from __future__ import annotations

import colorsys
from typing import Any

import numpy as np

__all__ = ["PROP_KEYS", "PART_KEYS", "PROP_KINDS", "PROP_TEXTURES", "clutter_props", "add_props", "add_part",
           "check_unhidden", "prop_color_problem"]

PROP_KINDS = ("box", "cylinder", "sphere")
PROP_TEXTURES = ("none", "checker", "speckle", "gradient")

PROP_KEYS: dict[str, tuple[str, Any, str]] = {
    "name": ("str", "", "the prop's name (default: prop<i>); messages name it"),
    "kind": ("str", "box", "one of: " + ", ".join(PROP_KINDS)),
    "size_m": ("vec3", [0.05, 0.05, 0.05], "[m]: a box's half-sizes (x, y, z), a cylinder's radius and half-height (third unused), a sphere's radius (others unused)"),
    "position_m": ("vec3", None, "centre in the world frame [m] (required)"),
    "euler_deg": ("vec3", [0.0, 0.0, 0.0], "orientation: rotations about the world's x, y, z, in that order [deg]"),
    "rgb": ("vec3", [0.6, 0.6, 0.6], "colour in [0, 1]; its hue must not be the tip's red or the contour's green"),
    "texture": ("str", "none", "one of: " + ", ".join(PROP_TEXTURES)),
}

PART_KEYS: dict[str, tuple[str, Any, str]] = {
    "kind": ("str", "none", "`none`, or `flare`: a sheet-metal duct whose rim is the (closed, roughly planar) contour"),
    "depth_m": ("float", 0.04, "how far the duct's wall runs back from the rim [m]"),
    "flare_deg": ("float", 35.0, "the wall's angle outwards from the rim's axis [deg], in [0, 60]"),
    "rgb": ("vec3", [0.55, 0.56, 0.58], "the sheet metal's colour"),
}


def prop_color_problem(rgb) -> str | None:
    """Why a prop of colour ``rgb`` would be taken for the tip or the contour (None: it would
    not): a saturated hue inside the vision's red or green range."""
    from .vision_base import DEFAULT_VISION_CONFIG as cfg

    r, g, b = (float(np.clip(c, 0, 1)) for c in rgb)
    chroma = 255.0 * (max(r, g, b) - min(r, g, b))
    if chroma < cfg.chroma_weight[0]:
        return None  # grey enough: no soft weight at all
    hue = colorsys.rgb_to_hsv(r, g, b)[0] * 180.0  # OpenCV's units
    for what, rng in (("the tip's red", cfg.tip.hue), ("the contour's green", cfg.contour.hue)):
        h0, h1 = rng
        inside = h0 <= hue <= h1 if h0 <= h1 else (hue >= h0 or hue <= h1)
        if inside:
            return f"its hue {hue:.0f} (OpenCV units) is {what} (hue {h0}–{h1}), which the vision looks for"
    return None


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def clutter_props(scene) -> list[dict[str, Any]]:
    """The standard cell of ``render.clutter`` around ``scene``: from the contour's bounding box
    and the cameras' mean position (the objects below and beside the contour's image, the wall
    behind the robot)."""
    pts = np.asarray(scene.contour.dense(2e-3))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c = 0.5 * (lo + hi)
    cams = np.mean([cam.position for cam in scene.rig.cameras], axis=0)
    top = max(lo[2] - 0.09, 0.06)  # the bench's top, below the contour
    back = _unit([cams[0] - c[0], cams[1] - c[1], 0.0])  # horizontal, towards the cameras
    side = np.cross([0.0, 0.0, 1.0], back)
    yaw = float(np.degrees(np.arctan2(back[1], back[0])))
    bench_c = c + 0.05 * back
    props = [
        {"name": "bench", "kind": "box", "size_m": [0.22, 0.45, top / 2], "euler_deg": [0.0, 0.0, yaw],
         "position_m": [bench_c[0], bench_c[1], top / 2], "rgb": [0.42, 0.42, 0.45], "texture": "speckle"},
        {"name": "wall", "kind": "box", "size_m": [0.02, 2.5, 1.5], "euler_deg": [0.0, 0.0, yaw],
         "position_m": list((c - 1.2 * back)[:2]) + [1.5], "rgb": [0.72, 0.70, 0.66], "texture": "gradient"},
        {"name": "bin", "kind": "box", "size_m": [0.05, 0.06, 0.035], "euler_deg": [0.0, 0.0, yaw + 10.0],
         "position_m": list((bench_c + 0.14 * back + 0.13 * side)[:2]) + [top + 0.035], "rgb": [0.12, 0.25, 0.7]},
        {"name": "box", "kind": "box", "size_m": [0.04, 0.04, 0.03], "euler_deg": [0.0, 0.0, yaw - 20.0],
         "position_m": list((bench_c + 0.1 * back - 0.17 * side)[:2]) + [top + 0.03], "rgb": [0.85, 0.72, 0.1]},
        {"name": "can", "kind": "cylinder", "size_m": [0.022, 0.03, 0.0], "euler_deg": [0.0, 0.0, 0.0],
         "position_m": list((bench_c + 0.16 * back - 0.02 * side)[:2]) + [top + 0.03], "rgb": [0.95, 0.95, 0.95]},
    ]
    return [{**{k: v[1] for k, v in PROP_KEYS.items()}, **p} for p in props]


def _texture(spec, name: str, kind: str, rgb) -> str | None:
    import mujoco

    if kind == "none":
        return None
    rgb = np.clip(np.asarray(rgb, float), 0, 1)
    dark = list(0.8 * rgb)
    light = list(np.minimum(1.0, 1.1 * rgb + 0.03))
    if kind == "checker":
        tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D,
                               builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=light, rgb2=dark, width=128, height=128)
    elif kind == "gradient":
        tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D,
                               builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=light, rgb2=dark, width=256, height=256)
    else:  # speckle: a flat colour with random lighter dots (seeded by MuJoCo)
        tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D,
                               builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT, rgb1=list(rgb), rgb2=list(rgb),
                               mark=mujoco.mjtMark.mjMARK_RANDOM, markrgb=light, random=0.08, width=256, height=256)
    return tex.name


def add_props(spec, props: list[dict[str, Any]]) -> None:
    """Add each prop (a :data:`PROP_KEYS` table) to the world body of ``spec``."""
    import mujoco

    from .camera import rotation_about

    kinds = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
             "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}
    for p in props:
        name = p["name"]
        R = np.eye(3)
        for axis, angle in zip(np.eye(3), p["euler_deg"]):
            if angle:
                R = rotation_about(axis, np.radians(angle)) @ R
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, R.flatten())
        tex = _texture(spec, f"prop_{name}", p["texture"], p["rgb"])
        mat = spec.add_material(name=f"prop_{name}", rgba=[*p["rgb"], 1.0], specular=0.1, shininess=0.2,
                                texrepeat=[4, 4] if p["texture"] != "gradient" else [1, 1])
        if tex is not None:
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex
            mat.rgba = [1.0, 1.0, 1.0, 1.0]  # the texture carries the colour
            mat.texuniform = p["texture"] != "gradient"
        size = [float(v) for v in p["size_m"]]
        body = spec.worldbody.add_body(name=f"prop_{name}", pos=list(p["position_m"]), quat=list(q))
        body.add_geom(name=f"prop_{name}", type=kinds[p["kind"]], size=size, material=mat.name,
                      contype=0, conaffinity=0, group=2)


def flare_mesh(points: np.ndarray, towards: np.ndarray, depth: float, flare_deg: float,
               rings: int = 8, start: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a duct wall leaving the closed curve ``points`` backwards
    (away from ``towards``, a point such as the cameras' centre) and outwards at ``flare_deg``,
    from ``start`` [m] along the wall (the rim's paint covers its edge) to ``depth``."""
    P = np.asarray(points, float)
    c = P.mean(axis=0)
    _, _, Vt = np.linalg.svd(P - c)
    n = Vt[2] if (np.asarray(towards) - c) @ Vt[2] > 0 else -Vt[2]  # the rim's axis, towards the cameras
    radial = (P - c) - np.outer((P - c) @ n, n)
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    phi = np.radians(flare_deg)
    w = -np.cos(phi) * n[None, :] + np.sin(phi) * radial
    s = np.linspace(start, depth, rings + 1)
    V = (P[None, :, :] + s[:, None, None] * w[None, :, :]).reshape(-1, 3)
    m = len(P)
    i = np.arange(rings)[:, None]
    k = np.arange(m)[None, :]
    a0, a1 = i * m + k, i * m + (k + 1) % m
    b0, b1 = (i + 1) * m + k, (i + 1) * m + (k + 1) % m
    F = np.concatenate([np.stack([a0, b0, b1], -1).reshape(-1, 3), np.stack([a0, b1, a1], -1).reshape(-1, 3)])
    F = np.concatenate([F, F[:, ::-1]])  # both faces: the inside and the outside are seen
    return V, F


def add_part(spec, scene) -> None:
    """The ``[part]`` of ``scene`` (a flared duct whose rim is the contour), if any."""
    import mujoco

    part = scene.settings["part"]
    if part["kind"] == "none":
        return
    cams = np.mean([c.position for c in scene.rig.cameras], axis=0)
    # The wall starts behind the rim's paint (the tube), never inside it: a wall through the tube's
    # centre showed in front of its outer half in the renders (1.2-px bias of the centreline).
    tube = scene.settings["contour"]["tube_radius_m"]
    V, F = flare_mesh(scene.contour.dense(3e-3), cams, part["depth_m"], part["flare_deg"], start=1.0 * tube)
    mesh = spec.add_mesh(name="part_wall", uservert=V.ravel().tolist(), userface=F.ravel().tolist())
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    mat = spec.add_material(name="part_metal", rgba=[*part["rgb"], 1.0], specular=0.35, shininess=0.5,
                            reflectance=0.0)
    body = spec.worldbody.add_body(name="part")
    body.add_geom(name="part_wall", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, material=mat.name,
                  contype=0, conaffinity=0, group=2)


def check_unhidden(world, margin_m: float = 0.0) -> None:
    """SceneError when a prop or the part hides a point of the contour from a camera (a ray
    from the camera's centre to the contour point meets its geom first)."""
    import mujoco

    from .errors import SceneError

    m, d = world.model, world.data
    scene = world.scene
    mine = [i for i in range(m.ngeom) if (m.geom(i).name or "").startswith(("prop_", "part_"))]
    if not mine:
        return
    pts = np.asarray(scene.contour.dense(4e-3))
    geomid = np.zeros(1, dtype=np.int32)
    groups = np.zeros(6, dtype=np.uint8)
    groups[2] = 1  # props and the part only
    path = str(scene.path) if scene.path is not None else "<scene>"
    tube = scene.settings["contour"]["tube_radius_m"]
    for cam in scene.rig.cameras:
        hidden = []
        for p in pts:
            v = p - cam.position
            dist = float(np.linalg.norm(v))
            hit = mujoco.mj_ray(m, d, cam.position, v / dist, groups, 1, -1, geomid)
            if hit >= 0 and hit < dist - tube - margin_m:
                hidden.append(m.geom(int(geomid[0])).name)
        if hidden:
            name = max(set(hidden), key=hidden.count)
            key = "part" if name.startswith("part_") else "prop"
            raise SceneError(path, key, f"{name.removeprefix('prop_').removeprefix('part_')!r} hides "
                             f"{100 * len(hidden) / len(pts):.0f}% of the contour from camera {cam.name!r}; move it out of "
                             "the camera's line of sight to the contour")
