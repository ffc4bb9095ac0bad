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
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import mujoco
import numpy as np

from .controller import ControllerConfig, StereoServoController, Status
from .errors import IKError, StereoServoError, VisionError
from .ik import DifferentialIK
from .metrics import episode_metrics
from .records import OutputDir, VideoWriter, video_disabled, write_json
from .render import StereoRenderer
from .roi import RoiReadout, roi_size
from .robot import load_pinocchio_arm
from .scene import Scene, load_scene
from .vision import DEFAULT_VISION_CONFIG, TipTracker, capture_contours
from .world import World, build_world

__all__ = ["EpisodeResult", "run_episode", "EPISODE_STATUSES", "PHASES", "controller_config"]

#: The phases of a control step, in order (columns of the log's ``step_time_s``).
PHASES = ("render", "vision", "control", "ik", "log", "physics")

#: Every way an episode can end.
EPISODE_STATUSES = (
    "completed",  # the controller visited the whole contour (M(t) exhausted)
    "timeout",  # episode.duration_s elapsed first
    "tip_lost",  # the tip stayed unseen in an image longer than episode.tip_lost_timeout_s
    "ik_failure",  # the differential IK could not produce a valid joint velocity
    "stuck",  # the controller saw no progress for its stall time with the error above ε
    "ghost",  # the controller detected convergence onto a ghost (e = 0 off the contour)
    "degenerate",  # the contour lies (nearly) in an epipolar plane: the views cannot locate it
    "interrupted",  # Ctrl-C
    "error",  # any other exception (its message is in metrics["error"])
)

#: Controller statuses that end an episode (the episode status has the same name).
_ENDS_EPISODE = tuple(s for s in Status if s.ends_episode)  # one definition: Status.ends_episode


def _noisy(images, sigma: float, rng: np.random.Generator):
    """Add Gaussian pixel noise of ``sigma`` grey levels (none when 0)."""
    if sigma <= 0:
        return images
    return tuple(np.clip(img + rng.normal(0.0, sigma, img.shape), 0, 255).astype(np.uint8) for img in images)


def _overlay_step(step):
    """What the video's overlay reads of a ControlStep, copied (the frame is drawn later)."""
    from types import SimpleNamespace

    return SimpleNamespace(yd=np.array(step.yd, float), falsified=step.falsified, status=step.status)


@contextmanager
def _arm_clear(world: World, clear: bool = True):
    """The survey pose of ``vision.capture = "survey"``: the arm moved out of both cameras'
    views (its base shifted far away; joints, velocities and servo targets untouched) for the
    duration of the block, then moved back, as a cell would capture the contour before the
    arm goes in. Nothing of the episode's physics changes."""
    if not clear:
        yield
        return
    m, d = world.model, world.data
    root = int(m.jnt_bodyid[m.dof_jntid[world.dof_adr[0]]])
    while m.body_parentid[root] != 0:
        root = int(m.body_parentid[root])
    saved = m.body_pos[root].copy()
    try:
        m.body_pos[root] = saved + np.array([0.0, 0.0, -100.0])  # 100 m under the floor
        mujoco.mj_kinematics(m, d)
        yield
    finally:
        m.body_pos[root] = saved
        mujoco.mj_forward(m, d)


def _check_captured(camera: str, obs, closed: bool, survey: bool) -> None:
    """The contour's image at t = 0 must be one curve, closed like the contour; otherwise
    say what is wrong and the likely cause (never the controller's pairing)."""
    n = len(obs.pieces)
    if n == 1 and obs.pieces[0].closed == closed:
        return
    what = (f"splits into {n} pieces" if n != 1 else "is an open curve though the contour is closed" if closed
            else "is a closed curve though the contour is open")
    if survey:
        cause = ("with the arm moved clear: something else hides part of it, it leaves the view, "
                 "or it crosses itself where the vision cannot follow it")
    else:
        cause = ("part of it is hidden, most likely by the arm at its start pose, or leaves the view; "
                 "capture it with the arm moved clear (vision.capture = \"survey\") or start the tip elsewhere")
    raise VisionError(f"camera '{camera}': the contour's image at t = 0 {what}: {cause}; "
                      "the controller needs one whole curve per image")


def controller_config(scene: Scene) -> ControllerConfig:
    """The controller's settings from the scene (mm → m, ε mm → px)."""
    c = scene.settings["controller"]
    return ControllerConfig(
        k=c["k"],
        v_max=c["v_max_mm_s"] * 1e-3,
        epsilon_px=scene.epsilon_px,
        tangent_weight=c["tangent_weight"],
        open_approach=c["open_approach"],
        window_px=c["window_px"],
        stuck_time_s=c["stuck_time_s"],
        min_epipolar_angle_deg=c["min_epipolar_angle_deg"],
        avoid_ghosts=c["avoid_ghosts"],
        pairing=c["pairing"],
        min_conditioning=c["min_conditioning"],
        max_exit_jump_mm=c["max_exit_jump_mm"],
        max_unverified_fraction=c["max_unverified_fraction"],
        max_zone_fraction=c["max_zone_fraction"],
    )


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
        "yd": (4,), "e": (4,), "u": (3,), "distance": (), "status": (), "confidence": (),
    }

    def __init__(self, capacity: int, n_joints: int) -> None:
        self.n = 0
        self._a = {
            k: np.full((capacity, *(n_joints if d == "n" else d for d in shape)),
                       np.nan if k not in ("visible", "status") else 0,
                       dtype=bool if k == "visible" else (np.int16 if k == "status" else float))
            for k, shape in self.FIELDS.items()
        }

    def append(self, **row: Any) -> None:
        for k, v in row.items():
            self._a[k][self.n] = v
        self.n += 1

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: v[: self.n].copy() for k, v in self._a.items()}


def run_episode(
    scene: Scene | str | Path,
    *,
    overrides: dict[str, Any] | list[str] | None = None,
    out_dir: str | Path | None = None,
    video: bool = True,
    figure: bool = True,
    progress: bool = False,
    max_steps: int | None = None,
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
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene, overrides)
    elif overrides:
        raise StereoServoError("overrides apply to a scene path or name; load_scene(path, overrides) first")
    out = Path(out_dir) if out_dir is not None else None
    outdir = OutputDir(out).check() if out is not None else None  # before any simulation
    video = bool(video and out is not None and not video_disabled())
    ep = scene.settings["episode"]
    rate = ep["control_rate_hz"]
    dt_c = 1.0 / rate
    n_sub = max(1, int(round(dt_c / ep["physics_dt_s"])))
    n_steps = int(np.floor(ep["duration_s"] * rate + 1e-9))
    if max_steps is not None:
        n_steps = min(n_steps, max_steps)
    rng = np.random.default_rng(ep["seed"])
    sigma = scene.settings["vision"]["noise_sigma"]

    wall0 = time.perf_counter()
    world = build_world(scene)
    m, d = world.model, world.data
    arm = load_pinocchio_arm(robot=scene.robot)
    n_joints = arm.model.nq
    ik = DifferentialIK(arm, dt=dt_c, q_ref=world.q, tool_axis=scene.tool_axis)
    # Velocity feed-forward folded into the servo target: force = kp (ctrl − q) − kv q̇, so a
    # target q_cmd + (kv/kp) q̇_cmd removes the servos' steady lag at constant joint speed.
    kp = m.actuator_gainprm[:, 0].copy()
    kv = -m.actuator_biasprm[:, 2].copy()
    lead = kv / kp
    q_cmd = world.q
    dq_cmd = np.zeros(n_joints)

    log = _Log(n_steps + 1, n_joints)
    # Per-step wall time of each phase [s]: render, vision, control, ik, log, physics.
    step_times = np.full((n_steps + 1, len(PHASES)), np.nan)
    trackers = [TipTracker(DEFAULT_VISION_CONFIG, camera=c.name) for c in scene.rig.cameras]

    status = "timeout"
    error_msg: str | None = None
    error_trace: str | None = None
    writer = None
    controller = None
    lost_since: float | None = None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, desc=scene.name, unit="step", leave=False, disable=None)  # off without a TTY

    rset = scene.settings["render"]
    renderer = StereoRenderer(world, samples=rset["samples"])
    # Region-of-interest readout after t = 0 (render.roi), or full frames every step.
    readout = RoiReadout(renderer, trackers, roi_size(scene.settings, scene.resolution) if rset["roi"] else None,
                         noise=lambda images: _noisy(images, sigma, rng))
    video_stats = None
    try:
        if video:  # composed, rendered (render.video_scale) and encoded in a worker thread
            from .video import VideoPipeline

            writer = VideoPipeline(world, out / "video.mp4", fps=rate, scale=rset["video_scale"],
                                   temp_path=outdir.temp("video.mp4"))
        for k in range(n_steps + 1):
            t = k * dt_c
            t0 = time.perf_counter()
            images = readout.render()
            t1 = time.perf_counter()
            if controller is None:  # t = 0: capture the contours (M(0)) before the tip moves
                still = images
                survey = scene.settings["vision"]["capture"] == "survey"
                if survey or rset["capture_samples"] != rset["samples"]:
                    with _arm_clear(world, survey), StereoRenderer(world, samples=rset["capture_samples"]) as capture:
                        still = _noisy(capture.render(), sigma, rng)
                contours = capture_contours({c.name: img for c, img in zip(scene.rig.cameras, still)},
                                            DEFAULT_VISION_CONFIG, closed_hint=scene.contour.closed)
                polylines = []
                for c in scene.rig.cameras:
                    obs = contours[c.name]
                    _check_captured(c.name, obs, scene.contour.closed, survey)
                    polylines.append(obs.pieces[0].polyline())
                controller = StereoServoController(scene.model_rig, tuple(polylines), controller_config(scene))
            obs, _ = readout.measure(images)
            visible = np.array([o.visible for o in obs])
            t2 = time.perf_counter()

            tip = world.tip_position
            dist = float(scene.contour.distance(tip))
            if visible.all():
                lost_since = None
                y = np.concatenate([o.center_px for o in obs])
                step = controller.step(y, t)
                u = np.asarray(step.u, float)
                yd, e, cstat, conf = step.yd, step.e, step.status, step.confidence
            else:
                y = np.concatenate([o.center_px if o.visible else np.full(2, np.nan) for o in obs])
                u, yd, e, cstat, conf = np.zeros(3), np.full(4, np.nan), np.full(4, np.nan), None, np.nan
                lost_since = t if lost_since is None else lost_since
            t3 = time.perf_counter()
            if not np.all(np.isfinite(u)):
                raise StereoServoError(f"controller returned a non-finite command u = {u} at t = {t:.3f} s")

            try:
                dq_cmd = ik.solve(q_cmd, u) if visible.all() else np.zeros(n_joints)
            except IKError as exc:
                status, error_msg = "ik_failure", str(exc)
                dq_cmd = np.zeros(n_joints)
            t4 = time.perf_counter()

            log.append(t=t, q=world.q, dq=world.dq, q_cmd=q_cmd, tip=tip, y=y, visible=visible, yd=yd, e=e, u=u,
                       distance=dist, status=(list(Status).index(cstat) if cstat is not None else -1),
                       confidence=conf)
            if writer is not None:  # the worker renders the views from q unless they are whole frames here
                whole = readout.size is None and writer.scale == 1.0
                writer.submit(d.qpos, obs, _overlay_step(step) if visible.all() else None, polylines, t, dist,
                              images=images if whole else None)
            t5 = time.perf_counter()
            if bar is not None:
                bar.update(1)
                bar.set_postfix(dist_mm=f"{dist * 1e3:.2f}", status=(cstat.value if cstat else "tip not seen"))

            # End conditions, checked after logging this step.
            if status == "ik_failure":
                break
            if cstat is Status.COMPLETED and not ep["stop_at_completion"]:
                status = "completed"  # hold on the contour until duration_s
            elif cstat in _ENDS_EPISODE:
                status = cstat.value
                break
            if lost_since is not None and t - lost_since >= ep["tip_lost_timeout_s"]:
                status = "tip_lost"
                break
            if k == n_steps:
                break

            # Joint targets integrated from the IK's velocities; servos track during substeps.
            q_next = q_cmd + dq_cmd * dt_c
            for i in range(n_sub):
                a = (i + 1) / n_sub
                d.ctrl[:] = (1 - a) * q_cmd + a * q_next + lead * dq_cmd
                mujoco.mj_step(m, d)
            q_cmd = q_next
            t6 = time.perf_counter()
            step_times[k] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5)
            if np.any(d.warning.number):
                bad = [mujoco.mjtWarning(i).name for i in np.flatnonzero(d.warning.number)]
                raise StereoServoError(f"MuJoCo warnings during the episode at t = {t:.3f} s: {bad}")
    except KeyboardInterrupt:
        status = "interrupted"
    except Exception as exc:  # noqa: BLE001 - the episode ends "error" and keeps its log
        import traceback

        status, error_msg = "error", f"{type(exc).__name__}: {exc}"
        error_trace = traceback.format_exc()
    finally:
        renderer.close()
        if writer is not None:
            video_stats = writer.close()
        if bar is not None:
            bar.close()

    arrays = log.arrays()
    steps = int(len(arrays["t"]))
    arrays["step_time_s"] = step_times[:steps]
    wall = time.perf_counter() - wall0
    metrics = episode_metrics(scene, arrays, status=status)
    metrics.update(
        steps=steps,
        wall_s=wall,
        control_rate_hz=rate,
        physics_substeps=n_sub,
        realtime_factor=(steps * dt_c / wall) if wall > 0 else None,
        timing_ms={k: (float(np.nanmedian(step_times[:steps, i])) * 1e3 if np.isfinite(step_times[:steps, i]).any() else None)
                   for i, k in enumerate(PHASES)},
        error=error_msg,
        traceback=error_trace,
        roi=readout.stats(),
        video=video_stats,
        # The share of the contour followed without the images confirming the pairing (set
        # when M(t) is exhausted; AMBIGUOUS above controller.max_unverified_fraction).
        unverified_fraction=getattr(controller, "unverified_fraction", None),
        settings=scene.settings,
    )
    result = EpisodeResult(scene=scene, status=status, metrics=metrics, log=arrays)
    if outdir is not None:
        _write_results(outdir, result, writer, figure)
    return result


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
