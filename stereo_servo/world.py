"""Assemble the MuJoCo world of a scene with MjSpec.

robot file (``models/<arm.robot>.xml``, meshes from the installed package) + the two cameras of the
true rig + the contour as a thin emissive tube mesh + a floor + one light without
shadows (unless the scene asks for them) + offscreen-buffer and anti-aliasing settings.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from . import _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import mujoco
import numpy as np

from .camera import MUJOCO_FROM_OPENCV, CameraSpec
from .errors import ModelError
from .robots import RobotSpec, get_robot
from .scene import Scene

__all__ = ["World", "build_world", "build_spec", "export_xml", "camera_quat", "camera_principal_pixel", "add_camera",
           "TUBE_SEGMENT_M", "CONTOUR_RGB"]

HEADLIGHT_GAIN = 0.35  # the camera-side headlight's ambient and diffuse at render.light_level = 1
KEY_LIGHT_GAIN = 0.6  # the key light's diffuse at render.light_level = 1
TUBE_SEGMENT_M = 2e-3  # [m] spacing of the rings of the rendered contour tube
CONTOUR_RGB = (0.1, 0.9, 0.1)  # saturated green, emissive: the vision pipeline's contour colour


def camera_quat(cam: CameraSpec) -> np.ndarray:
    """MuJoCo (w, x, y, z) orientation of an OpenCV-convention camera."""
    R_mj = cam.rotation @ MUJOCO_FROM_OPENCV
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, R_mj.flatten())
    return q


def camera_principal_pixel(cam: CameraSpec) -> np.ndarray:
    """MuJoCo ``principalpixel`` of a camera whose principal point is ``cam.principal_offset``
    = (du, dv) px from the image centre, u right and v down (camera.py's convention).

    Since MuJoCo 3.6 (the fix of its swapped vertical frustum bounds) ``principalpixel`` =
    (px, py) puts the principal point at (W/2 − px, H/2 − py) in (column, row): both signs
    flip. Before 3.6 the row was H/2 + py (pyproject.toml's lower bound is above 3.6);
    tests/test_principal_point.py checks the convention on the installed MuJoCo."""
    du, dv = cam.principal_offset
    return np.array([-du, -dv], dtype=float)


def add_camera(body: mujoco.MjsBody, cam: CameraSpec) -> mujoco.MjsCamera:
    """Add ``cam`` to ``body`` (a fixed MuJoCo camera) with its intrinsics: sensor size,
    focal length, resolution and principal point."""
    c = body.add_camera(name=cam.name, pos=cam.position, quat=camera_quat(cam))
    c.sensor_size = np.array(cam.sensor_size, dtype=float)
    c.focal_length = np.array([cam.focal_length, cam.focal_length], dtype=float)
    c.resolution = np.array(cam.resolution, dtype=float)
    c.principal_pixel = camera_principal_pixel(cam)
    return c


def robot_spec(robot: str | RobotSpec = "ur5") -> mujoco.MjSpec:
    """The robot file of ``robot`` (a registry name) as an MjSpec, meshes resolved against the
    installed package."""
    robot = get_robot(robot)
    spec = mujoco.MjSpec.from_file(str(robot.mjcf_path))
    spec.meshdir = str(robot.mesh_path())
    return spec


def build_spec(scene: Scene) -> mujoco.MjSpec:
    """The whole world of ``scene`` as an (uncompiled) MjSpec."""
    spec = robot_spec(scene.robot)
    spec.modelname = f"stereo_servo_{scene.name}"
    W, H = scene.resolution
    spec.visual.global_.offwidth = max(640, W)
    spec.visual.global_.offheight = max(480, H)
    spec.visual.quality.offsamples = scene.config.render.samples  # multisample anti-aliasing
    spec.visual.quality.shadowsize = 4096
    level = scene.config.render.light_level
    spec.visual.headlight.ambient = [HEADLIGHT_GAIN * level] * 3
    spec.visual.headlight.diffuse = [HEADLIGHT_GAIN * level] * 3
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.option.timestep = scene.config.episode.physics_dt_s
    wb = spec.worldbody

    if scene.config.render.floor:
        tex = spec.add_texture(
            name="floor_grid",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            rgb1=[0.42, 0.42, 0.42],
            rgb2=[0.36, 0.36, 0.36],
            width=256,
            height=256,
        )
        mat = spec.add_material(name="floor", texrepeat=[8, 8], reflectance=0.0)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
        wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.05],
                    material="floor", contype=0, conaffinity=0)

    wb.add_light(
        name="key_light",
        pos=[1.5, 0.0, 2.0],
        dir=list(scene.config.render.light_direction),
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        castshadow=bool(scene.config.render.shadows),
        diffuse=[KEY_LIGHT_GAIN * level] * 3,
        specular=[0.1, 0.1, 0.1],
    )

    for cam in scene.rig.cameras:
        add_camera(wb, cam)

    _add_tube(spec, scene)
    from .props import add_part, add_props, clutter_props

    add_part(spec, scene)
    add_props(spec, [*scene.settings["prop"], *(clutter_props(scene) if scene.config.render.clutter else [])])

    q0 = scene.initial_q if scene.initial_q is not None else np.array(spec.key("home").qpos)
    key = spec.add_key(name="initial", qpos=list(q0), ctrl=list(q0))
    del key
    return spec


TUBE_SIDES = 12  # polygon sides of the tube's cross-section


def tube_mesh(points: np.ndarray, radius: float, closed: bool, sides: int = TUBE_SIDES) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n·sides (+2), 3) and triangles (m, 3) of a tube of ``radius`` swept along the
    ordered ``points`` (a polygon cross-section carried by parallel transport, so the tube does
    not twist; flat caps on an open curve).

    The walls face inward: MuJoCo culls back faces, so each camera sees only the tube's far
    half, and the tip touching the curve is not hidden by the near wall (the contour is a
    marker, like a painted line, which cannot hide a tool on it; only a cap, past an open
    end, can hide a part of a tip beyond that end). The caps face both ways,
    so an open end's silhouette is its whole cap from either side: the mask reaches 0 to a
    half-width past the curve's end whichever way the end faces (the vision's end model,
    ``contour_end_cap_widths``). With one-sided caps an end facing away from a camera showed
    the far wall only and ended up to a half-width short."""
    P = np.asarray(points, float)
    n = len(P)
    T = (np.roll(P, -1, 0) - np.roll(P, 1, 0)) if closed else np.gradient(P, axis=0)
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    N = np.empty_like(P)
    ref = np.eye(3)[int(np.argmin(np.abs(T[0])))]
    N[0] = np.cross(T[0], ref)
    N[0] /= np.linalg.norm(N[0])
    for i in range(1, n):
        v = N[i - 1] - (N[i - 1] @ T[i]) * T[i]
        N[i] = v / np.linalg.norm(v)
    B = np.cross(T, N)
    th = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.cos(th)[None, :, None] * N[:, None, :] + np.sin(th)[None, :, None] * B[:, None, :]
    V = (P[:, None, :] + radius * ring).reshape(-1, 3)
    i = np.arange(n if closed else n - 1)[:, None]
    k = np.arange(sides)[None, :]
    a0, a1 = i * sides + k, i * sides + (k + 1) % sides
    b0, b1 = ((i + 1) % n) * sides + k, ((i + 1) % n) * sides + (k + 1) % sides
    F = np.concatenate([np.stack([a0, b0, b1], -1).reshape(-1, 3), np.stack([a0, b1, a1], -1).reshape(-1, 3)])
    if not closed:
        c0, c1 = len(V), len(V) + 1
        V = np.vstack([V, P[0], P[-1]])
        k = np.arange(sides)
        caps0 = np.stack([np.full(sides, c0), (k + 1) % sides, k], -1)
        caps1 = np.stack([np.full(sides, c1), (n - 1) * sides + k, (n - 1) * sides + (k + 1) % sides], -1)
        F = np.concatenate([F, caps0, caps1, caps0[:, ::-1], caps1[:, ::-1]])
    return V, F


def _add_tube(spec: mujoco.MjSpec, scene: Scene) -> None:
    """The contour as one emissive tube mesh (one geom: ~3× cheaper to render on the CPU than
    a chain of ~100 capsules at MuJoCo's default tessellation)."""
    c = scene.settings["contour"]
    mat = spec.add_material(name="contour", rgba=[*CONTOUR_RGB, 1.0], emission=1.0, specular=0.0, shininess=0.0)
    V, F = tube_mesh(scene.contour.dense(TUBE_SEGMENT_M), c["tube_radius_m"], scene.contour.closed)
    mesh = spec.add_mesh(name="contour_tube", uservert=V.ravel().tolist(), userface=F.ravel().tolist())
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    body = spec.worldbody.add_body(name="contour")
    body.add_geom(name="contour_tube", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, material=mat.name,
                  contype=0, conaffinity=0, group=1)


@dataclass
class World:
    """A compiled world: model, data, and the ids the episode needs."""

    scene: Scene
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    tip_site: int
    tip_geom: int
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    contour_geoms: np.ndarray
    #: the arm's qpos at the last physics sub-steps, for a camera's exposure
    #: (:mod:`stereo_servo.exposure`; None: instantaneous images)
    qpos_history: object = None

    def reset(self) -> None:
        """Back to the scene's initial configuration, at rest."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("initial").id)
        mujoco.mj_forward(self.model, self.data)
        if self.qpos_history is not None:
            self.qpos_history.reset(self.data.qpos)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[self.qpos_adr].copy()

    @property
    def dq(self) -> np.ndarray:
        return self.data.qvel[self.dof_adr].copy()

    def set_q(self, q: np.ndarray) -> None:
        """Teleport the arm (tests, rendering poses): qpos and servo targets, then forward."""
        self.data.qpos[self.qpos_adr] = q
        self.data.qvel[self.dof_adr] = 0.0
        self.data.ctrl[:] = q
        mujoco.mj_forward(self.model, self.data)

    @property
    def tip_position(self) -> np.ndarray:
        """True 3-D tip position [m] (ground truth; never given to the controller)."""
        return self.data.site_xpos[self.tip_site].copy()

    @property
    def velocity_limit(self) -> np.ndarray:
        return np.asarray(self.model.numeric("velocity_limit").data, float).copy()


def lighting_at(scene: Scene, t: float) -> tuple[float, np.ndarray]:
    """The lighting's level and the key light's unit direction at time ``t`` [s]: the start's,
    or on the way to ``render.light_level_end`` / ``light_direction_end`` (linear in the level,
    uniform in the angle), reached at ``episode.duration_s``."""
    r = scene.config.render
    a = min(max(t / scene.config.episode.duration_s, 0.0), 1.0)
    level = r.light_level if not r.light_level_end else (1 - a) * r.light_level + a * r.light_level_end
    d0 = np.asarray(r.light_direction, float)
    d0 = d0 / np.linalg.norm(d0)
    if not np.any(r.light_direction_end):
        return float(level), d0
    d1 = np.asarray(r.light_direction_end, float)
    d1 = d1 / np.linalg.norm(d1)
    angle = float(np.arccos(np.clip(d0 @ d1, -1.0, 1.0)))
    if angle < 1e-12:
        return float(level), d0
    d = (np.sin((1 - a) * angle) * d0 + np.sin(a * angle) * d1) / np.sin(angle)  # slerp
    return float(level), d / np.linalg.norm(d)


def set_lighting(world: "World", t: float) -> None:
    """Put the scene's lighting at time ``t`` into the world's model (and the light's current
    direction into its data): the renders that follow see it."""
    level, d = lighting_at(world.scene, t)
    m = world.model
    m.vis.headlight.ambient[:] = HEADLIGHT_GAIN * level
    m.vis.headlight.diffuse[:] = HEADLIGHT_GAIN * level
    lid = m.light("key_light").id
    m.light_diffuse[lid] = KEY_LIGHT_GAIN * level
    m.light_dir[lid] = d
    world.data.light_xdir[lid] = d


def build_world(scene: Scene, spec: mujoco.MjSpec | None = None) -> World:
    """Compile the scene's world (or ``spec``, that world with additions of the caller's, such
    as the calibration board) and reset it to the initial configuration."""
    spec = build_spec(scene) if spec is None else spec
    model = spec.compile()
    data = mujoco.MjData(model)
    joints = [model.joint(n) for n in get_robot(scene.robot).joint_names]
    geoms = np.array(
        [i for i in range(model.ngeom) if (model.geom(i).name or "").startswith("contour")], dtype=int
    )
    world = World(
        scene=scene,
        spec=spec,
        model=model,
        data=data,
        tip_site=model.site("tip").id,
        tip_geom=model.geom("tip").id,
        qpos_adr=np.array([j.qposadr[0] for j in joints]),
        dof_adr=np.array([j.dofadr[0] for j in joints]),
        contour_geoms=geoms,
    )
    world.reset()
    from .props import check_unhidden

    check_unhidden(world)
    return world


def export_xml(scene: Scene, path: str | Path) -> Path:
    """Write the assembled MJCF with its meshes beside it, so that the directory opens in plain
    MuJoCo on any machine (``python -m mujoco.viewer --mjcf=DIR/world.xml``).

    ``path`` is a directory (an existing one, or one named with a trailing ``/``), which gets
    ``world.xml``, or the ``.xml`` file itself. The robot's meshes are copied into
    ``meshes/`` beside the file and the MJCF's ``meshdir`` is that relative path; nothing in
    the file points at this machine's installation. Returns the file written."""
    import shutil

    spec = build_spec(scene)
    spec.compile()  # the world is valid with the installed meshes before it is written
    out = Path(path)
    if str(path).endswith(("/", "\\")) or out.is_dir() or out.suffix.lower() != ".xml":
        out = out / "world.xml"
    out.parent.mkdir(parents=True, exist_ok=True)
    src = Path(spec.meshdir)
    dst = out.parent / "meshes"
    dst.mkdir(exist_ok=True)
    for mesh in spec.meshes:
        if mesh.file:
            target = dst / mesh.file
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src / mesh.file, target)
    spec.meshdir = str(dst.resolve())  # to_xml compiles: against the copies, then made relative
    import xml.etree.ElementTree as ET

    root = ET.fromstring(spec.to_xml())
    compilers = root.findall("compiler")
    if len(compilers) != 1 or compilers[0].get("meshdir") != spec.meshdir:
        raise ModelError(f"export: the MJCF holds {len(compilers)} <compiler> elements, expected one with meshdir")
    compilers[0].set("meshdir", "meshes")
    ET.indent(root)
    out.write_text(ET.tostring(root, encoding="unicode") + "\n")
    return out
