"""The comparison (issues 12 and 28): every controller kind under ladders of calibration error.

Every controller kind (:data:`CONTROLLERS`: the paper's law ``chang_paper``, ``chang``,
``chang_adaptive``, ``pbvs``, ``ibvs_stereo``) and two variants (:data:`VARIANTS`): ``chang_arm``,
``chang`` with the ``arm_jacobian`` layer (J_q at the arm's own tip), and ``pbvs_exact``, pbvs
with G_q the true rig: the calibrated upper bound) runs the same shipped scenes' geometry (true rig, contour, start) while
the model rig G_q is off by one error type at a time, at increasing levels (:data:`LADDER`, all
``model_error.<camera>.*`` scene keys but ``noise``; the level-0 case is the exact model, run
once and shared by every error type). Per camera and for both, in both senses
(:data:`DESCRIPTION` says each rung in words):

- rotation: ``rotation`` both cameras verged (about each camera's image-down axis j; + inwards,
  as scenes/circle_rotated.toml writes the paper's 20°), ``rotation_tilt`` both about i,
  ``rotation_roll`` both about the optical axis k, and the right camera alone about each axis
  (``rotation_right_pan``, ``_tilt``, ``_roll``);
- ``focal`` both cameras, ``focal_right`` the right one alone (which changes the epipolar
  geometry; the same error on both keeps a parallel rig's epipolar lines);
- ``baseline``: G_q's baseline longer by the level, each optical centre moved half of it along
  the baseline;
- ``position_across`` / ``position_along``: the right camera's optical centre moved along its
  own j axis (across the baseline and the optical axis) / along its optical axis k;
- ``principal`` the right camera's principal point off by (p, p), ``principal_both`` both;
- ``noise``: the plant's pixel noise σ (exact model).

``pbvs_exact`` runs only the rungs its exact model sees (the exact case and ``noise``).
On the kinematic plant ṙ = u (:func:`stereo_servo.plant.simulate`, ideal measurements, the
scene's controller settings per kind) for every case, for ``duration_factor`` (2) times the
scene's episode duration (``"auto"``: the approach plus the contour at a stated minimum speed),
a cap that every kind's completion comes well inside: each row has its time to completion
(``completion_s``) and its cost per control step (``step_ms``, the whole plant step, measured in
the same run). A representative closed-loop subset (rendered images, OpenCV segmentation, the
dynamic UR5: :func:`stereo_servo.episode.run_episode`) with 1.5× the scene's duration:
:data:`RENDERED`. The figures per case are :func:`stereo_servo.metrics.following_stats`
(p95 / max following error after contact, speed along the contour, coverage) and
:func:`stereo_servo.metrics.false_completion`; a case without contact has ``None`` for the
error and speed figures.

    python scripts/compare_controllers.py                 # docs/results/comparison.json + figures
    python scripts/compare_controllers.py --no-rendered   # the plant ladder only
    python scripts/compare_controllers.py --scenes line --controllers chang pbvs -o /tmp/c.json
    python scripts/compare_controllers.py --controllers chang chang_arm -o /tmp/c.json --figures /tmp
    python scripts/compare_controllers.py --merge /tmp/c.json   # its controllers' rows into the recorded JSON
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

CONTROLLERS = ("chang_paper", "chang", "chang_arm", "chang_adaptive", "pbvs", "pbvs_exact", "ibvs_stereo")
SCENES = ("line", "circle", "helix", "circle_tilted", "knot", "ellipse_tilted")
#: The controller labels that are not kinds: label → (kind, runs with the exact model, its overrides).
VARIANTS: dict[str, tuple[str, bool, tuple[str, ...]]] = {
    "pbvs_exact": ("pbvs", True, ()),
    "chang_arm": ("chang", False, ("controller.arm_jacobian.enabled=true",)),  # J_q at the arm's own tip
}
#: error type → levels (0 = the exact model).
LADDER: dict[str, list[float]] = {
    "rotation": [-20, -10, -5, 0, 5, 10, 20, 30, 40],
    "rotation_tilt": [-10, 0, 10],
    "rotation_roll": [-10, 0, 10],
    "rotation_right_pan": [-10, -5, 0, 5, 10],
    "rotation_right_tilt": [-10, 0, 10],
    "rotation_right_roll": [-10, 0, 10],
    "focal": [-20, -10, 0, 10, 20],
    "focal_right": [-10, -5, 0, 5, 10],
    "baseline": [-40, -20, 0, 20, 40],
    "position_across": [-50, -10, 0, 10, 50],
    "position_along": [-50, 0, 50],
    "principal": [0, 5, 10, 20],
    "principal_both": [0, 10, 20],
    "noise": [0, 0.1, 0.3, 1.0],
}
UNITS = {et: "deg" for et in LADDER if et.startswith("rotation")}
UNITS.update({"focal": "%", "focal_right": "%", "baseline": "mm", "position_across": "mm", "position_along": "mm",
              "principal": "px", "principal_both": "px", "noise": "px"})
DESCRIPTION = {
    "rotation": "both true cameras verged inwards by the level relative to G_q (about each camera's j axis; "
                "negative: outwards)",
    "rotation_tilt": "both cameras' G_q rotated by the level about their i axes (the same sense)",
    "rotation_roll": "both cameras' G_q rotated by the level about their optical axes (the same sense)",
    "rotation_right_pan": "the right camera's G_q rotated by the level about its j axis",
    "rotation_right_tilt": "the right camera's G_q rotated by the level about its i axis",
    "rotation_right_roll": "the right camera's G_q rotated by the level about its optical axis",
    "focal": "both cameras' focal length off by the level [%]",
    "focal_right": "the right camera's focal length off by the level [%]",
    "baseline": "G_q's baseline longer by the level [mm], each optical centre moved half of it along the baseline",
    "position_across": "the right camera's optical centre off by the level along its j axis (across the baseline "
                       "and the optical axis) [mm]",
    "position_along": "the right camera's optical centre off by the level along its optical axis [mm]",
    "principal": "the right camera's principal point off by (level, level) [px]",
    "principal_both": "both cameras' principal points off by (level, level) [px]",
    "noise": "the plant's pixel noise σ [px] (exact model)",
}
#: The rungs a controller with the exact model has (its model ignores every other error).
EXACT_MODEL_TYPES = ("noise",)
_AXIS = {"pan": [0.0, 1.0, 0.0], "tilt": [1.0, 0.0, 0.0], "roll": [0.0, 0.0, 1.0]}
#: The closed-loop subset: scenes × (error type, level) cases, all controllers.
RENDERED: dict[str, Any] = {"scenes": ["circle", "line"],
                            "cases": [["exact", 0], ["rotation", -10], ["rotation", 10], ["rotation", 20],
                                      ["rotation_right_pan", 5], ["focal_right", 5], ["baseline", 20],
                                      ["principal", 10]]}
PLANT_DURATION_FACTOR = 2.0
RENDERED_DURATION_FACTOR = 1.5
ROW_KEYS = ("mode", "scene", "controller", "error_type", "level", "overrides", "status", "completed",
            "false_completion", "contact_s", "p95_mm", "max_mm", "speed_mm_s", "coverage", "duration_s",
            "completion_s", "step_ms", "wall_s", "error")


def _vec(v) -> str:
    return "[" + ", ".join(f"{float(x):.9g}" for x in v) + "]"


@lru_cache(maxsize=None)
def _rig(scene_name: str):
    from stereo_servo.scene import load_scene

    return load_scene(scene_name, check_reach=False).rig


def overrides_for(error_type: str, level: float, scene_name: str | None = None) -> list[str]:
    """The scene-key overrides of one rung (``exact`` or level 0: none). ``baseline`` and the
    ``position_*`` rungs move a camera along its own axes, so they need the scene's true rig."""
    lv = float(level)
    if error_type == "exact" or lv == 0:
        return []
    if error_type == "rotation":
        return [f"model_error.left.rotation_deg={-lv}", f"model_error.right.rotation_deg={lv}"]
    if error_type in ("rotation_tilt", "rotation_roll"):
        ax = _vec(_AXIS[error_type.split("_")[1]])
        return [f"model_error.{c}.{k}" for c in ("left", "right") for k in (f"rotation_deg={lv}", f"rotation_axis={ax}")]
    if error_type.startswith("rotation_right_"):
        return [f"model_error.right.rotation_deg={lv}", f"model_error.right.rotation_axis={_vec(_AXIS[error_type[15:]])}"]
    if error_type == "focal":
        return [f"model_error.left.focal_pct={lv}", f"model_error.right.focal_pct={lv}"]
    if error_type == "focal_right":
        return [f"model_error.right.focal_pct={lv}"]
    if error_type == "principal":
        return [f"model_error.right.principal_px=[{lv}, {lv}]"]
    if error_type == "principal_both":
        return [f"model_error.{c}.principal_px=[{lv}, {lv}]" for c in ("left", "right")]
    if error_type == "noise":
        return [f"episode.plant_noise_px={lv}"]
    if error_type in ("baseline", "position_across", "position_along"):
        if scene_name is None:
            raise ValueError(f"error type {error_type!r} moves a camera along the scene's own axes: pass scene_name")
        left, right = _rig(scene_name).cameras
        if error_type == "baseline":
            b = (right.position - left.position) / np.linalg.norm(right.position - left.position)
            return [f"model_error.left.position_mm={_vec(-0.5 * lv * b)}", f"model_error.right.position_mm={_vec(0.5 * lv * b)}"]
        axis = right.rotation[:, 1 if error_type == "position_across" else 2]
        return [f"model_error.right.position_mm={_vec(lv * axis)}"]
    raise ValueError(f"unknown error type {error_type!r}: allowed {', '.join(LADDER)}")


#: Every model_error key zeroed: G_q the true rig (a scene's own model errors too).
EXACT_MODEL = [f"model_error.{c}.{k}" for c in ("left", "right")
               for k in ("rotation_deg=0", "focal_pct=0", "principal_px=[0, 0]", "position_mm=[0, 0, 0]")]


def case_overrides(kind: str, error_type: str, level: float, scene_name: str | None = None) -> tuple[str, list[str]]:
    """(the controller kind to run, the rung's overrides) for a controller label of :data:`CONTROLLERS`."""
    base, exact, own = VARIANTS.get(kind, (kind, False, ()))
    ov = [*overrides_for(error_type, level, scene_name), *own]
    if exact:
        if error_type not in ("exact", *EXACT_MODEL_TYPES) and float(level) != 0:
            raise ValueError(f"{kind} has the exact model: only the rungs exact and {', '.join(EXACT_MODEL_TYPES)}")
        ov = [*EXACT_MODEL, *ov]
    return base, ov


def _exact(kind: str | None) -> bool:
    """Whether a controller label runs with the exact model (:data:`VARIANTS`)."""
    return kind in VARIANTS and VARIANTS[kind][1]


def cases(ladder: dict[str, list[float]], kind: str | None = None) -> list[tuple[str, float]]:
    """(error type, level) rungs with one shared ``("exact", 0)`` (for an exact-model label of
    :data:`VARIANTS`, only the rungs it sees)."""
    out = [("exact", 0.0)]
    exact = _exact(kind)
    for et, levels in ladder.items():
        if exact and et not in EXACT_MODEL_TYPES:
            continue
        out += [(et, float(v)) for v in levels if v != 0]
    return out


@lru_cache(maxsize=None)
def _arm(robot: str):
    from stereo_servo.robot import load_pinocchio_arm

    return load_pinocchio_arm(robot=robot)


def _finite(v) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else float(v)


def _row(mode, scene, kind, et, level, ov, status, st, duration_s, wall_s, error=None, steps=None) -> dict[str, Any]:
    from stereo_servo.metrics import false_completion

    p95 = _finite(st.get("p95_mm"))
    cov = _finite(st.get("coverage"))
    return {"mode": mode, "scene": scene, "controller": kind, "error_type": et, "level": float(level), "overrides": ov,
            "status": status, "completed": status == "completed",
            "false_completion": false_completion(status, p95, cov),
            "contact_s": _finite(st.get("contact_s")), "p95_mm": p95, "max_mm": _finite(st.get("max_mm")),
            "speed_mm_s": _finite(st.get("speed_mm_s")), "coverage": cov, "duration_s": duration_s,
            "completion_s": duration_s if status == "completed" else None,
            "step_ms": 1e3 * wall_s / steps if steps else None, "wall_s": wall_s, "error": error}


def run_plant_case(scene_name: str, kind: str, error_type: str, level: float,
                   duration_factor: float = PLANT_DURATION_FACTOR, duration_s: float | None = None,
                   return_run: bool = False, extra: tuple[str, ...] = ()):
    """One case on the kinematic plant: a row (and the scene and PlantRun with ``return_run``);
    ``extra``: overrides after the rung's (another script's own errors, say)."""
    from stereo_servo.controllers.chang.config import ControllerConfig
    from stereo_servo.controllers import COMMON_KEYS, get_controller_kind
    from stereo_servo.metrics import following_stats
    from stereo_servo.plant import simulate
    from stereo_servo.scene import load_scene

    t0 = time.perf_counter()
    scene = run = None
    ov: list[str] = []
    try:
        base, ov = case_overrides(kind, error_type, level, scene_name)
        ov = [*ov, *extra]
        scene = load_scene(scene_name, [f"controller.kind={base}", *ov], check_reach=False)
        c = scene.settings["controller"]
        own = get_controller_kind(base).scene_keys
        layers = get_controller_kind(base).layers  # the scene's [controller.<layer>] tables
        settings = {k: v for k, v in c.items() if k != "kind" and (k in COMMON_KEYS or k in own or k in layers)}
        r0 = _arm(scene.robot).tip_position(scene.initial_q)
        T = duration_s if duration_s is not None else scene.settings["episode"]["duration_s"] * duration_factor
        t_run = time.perf_counter()
        run = simulate(scene.rig, scene.model_rig, scene.contour, r0, controller=base, settings=settings,
                       config=ControllerConfig(epsilon_px=scene.epsilon_px), duration_s=T,
                       noise_px=scene.settings["episode"]["plant_noise_px"], seed=scene.settings["episode"]["seed"])
        t_run = time.perf_counter() - t_run
        st = following_stats(scene.contour, run.t, run.r, run.distance, run.s_contour)  # the one definition
        status = run.final_status.value if run.final_status.ends_episode else "timeout"
        row = _row("plant", scene_name, kind, error_type, level, ov, status, st, float(run.t[-1]),
                   time.perf_counter() - t0, steps=len(run.t))
        row["step_ms"] = 1e3 * t_run / len(run.t)  # the run alone, not the scene's loading
    except Exception as exc:  # noqa: BLE001 - a failing case is a row, never the end of the ladder
        row = _row("plant", scene_name, kind, error_type, level, ov, "error", {}, None, time.perf_counter() - t0,
                   f"{type(exc).__name__}: {exc}")
    return (row, scene, run) if return_run else row


def run_rendered_case(scene_name: str, kind: str, error_type: str, level: float,
                      duration_factor: float = RENDERED_DURATION_FACTOR, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """One closed-loop (rendered) episode: a row with the episode's own metrics (``extra`` as
    for :func:`run_plant_case`)."""
    from stereo_servo.episode import run_episode
    from stereo_servo.scene import load_scene

    t0 = time.perf_counter()
    ov: list[str] = []
    try:
        base, ov = case_overrides(kind, error_type, level, scene_name)
        ov = [*ov, *extra]
        T = load_scene(scene_name).settings["episode"]["duration_s"] * duration_factor
        res = run_episode(scene_name, overrides=[f"controller.kind={base}", f"episode.duration_s={T}", *ov],
                          video=False, figure=False)
        m = res.metrics
        fe = m.get("following_error_mm") or {}
        st = {"contact_s": m.get("time_to_contact_s"), "p95_mm": fe.get("p95"), "max_mm": fe.get("max"),
              "speed_mm_s": m.get("mean_speed_mm_s"), "coverage": m.get("coverage")}
        row = _row("rendered", scene_name, kind, error_type, level, ov, res.status, st, m.get("duration_s"),
                   time.perf_counter() - t0, m.get("error"), steps=m.get("steps"))
        phases = [v for v in (m.get("timing_ms") or {}).values() if v is not None]
        if phases:
            row["step_ms"] = float(sum(phases))  # the loop's own step (its phases' medians), without set-up
        return row
    except Exception as exc:  # noqa: BLE001
        return _row("rendered", scene_name, kind, error_type, level, ov, "error", {}, None,
                    time.perf_counter() - t0, f"{type(exc).__name__}: {exc}")


def _call(args):
    fn, a, kw = args
    return fn(*a, **kw)


def run_all(jobs: list[tuple], workers: int) -> list[dict[str, Any]]:
    """Run (function, args, kwargs) jobs, in order, on ``workers`` processes (1: in-process)."""
    if workers <= 1:
        return [_call(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as ex:
        return list(ex.map(_call, jobs, chunksize=1))


def plant_jobs(scenes, controllers, ladder, **kw) -> list[tuple]:
    return [(run_plant_case, (s, k, et, lv), kw) for s in scenes for k in controllers for et, lv in cases(ladder, k)]


def rendered_jobs(rendered: dict[str, Any], controllers) -> list[tuple]:
    exact_ok = ("exact", *EXACT_MODEL_TYPES)
    return [(run_rendered_case, (s, k, et, float(lv)), {}) for s in rendered["scenes"] for k in controllers
            for et, lv in rendered["cases"] if not _exact(k) or et in exact_ok]


# ---------------------------------------------------------------------------------------
def _median_p95(rows: list[dict[str, Any]]) -> float | None:
    """Median p95 over the rows, a case without contact counting as +inf (worse than any):
    None when half or more of them never made contact."""
    v = [r["p95_mm"] if r["p95_mm"] is not None else math.inf for r in rows]
    if not v:
        return None
    m = statistics.median(v)
    return None if math.isinf(m) else float(m)


def _median(v) -> float | None:
    v = [x for x in v if x is not None]
    return float(statistics.median(v)) if v else None


def group(rows: list[dict[str, Any]], mode: str, kind: str, error_type: str, level: float) -> list[dict[str, Any]]:
    """The rows of one rung; level 0 of any error type is the shared exact case."""
    def match(r):
        if r["mode"] != mode or r["controller"] != kind:
            return False
        if float(level) == 0.0:
            return r["error_type"] == "exact"
        return r["error_type"] == error_type and r["level"] == float(level)
    return [r for r in rows if match(r)]


def summarize_rows(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One rung's aggregate over its scenes."""
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    n = len(rows)
    done = sum(r["completed"] for r in rows)
    return {"n": n, "contact": sum(r["p95_mm"] is not None for r in rows), "completed": done,
            "completion_rate": done / n if n else None, "false_completions": sum(r["false_completion"] for r in rows),
            "true_completions": sum(r["completed"] and not r["false_completion"] for r in rows),
            "p95_mm_median": _median_p95(rows), "max_mm_median": _median([r["max_mm"] for r in rows]),
            "speed_mm_s_median": _median([r["speed_mm_s"] for r in rows]),
            "coverage_median": _median([r["coverage"] for r in rows]),
            "completion_s_median": _median([r.get("completion_s") for r in rows]),
            "step_ms_median": _median([r.get("step_ms") for r in rows]),
            "statuses": dict(sorted(statuses.items()))}


def summarize(rows: list[dict[str, Any]], ladder: dict[str, list[float]], controllers, mode: str = "plant"):
    """``[{controller, error_type, level, **summarize_rows}]`` per controller × error type × level."""
    out = []
    for kind in controllers:
        for et, levels in ladder.items():
            for lv in levels:
                g = group(rows, mode, kind, et, lv)
                if g:
                    out.append({"controller": kind, "error_type": et, "level": float(lv), **summarize_rows(g)})
    return out


# ---------------------------------------------------------------------------------------
MARK = {"chang_paper": ("v", "tab:gray"), "chang": ("o", "tab:blue"), "chang_arm": ("*", "tab:cyan"),
        "chang_adaptive": ("s", "tab:green"),
        "pbvs": ("^", "tab:red"), "pbvs_exact": ("P", "tab:orange"), "ibvs_stereo": ("D", "tab:purple")}


def figure_error_vs_calibration(rows, ladder, controllers, path: Path) -> None:
    """p95 (log) against each error type's level: per controller the median over scenes (line)
    and every case (small markers: filled = completed truly, hollow = not completed, × = a false
    completion; cases without contact drawn on the top edge)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncol = min(len(ladder), 5)
    nrow = -(-len(ladder) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 4.6 * nrow), sharey=True, squeeze=False)
    for ax in axes.flat[len(ladder):]:
        ax.set_visible(False)
    axes = list(axes.flat)
    p95s = [r["p95_mm"] for r in rows if r["mode"] == "plant" and r["p95_mm"] is not None]
    lo = 1e-3  # [mm]: smaller p95s (the exact line) are drawn on the bottom edge
    top = max(max(p95s) * 2, 10.0) if p95s else 100.0

    def y_of(p95):
        return top if p95 is None else max(p95, lo)
    for ax, (et, levels) in zip(axes, ladder.items()):
        span = (max(levels) - min(levels)) or 1.0
        for j, kind in enumerate(controllers):
            m, col = MARK.get(kind, ("o", None))
            off = (j - (len(controllers) - 1) / 2) * 0.012 * span
            xs, ys = [], []
            for lv in levels:
                g = group(rows, "plant", kind, et, lv)
                med = _median_p95(g) if g else None
                xs.append(lv + off)
                ys.append(y_of(med))
                for r in g:
                    y = y_of(r["p95_mm"])
                    if r["false_completion"]:
                        ax.plot(lv + off, y, "x", color=col, ms=6, mew=1.5)
                    elif r["completed"]:
                        ax.plot(lv + off, y, m, color=col, ms=4, alpha=0.5)
                    else:
                        ax.plot(lv + off, y, m, mfc="none", color=col, ms=4, alpha=0.5)
            ax.plot(xs, ys, "-", marker=m, color=col, lw=1.8, ms=7, label=kind)
        ax.set_yscale("log")
        ax.set_ylim(lo, top * 1.6)
        ax.axhline(1.0, color="0.6", lw=0.8, ls="--")
        ax.axhline(top, color="0.8", lw=0.6)
        ax.text(min(levels), top * 1.15, "no contact", fontsize=7, color="0.4")
        ax.set_xlabel(f"{et} error [{UNITS[et]}]")
        ax.set_title(DESCRIPTION[et].replace(" by the level", "").replace(" off by the level", ""), fontsize=8)
        ax.grid(True, which="both", alpha=0.25)
    axes[0].set_ylabel("following error p95 [mm]; line: median over scenes")
    axes[0].legend(fontsize=8, loc="center left")
    fig.suptitle("Kinematic plant: filled = completed, hollow = not completed, × = false completion, "
                 "top edge = no contact; dashed = 1 mm", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_paths(scene_name: str, error_type: str, level: float, controllers, path: Path,
                 duration_factor: float = PLANT_DURATION_FACTOR) -> list[dict[str, Any]]:
    """One case, the controllers side by side: both image paths and the 3-D path against the
    true contour (plant runs). Returns the runs' rows."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(4.0 * len(controllers), 10.5))
    rows = []
    for j, kind in enumerate(controllers):
        row, scene, run = run_plant_case(scene_name, kind, error_type, level, duration_factor, return_run=True)
        rows.append(row)
        head = f"{kind}: {row['status']}" + (f", p95 {row['p95_mm']:.2f} mm" if row["p95_mm"] is not None else ", no contact")
        if run is None:
            fig.add_subplot(3, len(controllers), j + 1).set_title(head + f"\n{row['error']}", fontsize=8)
            continue
        W, H = scene.resolution
        for i in range(2):
            ax = fig.add_subplot(3, len(controllers), i * len(controllers) + j + 1)
            c = run.contours[i].vertices
            y = run.y[:, 2 * i: 2 * i + 2]
            ax.plot(c[:, 0], c[:, 1], ":", color="k", lw=1.5, label="contour")
            ok = np.all(np.isfinite(y), axis=1)
            ax.plot(y[ok, 0], y[ok, 1], "-", color=MARK.get(kind, ("o", "tab:red"))[1], lw=1.0, label="tip")
            if ok.any():
                k0 = int(np.argmax(ok))
                ax.plot(y[k0, 0], y[k0, 1], "*", color="k", ms=10, label="start")
            box = np.vstack([c, y[ok][:1]])  # the contour and the start, 40 px around, within the frame
            (u0, v0), (u1, v1) = box.min(axis=0) - 40, box.max(axis=0) + 40
            ax.set_xlim(max(u0, -0.5), min(u1, W - 0.5))
            ax.set_ylim(min(v1, H - 0.5), max(v0, -0.5))
            ax.set_aspect("equal")
            ax.set_title((head + "\n" if i == 0 else "") + f"image: {scene.rig.cameras[i].name}", fontsize=9)
            ax.tick_params(labelsize=7)
            if i == 0 and j == 0:
                ax.legend(fontsize=7, loc="best")
        ax3 = fig.add_subplot(3, len(controllers), 2 * len(controllers) + j + 1, projection="3d")
        C = np.asarray(scene.contour.dense(1e-3)) * 1e3
        R = run.r * 1e3
        ax3.plot(C[:, 0], C[:, 1], C[:, 2], ":", color="k", lw=1.5)
        ax3.plot(R[:, 0], R[:, 1], R[:, 2], "-", color=MARK.get(kind, ("o", "tab:red"))[1], lw=1.0)
        ax3.plot(R[:1, 0], R[:1, 1], R[:1, 2], "*", color="k", ms=10)
        ax3.set_title("3-D [mm]: true contour (dotted), tip", fontsize=9)
        ax3.tick_params(labelsize=6)
    fig.suptitle(f"{scene_name} on the kinematic plant, {error_type} error {level:g} {UNITS.get(error_type, '')}: "
                 f"{DESCRIPTION.get(error_type, 'exact model')}", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return rows


# ---------------------------------------------------------------------------------------
def _path_controllers(controllers, error_type: str) -> list[str]:
    """The labels that have the paths figure's case (an exact-model label only the exact and noise cases)."""
    return [k for k in controllers if not _exact(k) or error_type in ("exact", *EXACT_MODEL_TYPES)]


def rendered_summary(rows: list[dict[str, Any]], controllers) -> list[dict[str, Any]]:
    """Per controller, rendered scene and case of :data:`RENDERED`: :func:`summarize_rows`."""
    out = [{"controller": k, "scene": s, "case": f"{et} {lv:g}", **summarize_rows(
        [r for r in rows if r["mode"] == "rendered" and r["controller"] == k and r["scene"] == s
         and r["error_type"] == et and r["level"] == float(lv)])}
        for k in controllers for s in RENDERED["scenes"] for et, lv in RENDERED["cases"]]
    return [g for g in out if g["n"]]  # an exact-model label has the exact and noise cases only


def merge(run_path: Path, into: Path, figures: Path | None, paths_case=None) -> int:
    """Put a run's controllers into the recorded comparison: their rows replace the recorded
    ones (the same scenes, rungs and rendered cases: refused otherwise), the summaries and
    figures are redone, and ``merged`` keeps each merged controller's provenance (the recorded
    JSON keeps its own, and its wall times)."""
    base, run = json.loads(into.read_text()), json.loads(run_path.read_text())
    key = lambda r: (r["mode"], r["scene"], r["error_type"], r["level"])  # noqa: E731
    names = list(run["controllers"])
    for name in names:
        want = {key(r) for r in base["rows"] if r["controller"] == name}
        got = {key(r) for r in run["rows"] if r["controller"] == name}
        if want and got != want:
            raise SystemExit(f"{run_path}: controller {name!r} ran {len(got)} cases, not the {len(want)} of {into}; "
                             "run it with the recorded JSON's scenes and its rendered subset")
    controllers = list(base["controllers"]) + [k for k in names if k not in base["controllers"]]
    rows = [r for r in base["rows"] if r["controller"] not in names] + run["rows"]
    ladder = {et: v["levels"] for et, v in base["ladder"].items()}
    base.update(controllers=controllers, rows=rows, summary=summarize(rows, ladder, controllers, "plant"),
                rendered_summary=rendered_summary(rows, controllers))
    # the recorded run's provenance and wall times stay; each merged controller's are its run's
    n = {m: sum(r["mode"] == m for r in run["rows"]) for m in ("plant", "rendered")}
    base.setdefault("merged", {}).update({name: {**run["provenance"], "wall_s": run["wall_s"], "cases": n}
                                          for name in names})
    into.write_text(json.dumps(base, indent=1) + "\n")
    if figures is not None:  # None: the JSON only
        figure_error_vs_calibration(rows, ladder, controllers, figures / "comparison_error_vs_calibration.png")
        sc, et, lv = paths_case
        figure_paths(sc, et, float(lv), _path_controllers(controllers, et), figures / "comparison_paths.png")
    print(f"merged {', '.join(names)} from {run_path} into {into}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    ap.add_argument("--no-rendered", action="store_true", help="skip the closed-loop subset")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "results" / "comparison.json")
    ap.add_argument("--figures", type=Path, default=ROOT / "docs" / "figures")
    ap.add_argument("--paths-case", nargs=3, default=["circle", "rotation", "20"], metavar=("SCENE", "TYPE", "LEVEL"))
    ap.add_argument("--replot", action="store_true", help="only redraw the figures from the JSON at -o")
    ap.add_argument("--merge", type=Path, default=None, metavar="RUN",
                    help="put RUN's controllers (a run with --controllers ... -o RUN) into the JSON at -o, "
                         "each merged controller's own provenance kept under 'merged'")
    args = ap.parse_args(argv)
    if args.merge is not None:
        return merge(args.merge, args.output, args.figures, args.paths_case)
    from stereo_servo.provenance import provenance

    # the tree as it is when the run starts (a recorded result's provenance)
    prov = provenance("python scripts/compare_controllers.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))
    if args.replot:
        d = json.loads(args.output.read_text())
        figure_error_vs_calibration(d["rows"], {et: v["levels"] for et, v in d["ladder"].items()}, d["controllers"],
                                    args.figures / "comparison_error_vs_calibration.png")
        sc, et, lv = args.paths_case
        figure_paths(sc, et, float(lv), _path_controllers(d["controllers"], et), args.figures / "comparison_paths.png")
        return 0

    from stereo_servo.bench import machine_info

    t_start = time.perf_counter()
    machine = machine_info()
    rows = run_all(plant_jobs(args.scenes, args.controllers, LADDER), args.workers)
    t_plant = time.perf_counter() - t_start
    print(f"plant: {len(rows)} cases in {t_plant:.0f} s", flush=True)
    if not args.no_rendered:
        t0 = time.perf_counter()
        rrows = run_all(rendered_jobs(RENDERED, args.controllers), args.workers)
        t_rendered = time.perf_counter() - t0
        rows += rrows
        print(f"rendered: {len(rrows)} episodes in {t_rendered:.0f} s", flush=True)
    else:
        t_rendered = None
    machine["load_average_end"] = machine_info()["load_average"]
    summary = summarize(rows, LADDER, args.controllers, "plant")
    rsummary = rendered_summary(rows, args.controllers) if not args.no_rendered else []
    figure_error_vs_calibration(rows, LADDER, args.controllers, args.figures / "comparison_error_vs_calibration.png")
    sc, et, lv = args.paths_case
    figure_paths(sc, et, float(lv), _path_controllers(args.controllers, et), args.figures / "comparison_paths.png")
    cmd = " ".join(["python scripts/compare_controllers.py", *(sys.argv[1:] if argv is None else argv)])
    out = {"provenance": prov, "command": cmd, "machine": machine,
           "ladder": {et: {"levels": lv, "unit": UNITS[et], "description": DESCRIPTION[et]} for et, lv in LADDER.items()},
           "scenes": list(args.scenes), "controllers": list(args.controllers),
           "plant_duration_factor": PLANT_DURATION_FACTOR, "rendered": {**RENDERED, "duration_factor": RENDERED_DURATION_FACTOR},
           "wall_s": {"plant": t_plant, "rendered": t_rendered, "total": time.perf_counter() - t_start},
           "rows": rows, "summary": summary, "rendered_summary": rsummary}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(out, indent=1) + "\n")
    for s in summary:
        print(f"{s['controller']:<15}{s['error_type']:<10}{s['level']:>6g}  p95 median {s['p95_mm_median']}  "
              f"completed {s['completed']}/{s['n']}  false {s['false_completions']}")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
