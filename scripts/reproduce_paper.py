"""Reproduce Chang's simulations (figs. 2–5) on the kinematic plant ṙ = u.

Perfect measurements (the true projection of the tip and of the contour, each image's contour
resampled independently), the true rig for measurement and the model rig G_q in the law, at
30 Hz, with the paper's k = 20, v_max = 50 mm/s, ε = 0.02 mm. Cases: the shipped scenes'
geometry: the line and the circle, with exact calibration and with both true cameras rotated
20° inwards while G_q assumes parallel axes (the paper's figs. 2–5), plus the helix.

    python scripts/reproduce_paper.py            # figures to docs/figures/paper_*.png + table
    python scripts/reproduce_paper.py -o /tmp/figs --scenes line circle
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from stereo_servo.episode import controller_config
from stereo_servo.figures import paper_figure
from stereo_servo.metrics import CONTACT_M, following_stats
from stereo_servo.plant import simulate
from stereo_servo.robot import REPO_ROOT, load_pinocchio_arm
from stereo_servo.scene import load_scene

CASES = {
    "line": "paper_fig2_line_exact.png",
    "line_rotated": "paper_fig3_line_rotated.png",
    "circle": "paper_fig4_circle_exact.png",
    "circle_rotated": "paper_fig5_circle_rotated.png",
    "helix": "paper_helix_exact.png",
    "helix_rotated": "paper_helix_rotated.png",
}


def run_case(name: str):
    """(scene, PlantRun, summary dict) for one shipped scene's geometry on the plant."""
    scene = load_scene(name)
    r0 = load_pinocchio_arm(robot=scene.robot).tip_position(scene.initial_q)
    run = simulate(scene.rig, scene.model_rig, scene.contour, r0, config=controller_config(scene),
                   duration_s=scene.settings["episode"]["duration_s"])
    st = following_stats(scene.contour, run.t, run.r, run.distance, run.s_contour)  # the one definition
    summary = {"scene": name, "status": run.final_status.value, "contact_s": st["contact_s"]}
    if st["contact_s"] is not None:
        ci = int(np.flatnonzero(run.distance < CONTACT_M)[0])
        speed_approach = np.linalg.norm(np.diff(run.r[: ci + 1], axis=0), axis=1) / np.diff(run.t[: ci + 1])
        summary.update(
            approach_mm_s=float(np.median(speed_approach) * 1e3) if len(speed_approach) else None,
            p95_mm=st["p95_mm"], max_mm=st["max_mm"], speed_mm_s=st["speed_mm_s"], coverage=st["coverage"],
        )
    return scene, run, summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", type=Path, default=REPO_ROOT / "docs" / "figures")
    ap.add_argument("--scenes", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--json", type=Path, default=REPO_ROOT / "docs" / "results" / "paper.json")
    args = ap.parse_args(argv)
    from stereo_servo.provenance import provenance

    # the tree as it is when the run starts (a recorded result's provenance)
    prov = provenance("python scripts/reproduce_paper.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))
    summaries = []
    print(f"{'scene':<16}{'status':<11}{'contact s':>10}{'approach':>10}{'p95 mm':>8}{'max mm':>8}{'mm/s':>7}{'cover':>7}")
    for name in args.scenes:
        scene, run, s = run_case(name)
        dense = scene.contour.dense(1e-3)
        title = (f"{name} on the kinematic plant: {s['status']}"
                 + (f" — following p95 {s['p95_mm']:.2f} mm, {s['speed_mm_s']:.0f} mm/s" if s["contact_s"] else ""))
        paper_figure(
            contour_images=[c.vertices for c in run.contours],
            tip_images=[run.y[:, :2], run.y[:, 2:]],
            contour_3d=dense,
            tip_3d=run.r,
            t=run.t,
            distance_m=run.distance,
            camera_names=[c.name for c in scene.rig.cameras],
            resolution=scene.resolution,
            title=title,
            path=args.output / CASES[name],
        )
        summaries.append(s)
        if s["contact_s"] is None:
            print(f"{name:<16}{s['status']:<11}{'—':>10}")
        else:
            print(f"{name:<16}{s['status']:<11}{s['contact_s']:>10.2f}{s['approach_mm_s']:>10.1f}{s['p95_mm']:>8.3f}"
                  f"{s['max_mm']:>8.3f}{s['speed_mm_s']:>7.1f}{100 * s['coverage']:>6.1f}%")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"provenance": prov, "command": "python scripts/reproduce_paper.py", "results": summaries}, indent=2) + "\n")
    print(f"figures in {args.output}, table in {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
