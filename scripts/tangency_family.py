"""The tangency benchmark (issue 10): random contour families on the kinematic plant.

Families (``stereo_servo.family``): ``closed`` (circles and ellipses of 30-90 mm, plane normals
up to 60° from the viewing axis), ``knot`` (trefoils whose images cross themselves), ``line``
(half of them 5-15° from an epipolar plane), ``spline`` (open) and, with ``--polyline N``,
``polyline`` (straight segments meeting at corners: closed polygons and open chains), each with the exact model
(the rig of scenes/circle.toml) and the 20°-rotated one (scenes/circle_rotated.toml: true cameras
verged 20° inwards, G_q parallel). Ideal measurements unless ``--noise-px``. The controller is
the scene's (k = 20, v_max = 50 mm/s, ε = 0.01 mm) with ``--set`` overrides of its fields.

    python scripts/tangency_family.py                       # the recorded JSON
    python scripts/tangency_family.py --closed 20 --quick   # a smoke run
    python scripts/tangency_family.py --set pairing=frontier -o /tmp/frontier.json
    python scripts/tangency_family.py --controller chang_adaptive -o docs/results/tangency_adaptive.json
    python scripts/tangency_family.py --closed 0 --knot 0 --line 0 --spline 0 --polyline 30 -o docs/results/polyline.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from stereo_servo.episode import controller_config
from stereo_servo.family import make_family, run_case, summarize, summary_lines
from stereo_servo.scene import load_scene, parse_override

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--closed", type=int, default=200, help="closed contours per model")
    ap.add_argument("--knot", type=int, default=10)
    ap.add_argument("--line", type=int, default=30)
    ap.add_argument("--spline", type=int, default=20)
    ap.add_argument("--polyline", type=int, default=0,
                    help="polylines with corners per model (closed polygons and open chains; recorded apart: "
                         "docs/results/polyline.json)")
    ap.add_argument("--noise-px", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--controller", default="chang", metavar="KIND",
                    help="controller.kind to run (default chang; e.g. chang_adaptive)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a ControllerConfig field (e.g. pairing=frontier); with --controller "
                         "another kind, a key of its [controller] table")
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "results" / "tangency.json")
    ap.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"), default=None,
                    help="the rigs' image size [px] (default: the shipped scenes'); ε and the pixel noise stay in pixels of it")
    ap.add_argument("--quick", action="store_true", help="do not write the JSON")
    args = ap.parse_args(argv)
    from stereo_servo.provenance import provenance

    # the tree as it is when the run starts (a recorded result's provenance)
    prov = provenance("python scripts/tangency_family.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))
    over = [f"rig.resolution=[{args.resolution[0]},{args.resolution[1]}]"] if args.resolution else []
    rigs = {}
    for model, name in (("exact", "circle"), ("rotated", "circle_rotated")):
        sc = load_scene(name, over)
        rigs[model] = (sc.rig, sc.model_rig)
    cfg = controller_config(load_scene("circle", over))
    kind, settings = None, None
    if args.controller == "chang":
        fields = {f.name: f for f in dataclasses.fields(cfg)}
        for item in args.set:
            key, val = parse_override(item)  # TOML values, as the scene's --set (true/false, numbers, bare strings)
            if key not in fields:
                ap.error(f"--set {item}: unknown ControllerConfig field {key!r}; allowed: {', '.join(fields)}")
            if isinstance(getattr(cfg, key), float) and isinstance(val, int) and not isinstance(val, bool):
                val = float(val)
            cfg = dataclasses.replace(cfg, **{key: val})
    else:
        # Another kind: circle.toml's [controller] table with that kind and the --set keys, checked
        # as a scene's are (a bad key names the kind's allowed keys).
        sc = load_scene("circle", [*over, f"controller.kind={args.controller}", *(f"controller.{a}" for a in args.set)])
        kind = args.controller
        settings = {k: v for k, v in sc.settings["controller"].items() if k != "kind"}
        cfg = controller_config(sc)
    rows = []
    t0 = time.time()
    for fam in ("closed", "knot", "line", "spline", "polyline"):
        n = getattr(args, fam)
        for case in make_family(fam, n, rigs, seed=args.seed):
            row = run_case(case, rigs, cfg, noise_px=args.noise_px, controller=kind, settings=settings)
            rows.append(row)
            if row["false_completion"]:
                print(f"  false completion: {fam} #{case.index} {case.model}: {case.description}, "
                      f"p95 {row['p95_mm']}, coverage {row['coverage']:.3f}", flush=True)
    groups = {}
    for fam in ("closed", "knot", "line", "spline", "polyline"):
        for model in rigs:
            sel = [r for r in rows if r["family"] == fam and r["model"] == model]
            if sel:
                groups[f"{fam}/{model}"] = summarize(sel)
    print("\n".join(summary_lines(groups, "family")))
    print(f"{len(rows)} episodes in {time.time() - t0:.0f} s")
    if not args.quick:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        cmd = "python scripts/tangency_family.py" + "".join(f" {a}" for a in (argv if argv is not None else sys.argv[1:]))
        args.output.write_text(json.dumps({"provenance": prov, "command": cmd, "controller_kind": args.controller,
                                           "controller": dataclasses.asdict(cfg) if kind is None else settings,
                                           "noise_px": args.noise_px, "resolution": list(rigs["exact"][0].cameras[0].resolution), "summary": groups, "episodes": rows}, indent=1) + "\n")
        print(f"written {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
