"""Random contour families for the tangency benchmark (issue 10), on the kinematic plant.

Each case is a contour, a rig pair (true G, model G_q) and a start r0; :func:`run_case` runs it
on :func:`stereo_servo.plant.simulate` with ideal (or noisy) measurements and reports the
ground-truth outcome. ``false_completion`` is the number that matters: the controller said
``completed`` while the tip's 3-D p95 following error exceeded 1 mm or it covered less than 95 %
of the contour.

Families (:func:`make_family`):

- ``closed``: circles and ellipses, radius / semi-axes 30–90 mm, plane normals up to 60° from the
  viewing axis, random in-plane rotation, centre jittered ±20 mm, start 40–80 mm from the centre
  in a random direction (in view of both cameras, ≥ 10 mm from the contour).
- ``knot``: trefoil knots (closed splines) whose images cross themselves.
- ``line``: open segments of 60–120 mm at random orientations; half of them 5–15° from the
  epipolar plane through their midpoint.
- ``spline``: open smooth splines through 5 random points.

Rigs (:func:`other_rigs`): besides the shipped scenes' rigs (the paper's horizontal baseline),
three that no scene uses (a diagonal baseline, a vertical one, a wide verged pair off to one
side), each exact and with a small calibration error on both cameras, for the question a user
with their own rig asks: does it still follow, and does it still never claim a false success?

Pure numpy + scipy (no MuJoCo).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .camera import CameraSpec, StereoRig, look_at_rotation
from .contour import Circle, Contour, Ellipse, Line, Spline
from .controllers.chang.config import ControllerConfig
from .metrics import false_completion, following_stats
from .plant import simulate

__all__ = ["Case", "make_family", "run_case", "summarize", "summary_lines", "other_rigs", "contour_table", "case_scene",
           "FAMILIES", "OTHER_RIG_NAMES"]

FAMILIES = ("closed", "knot", "line", "spline", "polyline")


@dataclass(frozen=True)
class Case:
    """One benchmark case: ``family``/``index`` name it; ``model`` is "exact" or "rotated"."""

    family: str
    index: int
    model: str
    contour: Contour
    r0: np.ndarray
    description: str


#: The rigs of :func:`other_rigs`: camera centres [m] (both look at the family's centre) and
#: the world direction that appears upwards in their images.
_OTHER_RIGS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]] = {
    "diagonal": ((1.45, -0.2, 0.3), (1.45, 0.2, 0.5), (0.0, 0.0, 1.0)),      # baseline 45° to the floor
    "vertical": ((1.45, 0.0, 0.2), (1.45, 0.0, 0.6), (0.0, 1.0, 0.0)),       # one camera above the other
    "wide_verged": ((1.2, -0.4, 0.2), (1.3, 0.35, 0.25), (0.0, 0.0, 1.0)),   # 0.75 m apart, verged ~45°, low
}
OTHER_RIG_NAMES = tuple(_OTHER_RIGS)

#: The ``approx`` models' calibration errors (:meth:`CameraSpec.with_errors`): a couple of
#: degrees, percent of focal length, millimetres and pixels on each camera, none shared.
_APPROX_ERRORS = (
    {"rotation_deg": 2.0, "focal_pct": 3.0, "position_m": (0.005, 0.0, -0.003), "principal_px": (4.0, -3.0)},
    {"rotation_deg": -1.5, "rotation_axis": (1.0, 0.0, 0.0), "focal_pct": -2.0, "position_m": (0.0, 0.004, 0.002),
     "principal_px": (-3.0, 5.0)},
)


def other_rigs(name: str, center: np.ndarray = (0.5, 0.0, 0.4)) -> dict[str, tuple[StereoRig, StereoRig]]:
    """Rig ``name`` (one of :data:`OTHER_RIG_NAMES`) as {"exact": (G, G), "approx": (G, G_q)}:
    the shipped scenes' cameras (12 mm, 2/3-inch sensor, 1280×960) placed elsewhere, looking
    at ``center``; G_q carries a small calibration error on both cameras."""
    if name not in _OTHER_RIGS:
        raise ValueError(f"unknown rig {name!r}: allowed {', '.join(OTHER_RIG_NAMES)}")
    p1, p2, up = _OTHER_RIGS[name]
    target = np.asarray(center, float)
    cams = tuple(CameraSpec(cam, np.array(p), look_at_rotation(np.array(p), target, np.array(up)), 12e-3,
                            (8.8e-3, 6.6e-3), (1280, 960)) for cam, p in (("left", p1), ("right", p2)))
    rig = StereoRig(cams)
    return {"exact": (rig, rig), "approx": (rig, rig.with_errors(_APPROX_ERRORS))}


def _rand_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _tilted(axis: np.ndarray, max_deg: float, rng: np.random.Generator) -> np.ndarray:
    """A unit vector within ``max_deg`` of ``axis`` (uniform over the spherical cap)."""
    axis = axis / np.linalg.norm(axis)
    cos_max = math.cos(math.radians(max_deg))
    c = rng.uniform(cos_max, 1.0)
    perp = np.cross(axis, _rand_unit(rng))
    perp /= np.linalg.norm(perp)
    return c * axis + math.sqrt(max(0.0, 1 - c * c)) * perp


def _in_view(rig: StereoRig, pts: np.ndarray, margin_px: float) -> bool:
    return all(bool(np.all(cam.in_view(pts, margin_px))) for cam in rig.cameras)


def _start(rig: StereoRig, contour: Contour, center: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    for _ in range(200):
        r0 = center + _rand_unit(rng) * rng.uniform(0.04, 0.08)
        if _in_view(rig, r0[None], 20.0) and float(contour.distance(r0[None])[0]) > 0.01:
            return r0
    raise RuntimeError("no start in view found")


def _closed(rig, rng, view_axis, center0):
    for _ in range(100):
        c = center0 + rng.uniform(-0.02, 0.02, 3)
        n = _tilted(view_axis, 60.0, rng)
        if rng.random() < 0.3:
            r = rng.uniform(0.03, 0.09)
            cont, desc = Circle(c, r, n), f"circle r={r * 1e3:.0f} mm"
        else:
            a, b = sorted(rng.uniform(0.03, 0.09, 2), reverse=True)
            cont, desc = Ellipse(c, (a, b), n, _rand_unit(rng)), f"ellipse {a * 1e3:.0f}×{b * 1e3:.0f} mm"
        if _in_view(rig, cont.dense(2e-3), 10.0):
            return cont, c, desc + f", normal {np.degrees(np.arccos(abs(n @ view_axis))):.0f}° off axis"
    raise RuntimeError("no closed contour in view found")


def _knot(rig, rng, view_axis, center0):
    t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    P = np.stack([np.sin(t) + 2 * np.sin(2 * t), np.cos(t) - 2 * np.cos(2 * t), -np.sin(3 * t)], axis=1)
    for _ in range(100):
        scale = rng.uniform(0.012, 0.02)
        # Rotate the knot so its projection along the viewing axis crosses itself.
        z = _tilted(view_axis, 30.0, rng)
        x = np.cross(z, _rand_unit(rng))
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z], axis=1)
        c = center0 + rng.uniform(-0.02, 0.02, 3)
        cont = Spline(c + scale * P @ R.T, closed=True)
        if _in_view(rig, cont.dense(2e-3), 10.0):
            return cont, c, f"trefoil knot, {scale * 1e3 * 3:.0f} mm"
    raise RuntimeError("no knot in view found")


def _line(rig, rng, view_axis, center0, near_epipolar: bool):
    c1, c2 = rig.cameras
    bh = (c2.position - c1.position) / np.linalg.norm(c2.position - c1.position)
    for _ in range(100):
        m = center0 + rng.uniform(-0.03, 0.03, 3)
        L = rng.uniform(0.06, 0.12)
        if near_epipolar:
            ne = np.cross(bh, m - c1.position)
            ne /= np.linalg.norm(ne)
            inplane = np.cross(ne, _rand_unit(rng))
            inplane /= np.linalg.norm(inplane)
            alpha = math.radians(rng.uniform(5.0, 15.0))
            d = math.cos(alpha) * inplane + math.sin(alpha) * ne * rng.choice([-1, 1])
            desc = f"line {L * 1e3:.0f} mm, {math.degrees(alpha):.0f}° from the epipolar plane"
        else:
            d = _rand_unit(rng)
            desc = f"line {L * 1e3:.0f} mm"
        # Not along a viewing ray (a point in one image).
        if abs(float(d @ view_axis)) > 0.9:
            continue
        cont = Line(m - 0.5 * L * d, m + 0.5 * L * d)
        if _in_view(rig, cont.dense(2e-3), 10.0):
            return cont, m, desc
    raise RuntimeError("no line in view found")


def _spline(rig, rng, view_axis, center0):
    for _ in range(100):
        c = center0 + rng.uniform(-0.02, 0.02, 3)
        pts = [c + _rand_unit(rng) * 0.01]
        d = _rand_unit(rng)
        for _k in range(4):
            d = d + 0.8 * _rand_unit(rng)
            d /= np.linalg.norm(d)
            pts.append(pts[-1] + 0.03 * d)
        cont = Spline(np.array(pts), closed=False)
        if _in_view(rig, cont.dense(2e-3), 10.0):
            return cont, c, "open spline through 5 points"
    raise RuntimeError("no spline in view found")


def _polyline(rig, rng, view_axis, center0):
    """A polyline with corners (``interpolation = "linear"``): half of them closed polygons of
    3–6 vertices on a jittered ring of 35–70 mm (its plane up to 50° from the viewing axis, the
    vertices up to 8 mm out of it), half open chains of 3–5 segments of 25–45 mm turning
    30–110° at each corner."""
    for _ in range(200):
        c = center0 + rng.uniform(-0.02, 0.02, 3)
        if rng.random() < 0.5:
            n = _tilted(view_axis, 50.0, rng)
            a = np.cross(n, _rand_unit(rng))
            a /= np.linalg.norm(a)
            b = np.cross(n, a)
            k = int(rng.integers(3, 7))
            th = np.sort(2 * np.pi * (np.arange(k) + rng.uniform(-0.25, 0.25, k)) / k)
            r = rng.uniform(0.035, 0.07) * rng.uniform(0.85, 1.15, k)
            pts = c + r[:, None] * (np.cos(th)[:, None] * a + np.sin(th)[:, None] * b) + rng.uniform(-0.008, 0.008, (k, 1)) * n
            closed, desc = True, f"closed polygon, {k} corners"
        else:
            k = int(rng.integers(3, 6))
            d = _rand_unit(rng)
            d -= 0.7 * (d @ view_axis) * view_axis  # mostly across the view
            d /= np.linalg.norm(d)
            pts = [c - 0.04 * d]
            for _k in range(k):
                pts.append(pts[-1] + rng.uniform(0.025, 0.045) * d)
                turn = math.radians(rng.uniform(30.0, 110.0))
                axis = np.cross(d, _rand_unit(rng))
                axis /= np.linalg.norm(axis)
                from .camera import rotation_about

                d = rotation_about(axis, turn) @ d
            pts = np.array(pts[:-1] + [pts[-1]])
            closed, desc = False, f"open polyline, {k} segments"
        try:
            cont = Spline(np.asarray(pts), closed=closed, interpolation="linear")
        except Exception:  # noqa: BLE001 - coincident points: draw again
            continue
        if _in_view(rig, cont.dense(2e-3), 10.0):
            return cont, c, desc
    raise RuntimeError("no polyline in view found")


def make_family(family: str, n: int, rigs: dict[str, tuple[StereoRig, StereoRig]], *, seed: int = 0,
                center: np.ndarray = (0.5, 0.0, 0.4)) -> list[Case]:
    """``n`` cases of ``family`` for each model in ``rigs`` (name → (true rig, model rig)). The
    contours are drawn once per index and shared by the models (paired comparison)."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}: allowed {', '.join(FAMILIES)}")
    center = np.asarray(center, float)
    out = []
    ref_rig = next(iter(rigs.values()))[0]
    view_axis = -(ref_rig.cameras[0].rotation[:, 2] + ref_rig.cameras[1].rotation[:, 2])
    view_axis /= np.linalg.norm(view_axis)
    for i in range(n):
        rng = np.random.default_rng([seed, FAMILIES.index(family), i])
        if family == "closed":
            cont, c, desc = _closed(ref_rig, rng, view_axis, center)
        elif family == "knot":
            cont, c, desc = _knot(ref_rig, rng, view_axis, center)
        elif family == "line":
            cont, c, desc = _line(ref_rig, rng, view_axis, center, near_epipolar=(i % 2 == 0))
        elif family == "polyline":
            cont, c, desc = _polyline(ref_rig, rng, view_axis, center)
        else:
            cont, c, desc = _spline(ref_rig, rng, view_axis, center)
        for model, (true_rig, _) in rigs.items():
            r0 = _start(true_rig, cont, c, rng)
            out.append(Case(family, i, model, cont, r0, desc))
    return out


def run_case(case: Case, rigs: dict[str, tuple[StereoRig, StereoRig]], config: ControllerConfig, *,
             duration_s: float = 60.0, noise_px: float = 0.0, controller: str | None = None,
             settings: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run one case on the plant; the ground-truth summary (lengths in mm, speeds in mm/s).

    ``controller``: a registered ``controller.kind`` built from the ``[controller]`` table
    ``settings`` (its defaults where absent; ``config`` still gives ε in px), instead of
    Chang's controller with ``config``."""
    true_rig, model_rig = rigs[case.model]
    run = simulate(true_rig, model_rig, case.contour, case.r0, config=config, duration_s=duration_s,
                   noise_px=noise_px, seed=case.index, controller=controller, settings=settings)
    stats = following_stats(case.contour, run.t, run.r, run.distance, run.s_contour)
    out: dict[str, Any] = {"family": case.family, "index": case.index, "model": case.model,
                           "description": case.description, "status": run.final_status.value, **stats}
    out["false_completion"] = false_completion(out["status"], stats["p95_mm"], stats["coverage"])
    parts = getattr(run.controller, "unverified_parts", None)
    if parts is not None:  # the verdict's unverified fraction by cause (its nonzero parts)
        out["unverified"] = {k: v for k, v in parts.items() if v > 0}
    reason = getattr(run.controller, "ambiguous_reason", None)
    if out["status"] == "ambiguous" and reason:
        out["ambiguous_reason"] = reason  # and its words
    return out


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Completion rate, false completions and the distribution of p95 / max / coverage / speed."""
    def pct(v, q):
        v = [x for x in v if x is not None and math.isfinite(x)]
        return float(np.percentile(v, q)) if v else None

    n = len(rows)
    p95 = [r["p95_mm"] for r in rows]
    return {
        "n": n,
        "completed": sum(r["status"] == "completed" for r in rows),
        "statuses": {s: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})},
        "false_completions": sum(bool(r["false_completion"]) for r in rows),
        "p95_mm_median": pct(p95, 50),
        "p95_mm_90th": pct(p95, 90),
        "share_p95_le_0.3": float(np.mean([x is not None and x <= 0.3 for x in p95])) if n else None,
        "share_p95_le_0.5": float(np.mean([x is not None and x <= 0.5 for x in p95])) if n else None,
        "max_mm_median": pct([r["max_mm"] for r in rows], 50),
        "coverage_median": pct([r["coverage"] for r in rows], 50),
        "speed_mm_s_median": pct([r["speed_mm_s"] for r in rows], 50),
        # Among the episodes the controller called completed: how good they really were.
        "completed_p95_mm_max": pct([r["p95_mm"] for r in rows if r["status"] == "completed"], 100),
        "completed_share_p95_le_0.5": (float(np.mean([r["p95_mm"] <= 0.5 for r in rows if r["status"] == "completed"]))
                                       if any(r["status"] == "completed" for r in rows) else None),
    }


def summary_lines(groups: dict[str, dict[str, Any]], label: str = "family") -> list[str]:
    """A plain-text table of :func:`summarize` results by group name (the scripts' console output)."""
    def f(v, fmt):
        return (fmt % v) if v is not None else "—"

    w = max([len(label), *(len(k) for k in groups)]) + 2
    out = [f"{label:<{w}}{'n':>4}{'done':>6}{'false':>6}{'p95 med':>9}{'p95 90%':>9}{'≤0.3':>7}{'≤0.5':>7}{'cover':>8}{'mm/s':>7}  statuses"]
    for k, g in groups.items():
        out.append(f"{k:<{w}}{g['n']:>4}{g['completed']:>6}{g['false_completions']:>6}{f(g['p95_mm_median'], '%.3f'):>9}"
                   f"{f(g['p95_mm_90th'], '%.3f'):>9}{100 * g['share_p95_le_0.3']:>6.0f}%{100 * g['share_p95_le_0.5']:>6.0f}%"
                   f"{f(g['coverage_median'], '%.3f'):>8}{f(g['speed_mm_s_median'], '%.1f'):>7}  {g['statuses']}")
    return out


def contour_table(c: Contour, tube_radius_m: float) -> dict[str, Any]:
    """The scene's ``[contour]`` table of a family contour (circle, ellipse, line, spline)."""
    if isinstance(c, Circle):  # (a Circle is an Ellipse too)
        return {"kind": "circle", "center_m": c.center.tolist(), "radius_m": float(c.radius),
                "normal": c.normal.tolist(), "tube_radius_m": tube_radius_m}
    if isinstance(c, Ellipse):
        return {"kind": "ellipse", "center_m": c.center.tolist(), "semi_axes_m": list(c.semi_axes),
                "normal": c.normal.tolist(), "major_axis": c._a.tolist(), "tube_radius_m": tube_radius_m}
    if isinstance(c, Line):
        return {"kind": "line", "start_m": c.start.tolist(), "end_m": c.end.tolist(), "tube_radius_m": tube_radius_m}
    if isinstance(c, Spline):
        return {"kind": "points", "points_m": c.points.tolist(), "closed": bool(c.closed),
                "interpolation": c.interpolation, "tube_radius_m": tube_radius_m}
    raise TypeError(f"not a family contour: {type(c).__name__}")


def case_scene(case, scene: str, *, duration_s: float = 45.0, name: str | None = None, **tables: dict[str, Any]):
    """The shipped scene ``scene`` with a family case's contour and start (anything with
    ``contour``, ``r0``, ``family``, ``index``, ``model``) for a rendered episode; ``tables``:
    more keys per table, e.g. ``vision={"capture": "survey"}``."""
    from .scene import _read_toml, load_scene, scene_from_dict

    base = load_scene(scene)
    raw = _read_toml(base.path)
    for table, keys in tables.items():
        raw.setdefault(table, {}).update(keys)
    raw["contour"] = contour_table(case.contour, base.settings["contour"]["tube_radius_m"])
    raw.setdefault("arm", {}).pop("initial_q_rad", None)
    raw["arm"]["initial_tip_m"] = case.r0.tolist()
    raw.setdefault("episode", {})["duration_s"] = duration_s
    return scene_from_dict(raw, str(base.path), name_default=name or f"{case.family}{case.index}_{case.model}")
