"""The tangency family on rigs that no shipped scene uses, on the kinematic plant.

The family of ``scripts/tangency_family.py`` (``stereo_servo.family``: closed circles and
ellipses, lines, open splines, trefoil knots) drawn for each rig of
``stereo_servo.family.other_rigs``: a diagonal baseline, a vertical one, and a wide verged pair
off to one side, each with the exact model and with a small calibration error on both cameras
(2°, 3 %, 5 mm, 4 px). The controller is circle.toml's (k = 20, v_max = 50 mm/s, ε = 0.01 mm).
What it answers: on a rig the code was never tuned on, how often does the tip follow within
0.5 mm, and is any traversal falsely called ``completed``?

    python scripts/rig_family.py                   # the recorded JSON (docs/results/rigs.json)
    python scripts/rig_family.py --closed 5 --quick
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from stereo_servo.episode import controller_config
from stereo_servo.family import OTHER_RIG_NAMES, make_family, other_rigs, run_case, summarize, summary_lines
from stereo_servo.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--closed", type=int, default=30, help="closed contours per rig and model")
    ap.add_argument("--knot", type=int, default=3)
    ap.add_argument("--line", type=int, default=8)
    ap.add_argument("--spline", type=int, default=8)
    ap.add_argument("--rigs", nargs="+", default=list(OTHER_RIG_NAMES), choices=OTHER_RIG_NAMES)
    ap.add_argument("--seed", type=int, default=7, help="the family's seed (the shipped rigs' benchmark uses 0)")
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "results" / "rigs.json")
    ap.add_argument("--quick", action="store_true", help="do not write the JSON")
    args = ap.parse_args(argv)
    from stereo_servo.provenance import provenance

    # the tree as it is when the run starts (a recorded result's provenance)
    prov = provenance("python scripts/rig_family.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))
    cfg = controller_config(load_scene("circle"))
    rows, t0 = [], time.time()
    for name in args.rigs:
        rigs = other_rigs(name)
        for fam in ("closed", "knot", "line", "spline"):
            for case in make_family(fam, getattr(args, fam), rigs, seed=args.seed):
                row = {"rig": name, **run_case(case, rigs, cfg)}
                rows.append(row)
                if row["false_completion"]:
                    print(f"  false completion: {name} {fam} #{case.index} {case.model}: {case.description}, "
                          f"p95 {row['p95_mm']}, coverage {row['coverage']:.3f}", flush=True)
    groups = {}
    for name in args.rigs:
        for model in ("exact", "approx"):
            for fam in ("closed", "knot", "line", "spline"):
                sel = [r for r in rows if r["rig"] == name and r["family"] == fam and r["model"] == model]
                if sel:
                    groups[f"{name}/{model}/{fam}"] = summarize(sel)
    print("\n".join(summary_lines(groups, "rig/model/family")))
    print(f"{len(rows)} episodes in {time.time() - t0:.0f} s")
    if not args.quick:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        cmd = "python scripts/rig_family.py" + "".join(f" {a}" for a in (argv if argv is not None else sys.argv[1:]))
        args.output.write_text(json.dumps({"provenance": prov, "command": cmd, "controller": dataclasses.asdict(cfg), "seed": args.seed,
                                           "summary": groups, "episodes": rows}, indent=1) + "\n")
        print(f"written {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
