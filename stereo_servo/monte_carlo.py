"""The Monte Carlo comparison (issue 28): every controller kind under the same joint random
calibration errors, on the sweep engine; rates with 95% Wilson intervals and the ECDF of p95.

A draw perturbs every part of the model G_q at once, independently per camera, uniformly
within the magnitudes of :data:`DRAWS`: those of a rig measured by hand (a tape and a
protractor, the intrinsics from the lens's data sheet), not of a checkerboard calibration, which
is ten times better. The same draws (the sweep's ``[random]`` table, one seed) go to every
controller and every scene, so the rows are a paired comparison.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np

__all__ = ["DRAWS", "MAGNITUDES", "CONTROLLERS", "SCENES", "wilson", "spec", "summarize", "ecdf_figure"]

#: What one draw perturbs, and by how much (uniform in ±, per camera independently).
MAGNITUDES = {
    "rotation_deg": (3.0, "rotation of the camera about a random axis [deg]"),
    "focal_pct": (5.0, "focal length [%] (one camera's alone changes the epipolar geometry)"),
    "principal_px": (20.0, "principal point, each axis [px at 1280×960]"),
    "position_mm": (15.0, "optical centre, each axis [mm]: the baseline's length and the position across and along "
                          "the optical axis"),
    "plant_noise_px": (0.3, "pixel noise of the plant's ideal sensor, σ in [0, 0.3] px (the same for both images)"),
}

#: The sweep's ``[random]`` keys of :data:`MAGNITUDES` (a vector key: one [lo, hi] per component).
DRAWS: dict[str, Any] = {}
for _cam in ("left", "right"):
    _r = MAGNITUDES["rotation_deg"][0]
    DRAWS[f"model_error.{_cam}.rotation_deg"] = [-_r, _r]
    # in the camera's frame (i, j, k); the angle's sign covers the other hemisphere
    DRAWS[f"model_error.{_cam}.rotation_axis"] = [[-1.0, 1.0], [-1.0, 1.0], [0.0, 1.0]]
    DRAWS[f"model_error.{_cam}.focal_pct"] = [-MAGNITUDES["focal_pct"][0], MAGNITUDES["focal_pct"][0]]
    _p = MAGNITUDES["principal_px"][0]
    DRAWS[f"model_error.{_cam}.principal_px"] = [[-_p, _p], [-_p, _p]]
    _d = MAGNITUDES["position_mm"][0]
    DRAWS[f"model_error.{_cam}.position_mm"] = [[-_d, _d], [-_d, _d], [-_d, _d]]
DRAWS["episode.plant_noise_px"] = [0.0, MAGNITUDES["plant_noise_px"][0]]

CONTROLLERS = ("chang_paper", "chang", "chang_adaptive", "pbvs", "ibvs_stereo")
#: A line, closed curves (one along the epipolar planes), a helix and a self-crossing knot.
SCENES = ("line", "circle", "ellipse_tilted", "helix", "knot")
#: Long enough for ``pbvs`` (a fixed 15 mm/s) to finish the longest contour; a completed
#: episode stops at its completion.
DURATION_S = 80.0


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of a rate k/n (95% for the default z); (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def spec(samples: int, *, controllers: Iterable[str] = CONTROLLERS, scenes: Iterable[str] = SCENES,
         seed: int = 0, rendered: bool = False, exact_model: bool = False) -> dict[str, Any]:
    """The sweep spec: scenes × controllers × ``samples`` joint draws (without pixel noise on
    rendered images, whose noise is the rendering's and the vision's own). ``exact_model``: G_q
    is the true rig (every ``model_error`` key zero, a scene's own included), and only the pixel
    noise is drawn: the calibrated upper bound of a correspondence-based controller."""
    draws = {k: v for k, v in DRAWS.items() if not (rendered and k == "episode.plant_noise_px")}
    fixed: dict[str, Any] = {"episode.duration_s": DURATION_S}
    if exact_model:
        zero = {"rotation_deg": 0.0, "rotation_axis": [0.0, 1.0, 0.0], "focal_pct": 0.0,
                "principal_px": [0.0, 0.0], "position_mm": [0.0, 0.0, 0.0]}
        model_keys = [k for k in draws if k.startswith("model_error.")]
        fixed.update({k: zero[k.rsplit(".", 1)[1]] for k in model_keys})
        draws = {k: v for k, v in draws.items() if k not in model_keys}
    return {"scenes": list(scenes), "seeds": [0], "plant": not rendered,
            "grid": {"controller.kind": list(controllers)},
            "random": {"samples": int(samples), "seed": int(seed), **draws},
            "set": fixed}


def _p95(row: dict[str, Any]) -> float:
    v = row.get("p95_mm")
    return math.inf if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-controller figures of rows with ``status``, ``p95_mm`` (None: no contact, counted as
    worst), ``false_completion``: n, the median and 90th percentile of p95, the completion and
    false-completion rates with their 95% Wilson intervals."""
    n = len(rows)
    if n == 0:
        return {"n": 0}
    p95 = np.array([_p95(r) for r in rows])
    done = sum(r["status"] == "completed" for r in rows)
    false = sum(bool(r["false_completion"]) for r in rows)

    def pct(q: float) -> float | None:
        v = float(np.percentile(p95, q, method="inverted_cdf"))
        return None if math.isinf(v) else v

    return {"n": n, "p95_mm_median": pct(50), "p95_mm_p90": pct(90),
            "no_contact": int(np.sum(np.isinf(p95))),
            "completed": done, "completion_rate": done / n, "completion_ci95": list(wilson(done, n)),
            "false_completions": false, "false_completion_rate": false / n,
            "false_completion_ci95": list(wilson(false, n)),
            "within_0_5mm": int(np.sum(p95 <= 0.5)),
            "statuses": {s: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})}}


def ecdf_figure(rows_by_controller: dict[str, list[dict[str, Any]]], path, title: str) -> None:
    """The ECDF of p95 per controller (log x; a case without contact never reaches the curve's
    top, so a curve ending below 1 shows the share without contact)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for name, rows in rows_by_controller.items():
        v = np.sort([_p95(r) for r in rows])
        finite = v[np.isfinite(v)]
        if len(v) == 0:
            continue
        y = np.arange(1, len(finite) + 1) / len(v)
        ax.step(np.maximum(finite, 1e-3), y, where="post", label=f"{name} (n={len(v)})")
    ax.axvline(0.5, color="0.6", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_xlabel("p95 following error after contact [mm] (log)")
    ax.set_ylabel("share of episodes")
    ax.set_ylim(0, 1.0)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
