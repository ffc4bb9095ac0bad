"""The Monte Carlo comparison (issue 28): every controller kind under joint random calibration
errors (:mod:`stereo_servo.monte_carlo`), on the sweep engine; writes
docs/results/monte_carlo.json (with its provenance) and docs/figures/monte_carlo_ecdf*.png.

    python scripts/monte_carlo.py                          # 40 draws × 5 scenes per controller on the plant
    python scripts/monte_carlo.py --rendered 8 --rendered-controllers chang_paper chang
    python scripts/monte_carlo.py --samples 4 --rendered 0 -o /tmp/mc.json --figures /tmp
    python scripts/monte_carlo.py --exact-model-controllers          # without pbvs's exact-model part

A sweep directory per part is kept under ``--work`` (``--resume`` there continues a run).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from stereo_servo.monte_carlo import CONTROLLERS, MAGNITUDES, SCENES, ecdf_figure, spec, summarize  # noqa: E402
from stereo_servo.provenance import provenance  # noqa: E402
from stereo_servo.records import write_json  # noqa: E402
from stereo_servo.robot import REPO_ROOT  # noqa: E402
from stereo_servo.sweeps import prepare, sweep  # noqa: E402


def _rows(df) -> list[dict]:
    out = []
    for r in df.to_dict("records"):
        p95 = r.get("following_error_mm.p95")
        out.append({"controller": r["controller.kind"], "scene": r["scene"], "episode_id": r["episode_id"],
                    "status": r["status"],
                    "p95_mm": None if p95 is None or (isinstance(p95, float) and math.isnan(p95)) else float(p95),
                    "coverage": r.get("coverage"), "speed_mm_s": r.get("mean_speed_mm_s"),
                    "false_completion": bool(r.get("false_completion")), "error": r.get("error"),
                    "wall_s": r.get("wall_s"), "plant_noise_px": r.get("episode.plant_noise_px")})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=40, help="joint draws per scene on the plant (default 40: 200 per controller)")
    ap.add_argument("--controllers", nargs="*", default=list(CONTROLLERS))
    ap.add_argument("--rendered", type=int, default=8, help="draws per scene rendered (default 8: 40 per controller)")
    ap.add_argument("--rendered-controllers", nargs="*", default=["chang_paper", "chang"])
    ap.add_argument("--exact-model-controllers", nargs="*", default=["pbvs"],
                    help="also run these on the plant with the exact model (only the pixel noise drawn): "
                         "the part 'plant_exact_model', the calibrated upper bound")
    ap.add_argument("--workers", type=int, default=min(os.cpu_count() or 1, 2))
    ap.add_argument("--work", type=Path, default=Path("sweeps") / "monte_carlo")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--note", default=None,
                    help="a line stored with the provenance: with --resume, say where the rows it kept were run "
                         "(their commit) and why they still hold")
    ap.add_argument("-o", "--output", type=Path, default=REPO_ROOT / "docs" / "results" / "monte_carlo.json")
    ap.add_argument("--figures", type=Path, default=REPO_ROOT / "docs" / "figures")
    args = ap.parse_args(argv)
    prov = provenance("python scripts/monte_carlo.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))
    if args.note:
        prov["note"] = args.note
    t0 = time.time()
    parts = {"plant": spec(args.samples, controllers=args.controllers)}
    if args.exact_model_controllers:
        parts["plant_exact_model"] = spec(args.samples, controllers=args.exact_model_controllers, exact_model=True)
    if args.rendered:
        parts["rendered"] = spec(args.rendered, controllers=args.rendered_controllers, rendered=True)
    doc = {"provenance": prov, "magnitudes": {k: {"bound": b, "what": w} for k, (b, w) in MAGNITUDES.items()},
           "scenes": list(SCENES), "specs": parts, "summary": {}, "rows": {}, "wall_s": {}, "ran": {}}
    args.figures.mkdir(parents=True, exist_ok=True)
    for part, sp in parts.items():
        t = time.time()
        df = sweep(sp, args.work / part, workers=args.workers, resume=args.resume, progress=True, figures=False)
        ids = {ep.episode_id for ep in prepare(sp)}  # a resumed directory may hold other draws' rows too
        rows = [r for r in _rows(df) if r["episode_id"] in ids]
        if len(rows) != len(ids):
            raise SystemExit(f"{part}: {len(rows)} rows for {len(ids)} episodes of the spec")
        by = {k: [r for r in rows if r["controller"] == k] for k in sp["grid"]["controller.kind"]}
        doc["rows"][part] = rows
        doc["summary"][part] = {k: summarize(v) for k, v in by.items()}
        doc["wall_s"][part] = time.time() - t
        # per controller, how many of its rows this run ran (the rest a --resume kept)
        ran = set(df.attrs.get("ran", [])) & ids
        doc["ran"][part] = {k: sum(r["episode_id"] in ran for r in v) for k, v in by.items()}
        n = sp["random"]["samples"] * len(sp["scenes"])
        ecdf_figure(by, args.figures / f"monte_carlo_ecdf_{part}.png",
                    f"p95 under joint calibration errors, {part} ({n} draws per controller)")
        for k, s in doc["summary"][part].items():
            print(f"{part} {k}: n={s['n']} completed {s['completed']} ({100 * s['completion_rate']:.0f}%), "
                  f"false {s['false_completions']}, p95 median {s['p95_mm_median']}, p90 {s['p95_mm_p90']}", flush=True)
    doc["total_wall_s"] = time.time() - t0
    write_json(args.output, doc)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
