"""The target family (issue 28): set-points chosen in one image, held, on random contours with
half of the targets at an epipolar tangency; zero false ``reached`` is the goal.

On the kinematic plant (ideal measurements), ``--n`` targets with each model: exact (the rig of
scenes/circle.toml) and 20° rotated (scenes/circle_rotated.toml: true cameras verged 20°
inwards, G_q parallel). Rendered (OpenCV segmentation, the dynamic UR5): the first ``--rendered``
closed-contour targets of the same family (half each model) whose start the arm reaches.

    python scripts/target_family.py                            # → docs/results/targets.json
    python scripts/target_family.py --n 20 --rendered 0 -o /tmp/t.json
    python scripts/target_family.py --seed 1 -o /tmp/held_out.json   # targets never tuned on

Per case: status, target_error_mm (the tip's distance to the target's true contour point at
the end of its approach), false_reached (``reached`` with more than 0.5 mm), the evidence the
controller weighed (``evidence_mm``: how far along the target's ray the images leave the tip).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stereo_servo.episode import controller_config, run_episode
from stereo_servo.errors import StereoServoError
from stereo_servo.metrics import false_reached
from stereo_servo.provenance import provenance
from stereo_servo.records import write_json
from stereo_servo.robot import REPO_ROOT
from stereo_servo.scene import load_scene
from stereo_servo.target_family import make_target_family, run_target_case, summarize_targets, target_scene

SCENES = {"exact": "circle", "rotated": "circle_rotated"}


def _line(r: dict) -> str:
    err = r["target_error_mm"]
    return (f"{r['family']:7s}{r['index']:4d} {r['model']:8s} cam{r['camera']} sine={r['sine']:.3f} "
            f"{r['status']:10s} err={'—' if err is None else f'{err:.3f}'} {'FALSE' if r['false_reached'] else ''}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=200, help="plant targets per model (default 200)")
    ap.add_argument("--rendered", type=int, default=20, help="rendered targets, both models together (default 20)")
    ap.add_argument("--seed", type=int, default=0, help="the family's seed (the recorded JSON uses 0)")
    ap.add_argument("-o", "--output", type=Path, default=REPO_ROOT / "docs" / "results" / "targets.json")
    args = ap.parse_args(argv)
    # the tree as it is when the run starts (files edited while it runs are not its code)
    prov = provenance("python scripts/target_family.py " + " ".join(sys.argv[1:] if argv is None else argv))
    t0 = time.time()
    rigs = {m: (load_scene(s).rig, load_scene(s).model_rig) for m, s in SCENES.items()}
    cfg = controller_config(load_scene("circle"))
    plant = []
    for case in make_target_family(args.n, rigs, seed=args.seed):
        row = run_target_case(case, rigs, cfg)
        plant.append(row)
        print("plant    " + _line(row), flush=True)
    plant_s = time.time() - t0
    rendered, skipped = [], []
    if args.rendered > 0:
        # Closed contours (the scenes' vision captures a closed tube whole), alternating the
        # models; half the targets at a tangency as in the plant family.
        cases = [c for c in make_target_family(6 * args.rendered, rigs, seed=args.seed, families=("closed",))]
        per_model = {m: 0 for m in SCENES}
        for case in cases:
            if per_model[case.model] >= (args.rendered + (case.model == "exact")) // 2:
                continue
            try:
                scene = target_scene(case, SCENES)
                scene.start  # the arm reaches the start and the contour
            except StereoServoError as exc:
                skipped.append({"family": case.family, "index": case.index, "model": case.model, "why": str(exc)[:200]})
                continue
            r = run_episode(scene, video=False, figure=False)
            m = r.metrics
            row = {"family": case.family, "index": case.index, "model": case.model, "camera": case.camera,
                   "target_px": [float(v) for v in case.target_px], "sine": case.sine,
                   "near_tangency": case.near_tangency, "status": r.status, "target_error_mm": m.get("target_error_mm"),
                   "false_reached": false_reached(r.status, m.get("target_error_mm")),
                   "final_distance_mm": m.get("final_distance_mm"), "wall_s": m.get("wall_s"),
                   "description": case.description}
            for key in ("ambiguous_reason", "error"):
                if m.get(key):
                    row[key] = m[key]
            rendered.append(row)
            per_model[case.model] += 1
            print("rendered " + _line(row), flush=True)
    summary = {"plant": {m: summarize_targets([r for r in plant if r["model"] == m]) for m in SCENES}}
    if rendered:
        summary["rendered"] = summarize_targets(rendered)
    write_json(args.output, {
        "provenance": prov,
        "summary": summary, "plant": plant, "rendered": rendered, "skipped": skipped,
        "plant_wall_s": plant_s, "total_wall_s": time.time() - t0})
    for where, groups in summary.items():
        for key, g in (groups.items() if where == "plant" else [("", groups)]):
            a = g["all"]
            print(f"{where} {key}: {a['n']} targets, {a['statuses']}, {a['false_reached']} false reached, "
                  f"reached error max {a['reached_target_error_mm_max']}")
    print(f"wrote {args.output}")
    return 1 if any(r["false_reached"] for r in plant + rendered) else 0


if __name__ == "__main__":
    sys.exit(main())
