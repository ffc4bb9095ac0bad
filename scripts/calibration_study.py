"""A calibrated G_q against the hand-set one: every shipped scene, calibrated as a user would.

    python scripts/calibration_study.py [-o docs/results/calibration.json] [--seeds 3] [--rendered]

For each shipped scene and seed, `stereo-servo calibrate`'s pipeline (:func:`stereo_servo.calibrate`:
20 board poses chosen with the scene's own approximate model, the board's mount 2 mm and 1° off
nominal, the true lenses and the scene's sensor noise) gives a model; the scene then runs on the
kinematic plant twice: with its shipped G_q (``model_error``, hand-set) and with the calibrated
model (``model.file``). With ``--rendered``, seed 0 of each scene also runs rendered (1280×960,
OpenCV vision, the dynamic arm) with the calibrated model. Then the number of poses: ``circle_distorted``
calibrated from 6, 8, 12, 20 and 40 poses.

Per calibration: the reprojection RMS, the model's largest rotation [deg], position [mm], focal
[%] and principal-point [px] errors against the true rig, the contour's largest reprojection
error through the model [px], the mount's error; per episode: status, false completion, p95
[mm], speed [mm/s], coverage.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from stereo_servo.calibration import CalibrationOptions, calibrate, write_model
from stereo_servo.errors import CalibrationError
from stereo_servo.metrics import false_completion, following_stats
from stereo_servo.plant import simulate_scene
from stereo_servo.provenance import provenance
from stereo_servo.records import write_json
from stereo_servo.scene import _MODEL_ERROR_KEYS, list_scenes, load_scene

ROOT = Path(__file__).resolve().parents[1]
POSES = (6, 8, 12, 20, 40)


def without_model_error(name: str) -> dict:
    """Overrides that put every ``model_error`` key of scene ``name`` back to its default (a
    model file replaces them)."""
    scene = load_scene(name, check_reach=False)
    return {f"model_error.{cam}.{k}": default for cam in scene.rig.names
            for k, (_, default, _) in _MODEL_ERROR_KEYS.items()}


def calibration_row(name: str, cal) -> dict:
    errs = [c.error for c in cal.cameras]
    return {
        "scene": name, "seed": cal.options.seed, "poses": cal.poses,
        "views": [c.views for c in cal.cameras], "rms_px": cal.rms_px,
        "rotation_deg": max(e["rotation_deg"] for e in errs),
        "position_mm": max(e["position_mm"] for e in errs),
        "focal_pct": max(abs(v) for e in errs for v in e["focal_pct"]),
        "principal_px": max(abs(v) for e in errs for v in e["principal_px"]),
        "k1_error": max(abs(e["distortion"][0]) for e in errs),
        "contour_px": max(e["contour_px"] for e in errs),
        "mount_mm": cal.mount_error["position_mm"], "mount_deg": cal.mount_error["rotation_deg"],
    }


def plant_cell(scene) -> dict:
    run = simulate_scene(scene)
    st = following_stats(scene.contour, run.t, run.r, run.distance)
    status = run.final_status.value
    return {"status": status, "false_completion": false_completion(status, st["p95_mm"], st["coverage"]),
            "p95_mm": st["p95_mm"], "speed_mm_s": st["speed_mm_s"], "coverage": st["coverage"]}


def rendered_cell(name: str, overrides: dict) -> dict:
    from stereo_servo.episode import run_episode

    m = run_episode(name, overrides=overrides, video=False, figure=False).metrics
    fe = m.get("following_error_mm") or {}
    return {"status": m["status"], "false_completion": bool(m.get("false_completion")), "p95_mm": fe.get("p95"),
            "speed_mm_s": m.get("mean_speed_mm_s"), "coverage": m.get("coverage")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "results" / "calibration.json")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--scenes", nargs="*", default=[n for n, _ in list_scenes()])
    ap.add_argument("--rendered", action="store_true", help="also run seed 0 of each scene rendered")
    ap.add_argument("--no-poses", action="store_true", help="skip the number-of-poses ladder")
    args = ap.parse_args(argv)
    prov = provenance("python scripts/calibration_study.py " + " ".join(sys.argv[1:] if argv is None else argv))
    t0 = time.perf_counter()
    doc: dict = {"provenance": prov, "options": {"poses": CalibrationOptions().poses,
                                                 "mount_tolerance_mm": CalibrationOptions().mount_tolerance_mm,
                                                 "mount_tolerance_deg": CalibrationOptions().mount_tolerance_deg,
                                                 "max_tilt_deg": CalibrationOptions().max_tilt_deg},
                 "scenes": [], "poses": [], "failures": []}
    tmp = Path(tempfile.mkdtemp(prefix="calibration_study_"))

    def save():
        doc["wall_s"] = time.perf_counter() - t0
        write_json(args.output, doc)

    for name in args.scenes:
        reset = without_model_error(name)
        shipped = plant_cell(load_scene(name))
        for seed in range(args.seeds):
            try:
                cal = calibrate(load_scene(name), CalibrationOptions(seed=seed))
            except CalibrationError as exc:
                doc["failures"].append({"scene": name, "seed": seed, "reason": str(exc)})
                print(f"{name:16s} seed {seed}: calibration failed: {exc}", flush=True)
                save()
                continue
            model = write_model(cal, tmp / f"{name}_{seed}.toml")
            row = calibration_row(name, cal)
            row["plant_shipped_gq"] = shipped
            row["plant_calibrated"] = plant_cell(load_scene(name, {**reset, "model.file": str(model)}))
            if args.rendered and seed == 0:
                row["rendered_calibrated"] = rendered_cell(name, {**reset, "model.file": str(model)})
            doc["scenes"].append(row)
            pc = row["plant_calibrated"]
            print(f"{name:16s} seed {seed}: rms {row['rms_px']:.3f} px, rot {row['rotation_deg']:.3f}°, "
                  f"pos {row['position_mm']:.2f} mm, contour {row['contour_px']:.3f} px; plant {pc['status']} "
                  f"p95 {pc['p95_mm'] or float('nan'):.3f} (shipped G_q {shipped['status']} "
                  f"{shipped['p95_mm'] or float('nan'):.3f})"
                  + (f"; rendered {row['rendered_calibrated']['status']} p95 "
                     f"{row['rendered_calibrated']['p95_mm'] or float('nan'):.3f}" if "rendered_calibrated" in row else ""),
                  flush=True)
            save()
    if not args.no_poses:
        for n in POSES:
            for seed in range(args.seeds):
                try:
                    cal = calibrate(load_scene("circle_distorted"), CalibrationOptions(poses=n, seed=seed))
                except CalibrationError as exc:
                    doc["poses"].append({"scene": "circle_distorted", "poses": n, "seed": seed, "failed": str(exc)})
                    print(f"poses {n:3d} seed {seed}: failed: {exc}", flush=True)
                    save()
                    continue
                row = calibration_row("circle_distorted", cal)
                doc["poses"].append(row)
                print(f"poses {n:3d} seed {seed}: rms {row['rms_px']:.3f}, rot {row['rotation_deg']:.3f}°, "
                      f"pos {row['position_mm']:.2f} mm, k1 err {row['k1_error']:.4f}, contour {row['contour_px']:.3f} px",
                      flush=True)
                save()
    doc["false_completions"] = int(sum(r["plant_calibrated"]["false_completion"]
                                       + r.get("rendered_calibrated", {}).get("false_completion", False)
                                       for r in doc["scenes"]))
    save()
    print(f"wrote {args.output}: {len(doc['scenes'])} calibrations, {len(doc['failures'])} failed, "
          f"{doc['false_completions']} false completions, {doc['wall_s'] / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
