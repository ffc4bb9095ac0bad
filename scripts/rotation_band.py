"""The rotation band (issue 28): Chang's law under camera rotations of 0-30° in both senses.

Each draw turns each model camera about its own image-down axis j by an angle drawn uniformly in
±``--max-deg`` (30°), independently per camera: both cameras verged in or out (the paper's
construction: true cameras verged, G_q parallel), or turned the same way. On the plant the
pixel noise σ is drawn in [0, 0.3] px too, as in the Monte Carlo. The same draws go to every
controller label (a paired comparison): ``chang`` (the default), ``chang_adaptive`` (the learnt
Jacobian) and ``chang_arm`` (``chang`` with the ``arm_jacobian`` layer: J_q at the arm's own tip).
The goal is the issue's: p95 ≤ 0.5 mm at ≥ 15 mm/s, completing ≥ 95% of the draws.

    python scripts/rotation_band.py                            # docs/results/rotation_band.json + figure
    python scripts/rotation_band.py --samples 2 --rendered 1 -o /tmp/band.json --figure /tmp/band.png
    python scripts/rotation_band.py --plot docs/results/rotation_band.json   # the figure alone

Per part (plant, rendered) and label: the completion and false-completion rates with 95%
Wilson intervals, the share in the goal (completed, p95 ≤ 0.5 mm, speed ≥ 15 mm/s), the median
and 90th percentile of p95, the median speed, and the same by the larger of the two angles
(0-10°, 10-20°, 20-30°). :func:`by_verge` bins the rows by the draw's verge, (right − left) / 2,
and :func:`by_noise` the plant's by its pixel noise (docs/results/rotation_band.md's tables);
:func:`figure` marks every draw in the plane of the two angles by its outcome.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[1]

from stereo_servo.monte_carlo import SCENES, wilson  # noqa: E402

_spec = importlib.util.spec_from_file_location("compare_controllers", ROOT / "scripts" / "compare_controllers.py")
cc = importlib.util.module_from_spec(_spec)
sys.modules["compare_controllers"] = cc  # its functions pickle by name to the worker processes
_spec.loader.exec_module(cc)

LABELS = ("chang", "chang_adaptive", "chang_arm")
RENDERED_LABELS = ("chang", "chang_arm")
#: The goal per episode: completed, within this p95 [mm], at least this speed [mm/s].
GOAL_P95_MM = 0.5
GOAL_SPEED_MM_S = 15.0
BINS_DEG = ((0.0, 10.0), (10.0, 20.0), (20.0, 30.0))
#: Bins of the verge [deg]: the true cameras' inward verge relative to G_q, (right − left) / 2
#: (the comparison's ``rotation`` rung: G_q's left camera turned by −v, its right by +v).
VERGE_BINS_DEG = ((-30.0, -15.0), (-15.0, -5.0), (-5.0, 5.0), (5.0, 15.0), (15.0, 30.0))


def draws(samples: int, max_deg: float, seed: int, noise: bool) -> list[dict[str, float]]:
    """``samples`` draws: each camera's pan [deg] in ±max_deg, and (plant) the pixel noise σ [px]."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(samples):
        d = {"left_deg": float(rng.uniform(-max_deg, max_deg)), "right_deg": float(rng.uniform(-max_deg, max_deg))}
        d["noise_px"] = float(rng.uniform(0.0, 0.3)) if noise else 0.0
        out.append(d)
    return out


def overrides(d: dict[str, float], plant: bool) -> tuple[str, ...]:
    ov = [f"model_error.left.rotation_deg={d['left_deg']:.6f}", f"model_error.right.rotation_deg={d['right_deg']:.6f}",
          "model_error.left.rotation_axis=[0, 1, 0]", "model_error.right.rotation_axis=[0, 1, 0]",
          # the draw replaces a scene's own model errors (ellipse_tilted's), as the Monte Carlo's do
          *(f"model_error.{c}.{k}" for c in ("left", "right")
            for k in ("focal_pct=0", "principal_px=[0, 0]", "position_mm=[0, 0, 0]"))]
    if plant:
        ov.append(f"episode.plant_noise_px={d['noise_px']:.6f}")
    return tuple(ov)


def in_goal(r: dict[str, Any]) -> bool:
    return (r["status"] == "completed" and r["p95_mm"] is not None and r["p95_mm"] <= GOAL_P95_MM
            and r["speed_mm_s"] is not None and r["speed_mm_s"] >= GOAL_SPEED_MM_S)


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    done = sum(r["status"] == "completed" for r in rows)
    false = sum(bool(r["false_completion"]) for r in rows)
    goal = sum(in_goal(r) for r in rows)
    p95 = np.array([r["p95_mm"] if r["p95_mm"] is not None else np.inf for r in rows])
    speed = [r["speed_mm_s"] for r in rows if r["status"] == "completed" and r["speed_mm_s"] is not None]
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1

    def q(v, p):
        x = float(np.percentile(v, p)) if len(v) else None
        return None if x is None or not np.isfinite(x) else x
    return {"n": n, "completed": done, "completion_ci95": list(wilson(done, n)),
            "false_completions": false, "false_completion_ci95": list(wilson(false, n)),
            "in_goal": goal, "in_goal_ci95": list(wilson(goal, n)),
            "p95_mm_median": q(p95, 50), "p95_mm_p90": q(p95, 90),
            "speed_mm_s_median": float(np.median(speed)) if speed else None,
            "statuses": dict(sorted(statuses.items()))}


def binned(rows: list[dict[str, Any]], bins, value, sep: str = "-") -> dict[str, Any]:
    """:func:`summarize` per bin (lo, hi) of ``value(row)``, lo ≤ v < hi, the last bin closed;
    keyed "lo{sep}hi"."""
    out = {}
    for lo, hi in bins:
        g = [r for r in rows if lo <= value(r) < hi or (hi == bins[-1][1] and value(r) == hi)]
        out[f"{lo:g}{sep}{hi:g}"] = summarize(g)
    return out


def by_angle(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """:func:`binned` by the larger of the two angles (``BINS_DEG``)."""
    return binned(rows, BINS_DEG, lambda r: r["max_abs_deg"])


def verge_deg(d: dict[str, float]) -> float:
    """A draw's verge [deg]: how much more the true cameras verge inwards than G_q assumes,
    (right − left) / 2 (negative: outwards). The rest of the draw, (left + right) / 2, turns
    both cameras the same way."""
    return 0.5 * (float(d["right_deg"]) - float(d["left_deg"]))


def by_verge(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """:func:`binned` by :func:`verge_deg` (``VERGE_BINS_DEG``)."""
    return binned(rows, VERGE_BINS_DEG, verge_deg, sep=" to ")


#: Bins of the plant's pixel noise σ [px] (drawn in [0, 0.3]).
NOISE_BINS_PX = ((0.0, 0.1), (0.1, 0.2), (0.2, 0.3))


def by_noise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """:func:`binned` by the draw's pixel noise σ (``NOISE_BINS_PX``)."""
    return binned(rows, NOISE_BINS_PX, lambda r: r["noise_px"])


OUTCOME_STYLE = {  # outcome: (marker, colour, label)
    "goal": ("o", "tab:green", "in the goal"),
    "completed": ("s", "tab:orange", "completed, outside the goal"),
    "honest": ("x", "0.45", "not completed (ambiguous, timeout, stuck)"),
    "false": ("X", "tab:red", "false completion"),
}


def outcome(r: dict[str, Any]) -> str:
    """One of ``OUTCOME_STYLE``'s keys for an episode's row."""
    if r["false_completion"]:
        return "false"
    if in_goal(r):
        return "goal"
    return "completed" if r["status"] == "completed" else "honest"


def figure(doc: dict[str, Any], path: Path) -> Path:
    """Every draw in the plane of the two cameras' angles, one panel per part and controller
    label, marked by its outcome; the diagonals are the pure verge (right = −left) and the pure
    turn of both cameras the same way (right = left)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    parts = list(doc["rows"])
    labels = list(dict.fromkeys(r["controller"] for rows in doc["rows"].values() for r in rows))
    scenes = list(dict.fromkeys(r["scene"] for rows in doc["rows"].values() for r in rows))
    m = float(doc["max_deg"])
    # Every scene has the same draws: each draw is a ring of one marker per scene around its
    # point, clockwise from the top in the order of ``scenes``.
    ring = 0.045 * m
    off = {s: (ring * np.sin(2 * np.pi * k / len(scenes)), ring * np.cos(2 * np.pi * k / len(scenes)))
           for k, s in enumerate(scenes)}
    fig, axes = plt.subplots(len(parts), len(labels), figsize=(4.4 * len(labels), 4.4 * len(parts)),
                             squeeze=False)
    for i, part in enumerate(parts):
        for j, k in enumerate(labels):
            ax = axes[i][j]
            rows = [r for r in doc["rows"][part] if r["controller"] == k]
            ax.plot([-m, m], [m, -m], color="0.8", lw=0.8, zorder=0)
            ax.plot([-m, m], [-m, m], color="0.8", lw=0.8, ls="--", zorder=0)
            for key, (mk, col, lab) in OUTCOME_STYLE.items():
                pts = [(r["left_deg"] + off[r["scene"]][0], r["right_deg"] + off[r["scene"]][1])
                       for r in rows if outcome(r) == key]
                if pts:
                    x, y = zip(*pts)
                    ax.scatter(x, y, marker=mk, c=col, s=30 if key == "false" else 9, label=lab, lw=0.8,
                               zorder=3 if key == "false" else 2)
            if not rows:
                ax.set_visible(False)
                continue
            n_goal = sum(in_goal(r) for r in rows)
            ax.set_title(f"{part}: {k}  ({n_goal}/{len(rows)} in the goal)", fontsize=9)
            ax.set_xlim(-m * 1.05, m * 1.05)
            ax.set_ylim(-m * 1.05, m * 1.05)
            ax.set_aspect("equal")
            ax.text(-0.95 * m, 0.88 * m, "verged in", fontsize=7, color="0.4")
            ax.text(0.45 * m, -0.95 * m, "verged out", fontsize=7, color="0.4")
            below = [r for p in parts[i + 1:] for r in doc["rows"][p] if r["controller"] == k]
            if not below:  # the lowest panel of its column
                ax.set_xlabel("G_q's left camera turned [deg]")
            if j == 0:
                ax.set_ylabel("G_q's right camera turned [deg]")
    handles = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(handles.values(), handles.keys(), loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle(f"The rotation band: p95 ≤ {doc['goal']['p95_mm']:g} mm at ≥ {doc['goal']['speed_mm_s']:g} mm/s "
                 f"({str(doc['provenance']['commit'])[:7]}); each draw a ring of its scenes, clockwise from the "
                 f"top: {', '.join(scenes)}", fontsize=9)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def jobs(samples: int, labels, max_deg: float, seed: int, plant: bool) -> list[tuple]:
    ds = draws(samples, max_deg, seed, noise=plant)
    fn = cc.run_plant_case if plant else cc.run_rendered_case
    return [((fn, (s, k, "exact", 0.0), {"extra": overrides(d, plant)}), s, k, i, d)
            for s in SCENES for i, d in enumerate(ds) for k in labels]


def run_part(samples: int, labels, max_deg: float, seed: int, plant: bool, workers: int) -> list[dict[str, Any]]:
    js = jobs(samples, labels, max_deg, seed, plant)
    rows = cc.run_all([j[0] for j in js], workers)
    out = []
    for row, (_, s, k, i, d) in zip(rows, js):
        out.append({**{key: row[key] for key in ("scene", "controller", "status", "false_completion", "p95_mm",
                                                 "max_mm", "speed_mm_s", "coverage", "completion_s", "step_ms",
                                                 "wall_s", "error")},
                    "draw": i, **d, "max_abs_deg": max(abs(d["left_deg"]), abs(d["right_deg"]))})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=40, help="draws per scene on the plant (default 40: 200 per label)")
    ap.add_argument("--rendered", type=int, default=8, help="draws per scene rendered (default 8: 40 per label)")
    ap.add_argument("--max-deg", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=min(os.cpu_count() or 1, 2))
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "results" / "rotation_band.json")
    ap.add_argument("--figure", type=Path, default=ROOT / "docs" / "figures" / "rotation_band.png",
                    help="the draws' outcomes in the plane of the two angles (default docs/figures/rotation_band.png)")
    ap.add_argument("--plot", type=Path, metavar="JSON",
                    help="only draw --figure from a recorded JSON (runs no episode)")
    args = ap.parse_args(argv)
    if args.plot is not None:
        print(f"wrote {figure(json.loads(args.plot.read_text()), args.figure)}")
        return 0
    from stereo_servo.provenance import provenance
    from stereo_servo.records import write_json

    prov = provenance("python scripts/rotation_band.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))
    doc: dict[str, Any] = {"provenance": prov, "scenes": list(SCENES), "max_deg": args.max_deg, "seed": args.seed,
                           "goal": {"p95_mm": GOAL_P95_MM, "speed_mm_s": GOAL_SPEED_MM_S},
                           "rows": {}, "summary": {}, "by_angle": {}, "wall_s": {}}
    parts = [("plant", args.samples, LABELS, True)]
    if args.rendered:
        parts.append(("rendered", args.rendered, RENDERED_LABELS, False))
    for part, n, labels, plant in parts:
        t0 = time.time()
        rows = run_part(n, labels, args.max_deg, args.seed, plant, args.workers)
        doc["rows"][part] = rows
        doc["summary"][part] = {k: summarize([r for r in rows if r["controller"] == k]) for k in labels}
        doc["by_angle"][part] = {k: by_angle([r for r in rows if r["controller"] == k]) for k in labels}
        doc["wall_s"][part] = time.time() - t0
        for k, s in doc["summary"][part].items():
            print(f"{part} {k}: n={s['n']} completed {s['completed']}, in goal {s['in_goal']}, false "
                  f"{s['false_completions']}, p95 median {s['p95_mm_median']}, speed {s['speed_mm_s_median']}", flush=True)
    write_json(args.output, doc)
    print(f"wrote {args.output} and {figure(doc, args.figure)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
