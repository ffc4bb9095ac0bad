"""The closed-loop accuracy benchmark: every shipped line/circle/helix scene, exact calibration
and 20°-inwards cameras, rendered images at the scenes' resolution (1280×960 as shipped), OpenCV segmentation, the dynamic UR5.

    python scripts/accuracy_table.py                      # table + docs/results/accuracy.json
    python scripts/accuracy_table.py --scenes circle --set controller.k=10

Prints a Markdown table (the README's) of time to contact, following error p95/max after
contact, mean speed along the contour, coverage within 1 mm and wall time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from stereo_servo.provenance import provenance  # noqa: E402
from stereo_servo.bench import machine_info
from stereo_servo.episode import run_episode
from stereo_servo.records import to_jsonable
from stereo_servo.robot import REPO_ROOT

SCENES = ["line", "line_rotated", "circle", "circle_rotated", "helix", "helix_rotated",
          "circle_tilted", "ellipse_tilted", "knot", "circle_panda"]
#: Scenes whose model error is not the exact / 20°-inwards pair, and what it is.
CALIBRATION = {"ellipse_tilted": "focal ±2%, position 5 mm, roll 1°"}


def row(name: str, m: dict) -> str:
    fe = m.get("following_error_mm") or {}
    calib = CALIBRATION.get(name, "20° inwards" if name.endswith("_rotated") else "exact")
    def f(v, fmt):
        return format(v, fmt) if v is not None else "—"
    return (f"| {name.removesuffix('_rotated')} | {calib} | {m['status']}{' (false)' if m.get('false_completion') else ''} | {f(m.get('time_to_contact_s'), '.2f')} | "
            f"{f(fe.get('p95'), '.2f')} | {f(fe.get('max'), '.2f')} | {f(m.get('mean_speed_mm_s'), '.1f')} | "
            f"{100 * m['coverage']:.1f}% | {m['wall_s']:.1f} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", default=SCENES)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("-o", "--output", type=Path, default=REPO_ROOT / "docs" / "results" / "accuracy.json")
    args = ap.parse_args(argv)
    # the tree as it is when the run starts (a recorded result's provenance)
    prov = provenance("python scripts/accuracy_table.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))
    lines = ["| contour | calibration | status | contact [s] | p95 [mm] | max [mm] | speed [mm/s] | coverage | wall [s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    print("\n".join(lines), flush=True)
    results = {}
    t0 = time.time()
    for name in args.scenes:
        r = run_episode(name, overrides=args.set, video=False, figure=False)
        m = {k: v for k, v in r.metrics.items() if k not in ("settings", "traceback")}
        results[name] = m
        lines.append(row(name, m))
        print(lines[-1], flush=True)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(to_jsonable({
        "provenance": prov,
        "command": "python scripts/accuracy_table.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": machine_info(),
        "overrides": args.set, "results": results, "table": "\n".join(lines), "total_wall_s": time.time() - t0,
    }), indent=2) + "\n")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
