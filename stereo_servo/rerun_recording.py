"""An episode as a Rerun recording (``stereo-servo run SCENE --rerun PATH.rrd``).

One row per control step on the timeline ``step`` (and the simulation time on ``sim_time``):

- ``world/cameras/<name>/image``: each camera's whole image, downscaled as the video is
  (``render.video_scale``), under the camera's pinhole (so the 3-D view draws its frustum), with
  2-D overlays in the downscaled image's pixels: ``contour`` (the t = 0 contour image the
  controller uses), ``falsified`` (the arcs the falsifier removed), ``tip`` (the measured tip)
  and ``setpoint`` (y_di);
- the 3-D world: ``world/contour`` (the true C), ``world/tip`` and ``world/tip_path`` (the
  true tip and its path so far), ``world/setpoint`` (the set-point pair triangulated under the
  model rig G_q), and the arm: ``world/arm/<link>`` (each link's pose per step) with its mesh
  (``world/arm/<link>/mesh``, logged once) and ``world/arm/tool`` (the rod, flange to tip);
- scalars: ``scalars/distance_mm`` (to C), ``scalars/speed_mm_s`` (the commanded |u|),
  ``scalars/error_px`` (|e|), ``scalars/loop_gain`` (the controller's measured ρ where it has
  one), and ``status`` as a text log.

Open it with ``rerun PATH.rrd`` (``pip install 'stereo_servo[viewer]'`` brings the viewer), or
read it back with ``rerun.chunk.RrdReader``. Needs the ``viewer`` extra.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import MissingExtraError

if TYPE_CHECKING:
    from .world import World

__all__ = ["RerunRecording", "ENTITIES", "require_viewer_extra"]

#: Every entity path the recording logs (``<cam>`` each camera's name).
ENTITIES = (
    "world/contour", "world/tip", "world/tip_path", "world/setpoint", "world/cameras/<cam>",
    "world/cameras/<cam>/image", "world/cameras/<cam>/image/contour", "world/cameras/<cam>/image/falsified",
    "world/cameras/<cam>/image/tip", "world/cameras/<cam>/image/setpoint",
    "scalars/distance_mm", "scalars/speed_mm_s", "scalars/error_px", "scalars/loop_gain", "status",
    "world/arm/<link>", "world/arm/<link>/mesh", "world/arm/tool",
)


def arm_mesh_geoms(model) -> list[tuple[str, int]]:
    """(link name, geom id) of the arm's mesh geoms (the robot's links: not the contour, a part,
    a prop or a calibration board)."""
    import mujoco

    out = []
    for g in range(model.ngeom):
        name = model.geom(g).name or ""
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH or model.geom_bodyid[g] == 0:
            continue
        if name.startswith(("contour", "part_", "prop_", "calibration_")):
            continue
        out.append((model.body(model.geom_bodyid[g]).name, g))
    return out


def _vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    n = np.zeros_like(V)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    for k in range(3):
        np.add.at(n, F[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
_PATH_POINTS = 400  # the tip's path is logged with at most this many points (decimated)


def require_viewer_extra():
    """The ``rerun`` module, or :class:`MissingExtraError` saying what to install."""
    try:
        import rerun
    except ImportError:
        raise MissingExtraError("--rerun needs the viewer extra (rerun-sdk), which is not installed; "
                                "install it with: pip install 'stereo_servo[viewer]'") from None
    return rerun


class RerunRecording:
    """Logs an episode's steps into a Rerun recording saved to ``path`` (or spawned into a
    viewer with ``spawn=True``). The episode's recorder calls :meth:`step` once per step and
    :meth:`close` at the end.

    Args:
        world: the episode's world (its scene, cameras and the views' renderer).
        path: the ``.rrd`` file to write, or None with ``spawn``.
        scale: the images' size relative to the camera resolution (``render.video_scale``).
        spawn: also stream to a Rerun viewer started for it.
        controller: the episode's controller (its measured loop gain ρ, where it has one).
    """

    def __init__(self, world: "World", path: str | Path | None, *, scale: float, spawn: bool = False,
                 controller: Any = None) -> None:
        rr = require_viewer_extra()
        from .video import ViewRenderer

        self._rr = rr
        self.controller = controller
        self.scene = world.scene
        self.path = Path(path) if path is not None else None
        self.rec = rr.RecordingStream("stereo_servo", recording_id=None)
        if self.path is not None:
            self.rec.save(str(self.path))
        if spawn:
            self.rec.spawn(connect=self.path is None)
        self._views = ViewRenderer(world, scale)
        import mujoco

        self._mj = mujoco
        self._model = world.model
        self._data = mujoco.MjData(world.model)  # the arm's poses, apart from the episode's data
        self._links = arm_mesh_geoms(world.model)
        self._flange = int(world.model.geom_bodyid[world.tip_geom])  # the tool's body: the flange
        self.scene_tip_site = world.tip_site
        W, H = self.scene.resolution
        w, h = self._views.size
        self._k = np.array([w / W, h / H], float)  # camera pixels → image pixels
        self._names = tuple(c.name for c in self.scene.rig.cameras)
        self._path: list[np.ndarray] = []
        self.steps = 0
        self._log_static()

    def _log_static(self) -> None:
        rr, rec = self._rr, self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/contour", rr.LineStrips3D([self.scene.contour.dense(1e-3)], colors=[(40, 220, 40)],
                                                 radii=0.001), static=True)
        m = self._model
        for link, g in self._links:
            mid = m.geom_dataid[g]
            V = m.mesh_vert[m.mesh_vertadr[mid]:m.mesh_vertadr[mid] + m.mesh_vertnum[mid]].astype(np.float32)
            F = m.mesh_face[m.mesh_faceadr[mid]:m.mesh_faceadr[mid] + m.mesh_facenum[mid]].astype(np.uint32)
            rgb = (np.clip(m.geom_rgba[g][:3], 0, 1) * 255).astype(np.uint8)
            rec.log(f"world/arm/{link}/mesh", rr.Mesh3D(vertex_positions=V, triangle_indices=F,
                                                       vertex_normals=_vertex_normals(V, F).astype(np.float32),
                                                       albedo_factor=[*rgb.tolist(), 255]), static=True)
        w, h = self._views.size
        for cam in self.scene.rig.cameras:
            K = cam.K * np.array([[self._k[0]], [self._k[1]], [1.0]])  # the downscaled image's intrinsics
            rec.log(f"world/cameras/{cam.name}",
                    rr.Transform3D(translation=cam.position, mat3x3=cam.rotation), static=True)
            rec.log(f"world/cameras/{cam.name}",
                    rr.Pinhole(image_from_camera=K, resolution=[w, h], camera_xyz=rr.ViewCoordinates.RDF,
                               image_plane_distance=0.1), static=True)

    def step(self, record, qpos: np.ndarray, distance_m: float) -> None:
        """Log one step (a :class:`~stereo_servo.loop.StepRecord`) with the arm's joint
        positions (the views are rendered from them) and the distance to C [m]."""
        loop_gain = getattr(self.controller, "loop_gain_ratio", None)
        rr, rec = self._rr, self.rec
        k, t = record.k, record.t
        rec.set_time("step", sequence=k)
        rec.set_time("sim_time", duration=float(t))
        cmd, m = record.command, record.measurement
        info = cmd.info if cmd is not None else {}
        yd = np.asarray(info.get("yd", np.full(4, np.nan)), float).reshape(4)
        if k == 0:
            for name, contour in zip(self._names, record.contours):
                v = contour.vertices * self._k
                rec.log(f"world/cameras/{name}/image/contour",
                        rr.LineStrips2D([np.vstack([v, v[:1]]) if contour.closed else v], colors=[(40, 220, 40)],
                                        radii=0.5), static=True)
        for i, (name, view) in enumerate(zip(self._names, self._views.render(qpos))):
            base = f"world/cameras/{name}/image"
            rec.log(base, rr.Image(view))
            y = m.y[2 * i:2 * i + 2]
            rec.log(f"{base}/tip", rr.Points2D([y * self._k] if m.visible[i] else [], colors=[(255, 60, 60)],
                                               radii=3.0))
            rec.log(f"{base}/setpoint", rr.Points2D([yd[2 * i:2 * i + 2] * self._k] if np.all(np.isfinite(
                yd[2 * i:2 * i + 2])) else [], colors=[(255, 255, 0)], radii=3.0))
            arcs = []
            for lo, hi in (info.get("falsified") or ((), ()))[i]:
                s = np.linspace(lo, hi, max(int(hi - lo) + 2, 2))
                arcs.append(record.contours[i].point_at(s) * self._k)
            rec.log(f"{base}/falsified", rr.LineStrips2D(arcs, colors=[(255, 0, 255)], radii=1.0))
        d = self._data
        d.qpos[:] = qpos
        self._mj.mj_kinematics(self._model, d)
        for link, g in self._links:
            rec.log(f"world/arm/{link}", rr.Transform3D(translation=d.geom_xpos[g], mat3x3=d.geom_xmat[g].reshape(3, 3)))
        rec.log("world/arm/tool", rr.LineStrips3D([[d.xpos[self._flange], d.site_xpos[self.scene_tip_site]]],
                                                  colors=[(90, 90, 96)], radii=0.004))
        tip = np.asarray(record.tip, float)
        self._path.append(tip)
        stride = max(1, int(np.ceil(len(self._path) / _PATH_POINTS)))
        path = np.array(self._path[::stride] + ([tip] if (len(self._path) - 1) % stride else []))
        rec.log("world/tip", rr.Points3D([tip], colors=[(255, 60, 60)], radii=0.004))
        rec.log("world/tip_path", rr.LineStrips3D([path], colors=[(255, 120, 120)], radii=0.0007))
        if np.all(np.isfinite(yd)):
            rec.log("world/setpoint", rr.Points3D([self.scene.model_rig.triangulate(yd)], colors=[(255, 255, 0)],
                                                  radii=0.003))
        else:
            rec.log("world/setpoint", rr.Points3D(np.zeros((0, 3))))
        e = np.asarray(info.get("e", np.full(4, np.nan)), float)
        rec.log("scalars/distance_mm", rr.Scalars(float(distance_m) * 1e3))
        rec.log("scalars/speed_mm_s", rr.Scalars(float(np.linalg.norm(record.u)) * 1e3))
        rec.log("scalars/error_px", rr.Scalars(float(np.linalg.norm(e)) if np.all(np.isfinite(e)) else np.nan))
        rec.log("scalars/loop_gain", rr.Scalars(float(loop_gain) if loop_gain is not None else np.nan))
        rec.log("status", rr.TextLog(cmd.status.value if cmd is not None else "tip not seen"))
        self.steps += 1

    def close(self) -> None:
        """Flush and close the file (the recording is complete on disk after it)."""
        self._views.close()
        self.rec.flush()
        self.rec.disconnect()
