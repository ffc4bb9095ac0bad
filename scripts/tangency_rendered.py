"""The tangency family's closed-loop subset on rendered images (issue 10): the first closed
contours of the plant family (``stereo_servo.family``, circles and ellipses of 30–90 mm, normals
up to 60° off the viewing axis) as scenes of the shipped circle rigs (exact: ``circle``; 20°
rotated: ``circle_rotated``), rendered at the rigs' resolution (1280×960 as shipped; ``--set rig.resolution=[640,480]`` for the old one), OpenCV segmentation, the dynamic UR5.

    python scripts/tangency_rendered.py              # 20 contours × 2 models → docs/results/tangency_rendered.json
    python scripts/tangency_rendered.py -n 4 -o /tmp/t.json
    python scripts/tangency_rendered.py -n 10 --seed 5 -o /tmp/held_out.json   # contours never tuned on

A contour whose start the UR5 cannot reach (or that leaves a view) is skipped and listed.
Per episode: status, p95 / max following error, speed, coverage, false completion.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from stereo_servo.provenance import provenance  # noqa: E402
from stereo_servo.bench import machine_info
from stereo_servo.episode import run_episode
from stereo_servo.errors import StereoServoError
from stereo_servo.family import case_scene as family_case_scene
from stereo_servo.family import make_family
from stereo_servo.records import to_jsonable
from stereo_servo.robot import REPO_ROOT
from stereo_servo.scene import load_scene, parse_override

SCENES = {"exact": "circle", "rotated": "circle_rotated"}


def case_scene(case, **tables):
    """The shipped scene of the case's model with the case's contour and start (``tables``:
    more keys per table, e.g. ``vision={"capture": "survey"}``)."""
    return family_case_scene(case, SCENES[case.model], **tables)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-n", type=int, default=20, help="contours (each with both models)")
    ap.add_argument("--seed", type=int, default=0,
                    help="the family's seed (the recorded JSON uses 0; another one draws contours never tuned on)")
    ap.add_argument("-o", "--output", type=Path, default=REPO_ROOT / "docs" / "results" / "tangency_rendered.json")
    ap.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                    help="a scene key for every episode (e.g. controller.pairing.min_conditioning=0.3)")
    args = ap.parse_args(argv)
    # the tree as it is when the run starts (a recorded result's provenance)
    prov = provenance("python scripts/tangency_rendered.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))
    tables: dict[str, dict] = {}
    for item in args.set:
        key, value = parse_override(item)
        table, _, leaf = key.partition(".")
        tables.setdefault(table, {})[leaf] = value
    rigs = {m: (load_scene(s).rig, load_scene(s).model_rig) for m, s in SCENES.items()}
    cases = make_family("closed", 3 * args.n, rigs, seed=args.seed)  # drawn as in the plant family; more than needed: some are out of reach
    rows, skipped, done = [], [], set()
    t0 = time.time()
    for case in cases:
        if len({i for i, _ in done}) >= args.n and case.index not in {i for i, _ in done}:
            continue
        try:
            scene = case_scene(case, **tables)
            scene.start  # the arm reaches the start and the contour (the named start step)
        except StereoServoError as exc:
            skipped.append({"index": case.index, "model": case.model, "why": str(exc)[:200]})
            continue
        r = run_episode(scene, video=False, figure=False)
        m = r.metrics
        fe = m.get("following_error_mm") or {}
        row = {"index": case.index, "model": case.model, "description": case.description, "status": r.status,
               "p95_mm": fe.get("p95"), "max_mm": fe.get("max"), "speed_mm_s": m.get("mean_speed_mm_s"),
               "coverage": m.get("coverage"), "false_completion": m.get("false_completion"),
               "unverified_fraction": m.get("unverified_fraction"), "wall_s": m.get("wall_s")}
        if m.get("error"):
            row["error"] = m["error"]  # an episode that ended `error` says why
        if m.get("ambiguous_reason"):
            row["ambiguous_reason"] = m["ambiguous_reason"]  # and one that ended `ambiguous`
        if m.get("unverified"):
            row["unverified"] = {k: v for k, v in m["unverified"].items() if v > 0}
        if m.get("bridges"):
            row["bridges"] = [{k: b[k] for k in ("camera", "length_px", "status", "confirmed_t_s", "max_offset_px")}
                              for b in m["bridges"]]
        rows.append(row)
        done.add((case.index, case.model))
        print(f"{case.index:3d} {case.model:8s} {r.status:10s} p95={row['p95_mm']} cov={row['coverage']:.3f} "
              f"{'FALSE' if row['false_completion'] else ''} {case.description}", flush=True)
    summary = {}
    for model in SCENES:
        sub = [r for r in rows if r["model"] == model]
        p95 = [r["p95_mm"] for r in sub if r["p95_mm"] is not None]
        summary[model] = {"n": len(sub), "completed": sum(r["status"] == "completed" for r in sub),
                          "false_completions": sum(bool(r["false_completion"]) for r in sub),
                          "statuses": {s: sum(r["status"] == s for r in sub) for s in sorted({r["status"] for r in sub})},
                          "median_p95_mm": float(np.median(p95)) if p95 else None,
                          "completed_median_p95_mm": float(np.median([r["p95_mm"] for r in sub if r["status"] == "completed"]))
                          if any(r["status"] == "completed" for r in sub) else None,
                          "median_speed_mm_s": float(np.median([r["speed_mm_s"] for r in sub if r["speed_mm_s"] is not None]))}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(to_jsonable({
        "provenance": prov,
        "command": "python scripts/tangency_rendered.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": machine_info(), "summary": summary, "episodes": rows, "skipped": skipped,
        "total_wall_s": time.time() - t0}), indent=2) + "\n")
    print(json.dumps(summary, indent=1))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
