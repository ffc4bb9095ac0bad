"""The resolution study (issue 11): the closed-loop accuracy table at 640×480 and at 1280×960
(the sensor unchanged, so half the pixel size, and the ROI window scaled with the width), at
640×480 with full frames (``render.roi = false``), the agreement check of the two paths, and at
640×480 with the start tip moved 1 µm, the closed loop's own sensitivity to a change in the
measurements as small as the ROI path's.

    python scripts/resolution_study.py                    # all three, docs/results/resolution.json
    python scripts/resolution_study.py --scenes circle line --configs roi_640 roi_1280

All configurations run in one process, so they run the same code (the controller is imported
once), one scene after the other per configuration; the JSON is rewritten after every episode.
The table rows are those of scripts/accuracy_table.py.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

from stereo_servo.bench import machine_info
from stereo_servo.episode import run_episode
from stereo_servo.records import write_json
from stereo_servo.robot import REPO_ROOT

_spec = importlib.util.spec_from_file_location("accuracy_table", Path(__file__).with_name("accuracy_table.py"))
accuracy_table = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(accuracy_table)

def _start_moved(name: str) -> list[str]:
    """The scene's start tip moved 1 µm along x: the loop's own sensitivity to a measurement
    change of ~0.001 px, the size of the ROI path's (see agreement)."""
    from stereo_servo.scene import load_scene

    tip = load_scene(name).settings["arm"]["initial_tip_m"]
    return [R640, f"arm.initial_tip_m=[{tip[0] + 1e-6!r},{tip[1]!r},{tip[2]!r}]"]


R640 = "rig.resolution=[640,480]"
# Every configuration names its resolution: the study does not depend on the shipped default
# (1280×960 since the knot's capture holds there; 640×480 before).
CONFIGS = {
    "full_640": ("640×480, full frames (render.roi = false)", [R640, "render.roi=false"]),
    "roi_640": ("640×480, ROI readout (64-px windows)", [R640]),
    "roi_1280": ("1280×960, ROI readout (128-px windows), the shipped default", ["rig.resolution=[1280,960]"]),
    "roi_640_moved": ("640×480, ROI readout, the start tip moved 1 µm (the loop's sensitivity)", _start_moved),
}
HEADER = ["| contour | calibration | status | contact [s] | p95 [mm] | max [mm] | speed [mm/s] | coverage | wall [s] |",
          "|---|---|---|---|---|---|---|---|---|"]


def agreement(results: dict) -> dict | None:
    """Per scene, the ROI path's metrics against the full-frame path's at 640×480, and (where
    run) the ROI path's against itself with the start tip moved 1 µm."""
    def p95(m):
        return (m.get("following_error_mm") or {}).get("p95")

    a, b = results.get("full_640", {}).get("results", {}), results.get("roi_640", {}).get("results", {})
    c = results.get("roi_640_moved", {}).get("results", {})
    out = {}
    for name in a.keys() & b.keys():
        pa, pb = p95(a[name]), p95(b[name])
        out[name] = {
            "status": [a[name]["status"], b[name]["status"]],
            "p95_diff_mm": (pb - pa) if pa is not None and pb is not None else None,
            "wall_ratio": b[name]["wall_s"] / a[name]["wall_s"],
        }
        if name in c and pb is not None and p95(c[name]) is not None:
            out[name]["p95_diff_moved_mm"] = p95(c[name]) - pb
    return out or None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", default=accuracy_table.SCENES)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--merge", action="store_true", help="keep the other configurations already in --output")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="applied to every run")
    ap.add_argument("-o", "--output", type=Path, default=REPO_ROOT / "docs" / "results" / "resolution.json")
    args = ap.parse_args(argv)
    from stereo_servo.provenance import provenance

    # the tree as it is when the run starts (a recorded result's provenance)
    prov = provenance("python scripts/resolution_study.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))
    doc = {"command": "python scripts/resolution_study.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "machine": machine_info(), "overrides": args.set, "configs": {}}
    if args.merge and args.output.exists():
        old = json.loads(args.output.read_text())
        # each configuration kept names the run it came from (a record older than this names none)
        doc["configs"] = {k: {"provenance": old.get("provenance"), **v} if "provenance" not in v else v
                          for k, v in old["configs"].items() if k not in args.configs}
        doc["command"] = old["command"] + " ; " + doc["command"]
    t0 = time.time()
    for key in args.configs:
        title, ov = CONFIGS[key]
        lines = list(HEADER)
        entry = doc["configs"][key] = {"title": title, "overrides": ov if isinstance(ov, list) else {}, "results": {},
                                       "provenance": prov}
        print(f"\n{title}\n" + "\n".join(lines), flush=True)
        for name in args.scenes:
            scene_ov = ov if isinstance(ov, list) else ov(name)
            if not isinstance(ov, list):
                entry["overrides"][name] = scene_ov
            r = run_episode(name, overrides=[*scene_ov, *args.set], video=False, figure=False)
            entry["results"][name] = {k: v for k, v in r.metrics.items() if k not in ("settings", "traceback")}
            lines.append(accuracy_table.row(name, entry["results"][name]))
            entry["table"] = "\n".join(lines)
            print(lines[-1], flush=True)
            doc["agreement_640"] = agreement(doc["configs"])
            doc["total_wall_s"] = time.time() - t0
            write_json(args.output, {"provenance": prov, **doc})
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
