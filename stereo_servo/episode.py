"""The closed loop: render → vision → controller → differential IK → servos → physics.

Per control step (default 30 Hz): both cameras render the world's current state; the
vision pipeline measures the tip's pixels in each image; the controller (which only ever
sees the approximate model G_q and the two images' contours) computes the tip velocity u;
the differential IK maps u to joint velocities; the joint targets are integrated from them
and the position servos track them through the physics substeps (about 2 ms each), with
dynamics and gravity. The true 3-D tip position is used for ground truth and metrics only.

After t = 0 (the full frames the contours are captured from) each camera renders only a window
around the predicted tip (``render.roi``, :mod:`stereo_servo.roi`), with a full frame where the
window would not do; ``render.roi = false`` renders full frames every step. The video is
rendered, composed and encoded off the control path (:mod:`stereo_servo.video`).

A failing episode ends with an explicit status and keeps everything it logged.
"""

from __future__ import annotations

import signal
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from . import _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import numpy as np

from .controllers.chang.config import ControllerConfig
from .status import Status
from .controllers import build_controller
from .errors import StereoServoError
from .loop import PHASES, LoopEnd, PhaseTimer, StepRecord, run_loop
from .metrics import episode_metrics
from .plants import ArmPlant
from .records import OutputDir, VideoWriter, video_disabled, write_json
from .scene import Scene, load_scene
from .sensors import RenderedSensor
from .world import build_world

__all__ = ["EpisodeResult", "run_episode", "EPISODE_STATUSES", "PHASES", "controller_config"]

#: Every way an episode can end.
EPISODE_STATUSES = (
    "completed",  # the controller visited the whole contour (M(t) exhausted)
    "timeout",  # episode.duration_s elapsed first
    "tip_lost",  # the tip stayed unseen in an image longer than episode.tip_lost_timeout_s
    "ik_failure",  # the differential IK could not produce a valid joint velocity
    "stuck",  # the controller saw no progress for its stall time with the error above ε
    "ghost",  # the controller detected convergence onto a ghost (e = 0 off the contour)
    "degenerate",  # the contour lies (nearly) in an epipolar plane: the views cannot locate it
    "ambiguous",  # M(t) exhausted, but too much of it followed through unverified tangency zones
    "reached",  # the set-point chosen in one image was reached and held (controller.after_target = "hold")
    "interrupted",  # Ctrl-C
    "error",  # any other exception (its message is in metrics["error"])
)


def _overlay_step(cmd):
    """What the video's overlay reads of a command, copied (the frame is drawn later)."""
    from types import SimpleNamespace

    info = cmd.info
    yd = info.get("yd")
    return SimpleNamespace(yd=np.array(yd if yd is not None else np.full(4, np.nan), float),
                           falsified=info.get("falsified", ((), ())), status=cmd.status)


def _weak_tip_verdict(scene: Scene, log: dict[str, np.ndarray], status: str, metrics: dict[str, Any]) -> str:
    """``completed`` stands only where the tip was measured well while following: a centre
    fitted to less than ``vision.min_tip_arc_deg`` of its outline (a disk partly hidden by the
    tool rod, the wrist) can be biased by a fraction of a pixel, which is a millimetre in depth.
    More than ``vision.max_weak_tip_fraction`` of the following steps with such a measurement in
    either image makes the episode ``ambiguous`` (the reason in ``metrics["ambiguous_reason"]``).
    Sets ``metrics["weak_tip_fraction"]``."""
    v = scene.config.vision
    following = log["status"] == list(Status).index(Status.FOLLOWING)
    arcs = log["tip_arc_deg"][following]
    frac = float(np.mean(np.any(arcs < v.min_tip_arc_deg, axis=1))) if len(arcs) else 0.0
    metrics["weak_tip_fraction"] = frac
    verdict = (scene.settings["controller"].get("verdict") or {}).get("enabled", True)  # chang's verdict layer
    if status == "completed" and frac > v.max_weak_tip_fraction and verdict:
        metrics["ambiguous_reason"] = (
            f"the tip's centre rested on less than {v.min_tip_arc_deg:g}° of its outline (a partly hidden disk) "
            f"in {100 * frac:.0f}% of the following steps (vision.max_weak_tip_fraction = {v.max_weak_tip_fraction:g})")
        metrics["status"] = "ambiguous"
        metrics["false_completion"] = False
        return "ambiguous"
    return status


def _arcs(detail) -> np.ndarray:
    """Per image, the outline arc [deg] the tip's centre rests on (360: whole disk; NaN: unseen)."""
    return np.array([o.arc_deg if getattr(o, "arc_deg", None) is not None else np.nan for o in detail])


def controller_config(scene: Scene) -> ControllerConfig:
    """Chang's controller settings from the scene (mm → m, ε mm → px)."""
    from .controllers.chang import config_from_settings

    return config_from_settings(scene.settings["controller"], scene.epsilon_px,
                                tuple(c.name for c in scene.model_rig.cameras))


@dataclass
class EpisodeResult:
    """What an episode produced: its status, metrics, per-step log and files written."""

    scene: Scene
    status: str
    metrics: dict[str, Any]
    log: dict[str, np.ndarray] = field(repr=False)
    files: dict[str, Path] = field(default_factory=dict)

    def plot(self, path: str | Path | None = None):
        """The paper's figure layout (image planes, 3-D paths, distance vs time)."""
        from .figures import episode_figure

        return episode_figure(self, path)

    def show_video(self, width: int = 960):
        """The episode's video for a notebook cell (needs a run with video on)."""
        from IPython.display import Video

        if "video" not in self.files:
            raise StereoServoError("this episode was run without video (video=False or STEREO_SERVO_NO_VIDEO)")
        return Video(str(self.files["video"]), embed=True, width=width, html_attributes="controls loop")


class _Log:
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


def run_episode(
    scene: Scene | str | Path,
    *,
    overrides: dict[str, Any] | list[str] | None = None,
    out_dir: str | Path | None = None,
    video: bool = True,
    figure: bool = True,
    progress: bool = False,
    max_steps: int | None = None,
    timer: PhaseTimer | None = None,
    stop_on: Callable[[Status], bool] | None = None,
) -> EpisodeResult:
    """Run one closed-loop episode.

    Args:
        scene: a :class:`Scene` or a scene path/name (then ``overrides`` apply).
        out_dir: where to write ``video.mp4``, ``figure.png``, ``metrics.json``, ``log.npz``;
            ``None`` writes nothing. It is checked (created, written to) before the episode
            starts (:class:`~stereo_servo.errors.OutputError` otherwise); the files are written
            atomically and replace a previous run's results there as a set.
        video: encode the side-by-side video with overlays (also off when the environment
            variable ``STEREO_SERVO_NO_VIDEO`` is set).
        progress: show a progress bar (tqdm).
        max_steps: stop after this many control steps (status ``timeout``).
        timer: times the loop's phases (default: a :class:`~stereo_servo.loop.PhaseTimer`,
            whose per-step times are the log's ``step_time_s``).
        stop_on: which controller outcomes end the episode (default:
            :attr:`Status.ends_episode`; the benchmark's ``lambda s: False`` runs to ``duration_s``).
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene, overrides)
    elif overrides:
        raise StereoServoError("overrides apply to a scene path or name; load_scene(path, overrides) first")
    out = Path(out_dir) if out_dir is not None else None
    outdir = OutputDir(out).check() if out is not None else None  # before any simulation
    video = bool(video and out is not None and not video_disabled())
    ep = scene.config.episode
    rate = ep.control_rate_hz
    dt_c = 1.0 / rate
    n_steps = int(np.floor(ep.duration_s * rate + 1e-9))
    if max_steps is not None:
        n_steps = min(n_steps, max_steps)

    wall0 = time.perf_counter()
    world = build_world(scene)
    plant = ArmPlant.for_scene(scene, world)
    controller = build_controller(scene)
    sensor = RenderedSensor(scene, world, np.random.default_rng(ep.seed))
    timer = timer if timer is not None else PhaseTimer(n_steps + 1)
    rec = _Recorder(scene, plant, sensor, _Log(n_steps + 1, plant.ik.arm.model.nq))

    def stop_when(outcome: Status) -> bool:  # held on the contour once completed, if asked to
        if outcome is Status.COMPLETED and not ep.stop_at_completion:
            return False
        return stop_on(outcome) if stop_on is not None else outcome.ends_episode

    video_stats = None
    try:
        if progress:  # one record per step and one at t = 0: the bar ends at its total
            rec.open_progress(n_steps + 1)
        if video:  # composed, rendered (render.video_scale) and encoded in a worker thread
            from .video import VideoPipeline

            rec.writer = VideoPipeline(world, out / "video.mp4", fps=rate, scale=scene.config.render.video_scale,
                                       temp_path=outdir.temp("video.mp4"))
        end = run_loop(sensor, controller, plant, steps=n_steps, dt=dt_c, on_step=rec, stop_when=stop_when,
                       tip_lost_timeout_s=ep.tip_lost_timeout_s, unseen=ep.unseen_tip, timer=timer)
    except KeyboardInterrupt:  # while the video pipeline started
        end = LoopEnd("interrupted", rec.log.n)
    except Exception as exc:  # noqa: BLE001 - the episode ends "error" and keeps its log
        import traceback

        end = LoopEnd("error", rec.log.n, error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    finally:
        sensor.close()
        video_stats = rec.close()

    arrays = rec.log.arrays()
    arrays["step_time_s"] = timer.times[: len(arrays["t"])]
    metrics = _metrics(scene, arrays, end, time.perf_counter() - wall0, plant.substeps, video_stats, sensor, controller)
    status = _weak_tip_verdict(scene, arrays, end.status, metrics)
    result = EpisodeResult(scene=scene, status=status, metrics=metrics, log=arrays)
    if outdir is not None:
        _write_results(outdir, result, rec.writer, figure)
    return result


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


class _Recorder:
    """The episode's ``on_step`` hook: the log row, the video frame and the progress bar."""

    def __init__(self, scene: Scene, plant: ArmPlant, sensor: RenderedSensor, log: _Log) -> None:
        self.scene, self.plant, self.sensor, self.log = scene, plant, sensor, log
        self.writer = None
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
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(dist_mm=f"{dist * 1e3:.2f}", status=(cmd.status.value if cmd else "tip not seen"))

    def close(self):
        """Close the bar and the video (its statistics, or None without video)."""
        if self.bar is not None:
            self.bar.close()
        return self.writer.close() if self.writer is not None else None


def _metrics(scene: Scene, arrays: dict[str, np.ndarray], end: LoopEnd, wall: float, n_sub: int, video_stats,
             sensor: RenderedSensor, controller) -> dict[str, Any]:
    """metrics.json: the following figures (:func:`~stereo_servo.metrics.episode_metrics`) and the run's own."""
    rate = scene.config.episode.control_rate_hz
    steps = int(len(arrays["t"]))
    times = arrays["step_time_s"]
    metrics = episode_metrics(scene, arrays, status=end.status)
    metrics.update(
        steps=steps,
        wall_s=wall,
        control_rate_hz=rate,
        physics_substeps=n_sub,
        realtime_factor=(steps / rate / wall) if wall > 0 else None,
        timing_ms={k: (float(np.nanmedian(times[:, i])) * 1e3 if np.isfinite(times[:, i]).any() else None)
                   for i, k in enumerate(PHASES)},
        error=end.error,
        traceback=end.traceback,
        roi=sensor.stats(),
        # per camera, the t = 0 contour image bridged across an occluder [px] (vision.max_bridge_px)
        bridged_px=dict(sensor.bridged_px),
        # per bridged stretch: the later looks at it and whether one confirmed it
        # (vision.bridge_confirm_px); a confirmed one no longer counts as unverified
        bridges=[dict(b) for b in sensor.bridges],
        video=video_stats,
        # The share of the contour followed without the images confirming the pairing (set
        # when M(t) is exhausted; AMBIGUOUS above controller.max_unverified_fraction).
        unverified_fraction=getattr(controller, "unverified_fraction", None),
        # ... by cause, each a fraction of the contour (controllers.chang.follow.UNVERIFIED_CAUSES)
        unverified=getattr(controller, "unverified_parts", None),
        # The tip's median image distance to the contours while following [px] (AMBIGUOUS above
        # controller.max_offset_eps ε: it followed off the contour).
        offset_px=getattr(controller, "offset_px", None),
        # The share of the following commands that reversed the previous one (AMBIGUOUS above
        # controller.max_chatter_fraction: the law chattered about the contour).
        chatter_fraction=getattr(controller, "chatter_fraction", None),
        # How many times the depth-gain guard lowered k (controller.gain_backoff).
        gain_backoffs=getattr(controller, "gain_backoffs", None),
        # ρ: how much farther the tip's images moved than G_q predicted for the commands (the
        # last second's least squares); k was divided by it while following (controller.normalise_gain)
        loop_gain=getattr(controller, "loop_gain_ratio", None),
        # The epipolar geometry learnt from the tip's pixel pairs (controller.learn_epipolar):
        # refits, how many skipped the fits (G_q already predicted), how many it was trusted
        # after, from when [s], its last check (residuals [px], null ratio)
        epipolar_learning=getattr(controller, "epipolar_learning", None),
        settings=scene.settings,
    )
    reason = getattr(controller, "ambiguous_reason", None)
    if end.status == "ambiguous" and reason:
        metrics["ambiguous_reason"] = reason  # the verdict's own words (why the images could not tell)
    return metrics


def _write_results(outdir: OutputDir, result: EpisodeResult, writer: VideoWriter | None, figure: bool) -> None:
    """Write the log, figure and metrics to temporaries, then move them (and the closed video)
    into place as one set, replacing the previous run's; a temporary is never left under a
    result's name. A figure that fails to draw is reported in the metrics, not fatal."""
    try:
        if writer is not None and not writer.frames:
            writer.temp_path.unlink(missing_ok=True)
        with open(outdir.temp("log.npz"), "wb") as f:
            np.savez_compressed(f, status_names=np.array([s.value for s in Status]), **result.log)
        if figure:
            try:
                result.plot(outdir.temp("figure.png"))
            except Exception as exc:  # noqa: BLE001 - the results matter more than the picture
                outdir.temp("figure.png").unlink(missing_ok=True)
                result.metrics["figure_error"] = f"{type(exc).__name__}: {exc}"
        write_json(outdir.temp("metrics.json"), result.metrics)
        final = outdir.commit()
    except BaseException:
        outdir.discard()
        raise
    keys = {"log.npz": "log", "metrics.json": "metrics", "video.mp4": "video", "figure.png": "figure"}
    result.files.update({keys[n]: p for n, p in final.items()})
