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

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from . import _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import numpy as np

from .controllers.chang.config import ControllerConfig
from .status import Status
from .errors import StereoServoError
from .loop import PHASES, LoopEnd, PhaseTimer, run_loop
from .metrics import episode_metrics
from .records import OutputDir, VideoWriter, video_disabled, write_json
from .scene import Scene, load_scene
from .sensors import RenderedSensor
from .stages import Stages, build_stages, episode_steps

__all__ = ["EpisodeResult", "run_episode", "run", "finish", "EPISODE_STATUSES", "PHASES", "controller_config"]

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
    rerun: str | Path | None = None,
    rerun_spawn: bool = False,
) -> EpisodeResult:
    """Run one closed-loop episode: :func:`run` of :func:`~stereo_servo.stages.build_stages`.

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
        rerun: write a Rerun recording of the episode to this ``.rrd`` file
            (:mod:`stereo_servo.rerun_recording`; the ``viewer`` extra).
        rerun_spawn: also stream the recording to a Rerun viewer started for it.
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene, overrides)
    elif overrides:
        raise StereoServoError("overrides apply to a scene path or name; load_scene(path, overrides) first")
    checked = OutputDir(Path(out_dir)).check() if out_dir is not None else None  # before the world is built
    return run(build_stages(scene), out_dir=checked, video=video, figure=figure, progress=progress,
               max_steps=max_steps, timer=timer, stop_on=stop_on, rerun=rerun, rerun_spawn=rerun_spawn)


def run(
    stages: Stages,
    *,
    out_dir: str | Path | None = None,
    video: bool = True,
    figure: bool = True,
    progress: bool = False,
    max_steps: int | None = None,
    timer: PhaseTimer | None = None,
    stop_on: Callable[[Status], bool] | None = None,
    rerun: str | Path | None = None,
    rerun_spawn: bool = False,
    extra_metrics: Callable[[], dict[str, Any]] | None = None,
) -> EpisodeResult:
    """Run the episode of ``stages`` (:func:`~stereo_servo.stages.build_stages`, used once)
    and write its results; the arguments are :func:`run_episode`'s (``out_dir`` may be an
    :class:`~stereo_servo.records.OutputDir` already checked). ``extra_metrics``: called once
    the episode has ended, its keys join ``metrics.json`` before it is written (the viewer's
    own figures)."""
    scene, world, plant, sensor, controller, rec = (stages.scene, stages.world, stages.plant, stages.sensor,
                                                    stages.controller, stages.recorder)
    if isinstance(out_dir, OutputDir):
        outdir, out = out_dir, out_dir.path
    else:
        out = Path(out_dir) if out_dir is not None else None
        outdir = OutputDir(out).check() if out is not None else None  # before any simulation
    video = bool(video and out is not None and not video_disabled())
    if rerun is not None or rerun_spawn:
        from .rerun_recording import require_viewer_extra

        require_viewer_extra()  # before any simulation
    ep = scene.config.episode
    rate = ep.control_rate_hz
    dt_c = 1.0 / rate
    n_steps = episode_steps(scene)
    if max_steps is not None:
        n_steps = min(n_steps, max_steps)

    wall0 = time.perf_counter()
    timer = timer if timer is not None else PhaseTimer(n_steps + 1)

    def stop_when(outcome: Status) -> bool:  # held on the contour once completed, if asked to
        if outcome is Status.COMPLETED and not ep.stop_at_completion:
            return False
        return stop_on(outcome) if stop_on is not None else outcome.ends_episode

    video_stats = None
    try:
        if progress:  # one record per step and one at t = 0: the bar ends at its total
            rec.open_progress(n_steps + 1)
        if rerun is not None or rerun_spawn:
            from .rerun_recording import RerunRecording

            rec.rerun = RerunRecording(world, rerun, scale=scene.config.render.video_scale, spawn=rerun_spawn,
                                       controller=controller)
        if video:  # rendered (render.video_scale), composed and encoded in a process of its own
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
    return finish(stages, end, timer, time.perf_counter() - wall0, video_stats=video_stats, outdir=outdir,
                  figure=figure, extra_metrics=extra_metrics)


def finish(stages: Stages, end: LoopEnd, timer: PhaseTimer | None, wall_s: float, *, video_stats=None,
           outdir: OutputDir | None = None, figure: bool = False,
           extra_metrics: Callable[[], dict[str, Any]] | None = None) -> EpisodeResult:
    """The result of a run of ``stages`` that ended ``end``: the log, the metrics (one
    function for every caller), the verdict on the tip's evidence, and the files in ``outdir``."""
    scene, rec = stages.scene, stages.recorder
    arrays = rec.log.arrays()
    n = len(arrays["t"])
    arrays["step_time_s"] = timer.times[:n] if timer is not None else np.full((n, len(PHASES)), np.nan)
    metrics = _metrics(scene, arrays, end, wall_s, stages.plant.substeps, video_stats, stages.sensor,
                       stages.controller)
    status = _weak_tip_verdict(scene, arrays, end.status, metrics)
    if extra_metrics is not None:
        metrics.update(extra_metrics())
    result = EpisodeResult(scene=scene, status=status, metrics=metrics, log=arrays)
    if outdir is not None:
        _write_results(outdir, result, rec.writer, figure)
    return result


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
        # Per chunk of the following, the 3-D offset from C the tip's images' mean residual
        # measures [mm] (the minimum-norm one, G_q's Jacobian at the arm's tip corrected by the
        # motion; None: a tangency), and the share of the other chunks above
        # controller.max_residual_offset_mm (AMBIGUOUS above max_residual_offset_fraction).
        residual_offset_mm=getattr(controller, "residual_offset_mm", None),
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
