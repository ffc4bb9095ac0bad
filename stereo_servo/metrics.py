"""Episode metrics from the logged ground truth (the true 3-D tip and the analytic contour).

Contact is the first time the 3-D distance to the contour drops below ``CONTACT_M`` (1 mm).
After contact: the following error (rms, 95th percentile, max, in mm), the mean speed along
the contour (arc-length progress of the tip's nearest contour point per second) and the
coverage (fraction of the contour's arc length visited within 1 mm).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .contour import Contour

if TYPE_CHECKING:
    from .scene import Scene

__all__ = ["episode_metrics", "coverage", "arc_progress", "following_stats", "false_completion", "true_target_point",
           "target_error_mm", "scene_target_error_mm", "false_reached", "CONTACT_M",
           "FALSE_COMPLETION_P95_MM", "FALSE_COMPLETION_COVERAGE", "FALSE_REACHED_MM"]

CONTACT_M = 1e-3  # [m]
#: A ``completed`` status is false when the following p95 exceeds this [mm] ...
FALSE_COMPLETION_P95_MM = 1.0
#: ... or the coverage is below this fraction (ground truth; for tests and sweeps only).
FALSE_COMPLETION_COVERAGE = 0.95
#: A ``reached`` status is false when the tip ended its approach farther than this from the
#: target's true contour point [mm] (ground truth; for tests and sweeps only).
FALSE_REACHED_MM = 0.5
_BIN_M = 1e-3  # [m] arc-length bin of the coverage count


def arc_progress(contour: Contour, s: np.ndarray) -> np.ndarray:
    """Per-step arc-length increments |Δs| [m] of nearest-point positions, unwrapped for a
    closed contour (a step across the seam counts its short way round)."""
    ds = np.diff(s)
    if contour.closed:
        L = contour.length
        ds = (ds + L / 2) % L - L / 2
    return np.abs(ds)


def coverage(contour: Contour, s: np.ndarray, dist: np.ndarray, within_m: float = CONTACT_M,
             bin_m: float = _BIN_M) -> float:
    """Fraction of the arc length whose bins (``bin_m`` long at most, 1 mm by default) were
    visited within ``within_m``; between two consecutive samples that are both within, the bins
    in between count as visited (across the seam of a closed contour the shorter way).
    ``contour`` is anything with ``length`` and ``closed`` (a contour, a polyline); ``s`` are the
    samples' arc lengths on it [m], ``dist`` their distances to it [m]."""
    L = contour.length
    n_bins = max(int(np.ceil(L / bin_m)), 1)
    hit = np.zeros(n_bins, dtype=bool)
    ok = dist < within_m
    idx = np.flatnonzero(ok)

    def index(x):  # the bin of arc length x (a point on a boundary, to round-off, is in the upper bin)
        return np.floor(np.asarray(x) / L * n_bins + 1e-9).astype(int)

    def bins(lo: float, hi: float) -> np.ndarray:
        ks = np.arange(index(lo), index(hi) + 1)
        return ks % n_bins if contour.closed else np.minimum(ks, n_bins - 1)  # an open end is its last bin

    hit[np.minimum(index(s[idx]), n_bins - 1) % n_bins] = True
    for i in idx:
        if i + 1 < len(s) and ok[i + 1]:
            a, b = s[i], s[i + 1]
            if contour.closed and abs(b - a) > L / 2:  # across the seam
                a, b = (a, b + L) if b < a else (a + L, b)
            hit[bins(*sorted((a, b)))] = True
    return float(hit.mean())


def false_completion(status: str, p95_mm: float | None, coverage_: float | None) -> bool:
    """Ground truth: the controller said ``completed`` while the tip's 3-D following p95
    exceeded 1 mm or it covered less than 95 % of the contour (never contacting counts as
    false too). For tests and sweeps: the controller never sees it."""
    if status != "completed":
        return False
    if p95_mm is None or coverage_ is None:
        return True
    return bool(p95_mm > FALSE_COMPLETION_P95_MM or coverage_ < FALSE_COMPLETION_COVERAGE)


def false_reached(status: str, target_error_mm_: float | None) -> bool:
    """Ground truth: the controller said ``reached`` while the tip ended its approach more than
    :data:`FALSE_REACHED_MM` from the target's true contour point (no target error counts as
    false too). For tests and sweeps: the controller never sees it."""
    if status != "reached":
        return False
    return target_error_mm_ is None or bool(target_error_mm_ > FALSE_REACHED_MM)


def following_stats(contour: Contour, t: np.ndarray, r: np.ndarray, dist: np.ndarray,
                    s: np.ndarray | None = None) -> dict[str, Any]:
    """Contact time, following error (rms, p95, max [mm]) after contact, the speed along the
    contour after contact [mm/s] and the coverage: one definition for the episode, the plant
    and the benchmark scripts. ``s`` (arc lengths of the nearest contour points) is computed
    when not given."""
    if s is None:
        s, _ = contour.nearest(r)
    s = np.atleast_1d(np.asarray(s, float))
    contact = np.flatnonzero(dist < CONTACT_M)
    out: dict[str, Any] = {"contact_s": None, "rms_mm": None, "p95_mm": None, "max_mm": None, "speed_mm_s": None,
                           "coverage": coverage(contour, s, dist) if len(t) else 0.0}
    if len(contact) == 0:
        return out
    i0 = int(contact[0])
    after = dist[i0:] * 1e3
    T = float(t[-1] - t[i0])
    out.update(contact_s=float(t[i0]), rms_mm=float(np.sqrt(np.mean(after**2))),
               p95_mm=float(np.percentile(after, 95)), max_mm=float(after.max()),
               speed_mm_s=float(arc_progress(contour, s[i0:]).sum() / T * 1e3) if T > 0 else None)
    return out


def true_target_point(contour: Contour, camera, target_px) -> np.ndarray:
    """Ground truth of a set-point chosen in one image: the 3-D contour point whose image in
    the *true* ``camera`` is nearest ``target_px`` [m] (for tests and metrics only)."""
    dense = np.asarray(contour.dense(1e-4))
    uv = camera.project(dense)
    return dense[int(np.argmin(np.linalg.norm(uv - np.asarray(target_px, float), axis=1)))]


def target_error_mm(target_m: np.ndarray, tips: np.ndarray, approaching: np.ndarray) -> float | None:
    """3-D distance [mm] at the end of the approach (the first step not ``approaching``) from
    the tip to ``target_m``; None when the approach never ended."""
    idx = np.flatnonzero(~np.asarray(approaching, bool))
    if not len(idx):
        return None
    return float(np.linalg.norm(np.asarray(tips)[idx[0]] - target_m) * 1e3)


def episode_metrics(scene: "Scene", log: dict[str, np.ndarray], *, status: str) -> dict[str, Any]:
    """The metrics written to ``metrics.json`` (lengths in mm, speeds in mm/s)."""
    t = log["t"]
    tip = log["tip"]
    dist = log["distance"]
    out: dict[str, Any] = {"status": status, "duration_s": float(t[-1]) if len(t) else 0.0}
    out["target_error_mm"] = _episode_target_error(scene, log)
    out["false_reached"] = false_reached(status, out["target_error_mm"])
    if len(t) == 0:
        out.update(time_to_contact_s=None, following_error_mm=None, mean_speed_mm_s=None, coverage=0.0,
                   false_completion=false_completion(status, None, 0.0))
        return out
    st = following_stats(scene.contour, t, tip, dist)  # the one definition of the following figures
    out["initial_distance_mm"] = float(dist[0] * 1e3)
    out["final_distance_mm"] = float(dist[-1] * 1e3)
    # Approach speed: mean tip speed before contact (the paper: almost constant v_max).
    v = np.linalg.norm(np.diff(tip, axis=0), axis=1) / np.diff(t) if len(t) > 1 else np.zeros(0)
    if st["contact_s"] is None:
        out.update(time_to_contact_s=None, following_error_mm=None, mean_speed_mm_s=None,
                   coverage=st["coverage"], approach_speed_mm_s=float(np.mean(v) * 1e3) if len(v) else None)
        out["false_completion"] = false_completion(status, None, out["coverage"])
        return out
    i0 = int(np.flatnonzero(dist < CONTACT_M)[0])
    out["time_to_contact_s"] = st["contact_s"]
    out["approach_speed_mm_s"] = float(np.mean(v[: max(i0, 1)]) * 1e3) if len(v) else None
    out["following_error_mm"] = {"rms": st["rms_mm"], "p95": st["p95_mm"], "max": st["max_mm"]}
    out["following_time_s"] = float(t[-1] - t[i0])
    out["mean_speed_mm_s"] = st["speed_mm_s"]
    out["coverage"] = st["coverage"]
    out["false_completion"] = false_completion(status, st["p95_mm"], st["coverage"])
    return out


def scene_target_error_mm(scene: "Scene", tips: np.ndarray, approaching: np.ndarray) -> float | None:
    """``target_error_mm`` of an episode of ``scene`` with ``controller.target_camera`` (None
    without): its true tips (n, 3) [m] and which steps were still approaching (n,)."""
    c = scene.settings["controller"]
    if not c.get("target_camera") or not len(tips):
        return None
    cam = next(cam for cam in scene.rig.cameras if cam.name == c["target_camera"])  # the true camera
    return target_error_mm(true_target_point(scene.contour, cam, c["target_px"]), tips, approaching)


def _episode_target_error(scene: "Scene", log: dict[str, np.ndarray]) -> float | None:
    """``target_error_mm`` of a rendered episode's log (None without a target)."""
    from .status import Status

    approaching = np.isin(log["status"], (-1, list(Status).index(Status.APPROACHING)))  # -1: tip not seen
    return scene_target_error_mm(scene, log["tip"], approaching)
