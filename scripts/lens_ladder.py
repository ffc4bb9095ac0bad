"""How far a pinhole G_q carries under lens distortion: a k1 ladder on the kinematic plant.

    python scripts/lens_ladder.py [-o docs/results/lens.json]

For each scene (circle, circle_rotated, ellipse_tilted, knot, helix) and each k1 of the ladder
(both true cameras, k2 = p1 = p2 = k3 = 0), the scene runs on the kinematic plant with the ideal
sensor projecting through the lens, twice: with a pinhole G_q (``model_error.<cam>.pinhole =
true``: the lens is one more calibration error) and with the lens in G_q (the controller runs on
undistorted images). Per cell: status, false completion, p95 [mm], speed [mm/s], coverage. The
result says, per scene, the k1 nearest zero on either side at which the pinhole G_q stops
completing (a false completion counts as a failure).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from stereo_servo.metrics import false_completion, following_stats
from stereo_servo.plant import simulate_scene
from stereo_servo.provenance import provenance
from stereo_servo.records import write_json
from stereo_servo.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("circle", "circle_rotated", "ellipse_tilted", "knot", "helix")
K1 = (-0.4, -0.3, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2)


def cell(name: str, k1: float, pinhole: bool) -> dict:
    d = [k1, 0.0, 0.0, 0.0, 0.0]
    scene = load_scene(name, {"rig.camera.left.distortion": d, "rig.camera.right.distortion": d,
                              **{f"model_error.{c}.pinhole": pinhole for c in ("left", "right")}})
    run = simulate_scene(scene)
    st = following_stats(scene.contour, run.t, run.r, run.distance)
    status = run.final_status.value
    return {"scene": name, "k1": k1, "pinhole_gq": pinhole, "status": status,
            "false_completion": false_completion(status, st["p95_mm"], st["coverage"]),
            "p95_mm": st["p95_mm"], "speed_mm_s": st["speed_mm_s"], "coverage": st["coverage"]}


def limits(rows: list[dict], name: str) -> dict:
    """Per sense, the k1 nearest zero whose pinhole-G_q run did not complete truly (None: all did)."""
    ok = {r["k1"]: r["status"] == "completed" and not r["false_completion"]
          for r in rows if r["scene"] == name and r["pinhole_gq"]}
    neg = [k for k in sorted(ok, reverse=True) if k < 0 and not ok[k]]
    pos = [k for k in sorted(ok) if k > 0 and not ok[k]]
    return {"barrel": neg[0] if neg else None, "pincushion": pos[0] if pos else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "results" / "lens.json")
    args = ap.parse_args(argv)
    prov = provenance("python scripts/lens_ladder.py " + " ".join(sys.argv[1:] if argv is None else argv))
    t0 = time.perf_counter()
    rows = []
    for name in SCENES:
        for k1 in K1:
            for pinhole in (True, False):
                rows.append(cell(name, k1, pinhole))
                r = rows[-1]
                print(f"{name:15s} k1 {k1:+.2f} {'pinhole' if pinhole else 'lens   '} {r['status']:10s} "
                      f"p95 {r['p95_mm'] if r['p95_mm'] is not None else float('nan'):.3f} mm "
                      f"cov {r['coverage']:.3f}{'  FALSE' if r['false_completion'] else ''}", flush=True)
    out = {"provenance": prov, "k1": list(K1), "rows": rows,
           "pinhole_gq_fails_at": {n: limits(rows, n) for n in SCENES},
           "false_completions": int(sum(r["false_completion"] for r in rows)),
           "wall_s": time.perf_counter() - t0}
    write_json(args.output, out)
    print(f"wrote {args.output}: false completions {out['false_completions']}; "
          f"pinhole G_q fails at {out['pinhole_gq_fails_at']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
