"""Cameras like real ones, one factor at a time and all together: rendered episodes.

    python scripts/realism_study.py [-o docs/results/realism.json] [--workers 2] [--scenes ...]

Scenes: circle, circle_rotated, ellipse_tilted, knot, part_rim; every episode rendered at
1280×960 (OpenCV vision, the dynamic UR5). Cells, per scene:

- ``base``: the shipped scene;
- each factor alone: lens k1 ∈ {-0.3, -0.2, -0.1, +0.1} on both cameras with a pinhole G_q (the
  lens is an unmodelled error); sensor noise ``industrial`` (10 000 e- full well, 3 e- read
  noise, 12 bits) and ``cheap`` (4 000 e-, 8 e-, 8 bits); exposure 8 and 16 ms (motion blur);
  the lighting halving and turning over the episode; ``render.clutter`` (on ``part_rim``,
  which is cluttered already, the cell takes the clutter away);
- all together at a typical industrial camera's level (:data:`TYPICAL`: k1 = -0.1, the
  industrial sensor, 8 ms, the lighting change, clutter) with the scene's own G_q ignoring the
  lens (``pinhole``) and with a model from ``stereo-servo calibrate`` taken under those
  conditions (``calibrated``: 20 board poses, the lens and the sensor noise in its images).

Per cell: status, false completion, p95 and max [mm], speed [mm/s], coverage, the vision's
own error (the measured tip centre against the true tip's projection, median and p95 [px] over
the steps it was seen in both images), and the step's cost against two full-frame renders of
the same scene measured in the same process (``step_over_two_full_renders``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("circle", "circle_rotated", "ellipse_tilted", "knot", "part_rim")
INDUSTRIAL = {"render.sensor_noise.full_well_e": 10000.0, "render.sensor_noise.read_noise_e": 3.0,
              "render.sensor_noise.bits": 12}
CHEAP = {"render.sensor_noise.full_well_e": 4000.0, "render.sensor_noise.read_noise_e": 8.0,
         "render.sensor_noise.bits": 8}
LIGHT = {"render.light_level_end": 0.5, "render.light_direction_end": [0.3, 0.8, -0.4]}


def lens(k1: float) -> dict:
    d = [k1, 0.0, 0.0, 0.0, 0.0]
    return {"rig.camera.left.distortion": d, "rig.camera.right.distortion": d}


PINHOLE = {"model_error.left.pinhole": True, "model_error.right.pinhole": True}
#: "A typical industrial camera": a 12-mm C-mount lens with k1 = -0.1, a 10 000 e- / 3 e- /
#: 12-bit sensor, an 8-ms exposure, the lighting halving and turning, a cluttered cell.
TYPICAL = {**lens(-0.1), **INDUSTRIAL, "render.exposure_ms": 8.0, **LIGHT, "render.clutter": True}


def cells(scene: str) -> list[tuple[str, str, dict, bool]]:
    """(factor, level, overrides, calibrate) of one scene's cells."""
    out = [("base", "shipped", {}, False)]
    out += [("lens", f"k1 {k:+.1f}", {**lens(k), **PINHOLE}, False) for k in (-0.3, -0.2, -0.1, 0.1)]
    out += [("noise", "industrial", INDUSTRIAL, False), ("noise", "cheap", CHEAP, False)]
    out += [("exposure", f"{ms:g} ms", {"render.exposure_ms": ms}, False) for ms in (8.0, 16.0)]
    out += [("light", "halving, turning", LIGHT, False)]
    clutter = scene != "part_rim"
    out += [("clutter", "on" if clutter else "off", {"render.clutter": clutter}, False)]
    out += [("all", "pinhole G_q", {**TYPICAL, **PINHOLE}, False), ("all", "calibrated", TYPICAL, True)]
    return out


def _vision_error(scene, log) -> tuple[float | None, float | None]:
    both = log["visible"].all(axis=1)
    if not both.any():
        return None, None
    err = []
    for i, cam in enumerate(scene.rig.cameras):
        uv = cam.project(log["tip"][both])
        err.append(np.linalg.norm(log["y"][both][:, 2 * i:2 * i + 2] - uv, axis=1))
    e = np.concatenate(err)
    return float(np.median(e)), float(np.percentile(e, 95))


def _full_render_ms(scene, repeats: int = 10) -> float:
    from stereo_servo.render import StereoRenderer
    from stereo_servo.world import build_world

    world = build_world(scene)
    with StereoRenderer(world) as r:
        r.render()
        t0 = time.perf_counter()
        for _ in range(repeats):
            r.render()
        return 1e3 * (time.perf_counter() - t0) / repeats


def run_cell(args) -> dict:
    name, factor, level, overrides, calibrate = args
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from stereo_servo.calibration import CalibrationOptions, calibrate as do_calibrate, write_model
    from stereo_servo.episode import run_episode
    from stereo_servo.errors import CalibrationError
    from stereo_servo.scene import _MODEL_ERROR_KEYS, load_scene

    t0 = time.perf_counter()
    row = {"scene": name, "factor": factor, "level": level, "overrides": overrides}
    ov = dict(overrides)
    if calibrate:
        try:
            cal = do_calibrate(load_scene(name, ov), CalibrationOptions())
        except CalibrationError as exc:
            return {**row, "status": "calibration_failed", "reason": str(exc), "false_completion": False}
        model = write_model(cal, Path(tempfile.mkdtemp(prefix="realism_")) / "model.toml")
        row["calibration"] = {"rms_px": cal.rms_px, "contour_px": max(c.error["contour_px"] for c in cal.cameras),
                              "k1": [c.camera.distortion[0] for c in cal.cameras]}
        base = load_scene(name, check_reach=False)
        ov.update({f"model_error.{c}.{k}": d for c in base.rig.names for k, (_, d, _) in _MODEL_ERROR_KEYS.items()})
        ov["model.file"] = str(model)
    scene = load_scene(name, ov)
    r = run_episode(scene, video=False, figure=False)
    m = r.metrics
    fe = m.get("following_error_mm") or {}
    med, p95 = _vision_error(scene, r.log)
    steps = max(m.get("steps") or 1, 1)
    step_ms = 1e3 * m["wall_s"] / steps
    full = _full_render_ms(scene)
    row.update(status=m["status"], false_completion=bool(m.get("false_completion")), p95_mm=fe.get("p95"),
               max_mm=fe.get("max"), speed_mm_s=m.get("mean_speed_mm_s"), coverage=m.get("coverage"),
               ambiguous_reason=m.get("ambiguous_reason"), vision_error_px={"median": med, "p95": p95},
               step_ms=step_ms, two_full_renders_ms=full, step_over_two_full_renders=step_ms / full,
               wall_s=time.perf_counter() - t0)
    return row


def main(argv: list[str] | None = None) -> int:
    from stereo_servo.provenance import provenance
    from stereo_servo.records import write_json

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "results" / "realism.json")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scenes", nargs="*", default=list(SCENES))
    args = ap.parse_args(argv)
    prov = provenance("python scripts/realism_study.py " + " ".join(sys.argv[1:] if argv is None else argv))
    jobs = [(name, *c) for name in args.scenes for c in cells(name)]
    t0 = time.perf_counter()
    rows: list[dict] = []
    doc = {"provenance": prov, "typical": TYPICAL, "industrial": INDUSTRIAL, "cheap": CHEAP, "rows": rows}
    with ProcessPoolExecutor(args.workers) as pool:
        for row in pool.map(run_cell, jobs):
            rows.append(row)
            print(f"{row['scene']:15s} {row['factor']:9s} {row['level']:18s} {row['status']:11s} "
                  f"p95 {row.get('p95_mm') or float('nan'):.3f} mm, {row.get('speed_mm_s') or float('nan'):.1f} mm/s, "
                  f"vision p95 {(row.get('vision_error_px') or {}).get('p95') or float('nan'):.3f} px, "
                  f"step/2 renders {row.get('step_over_two_full_renders', float('nan')):.2f}"
                  + ("  FALSE" if row.get("false_completion") else ""), flush=True)
            doc["false_completions"] = int(sum(r["false_completion"] for r in rows))
            doc["wall_s"] = time.perf_counter() - t0
            write_json(args.output, doc)
    print(f"wrote {args.output}: {len(rows)} cells, {doc['false_completions']} false completions, "
          f"{doc['wall_s'] / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
