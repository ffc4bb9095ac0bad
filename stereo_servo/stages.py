"""An episode's stages, built once from a scene: the world, the sensor, the controller, the
plant and the recorder.

:func:`build_stages` is the one place they are made. :func:`stereo_servo.episode.run` runs
them through the loop (:func:`stereo_servo.loop.run_loop`); ``run_episode`` is the two in a
row; the Gymnasium environment (:mod:`stereo_servo.gym_env`) drives the same stages with a
policy's actions. To run an episode with stages of one's own (a spy on the controller, another
sensor), build the defaults and ``dataclasses.replace`` the one to change::

    stages = build_stages(scene)
    result = run(replace(stages, controller=MyController(scene.model_rig)))
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Mapping

from . import _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import numpy as np

from .controllers import build_controller
from .loop import Controller, StepRecord
from .plants import ArmPlant
from .scene import Scene
from .sensors import RenderedSensor
from .status import Status
from .world import World, build_world

__all__ = ["Stages", "build_stages", "episode_steps", "EpisodeLog", "Recorder"]


@dataclass(frozen=True)
class Stages:
    """What an episode runs: ``world`` (MuJoCo), ``sensor`` (render + vision),
    ``controller`` (on the model rig G_q), ``plant`` (differential IK + servos + physics) and
    ``recorder`` (the ``on_step`` hook: the log, the video, the progress bar). Stages are
    used once: build new ones for the next episode."""

    scene: Scene
    world: World
    sensor: RenderedSensor
    controller: Controller
    plant: ArmPlant
    recorder: "Recorder"


def episode_steps(scene: Scene) -> int:
    """The number of control steps after t = 0 that ``episode.duration_s`` holds."""
    ep = scene.config.episode
    return int(np.floor(ep.duration_s * ep.control_rate_hz + 1e-9))


def build_stages(scene: Scene, *, controller: Controller | None = None, seed: int | None = None,
                 renderer_class: type | None = None) -> Stages:
    """The scene's stages: its world, the rendered sensor (seeded by ``seed``, default the
    scene's ``episode.seed``; its cameras rendered by ``renderer_class``, default
    :class:`~stereo_servo.render.StereoRenderer`, or a subclass that edits what they read out,
    a fault injected), its ``controller.kind`` (or ``controller``), the arm and a recorder with
    a log for the whole ``episode.duration_s``."""
    world = build_world(scene)
    plant = ArmPlant.for_scene(scene, world)
    ctrl = build_controller(scene) if controller is None else controller
    sensor = RenderedSensor(scene, world, np.random.default_rng(scene.config.episode.seed if seed is None else seed),
                            renderer_class=renderer_class)
    recorder = Recorder(scene, plant, sensor, EpisodeLog(episode_steps(scene) + 1, plant.ik.arm.model.nq))
    return Stages(scene=scene, world=world, sensor=sensor, controller=ctrl, plant=plant, recorder=recorder)


def _overlay_step(cmd):
    """What the video's overlay reads of a command, copied (the frame is drawn later)."""
    from types import SimpleNamespace

    info = cmd.info
    yd = info.get("yd")
    return SimpleNamespace(yd=np.array(yd if yd is not None else np.full(4, np.nan), float),
                           falsified=info.get("falsified", ((), ())), status=cmd.status)


def _arcs(detail) -> np.ndarray:
    """Per image, the outline arc [deg] the tip's centre rests on (360: whole disk; NaN: unseen)."""
    return np.array([o.arc_deg if getattr(o, "arc_deg", None) is not None else np.nan for o in detail])


class EpisodeLog:
    """Per-control-step arrays, preallocated for the whole episode."""

    #: Shapes of one row; ``"n"`` is the arm's number of joints.
    FIELDS = {
        "t": (), "q": ("n",), "dq": ("n",), "q_cmd": ("n",), "tip": (3,), "y": (4,), "visible": (2,),
        "yd": (4,), "e": (4,), "u": (3,), "distance": (), "status": (), "confidence": (), "tip_arc_deg": (2,),
    }

    def __init__(self, capacity: int, n_joints: int) -> None:
        self.n = 0
        self._extra: dict[str, np.ndarray] = {}
        self._a = {
            k: np.full((capacity, *(n_joints if d == "n" else d for d in shape)),
                       np.nan if k not in ("visible", "status") else 0,
                       dtype=bool if k == "visible" else (np.int16 if k == "status" else float))
            for k, shape in self.FIELDS.items()
        }

    def append(self, info: Mapping[str, Any] | None = None, **row: Any) -> None:
        for k, v in row.items():
            self._a[k][self.n] = v
        # A controller's other scalar info (chang_adaptive's updates, say) as ``info_<key>``
        # columns, NaN on the steps without it.
        for k, v in (info or {}).items():
            if k in self.FIELDS or isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                continue
            col = self._extra.get(k)
            if col is None:
                col = self._extra[k] = np.full(len(self._a["t"]), np.nan)
            col[self.n] = float(v)
        self.n += 1

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: v[: self.n].copy() for k, v in self._a.items()}
        out.update({f"info_{k}": v[: self.n].copy() for k, v in self._extra.items()})
        return out


@contextmanager
def _sigint_deferred():
    """Hold a SIGINT that arrives inside the block and raise its KeyboardInterrupt on leaving
    it (main thread with a Python-level handler only; elsewhere the block runs as is)."""
    prev = signal.getsignal(signal.SIGINT) if threading.current_thread() is threading.main_thread() else None
    if not callable(prev):
        yield
        return
    got: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, prev)
    if got:
        raise KeyboardInterrupt


class Recorder:
    """The episode's ``on_step`` hook: the log row, the video frame and the progress bar."""

    def __init__(self, scene: Scene, plant: ArmPlant, sensor: RenderedSensor, log: EpisodeLog) -> None:
        self.scene, self.plant, self.sensor, self.log = scene, plant, sensor, log
        self.writer = None
        self.rerun = None  # a RerunRecording (stereo_servo.rerun_recording), or None
        self.watchers: list = []  # more per-step hooks, called with the StepRecord after it is logged (a viewer)
        self.bar = None
        self._status_index = {s: i for i, s in enumerate(Status)}

    def open_progress(self, n_records: int) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=n_records, desc=self.scene.name, unit="step", leave=False, disable=None)  # off without a TTY

    def __call__(self, rec: StepRecord) -> None:
        # The log row and the video frame are one record: Ctrl-C between them left an
        # interrupted episode with one row more than frames (88 frames for 89 steps).
        with _sigint_deferred():
            self._record(rec)

    def _record(self, rec: StepRecord) -> None:
        m, cmd, plant = rec.measurement, rec.command, self.plant
        dist = float(self.scene.contour.distance(rec.tip))
        info = cmd.info if cmd is not None else {}
        self.log.append(t=rec.t, q=plant.q, dq=plant.dq, q_cmd=plant.q_cmd, tip=rec.tip, y=m.y, visible=m.visible,
                        yd=info.get("yd", np.nan), e=info.get("e", np.nan), u=rec.u, distance=dist,
                        status=self._status_index[cmd.status] if cmd is not None else -1,
                        confidence=info.get("confidence", np.nan), tip_arc_deg=_arcs(m.detail), info=info)
        if self.writer is not None:  # the worker renders the views from q unless they are whole frames here
            whole = self.sensor.whole_frames and self.writer.scale == 1.0
            self.writer.submit(plant.world.data.qpos, m.detail, _overlay_step(cmd) if cmd is not None else None,
                               rec.contours, rec.t, dist, images=rec.frames if whole else None)
        if self.rerun is not None:
            self.rerun.step(rec, plant.world.data.qpos, dist)
        for watch in self.watchers:
            watch(rec)
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(dist_mm=f"{dist * 1e3:.2f}", status=(cmd.status.value if cmd else "tip not seen"))

    def close(self):
        """Close the bar, the Rerun recording and the video (its statistics, or None without video)."""
        if self.bar is not None:
            self.bar.close()
        if self.rerun is not None:
            self.rerun.close()
        return self.writer.close() if self.writer is not None else None


