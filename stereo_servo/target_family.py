"""The target family: set-points chosen in one image (``controller.target_camera`` /
``target_px``, held with ``after_target = "hold"``) on random contours, half of them near an
epipolar tangency, on the kinematic plant and rendered.

The question it answers: does ``reached`` ever claim a tip that is not on the target? A
``reached`` is false (:func:`stereo_servo.metrics.false_reached`) when the tip ended its
approach more than 0.5 mm from the target's true contour point. Near a tangency the other
image cannot place the tip along the target's viewing ray, and the honest outcome there is
``ambiguous`` (or ``stuck``), not ``reached``.

Each case (:func:`make_target_family`) takes a contour of :func:`stereo_servo.family.make_family`
(closed curves, knots, lines, splines, with their starts), a camera, and a point of the contour:
for even indices the point nearest an epipolar tangency (where the contour's tangent lies in the
epipolar plane, the sine of its angle to that plane below :data:`NEAR_TANGENCY_SINE`), for odd
ones a point drawn uniformly along it. The target pixel is that point's true image plus an
offset of up to :data:`MAX_OFFSET_PX` in a random direction, as a user's click is.

Pure numpy (the plant); :func:`target_scene` builds the rendered episode's scene.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .camera import StereoRig
from .contour import Contour
from .controllers.chang.config import ControllerConfig
from .family import FAMILIES, make_family
from .metrics import FALSE_REACHED_MM, false_reached, target_error_mm, true_target_point
from .plant import simulate

__all__ = ["TargetCase", "make_target_family", "run_target_case", "summarize_targets", "epipolar_sine",
           "target_scene", "NEAR_TANGENCY_SINE", "MAX_OFFSET_PX"]

#: A target "near a tangency" lies where the contour's tangent is within this sine of the
#: epipolar plane through it (about 6°).
NEAR_TANGENCY_SINE = 0.1
#: The target pixel's largest offset from the contour's true image [px] (a click on the curve).
MAX_OFFSET_PX = 3.0
#: The family's share of each contour family (closed curves most, as in the tangency family).
_MIX = (("closed", 0.5), ("knot", 0.1), ("line", 0.25), ("spline", 0.15))


@dataclass(frozen=True)
class TargetCase:
    """One target case: the contour and start of a family case, and the target.

    Attributes:
        family, index, model: the family case it came from (``model``: a key of the rigs).
        contour, r0: the contour and the tip's start [m].
        camera: the target camera's index (0, 1).
        target_px: the target pixel [u, v] in that camera.
        sine: the sine of the contour's angle to the epipolar plane at the target's true point
            (0: a tangency), under the true rig.
        near_tangency: whether the target was drawn at the contour's tangency.
        description: the contour, in words.
    """

    family: str
    index: int
    model: str
    contour: Contour
    r0: np.ndarray
    camera: int
    target_px: np.ndarray
    sine: float
    near_tangency: bool
    description: str


def epipolar_sine(rig: StereoRig, contour: Contour, spacing_m: float = 5e-4) -> tuple[np.ndarray, np.ndarray]:
    """Dense points of ``contour`` (n, 3) [m] and, at each, the sine of the angle between its
    tangent and the epipolar plane of ``rig`` through it (0 at an epipolar tangency)."""
    P = np.asarray(contour.dense(spacing_m))
    T = np.gradient(P, axis=0)
    if contour.closed:
        T = np.roll(P, -1, axis=0) - np.roll(P, 1, axis=0)
    T /= np.maximum(np.linalg.norm(T, axis=1, keepdims=True), 1e-300)
    c1, c2 = (cam.position for cam in rig.cameras)
    n = np.cross(P - c1, c2 - c1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return P, np.abs(np.einsum("ij,ij->i", T, n))


def make_target_family(n: int, rigs: dict[str, tuple[StereoRig, StereoRig]], *, seed: int = 0,
                       families: tuple[str, ...] = FAMILIES) -> list[TargetCase]:
    """``n`` target cases for each model in ``rigs`` (name → (true rig, model rig)), the
    contours shared by the models (a paired comparison), mixed over ``families`` in the
    proportions of :data:`_MIX`. A target whose pixel would leave its image is redrawn."""
    mix = [(f, w) for f, w in _MIX if f in families]
    if not mix:
        raise ValueError(f"no known family in {families!r}: allowed {', '.join(FAMILIES)}")
    total = sum(w for _, w in mix)
    counts = [int(math.floor(n * w / total)) for _, w in mix]
    counts[0] += n - sum(counts)
    out: list[TargetCase] = []
    for (fam, _), count in zip(mix, counts):
        if count <= 0:
            continue
        cases = make_family(fam, count, rigs, seed=seed)
        for case in cases:
            true_rig = rigs[case.model][0]
            rng = np.random.default_rng([seed, 28, FAMILIES.index(fam), case.index])  # the same per contour
            cam_i = int(rng.integers(2))
            near = case.index % 2 == 0
            P, sine = epipolar_sine(true_rig, case.contour)
            cam = true_rig.cameras[cam_i]
            W, H = cam.resolution
            for _ in range(50):
                if near:
                    # The point nearest a tangency, picked among the few lowest sines (the
                    # tangency itself and a little either side of it).
                    cand = np.flatnonzero(sine < NEAR_TANGENCY_SINE)
                    j = int(rng.choice(cand)) if len(cand) else int(np.argmin(sine))
                else:
                    j = int(rng.integers(len(P)))
                if not case.contour.closed:
                    j = int(min(max(j, 0.03 * len(P)), 0.97 * len(P)))  # not on an end: ends are a pair of their own
                ang = rng.uniform(0.0, 2.0 * np.pi)
                px = cam.project(P[j]) + rng.uniform(0.0, MAX_OFFSET_PX) * np.array([np.cos(ang), np.sin(ang)])
                if 0 <= px[0] < W and 0 <= px[1] < H:
                    break
            out.append(TargetCase(case.family, case.index, case.model, case.contour, case.r0, cam_i, px,
                                  float(sine[j]), near, case.description))
    return out


def run_target_case(case: TargetCase, rigs: dict[str, tuple[StereoRig, StereoRig]], config: ControllerConfig, *,
                    duration_s: float = 20.0, noise_px: float = 0.0) -> dict[str, Any]:
    """Run one target case on the plant, held at the target: its ground-truth summary."""
    true_rig, model_rig = rigs[case.model]
    cfg = dataclasses.replace(config, target_camera=case.camera, target_px=tuple(float(v) for v in case.target_px),
                              after_target="hold")
    run = simulate(true_rig, model_rig, case.contour, case.r0, config=cfg, duration_s=duration_s,
                   noise_px=noise_px, seed=case.index)
    status = run.final_status.value if run.final_status.ends_episode else "timeout"
    target = true_target_point(case.contour, true_rig.cameras[case.camera], case.target_px)
    err = target_error_mm(target, run.r, run.status == "approaching")
    ev = getattr(run.controller, "target_evidence", None)
    row: dict[str, Any] = {
        "family": case.family, "index": case.index, "model": case.model, "camera": case.camera,
        "target_px": [float(v) for v in case.target_px], "sine": case.sine, "near_tangency": case.near_tangency,
        "status": status, "target_error_mm": err, "false_reached": false_reached(status, err),
        "final_distance_mm": float(run.distance[-1] * 1e3),
        "evidence_mm": None if ev is None or not math.isfinite(ev.depth_m) else ev.depth_m * 1e3,
        "description": case.description,
    }
    reason = getattr(run.controller, "ambiguous_reason", None)
    if status == "ambiguous" and reason:
        row["ambiguous_reason"] = reason
    return row


def summarize_targets(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Statuses, false ``reached`` and the target error of the ``reached`` ones; the same for
    the targets near a tangency."""
    def part(sub: list[dict[str, Any]]) -> dict[str, Any]:
        reached = [r for r in sub if r["status"] == "reached"]
        errs = [r["target_error_mm"] for r in reached]
        return {
            "n": len(sub),
            "reached": len(reached),
            "false_reached": sum(bool(r["false_reached"]) for r in sub),
            "statuses": {s: sum(r["status"] == s for r in sub) for s in sorted({r["status"] for r in sub})},
            "reached_target_error_mm_median": float(np.median(errs)) if errs else None,
            "reached_target_error_mm_max": float(np.max(errs)) if errs else None,
            # what an honest non-reached verdict gave up: cases that ended within 0.5 mm anyway
            "not_reached_but_within_mm": sum(r["status"] != "reached" and r["target_error_mm"] is not None
                                             and r["target_error_mm"] <= FALSE_REACHED_MM for r in sub),
        }

    return {"all": part(rows), "near_tangency": part([r for r in rows if r["near_tangency"]]),
            "uniform": part([r for r in rows if not r["near_tangency"]])}


def target_scene(case: TargetCase, scenes: dict[str, str], **tables: dict[str, Any]):
    """The rendered scene of a target case: the shipped scene ``scenes[case.model]`` with the
    case's contour, start and target, held (``tables``: more keys per table)."""
    from .family import case_scene
    from .scene import load_scene

    base = load_scene(scenes[case.model])
    ctrl = {**tables.pop("controller", {}), "target_camera": base.rig.cameras[case.camera].name,
            "target_px": [float(v) for v in case.target_px], "after_target": "hold"}
    return case_scene(case, scenes[case.model], duration_s=20.0,
                      name=f"target_{case.family}{case.index}_{case.model}", controller=ctrl, **tables)
