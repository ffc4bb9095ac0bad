"""The benchmark: per-step cost against the rendering floor, controller scaling, memory.

One run, one scene, one resolution (issue 6):

- ``render2_ms``: two bare offscreen renders of the scene's **full** frames (the same
  :class:`StereoRenderer`, nothing else), the median over ``frames`` frames: the floor of a
  full-frame control step, kept as the yardstick of the recorded benchmarks (issue 6).
- ``roi_render2_ms``: two window renders (``render.roi``: ``render.roi_px`` squares around the
  tip, issue 11), the floor of a step that reads windows.
- ``step_full_ms``: the step of the full-frame path (``render.roi = false``, video off),
  measured in the same rounds, and ``speedup = step_full_ms / step_ms``.
- ``roi_render2_serial_ms`` / ``step_serial_ms``: the same windows and steps with the two
  cameras rendered one after the other (``render.parallel = off``), in the same rounds, and
  ``parallel_speedup = step_serial_ms / step_ms``.
- ``episode``: one whole episode as a user runs it (video off, to its end): the **mean** step
  and phases next to their medians, and its real-time factor on the mean. The timed steps
  above are medians over short episodes, which never meet the costly steps that come later
  (the learnt epipolar geometry's refits over a growing sample).
- ``roi_scaling`` / ``resolution_scaling``: the step's cost against ``render.roi_px`` and
  against the image resolution (shorter runs).
- ``step_ms`` / ``step_video_ms``: the full closed-loop step of :func:`run_episode` (physics
  substeps, two renders, segmentation, controller with falsifier, IK, logging), the median over
  ``frames`` control steps, video off / on, and the split of each into physics, render,
  vision, control, IK and log (log includes the video frame composition and encoding).
  ``overhead_ratio = step_ms / render2_ms``; ``realtime_factor`` = simulated seconds per wall
  second at the scene's control rate, ``(1 / rate) / step_ms``.
- controller step and nearest-point cost against the number of vertices per image contour
  (the scene's contour projected into both cameras and resampled to 500 … 20,000 vertices),
  driven in closed loop on the kinematic plant ṙ = u, with the fitted growth exponent.
- peak resident memory of a 10-s and a 60-s episode with video on, each in its own
  subprocess (``VmHWM`` of the control process; the video process's and its ffmpeg encoder's
  peaks separately).

Per-step times come from the real :func:`run_episode` code path: while it runs, its
collaborators (renderer, trackers, controller, IK, video writer, ``mujoco.mj_step``) are
replaced in :mod:`stereo_servo.episode`'s namespace by thin subclasses that only record
timestamps; consecutive render starts delimit a step, and the marks split it exactly like the
episode's own ``timing_ms`` (whose per-step *means* are reported alongside as a check). Not
thread-safe: run one benchmark per process.
"""

from __future__ import annotations

import inspect
import json
import os
import platform
import subprocess
import sys
import tempfile
import logging
import threading
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from . import _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import numpy as np

from .records import write_json

_log = logging.getLogger(__name__)

__all__ = [
    "run_bench",
    "machine_info",
    "measure_render2",
    "measure_steps",
    "measure_episode",
    "controller_scaling",
    "peak_memory",
    "fit_exponent",
    "format_table",
    "PHASES",
    "TARGETS",
]

#: The parts of a control step, in the order they run (as in the episode's ``timing_ms``).
from .loop import PHASES  # noqa: E402  (one definition: the loop's phases)

#: Targets on the reference machine (2 cores, CPU rendering, 640×480): issue 11's for the step
#: (which reads windows), issue 6's for the controller's scaling and the memory.
TARGETS = {
    "overhead_ratio_max": 0.35,  # step_ms / render2_ms, video off (issue 6: 1.2 with full frames)
    "video_ratio_max": 0.5,  # step_video_ms / render2_ms
    "video_step_ratio_max": 1.5,  # step_video_ms / step_ms (issue 31: 2.8 with the video in a thread)
    "realtime_factor_min": 3.0,  # video off
    "vision_ms_max": 1.0,  # [ms] both tips (the step's vision phase)
    "control_ms_max": 0.3,  # [ms] the controller step in the episode
    "controller_ms_at_5000_max": 0.5,  # [ms] controller step at 5,000 vertices per image
    "controller_exponent_max": 1.0,  # growth no worse than linear
    "memory_growth_max": 0.10,  # peak RSS of 60 s vs 10 s, relative
    "memory_peak_mib_max": 1024.0,  # [MiB]
}

DEFAULT_SIZES = (500, 1000, 2000, 5000, 10000, 20000)  # vertices per image
DEFAULT_ROI_SIZES = (32, 48, 64, 96, 128)  # render.roi_px of the window-size scaling [px]
DEFAULT_RESOLUTIONS = ((640, 480), (1280, 960))  # (W, H) of the resolution scaling [px]


# --- machine ------------------------------------------------------------------------------
def machine_info() -> dict[str, Any]:
    """CPU model, cores, load, library versions and the GL backend."""
    import mujoco

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gib = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem_gib = round(int(line.split()[1]) / 2**20, 2)
    except OSError:
        pass
    info: dict[str, Any] = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_gib": mem_gib,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "git": _git_state(),
    }
    for mod in ("cv2", "pinocchio"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - optional detail
            pass
    return info


def _git_state() -> dict[str, Any] | None:
    """The checkout's commit and modified files (a benchmark of a dirty tree says so)."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                                capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    if commit.returncode != 0:
        return None
    return {"commit": commit.stdout.strip(), "modified": [ln[3:] for ln in status.stdout.splitlines() if ln.strip()]}


def _gl_renderer_string() -> str | None:
    """The OpenGL renderer (e.g. llvmpipe: CPU rendering), if a context can say."""
    try:
        from OpenGL import GL

        s = GL.glGetString(GL.GL_RENDERER)  # needs the renderer's context current
        return s.decode() if s else None
    except Exception:  # noqa: BLE001 - optional detail
        return None


# --- statistics -----------------------------------------------------------------------------
def _ms(x: Sequence[float] | np.ndarray) -> float:
    return float(1e3 * np.median(np.asarray(x, dtype=float)))


def fit_exponent(n: Sequence[float], t: Sequence[float]) -> float:
    """Least-squares slope of log t against log n: t ∝ n^p."""
    p = np.polyfit(np.log(np.asarray(n, float)), np.log(np.asarray(t, float)), 1)
    return float(p[0])


# --- the rendering floor --------------------------------------------------------------------
def measure_render2(scene, frames: int = 200, warmup: int = 5) -> dict[str, Any]:
    """Two bare offscreen renders of ``scene`` (a :class:`Scene`), per frame [s] and median,
    with the episode's renderer settings (``render.samples`` where the renderer takes it)."""
    from .render import StereoRenderer
    from .world import build_world

    world = build_world(scene)
    times = []
    kwargs: dict[str, Any] = {}
    samples = scene.settings.get("render", {}).get("samples")
    if samples is not None and "samples" in inspect.signature(StereoRenderer).parameters:
        kwargs["samples"] = samples  # the episode's per-frame anti-aliasing
    with StereoRenderer(world, **kwargs) as r:
        for _ in range(warmup):
            r.render()
        gl = _gl_renderer_string()
        for _ in range(frames):
            t0 = time.perf_counter()
            r.render()
            times.append(time.perf_counter() - t0)
    return {**_render_summary(times), "gl_renderer": gl, "samples_s": np.asarray(times)}


def _render_summary(times: Sequence[float] | np.ndarray, key: str = "render2") -> dict[str, float]:
    return {
        f"{key}_ms": _ms(times),
        f"{key}_p10_ms": float(1e3 * np.percentile(times, 10)),
        f"{key}_p90_ms": float(1e3 * np.percentile(times, 90)),
    }


def measure_roi_render2(scene, frames: int = 200, warmup: int = 5, size: int | None = None,
                        parallel: bool | None = None) -> dict[str, Any]:
    """Two window renders of ``scene`` (a :class:`Scene`): each camera's ``size`` square
    (default: the scene's ``render.roi_px``) around the tip at the start pose, as the episode
    reads them after t = 0, both cameras at once or one after the other (``parallel``;
    default: the scene's ``render.parallel``); per frame [s] and median."""
    from .render import StereoRenderer, resolve_parallel, window_around
    from .roi import roi_size
    from .world import build_world

    world = build_world(scene)
    size = roi_size(scene.settings, scene.resolution) if size is None else int(size)
    tip = world.tip_position
    wins = [window_around(c.project(tip), size, scene.resolution) for c in scene.rig.cameras]
    times = []
    if parallel is None:
        parallel = resolve_parallel(scene.settings["render"]["parallel"], world.model)
    with StereoRenderer(world, samples=scene.settings["render"]["samples"], parallel=parallel) as r:
        for _ in range(warmup):
            r.render_windows(wins)
        for _ in range(frames):
            t0 = time.perf_counter()
            r.render_windows(wins)
            times.append(time.perf_counter() - t0)
    return {**_render_summary(times, "roi_render2"), "roi_px": size, "samples_s": np.asarray(times)}


# --- per-step phase times of run_episode ---------------------------------------------------------
def _per_step(step_time_s: np.ndarray, warmup: int) -> dict[str, np.ndarray]:
    """Per-step durations [s] of each phase, from an episode's log (the loop's
    :class:`~stereo_servo.loop.PhaseTimer`): the steps after ``warmup`` that ran a full cycle
    through physics (a phase that did not run, e.g. the controller while the tip is not seen,
    counts 0)."""
    arr = np.asarray(step_time_s, dtype=float)[warmup:]
    arr = arr[np.isfinite(arr[:, -1])]  # reached the physics
    arr = np.nan_to_num(arr, nan=0.0)
    out = {k: arr[:, i] for i, k in enumerate(PHASES)}
    out["step"] = arr.sum(axis=1)
    return out


@contextmanager
def _video_env(on: bool):
    """``STEREO_SERVO_NO_VIDEO`` set (video off) or cleared (video on) for the duration."""
    old = os.environ.get("STEREO_SERVO_NO_VIDEO")
    if on:
        os.environ.pop("STEREO_SERVO_NO_VIDEO", None)
    else:
        os.environ["STEREO_SERVO_NO_VIDEO"] = "1"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("STEREO_SERVO_NO_VIDEO", None)
        else:
            os.environ["STEREO_SERVO_NO_VIDEO"] = old


def _hold_overrides(overrides: Sequence[str], seconds: float) -> list[str]:
    """Overrides that keep an episode running (held on the contour once completed) ≥ seconds."""
    return [*overrides, "episode.stop_at_completion=false", f"episode.duration_s={seconds:g}"]


def _raise_if_failed(res) -> None:
    """A benchmark episode that ended ``error`` stops the benchmark, with its message and traceback."""
    if res.status == "error":
        raise RuntimeError(f"benchmark episode failed: {res.metrics.get('error')}\n{res.metrics.get('traceback')}")


def measure_steps(
    scene: str | Path,
    *,
    frames: int = 200,
    video: bool = False,
    overrides: Sequence[str] = (),
    warmup: int = 3,
    max_episodes: int = 20,
) -> dict[str, Any]:
    """Per-step times of real :func:`run_episode` runs, video on or off: medians of the step
    and of each phase [ms] over ``frames`` timed control steps.

    Each episode's first ``warmup`` steps (GL warm-up, contour capture, controller set-up) and
    its last one (no physics) are not timed. An episode that ends early (the controller stuck,
    say) is followed by another until ``frames`` steps are timed (at most ``max_episodes``).
    """
    from .episode import run_episode
    from .scene import load_scene

    rate = load_scene(scene, list(overrides)).settings["episode"]["control_rate_hz"]
    n_steps = frames + warmup + 1
    sc = load_scene(scene, _hold_overrides(overrides, (n_steps + 1) / rate))
    per: dict[str, list[np.ndarray]] = {k: [] for k in (*PHASES, "step")}
    timed = 0
    episodes = []
    video_bytes = 0
    while timed < frames and len(episodes) < max_episodes:
        with tempfile.TemporaryDirectory(prefix="stereo_servo_bench_") as tmp, _video_env(video):
            res = run_episode(sc, out_dir=tmp if video else None, video=video, figure=False,
                              max_steps=frames - timed + warmup)
            mp4 = Path(tmp) / "video.mp4"
            video_bytes += mp4.stat().st_size if video and mp4.exists() else 0
        _raise_if_failed(res)
        steps = _per_step(res.log["step_time_s"], warmup)
        n = len(steps["step"])
        episodes.append({"status": res.status, "steps": res.metrics["steps"], "timed_steps": n,
                         "timing_mean_ms": res.metrics["timing_ms"], "realtime_factor": res.metrics["realtime_factor"]})
        if n == 0 and res.metrics["steps"] <= warmup + 1:
            raise RuntimeError(f"benchmark episode ended after {res.metrics['steps']} steps ({res.status}): nothing timed")
        for k, v in steps.items():
            per[k].append(v)
        timed += n
    cat = {k: np.concatenate(v) for k, v in per.items()}
    return {
        **_step_summary(cat),
        "episodes": episodes,
        "control_rate_hz": rate,
        "physics_substeps": max(1, int(round(1.0 / rate / sc.settings["episode"]["physics_dt_s"]))),
        "video_bytes": video_bytes,
        "samples_s": cat,
    }


def measure_episode(scene: str | Path, *, overrides: Sequence[str] = (), warmup: int = 3,
                    duration_s: float | None = None, video: bool = False) -> dict[str, Any]:
    """One whole episode of ``scene`` as a user runs it (video off unless ``video``, to its own
    end, or to ``duration_s`` when given): the **mean** step and phases [ms] over its steps
    after ``warmup``, next to their medians, and the wall time of the whole
    :func:`run_episode` call (``run_wall_s``: with video, until the file is finished). A mean
    counts the rare costly steps a median hides (the learnt epipolar geometry's refits,
    fall-back full frames), which grow with the episode."""
    from .episode import run_episode
    from .scene import load_scene

    ov = list(overrides) + ([] if duration_s is None else [f"episode.duration_s={duration_s:g}"])
    sc = load_scene(scene, ov)
    with tempfile.TemporaryDirectory(prefix="stereo_servo_bench_") as tmp, _video_env(video):
        t0 = time.perf_counter()
        res = run_episode(sc, out_dir=tmp if video else None, video=video, figure=False)
        run_wall_s = time.perf_counter() - t0
    _raise_if_failed(res)
    steps = _per_step(res.log["step_time_s"], warmup)
    if len(steps["step"]) == 0:
        raise RuntimeError(f"benchmark episode ended after {res.metrics['steps']} steps ({res.status}): nothing timed")
    rate = sc.settings["episode"]["control_rate_hz"]
    med = _step_summary(steps)  # the medians, as the short episodes report them
    mean = {k: float(1e3 * np.mean(steps[k])) for k in PHASES}
    step_mean_s = float(np.mean(steps["step"]))
    learn = res.metrics.get("epipolar_learning") or {}
    return {
        "status": res.status,
        "steps": res.metrics["steps"],
        "timed_steps": med["timed_steps"],
        "simulated_s": res.metrics["steps"] / rate,
        "step_mean_ms": 1e3 * step_mean_s,
        "step_median_ms": med["step_ms"],
        "step_p99_ms": float(1e3 * np.percentile(steps["step"], 99)),
        "split_mean_ms": mean,
        "split_median_ms": med["split_ms"],
        "realtime_factor": (1.0 / rate) / step_mean_s,
        "refits": learn.get("refits"),
        "unfitted_refits": learn.get("unfitted_refits"),
        "roi": res.metrics.get("roi"),
        "video": video,
        "run_wall_s": run_wall_s,
        "video_close_wait_s": (res.metrics.get("video") or {}).get("close_wait_s"),
    }


def _step_summary(per: dict[str, np.ndarray]) -> dict[str, Any]:
    split = {k: _ms(per[k]) for k in PHASES}
    return {
        "step_ms": _ms(per["step"]),
        "step_p10_ms": float(1e3 * np.percentile(per["step"], 10)),
        "step_p90_ms": float(1e3 * np.percentile(per["step"], 90)),
        "split_ms": split,
        "split_sum_ms": float(sum(split.values())),
        "timed_steps": int(len(per["step"])),
    }


# --- the step against the window size and the resolution -----------------------------------
def roi_scaling(scene: str | Path, sizes: Sequence[int] = DEFAULT_ROI_SIZES, *, frames: int = 50,
                overrides: Sequence[str] = (), log: Callable[[str], Any] = lambda s: None) -> list[dict[str, Any]]:
    """Window renders and the step (video off) [ms] against ``render.roi_px``, and how often a
    window did not do (fall-back full frames per camera-step)."""
    from .scene import load_scene

    rows = []
    for n in sizes:
        log(f"window-size scaling: render.roi_px = {n} …")
        ov = [*overrides, f"render.roi_px={int(n)}"]
        sc = load_scene(scene, ov)
        st = measure_steps(scene, frames=frames, video=False, overrides=ov)
        rows.append({"roi_px": int(n), "roi_render2_ms": measure_roi_render2(sc, frames=frames)["roi_render2_ms"],
                     "step_ms": st["step_ms"], "split_ms": st["split_ms"], "timed_steps": st["timed_steps"]})
    return rows


def resolution_scaling(scene: str | Path, resolutions: Sequence[tuple[int, int]] = DEFAULT_RESOLUTIONS, *,
                       frames: int = 50, overrides: Sequence[str] = (),
                       log: Callable[[str], Any] = lambda s: None) -> list[dict[str, Any]]:
    """Full and window renders and the step with windows and with full frames (video off)
    [ms] at each (W, H): the sensor is unchanged (smaller pixels) and the window grows with the
    width (``render.roi_px`` = 0)."""
    from .roi import roi_size
    from .scene import load_scene

    rows = []
    for W, H in resolutions:
        log(f"resolution scaling: {W}×{H} …")
        ov = [*overrides, f"rig.resolution=[{int(W)},{int(H)}]", "render.roi_px=0"]
        sc = load_scene(scene, ov)
        st = measure_steps(scene, frames=frames, video=False, overrides=ov)
        full = measure_steps(scene, frames=frames, video=False, overrides=[*ov, "render.roi=false"])
        rows.append({"resolution": [int(W), int(H)], "roi_px": roi_size(sc.settings, sc.resolution),
                     "render2_ms": measure_render2(sc, frames=frames)["render2_ms"],
                     "roi_render2_ms": measure_roi_render2(sc, frames=frames)["roi_render2_ms"],
                     "step_ms": st["step_ms"], "step_full_ms": full["step_ms"], "split_ms": st["split_ms"]})
    return rows


# --- controller and nearest-point cost against contour length ---------------------------------
def _initial_tip(scene) -> np.ndarray:
    tip = scene.settings["arm"].get("initial_tip_m")
    if tip is not None:
        return np.asarray(tip, float)
    from .robot import load_pinocchio_arm

    return np.asarray(load_pinocchio_arm(robot=scene.robot).tip_position(scene.initial_q), float)


def _closed_loop_times(ctrl, rig, r0: np.ndarray, steps: int, dt: float) -> tuple[list[float], dict[str, int]]:
    """Per-step times [s] of ``ctrl`` on the kinematic plant ṙ = u measured through ``rig``."""
    r = np.asarray(r0, float).copy()
    times: list[float] = []
    statuses: dict[str, int] = {}
    for k in range(steps):
        y = rig.project(r)
        t0 = time.perf_counter()
        st = ctrl.step(y, k * dt)
        times.append(time.perf_counter() - t0)
        statuses[st.status.value] = statuses.get(st.status.value, 0) + 1
        r = r + np.asarray(st.u) * dt
    return times, statuses


def controller_scaling(
    scene,
    sizes: Sequence[int] = DEFAULT_SIZES,
    *,
    steps: int = 300,
    approach_steps: int = 60,
    queries: int = 300,
    seed: int = 0,
) -> dict[str, Any]:
    """Controller step [ms] and ``Polyline.nearest`` [µs] against vertices per image.

    ``scene`` is a :class:`Scene`. For each size N the scene's contour is projected through the
    true rig into both images and each image resampled to N vertices (independent starts).
    The controller then runs in closed loop on the kinematic plant ṙ = u, the same motion for
    every N: *following*, ``steps`` steps from 5 mm off the contour (towards the cameras), so
    nearly all of them follow; *approach*, ``approach_steps`` steps from the scene's start tip
    (global nearest points and ghost avoidance). Nearest-point queries are ``queries`` random
    points in the image contour's bounding box grown by 20 px.
    """
    from .controllers.chang.controller import StereoServoController
    from .episode import controller_config
    from .plant import image_contours

    closed = bool(scene.contour.closed)
    base = image_contours(scene.rig, scene.contour.dense(2e-4), closed, start_shift=(0.0, 0.37))
    cfg = controller_config(scene)
    dt = 1.0 / scene.settings["episode"]["control_rate_hz"]
    p0 = np.asarray(scene.contour.point(0.25 * scene.contour.length), float)
    towards = np.mean([c.position for c in scene.rig.cameras], axis=0) - p0
    r_follow = p0 + 5e-3 * towards / np.linalg.norm(towards)
    r_approach = _initial_tip(scene)
    rng = np.random.default_rng(seed)
    warm = tuple(p.resampled(n=int(sizes[0])) for p in base)  # untimed: first-call costs
    _closed_loop_times(StereoServoController(scene.model_rig, warm, cfg), scene.rig, r_follow, min(steps, 60), dt)
    rows = []
    for n in sizes:
        polys = tuple(p.resampled(n=int(n)) for p in base)
        ft, fs = _closed_loop_times(StereoServoController(scene.model_rig, polys, cfg), scene.rig, r_follow, steps, dt)
        at, as_ = _closed_loop_times(StereoServoController(scene.model_rig, polys, cfg), scene.rig, r_approach,
                                     approach_steps, dt)
        P = polys[0]
        lo, hi = P.vertices.min(axis=0) - 20.0, P.vertices.max(axis=0) + 20.0
        pts = rng.uniform(lo, hi, size=(queries, 2))
        P.nearest(pts[0])  # build the index outside the timing
        qt = []
        for p in pts:
            t0 = time.perf_counter()
            P.nearest(p)
            qt.append(time.perf_counter() - t0)
        rows.append({
            "vertices": int(len(P)),
            "controller_step_ms": _ms(ft),
            "controller_step_p90_ms": float(1e3 * np.percentile(ft, 90)),
            "controller_approach_ms": _ms(at),
            "nearest_us": 1e3 * _ms(qt),
            "statuses": fs,
            "approach_statuses": as_,
        })
    ns = [r["vertices"] for r in rows]

    def exponent(key: str) -> float | None:
        return fit_exponent(ns, [r[key] for r in rows]) if len(rows) > 1 else None

    def at_5000(key: str) -> float:
        vals = [r[key] for r in rows]
        return float(np.exp(np.interp(np.log(5000.0), np.log(ns), np.log(vals))))

    return {
        "sizes": rows,
        "steps": steps,
        "approach_steps": approach_steps,
        "controller_exponent": exponent("controller_step_ms"),
        "controller_approach_exponent": exponent("controller_approach_ms"),
        "nearest_exponent": exponent("nearest_us"),
        "controller_step_ms_at_5000": at_5000("controller_step_ms"),
        "controller_approach_ms_at_5000": at_5000("controller_approach_ms"),
    }


# --- memory -------------------------------------------------------------------------------------
class _ChildPeaks:
    """The peak resident memory of this process's descendants after their ``exec`` (the video
    process and its ffmpeg encoder), sampled from ``/proc`` every ``period_s`` until :meth:`stop`.

    Not ``getrusage(RUSAGE_CHILDREN).ru_maxrss``: imageio-ffmpeg starts ffmpeg with a
    ``preexec_fn`` (its own process group), so Python forks rather than vforks, and the kernel
    keeps the forked child's high-water mark from before its ``exec``, when it still mapped
    every page of the Python process (copy-on-write, shared, not a byte more in use). That
    counted the Python process twice: 397 MiB for an encoder whose own peak is 50 MiB. A
    descendant whose command line is still this process's has not exec'd yet and is skipped."""

    def __init__(self, period_s: float = 0.05) -> None:
        self.available = os.path.isdir(f"/proc/{os.getpid()}")
        self._peaks: dict[int, int] = {}  # pid → VmHWM [kB], after exec
        self._names: dict[int, str] = {}
        self._period = period_s
        self._stop = threading.Event()
        try:
            self._own_cmdline = Path(f"/proc/{os.getpid()}/cmdline").read_bytes() if self.available else b""
        except OSError:
            self._own_cmdline = b""
        self._thread = threading.Thread(target=self._run, daemon=True) if self.available else None
        if self._thread is not None:
            self._thread.start()

    def _descendants(self) -> list[int]:
        children: dict[int, list[int]] = {}
        for pid in os.listdir("/proc"):
            if pid.isdigit():
                try:
                    stat = Path(f"/proc/{pid}/stat").read_text()
                except OSError:
                    continue
                ppid = int(stat[stat.rindex(")") + 2:].split()[1])  # field 4 (the name may hold spaces)
                children.setdefault(ppid, []).append(int(pid))
        mine, frontier = [], [os.getpid()]
        while frontier:
            kids = children.get(frontier.pop(), [])
            mine += kids
            frontier += kids
        return mine

    def _sample(self) -> None:
        for pid in self._descendants():
            try:
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
                status = Path(f"/proc/{pid}/status").read_text()
            except OSError:
                continue
            if cmdline == self._own_cmdline:
                continue  # forked, not yet exec'd: its pages are this process's
            for line in status.splitlines():
                if line.startswith("VmHWM:"):
                    self._peaks[pid] = max(self._peaks.get(pid, 0), int(line.split()[1]))
                    self._names[pid] = b" ".join(cmdline.rstrip(b"\0").split(b"\0")).decode(errors="replace")[:160]

    def _run(self) -> None:
        while not self._stop.is_set():
            self._sample()
            self._stop.wait(self._period)

    def stop(self) -> float | None:
        """The descendants' peaks added [MiB] (an upper bound of their joint footprint; None:
        not measurable here, or none seen). :attr:`processes` has each one's."""
        if self._thread is None:
            return None
        self._stop.set()
        self._thread.join()
        return sum(self._peaks.values()) / 1024 if self._peaks else None

    @property
    def processes(self) -> list[dict[str, Any]]:
        """Each descendant seen: its command line (160 characters at most) and its peak [MiB]."""
        return [{"pid": pid, "name": self._names.get(pid, "?"), "peak_rss_mib": kb / 1024}
                for pid, kb in sorted(self._peaks.items())]


_CHILD = r"""
import json, os, resource, sys, tempfile
os.environ.pop("STEREO_SERVO_NO_VIDEO", None)
from stereo_servo.episode import run_episode
from stereo_servo.bench import _ChildPeaks
scene, overrides, full = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3] == "1"
# full: no controller outcome ends the episode: it runs (and streams video) for duration_s
stop_on = (lambda outcome: False) if full else None
kids = _ChildPeaks()
with tempfile.TemporaryDirectory(prefix="stereo_servo_mem_") as tmp:
    res = run_episode(scene, overrides=overrides, out_dir=tmp, video=True, figure=False, stop_on=stop_on)
    size = os.path.getsize(os.path.join(tmp, "video.mp4")) if os.path.exists(os.path.join(tmp, "video.mp4")) else 0
video_procs = kids.stop()
from stereo_servo.status import Status
idx = int(res.log["status"][-1]) if len(res.log["status"]) else None
last = None if idx is None else (list(Status)[idx].value if idx >= 0 else "tip not seen")
hwm = rss = None
for line in open("/proc/self/status"):
    if line.startswith("VmHWM:"):
        hwm = int(line.split()[1])
    if line.startswith("VmRSS:"):
        rss = int(line.split()[1])
print("BENCH_JSON " + json.dumps({
    "peak_rss_mib": (hwm if hwm is not None else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) / 1024,
    "final_rss_mib": rss / 1024 if rss is not None else None,
    "video_peak_rss_mib": video_procs,
    "video_processes": kids.processes,
    "children_maxrss_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
    "steps": res.metrics["steps"], "simulated_s": (res.metrics["steps"] - 1) / res.metrics["control_rate_hz"],
    "status": res.status, "last_controller_status": last,
    "wall_s": res.metrics["wall_s"], "control_rate_hz": res.metrics["control_rate_hz"],
    "video_bytes": size, "error": res.metrics.get("error"),
}))
"""


def peak_memory(
    scene: str | Path,
    duration_s: float,
    *,
    overrides: Sequence[str] = (),
    full_length: bool = True,
    timeout_s: float = 1800,
) -> dict:
    """Peak resident memory of one ``duration_s`` episode with video on, in a subprocess.

    With ``full_length`` no controller status (stuck, ghost, …) ends the episode early, and a
    completed contour is held (``episode.stop_at_completion=false``): the episode streams
    ``duration_s`` of video whatever the controller does, which is what the comparison of a
    short and a long episode needs. (It ends early only on a lost tip, an IK failure or an error;
    ``simulated_s`` says how long it ran.)
    """
    ov = _hold_overrides(overrides, duration_s)
    p = subprocess.run([sys.executable, "-c", _CHILD, str(scene), json.dumps(ov), "1" if full_length else "0"],
                       capture_output=True, text=True, timeout=timeout_s)
    for line in p.stdout.splitlines():
        if line.startswith("BENCH_JSON "):
            out = json.loads(line[len("BENCH_JSON "):])
            out["duration_s"] = duration_s
            out["full_length"] = bool(out["simulated_s"] >= duration_s - 1.0 / out["control_rate_hz"] - 1e-9) if out["steps"] else False
            # Upper bound of the episode's footprint: the control process's peak and the video's
            # processes' (the video process and its encoder) added. Where those could not be
            # sampled (no /proc), the children's ru_maxrss stands in: an overestimate, it counts
            # the pages a child shared with Python at fork.
            if out["video_peak_rss_mib"] is None:
                out["video_peak_rss_mib"] = out["children_maxrss_mib"]
                out["video_peak_source"] = "ru_maxrss of the children (an upper bound)"
            else:
                out["video_peak_source"] = "VmHWM of the video process and of ffmpeg, sampled and added"
            out["total_peak_mib"] = out["peak_rss_mib"] + out["video_peak_rss_mib"]
            return out
    raise RuntimeError(f"memory episode ({duration_s} s) failed (exit {p.returncode}):\n{p.stderr[-3000:]}")


# --- the whole benchmark ------------------------------------------------------------------------
def run_bench(
    scene: str | Path = "circle",
    *,
    output: str | Path | None = "bench.json",
    frames: int = 200,
    overrides: Sequence[str] = (),
    sizes: Sequence[int] = DEFAULT_SIZES,
    controller_steps: int = 300,
    approach_steps: int = 60,
    rounds: int = 2,
    memory_durations: tuple[float, float] = (10.0, 60.0),
    roi_sizes: Sequence[int] = DEFAULT_ROI_SIZES,
    resolutions: Sequence[tuple[int, int]] = DEFAULT_RESOLUTIONS,
    scaling_frames: int | None = None,
    episode_s: float | None = None,
    quiet: bool = False,
    log: Callable[[str], Any] | None = None,
    command: str | None = None,
) -> dict[str, Any]:
    """Run the benchmark on ``scene`` and write the JSON to ``output`` (``None``: don't write).

    Args:
        frames: timed frames for ``render2_ms`` and timed control steps for each of
            ``step_ms`` and ``step_video_ms``.
        rounds: the frames are taken in this many interleaved rounds of renders, steps
            without video and steps with video, pooled (fair comparisons on a busy machine).
        overrides: scene overrides (``"rig.resolution=[320,240]"`` …), applied everywhere.
        sizes: vertices per image contour for the controller scaling.
        controller_steps, approach_steps: closed-loop steps per size on the kinematic plant,
            following and approaching (see :func:`controller_scaling`).
        memory_durations: (short, long) episode lengths [s] for the peak-memory comparison.
        roi_sizes: ``render.roi_px`` values of the window-size scaling (empty: skipped).
        resolutions: (W, H) of the resolution scaling, the sensor unchanged and the window
            scaled with the width (empty: skipped).
        scaling_frames: timed frames per point of both scalings (default ``frames // 4``).
        episode_s: the whole episode's simulated length [s] (default: the scene's own, to its
            end), whose mean step is ``episode``.
        quiet: don't log the progress lines (logger ``stereo_servo.bench``, level INFO); the
            table is :func:`format_table` of the result (``stereo-servo bench`` prints it).
        command: the command line recorded in the result's ``provenance`` (default: the
            equivalent ``stereo-servo bench`` call).
    """
    from .roi import roi_size
    from .scene import load_scene

    say = log if log is not None else (lambda s: None if quiet else _log.info(s))
    t_start = time.perf_counter()
    overrides = list(overrides)
    sc = load_scene(scene, overrides)
    info = machine_info()
    # Interleaved rounds (renders, steps without video, steps with video), pooled: load that
    # drifts during the run weighs on the three alike.
    rounds = max(1, min(rounds, frames // 5))
    chunk = [frames // rounds + (1 if i < frames % rounds else 0) for i in range(rounds)]
    r_s: list[np.ndarray] = []
    roi_s: list[np.ndarray] = []
    roi_serial_s: list[np.ndarray] = []
    off_runs: list[dict[str, Any]] = []
    full_runs: list[dict[str, Any]] = []
    on_runs: list[dict[str, Any]] = []
    serial_runs: list[dict[str, Any]] = []
    full_overrides = [*overrides, "render.roi=false"]
    serial_overrides = [*overrides, "render.parallel=off"]
    for i, n in enumerate(chunk):
        say(f"bench {sc.name} at {sc.resolution[0]}×{sc.resolution[1]}, round {i + 1}/{rounds}: "
            f"{n} full and window renders, {n} steps without video (windows, one camera after the other, "
            f"full frames) and {n} with video …")
        rend = measure_render2(sc, frames=n)
        info["gl_renderer"] = rend["gl_renderer"]
        r_s.append(rend["samples_s"])
        roi_s.append(measure_roi_render2(sc, frames=n)["samples_s"])
        roi_serial_s.append(measure_roi_render2(sc, frames=n, parallel=False)["samples_s"])
        off_runs.append(measure_steps(scene, frames=n, video=False, overrides=overrides))
        serial_runs.append(measure_steps(scene, frames=n, video=False, overrides=serial_overrides))
        full_runs.append(measure_steps(scene, frames=n, video=False, overrides=full_overrides))
        on_runs.append(measure_steps(scene, frames=n, video=True, overrides=overrides))
    rend = {**_render_summary(np.concatenate(r_s)), **_render_summary(np.concatenate(roi_s), "roi_render2"),
            **_render_summary(np.concatenate(roi_serial_s), "roi_render2_serial")}

    def pooled(runs: list[dict[str, Any]]) -> dict[str, Any]:
        cat = {k: np.concatenate([r["samples_s"][k] for r in runs]) for k in runs[0]["samples_s"]}
        return {**runs[0], **_step_summary(cat), "episodes": [e for r in runs for e in r["episodes"]],
                "video_bytes": sum(r["video_bytes"] for r in runs)}

    off, on, full, serial = pooled(off_runs), pooled(on_runs), pooled(full_runs), pooled(serial_runs)
    say(f"one whole episode of {sc.name}, video off and on …")
    whole = measure_episode(scene, overrides=overrides, duration_s=episode_s)
    whole_video = measure_episode(scene, overrides=overrides, duration_s=episode_s, video=True)
    nf = max(5, frames // 4) if scaling_frames is None else int(scaling_frames)
    roi_scal = roi_scaling(scene, roi_sizes, frames=nf, overrides=overrides, log=say) if roi_sizes else None
    res_scal = resolution_scaling(scene, resolutions, frames=nf, overrides=overrides, log=say) if resolutions else None
    say("controller scaling …")
    scal = controller_scaling(sc, sizes, steps=controller_steps, approach_steps=approach_steps)
    say(f"peak memory of {memory_durations[0]:g}-s and {memory_durations[1]:g}-s episodes (video on) …")
    mem_short = peak_memory(scene, memory_durations[0], overrides=overrides)
    mem_long = peak_memory(scene, memory_durations[1], overrides=overrides)

    dt_c = 1.0 / off["control_rate_hz"]
    result: dict[str, Any] = {
        "scene": sc.name,
        "resolution": list(sc.resolution),
        "overrides": overrides,
        "frames": frames,
        "rounds": rounds,
        "control_rate_hz": off["control_rate_hz"],
        "physics_substeps": off["physics_substeps"],
        **rend,
        "step_ms": off["step_ms"],
        "step_p10_ms": off["step_p10_ms"],
        "step_p90_ms": off["step_p90_ms"],
        "step_video_ms": on["step_ms"],
        "step_video_p90_ms": on["step_p90_ms"],
        "step_full_ms": full["step_ms"],
        "step_full_p90_ms": full["step_p90_ms"],
        "speedup": full["step_ms"] / off["step_ms"],
        "step_serial_ms": serial["step_ms"],
        "step_serial_p90_ms": serial["step_p90_ms"],
        "split_serial_ms": serial["split_ms"],
        "parallel_speedup": serial["step_ms"] / off["step_ms"],
        "roi": {"enabled": bool(sc.settings["render"]["roi"]), "roi_px": roi_size(sc.settings, sc.resolution),
                "video_scale": sc.settings["render"]["video_scale"],
                "parallel": whole["roi"]["parallel"]},  # as the whole episode ran
        "episode": whole,
        "episode_video": whole_video,
        # the whole run_episode call, the video's file finished, against the same without video
        "episode_wall_ratio": whole_video["run_wall_s"] / whole["run_wall_s"],
        "video_step_ratio": on["step_ms"] / off["step_ms"],
        "timed_steps": off["timed_steps"],
        "timed_steps_video": on["timed_steps"],
        "split_ms": off["split_ms"],
        "split_sum_ms": off["split_sum_ms"],
        "split_video_ms": on["split_ms"],
        "split_video_sum_ms": on["split_sum_ms"],
        "split_full_ms": full["split_ms"],
        "split_full_sum_ms": full["split_sum_ms"],
        "overhead_ratio": off["step_ms"] / rend["render2_ms"],
        "video_ratio": on["step_ms"] / rend["render2_ms"],
        "full_overhead_ratio": full["step_ms"] / rend["render2_ms"],
        "video_overhead": on["step_ms"] / off["step_ms"] - 1.0,
        "realtime_factor": dt_c / (1e-3 * off["step_ms"]),
        "realtime_factor_video": dt_c / (1e-3 * on["step_ms"]),
        "episodes": {"video_off": off["episodes"], "video_on": on["episodes"], "full_frames": full["episodes"],
                     "serial": serial["episodes"], "video_bytes": on["video_bytes"]},
        "roi_scaling": roi_scal,
        "resolution_scaling": res_scal,
        "controller_scaling": scal,
        "memory": {"short": mem_short, "long": mem_long,
                   "growth": mem_long["peak_rss_mib"] / mem_short["peak_rss_mib"] - 1.0},
        "machine": info,
    }
    result["machine"]["load_average_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    result["bench_wall_s"] = time.perf_counter() - t_start
    result["targets"] = _check_targets(result)
    from .provenance import provenance

    if command is None:
        command = f"stereo-servo bench {scene}" + "".join(f" --set {o}" for o in overrides) + \
            (f" -o {output}" if output is not None else "")
    result["provenance"] = provenance(command)
    if output is not None:
        write_json(output, result)
    if not quiet:
        _log.info("bench done in %.0f s%s", result["bench_wall_s"], f": wrote {output}" if output is not None else "")
    return result


def _check_targets(r: dict[str, Any]) -> dict[str, dict[str, Any]]:
    T = TARGETS
    mem = r["memory"]
    peak = max(mem["short"]["total_peak_mib"], mem["long"]["total_peak_mib"])
    cs = r["controller_scaling"]
    ce = [e for e in (cs["controller_exponent"], cs["controller_approach_exponent"]) if e is not None] or [0.0]
    rows = {
        "overhead_ratio": (r["overhead_ratio"], f"≤ {T['overhead_ratio_max']}", r["overhead_ratio"] <= T["overhead_ratio_max"]),
        "video_ratio": (r["video_ratio"], f"≤ {T['video_ratio_max']}", r["video_ratio"] <= T["video_ratio_max"]),
        "video_step_ratio": (r["video_step_ratio"], f"≤ {T['video_step_ratio_max']}",
                             r["video_step_ratio"] <= T["video_step_ratio_max"]),
        "realtime_factor": (r["realtime_factor"], f"≥ {T['realtime_factor_min']:g}",
                            r["realtime_factor"] >= T["realtime_factor_min"]),
        "vision_ms": (r["split_ms"]["vision"], f"≤ {T['vision_ms_max']:g} ms", r["split_ms"]["vision"] <= T["vision_ms_max"]),
        "control_ms": (r["split_ms"]["control"], f"≤ {T['control_ms_max']:g} ms",
                       r["split_ms"]["control"] <= T["control_ms_max"]),
        "controller_follow_ms_at_5000": (cs["controller_step_ms_at_5000"], f"≤ {T['controller_ms_at_5000_max']} ms",
                                         cs["controller_step_ms_at_5000"] <= T["controller_ms_at_5000_max"]),
        "controller_approach_ms_at_5000": (cs["controller_approach_ms_at_5000"],
                                           f"≤ {T['controller_ms_at_5000_max']} ms",
                                           cs["controller_approach_ms_at_5000"] <= T["controller_ms_at_5000_max"]),
        "controller_exponent": (max(ce), f"≤ {T['controller_exponent_max']}", max(ce) <= T["controller_exponent_max"]),
        "memory_growth": (mem["growth"], f"≤ {T['memory_growth_max']:.0%}",
                          mem["growth"] <= T["memory_growth_max"] and mem["short"]["full_length"]
                          and mem["long"]["full_length"]),
        "memory_peak_mib": (peak, f"< {T['memory_peak_mib_max']:.0f} MiB", peak < T["memory_peak_mib_max"]),
    }
    return {k: {"value": v, "target": t, "met": bool(ok)} for k, (v, t, ok) in rows.items()}


def format_table(r: dict[str, Any]) -> str:
    """The benchmark as a readable plain-text table."""
    m = r["machine"]
    lines = [
        f"stereo-servo bench: scene {r['scene']}, {r['resolution'][0]}×{r['resolution'][1]}, "
        f"{r['control_rate_hz']:g} Hz control, {r['physics_substeps']} physics substeps, {r['frames']} frames",
        f"machine: {m['cpu']}, {m['cores']} cores, MuJoCo {m['mujoco']}, numpy {m['numpy']}, "
        f"MUJOCO_GL={m['MUJOCO_GL']}" + (f" ({m['gl_renderer']})" if m.get("gl_renderer") else "")
        + f", load {m['load_average'][0]:.2f} → {m['load_average_end'][0]:.2f}",
        "",
        f"{'':24}{'video off':>12}{'video on':>12}",
        f"{'render2_ms (floor)':24}{r['render2_ms']:12.2f}",
        f"{'roi_render2_ms':24}{r['roi_render2_ms']:12.2f}   (windows of {r['roi']['roi_px']} px)",
        f"{'roi_render2_serial_ms':24}{r['roi_render2_serial_ms']:12.2f}   (one camera after the other)",
        f"{'step_full_ms':24}{r['step_full_ms']:12.2f}   (full frames, render.roi = false)",
        f"{'step_serial_ms':24}{r['step_serial_ms']:12.2f}   (windows, render.parallel = off)",
        f"{'step_ms (median)':24}{r['step_ms']:12.2f}{r['step_video_ms']:12.2f}",
    ]
    for k in PHASES:
        lines.append(f"{'  ' + k:24}{r['split_ms'][k]:12.2f}{r['split_video_ms'][k]:12.2f}")
    lines += [
        f"{'  sum of parts':24}{r['split_sum_ms']:12.2f}{r['split_video_sum_ms']:12.2f}",
        f"{'overhead_ratio':24}{r['overhead_ratio']:12.3f}{r['step_video_ms'] / r['render2_ms']:12.3f}",
        f"{'realtime_factor':24}{r['realtime_factor']:12.2f}{r['realtime_factor_video']:12.2f}",
        f"{'video adds':24}{'':12}{r['video_overhead']:12.1%}",
        f"{'speedup (full / roi)':24}{r['speedup']:12.2f}",
        f"{'parallel_speedup':24}{r['parallel_speedup']:12.2f}",
    ]
    ep = r.get("episode")
    if ep:
        lines += [
            "",
            f"one whole episode ({ep['status']}, {ep['timed_steps']} timed steps, {ep['simulated_s']:.1f} s simulated, "
            f"{ep['refits']} refits of which {ep['unfitted_refits']} skipped):",
            f"{'':24}{'mean':>12}{'median':>12}",
            f"{'step_ms':24}{ep['step_mean_ms']:12.2f}{ep['step_median_ms']:12.2f}",
        ]
        lines += [f"{'  ' + k:24}{ep['split_mean_ms'][k]:12.2f}{ep['split_median_ms'][k]:12.2f}" for k in PHASES]
        lines.append(f"{'realtime_factor (mean)':24}{ep['realtime_factor']:12.2f}")
    epv = r.get("episode_video")
    if ep and epv:
        lines.append(f"{'whole run_episode wall':24}{ep['run_wall_s']:11.2f}s{epv['run_wall_s']:11.2f}s   (video off / on, "
                     f"the file finished: {r['episode_wall_ratio']:.2f}×; {epv['video_close_wait_s']:.2f} s of it "
                     f"after the loop)")
    lines += [
        "",
        f"{'vertices/image':>16}{'follow ms':>11}{'p90 ms':>9}{'approach ms':>13}{'nearest µs':>12}",
    ]
    cs = r["controller_scaling"]
    for row in cs["sizes"]:
        lines.append(f"{row['vertices']:16d}{row['controller_step_ms']:11.3f}{row['controller_step_p90_ms']:9.3f}"
                     f"{row['controller_approach_ms']:13.3f}{row['nearest_us']:12.1f}")

    def num(x: float | None) -> float:
        return x if x is not None else float("nan")

    lines.append(f"{'growth exponent':>16}{num(cs['controller_exponent']):11.2f}{'':9}"
                 f"{num(cs['controller_approach_exponent']):13.2f}{num(cs['nearest_exponent']):12.2f}")
    mem = r["memory"]
    lines += [
        "",
        f"{'peak RSS (video on)':24}{'control MiB':>12}{'video MiB':>12}{'sum MiB':>10}{'steps':>8}{'sim s':>8}",
    ]
    for key in ("short", "long"):
        e = mem[key]
        lines.append(f"{'  ' + format(e['duration_s'], 'g') + '-s episode':24}{e['peak_rss_mib']:12.1f}"
                     f"{e['video_peak_rss_mib']:12.1f}{e['total_peak_mib']:10.1f}{e['steps']:8d}"
                     f"{e['simulated_s']:8.2f}" + ("" if e["full_length"] else "  (ended early)"))
    lines.append(f"{'  growth long vs short':24}{mem['growth']:12.1%}")
    if r.get("roi_scaling"):
        lines += ["", f"{'render.roi_px':>16}{'roi_render2 ms':>16}{'step ms':>10}"]
        lines += [f"{row['roi_px']:16d}{row['roi_render2_ms']:16.2f}{row['step_ms']:10.2f}" for row in r["roi_scaling"]]
    if r.get("resolution_scaling"):
        lines += ["", f"{'resolution':>16}{'roi_px':>8}{'render2 ms':>12}{'roi_render2':>13}{'step ms':>10}{'full step':>11}"]
        lines += [f"{'×'.join(map(str, row['resolution'])):>16}{row['roi_px']:8d}{row['render2_ms']:12.2f}"
                  f"{row['roi_render2_ms']:13.2f}{row['step_ms']:10.2f}{row['step_full_ms']:11.2f}"
                  for row in r["resolution_scaling"]]
    lines += ["", "targets:"]
    for k, v in r["targets"].items():
        val = v["value"]
        lines.append(f"  {k:32}{val:10.3f}  {v['target']:<14}{'met' if v['met'] else 'MISSED'}")
    return "\n".join(lines)
