"""The comparison (issue 12): the four controller kinds under a ladder of calibration errors.

Every controller kind (``chang``, ``chang_adaptive``, ``pbvs``, ``ibvs_stereo``) runs the same
shipped scenes' geometry (true rig, contour, start) while the model rig G_q is off by one error
type at a time, at increasing levels (:data:`LADDER`, all as ``model_error.<camera>.*`` scene
keys; the level-0 case is the exact model, run once and shared by every error type):

- ``rotation`` [deg]: both true cameras verged inwards relative to G_q, the way
  scenes/circle_rotated.toml expresses the paper's 20° case (``model_error.left.rotation_deg =
  -θ``, ``model_error.right.rotation_deg = +θ``, about each camera's image-down axis j);
- ``focal`` [%]: both cameras' focal length off by the same percentage;
- ``position`` [mm]: the right camera's optical centre off by d along world +z (up: across the
  baseline and the viewing axis, so G_q's epipolar lines tilt against the true ones);
- ``principal`` [px]: the right camera's principal point off by (p, p) px (a vertical share
  shifts its epipolar lines against the left image's rows).

On the kinematic plant ṙ = u (:func:`stereo_servo.plant.simulate`, ideal measurements, the
scene's controller settings per kind) for every case, for ``duration_factor`` (2) times the
scene's episode duration (``pbvs`` follows at a fixed 15 mm/s; it needs about 30 s per lap of
the 440 mm circle after contact). A representative closed-loop subset (rendered images, OpenCV
segmentation, the dynamic UR5: :func:`stereo_servo.episode.run_episode`) with 1.5× the scene's
duration: :data:`RENDERED`. The figures per case are :func:`stereo_servo.metrics.following_stats`
(p95 / max following error after contact, speed along the contour, coverage) and
:func:`stereo_servo.metrics.false_completion`; a case without contact has ``None`` for the
error and speed figures.

    python scripts/compare_controllers.py                 # docs/results/comparison.json + figures
    python scripts/compare_controllers.py --no-rendered   # the plant ladder only
    python scripts/compare_controllers.py --scenes line --controllers chang pbvs -o /tmp/c.json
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

CONTROLLERS = ("chang", "chang_adaptive", "pbvs", "ibvs_stereo")
SCENES = ("line", "circle", "helix", "circle_tilted", "knot", "ellipse_tilted")
#: error type → levels (0 = the exact model).
LADDER: dict[str, list[float]] = {
    "rotation": [0, 5, 10, 20, 30, 40],
    "focal": [-20, -10, 0, 10, 20],
    "position": [0, 10, 25, 50],
    "principal": [0, 5, 10, 20],
}
UNITS = {"rotation": "deg", "focal": "%", "position": "mm", "principal": "px"}
DESCRIPTION = {
    "rotation": "both true cameras verged inwards by the level relative to G_q (about each camera's j axis)",
    "focal": "both cameras' focal length off by the level [%]",
    "position": "right camera's optical centre off by the level along world +z [mm]",
    "principal": "right camera's principal point off by (level, level) [px]",
}
#: The closed-loop subset: scenes × (error type, level) cases, all controllers.
RENDERED: dict[str, Any] = {"scenes": ["circle", "line"],
                            "cases": [["exact", 0], ["rotation", 10], ["rotation", 20], ["focal", -10], ["focal", 10]]}
PLANT_DURATION_FACTOR = 2.0
RENDERED_DURATION_FACTOR = 1.5
ROW_KEYS = ("mode", "scene", "controller", "error_type", "level", "overrides", "status", "completed",
            "false_completion", "contact_s", "p95_mm", "max_mm", "speed_mm_s", "coverage", "duration_s",
            "wall_s", "error")


def overrides_for(error_type: str, level: float) -> list[str]:
    """The scene-key overrides of one rung (``exact`` or level 0: none)."""
    if error_type == "exact" or level == 0:
        return []
    if error_type == "rotation":
        return [f"model_error.left.rotation_deg={-float(level)}", f"model_error.right.rotation_deg={float(level)}"]
    if error_type == "focal":
        return [f"model_error.left.focal_pct={float(level)}", f"model_error.right.focal_pct={float(level)}"]
    if error_type == "position":
        return [f"model_error.right.position_mm=[0.0, 0.0, {float(level)}]"]
    if error_type == "principal":
        return [f"model_error.right.principal_px=[{float(level)}, {float(level)}]"]
    raise ValueError(f"unknown error type {error_type!r}: allowed {', '.join(LADDER)}")


def cases(ladder: dict[str, list[float]]) -> list[tuple[str, float]]:
    """(error type, level) rungs with one shared ``("exact", 0)``."""
    out = [("exact", 0.0)]
    for et, levels in ladder.items():
        out += [(et, float(v)) for v in levels if v != 0]
    return out


@lru_cache(maxsize=None)
def _arm(robot: str):
    from stereo_servo.robot import load_pinocchio_arm

    return load_pinocchio_arm(robot=robot)


def _finite(v) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else float(v)


def _row(mode, scene, kind, et, level, ov, status, st, duration_s, wall_s, error=None) -> dict[str, Any]:
    from stereo_servo.metrics import false_completion

    p95 = _finite(st.get("p95_mm"))
    cov = _finite(st.get("coverage"))
    return {"mode": mode, "scene": scene, "controller": kind, "error_type": et, "level": float(level), "overrides": ov,
            "status": status, "completed": status == "completed",
            "false_completion": false_completion(status, p95, cov),
            "contact_s": _finite(st.get("contact_s")), "p95_mm": p95, "max_mm": _finite(st.get("max_mm")),
            "speed_mm_s": _finite(st.get("speed_mm_s")), "coverage": cov, "duration_s": duration_s,
            "wall_s": wall_s, "error": error}


def run_plant_case(scene_name: str, kind: str, error_type: str, level: float,
                   duration_factor: float = PLANT_DURATION_FACTOR, duration_s: float | None = None,
                   return_run: bool = False):
    """One case on the kinematic plant: a row (and the scene and PlantRun with ``return_run``)."""
    from stereo_servo.controllers.chang.config import ControllerConfig
    from stereo_servo.controllers import COMMON_KEYS, get_controller_kind
    from stereo_servo.metrics import following_stats
    from stereo_servo.plant import simulate
    from stereo_servo.scene import load_scene

    t0 = time.perf_counter()
    ov = overrides_for(error_type, level)
    scene = run = None
    try:
        scene = load_scene(scene_name, [f"controller.kind={kind}", *ov], check_reach=False)
        c = scene.settings["controller"]
        own = get_controller_kind(kind).scene_keys
        settings = {k: v for k, v in c.items() if k != "kind" and (k in COMMON_KEYS or k in own)}
        r0 = _arm(scene.robot).tip_position(scene.initial_q)
        T = duration_s if duration_s is not None else scene.settings["episode"]["duration_s"] * duration_factor
        run = simulate(scene.rig, scene.model_rig, scene.contour, r0, controller=kind, settings=settings,
                       config=ControllerConfig(epsilon_px=scene.epsilon_px), duration_s=T)
        st = following_stats(scene.contour, run.t, run.r, run.distance, run.s_contour)  # the one definition
        status = run.final_status.value if run.final_status.ends_episode else "timeout"
        row = _row("plant", scene_name, kind, error_type, level, ov, status, st, float(run.t[-1]),
                   time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - a failing case is a row, never the end of the ladder
        row = _row("plant", scene_name, kind, error_type, level, ov, "error", {}, None, time.perf_counter() - t0,
                   f"{type(exc).__name__}: {exc}")
    return (row, scene, run) if return_run else row


def run_rendered_case(scene_name: str, kind: str, error_type: str, level: float,
                      duration_factor: float = RENDERED_DURATION_FACTOR) -> dict[str, Any]:
    """One closed-loop (rendered) episode: a row with the episode's own metrics."""
    from stereo_servo.episode import run_episode
    from stereo_servo.scene import load_scene

    t0 = time.perf_counter()
    ov = overrides_for(error_type, level)
    try:
        T = load_scene(scene_name).settings["episode"]["duration_s"] * duration_factor
        res = run_episode(scene_name, overrides=[f"controller.kind={kind}", f"episode.duration_s={T}", *ov],
                          video=False, figure=False)
        m = res.metrics
        fe = m.get("following_error_mm") or {}
        st = {"contact_s": m.get("time_to_contact_s"), "p95_mm": fe.get("p95"), "max_mm": fe.get("max"),
              "speed_mm_s": m.get("mean_speed_mm_s"), "coverage": m.get("coverage")}
        return _row("rendered", scene_name, kind, error_type, level, ov, res.status, st, m.get("duration_s"),
                    time.perf_counter() - t0, m.get("error"))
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
    return [(run_plant_case, (s, k, et, lv), kw) for s in scenes for k in controllers for et, lv in cases(ladder)]


def rendered_jobs(rendered: dict[str, Any], controllers) -> list[tuple]:
    return [(run_rendered_case, (s, k, et, float(lv)), {}) for s in rendered["scenes"] for k in controllers
            for et, lv in rendered["cases"]]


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
MARK = {"chang": ("o", "tab:blue"), "chang_adaptive": ("s", "tab:green"), "pbvs": ("^", "tab:red"),
        "ibvs_stereo": ("D", "tab:purple")}


def figure_error_vs_calibration(rows, ladder, controllers, path: Path) -> None:
    """p95 (log) against each error type's level: per controller the median over scenes (line)
    and every case (small markers: filled = completed truly, hollow = not completed, × = a false
    completion; cases without contact drawn on the top edge)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(ladder), figsize=(4.2 * len(ladder), 5.0), sharey=True)
    axes = np.atleast_1d(axes)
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
    args = ap.parse_args(argv)
    from stereo_servo.provenance import provenance

    # the tree as it is when the run starts (a recorded result's provenance)
    prov = provenance("python scripts/compare_controllers.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))
    if args.replot:
        d = json.loads(args.output.read_text())
        figure_error_vs_calibration(d["rows"], {et: v["levels"] for et, v in d["ladder"].items()}, d["controllers"],
                                    args.figures / "comparison_error_vs_calibration.png")
        sc, et, lv = args.paths_case
        figure_paths(sc, et, float(lv), d["controllers"], args.figures / "comparison_paths.png")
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
    rsummary = [{"controller": k, "scene": s, "case": f"{et} {lv:g}", **summarize_rows(
        [r for r in rows if r["mode"] == "rendered" and r["controller"] == k and r["scene"] == s
         and r["error_type"] == et and r["level"] == float(lv)])}
        for k in args.controllers for s in RENDERED["scenes"] for et, lv in RENDERED["cases"]] if not args.no_rendered else []
    figure_error_vs_calibration(rows, LADDER, args.controllers, args.figures / "comparison_error_vs_calibration.png")
    sc, et, lv = args.paths_case
    figure_paths(sc, et, float(lv), args.controllers, args.figures / "comparison_paths.png")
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
