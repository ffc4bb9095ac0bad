"""The ablation (issue 27): ``chang_paper``, ``chang`` and ``chang`` with each layer switched off
in turn, on the plant family (exact and 20° rotated), a held-out draw of it, and a rendered
subset; writes docs/results/ablation.json (with its provenance) for the README's table.

    python scripts/ablation.py                                   # the recorded JSON (2 processes)
    python scripts/ablation.py --closed 4 --knot 1 --line 2 --spline 1 --held-out 0 --rendered 0 -o /tmp/a.json
    python scripts/ablation.py --variants chang_paper chang      # some rows only
    python scripts/ablation.py --variants "chang + arm_jacobian" -o /tmp/a.json
    python scripts/ablation.py --merge /tmp/a.json               # its rows into the recorded JSON

The variants and the columns are :mod:`stereo_servo.ablation`'s. The cases are the same for
every variant (the family is seeded), so the rows are a paired comparison.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco (the rendered rows)

from stereo_servo.ablation import SCENES, VARIANTS, plant_row, rendered_row, summarize  # noqa: E402
from stereo_servo.provenance import provenance  # noqa: E402
from stereo_servo.records import write_json  # noqa: E402
from stereo_servo.robot import REPO_ROOT  # noqa: E402

GROUPS = ("plant", "held_out", "rendered")


@lru_cache(maxsize=None)
def _rigs():
    from stereo_servo.scene import load_scene

    return {m: (load_scene(s).rig, load_scene(s).model_rig) for m, s in SCENES.items()}


@lru_cache(maxsize=None)
def _config():
    from stereo_servo.episode import controller_config
    from stereo_servo.scene import load_scene

    return controller_config(load_scene("circle"))


@lru_cache(maxsize=None)
def _cases(family: str, n: int, seed: int):
    from stereo_servo.family import make_family

    return {(c.index, c.model): c for c in make_family(family, n, _rigs(), seed=seed)}


def _task(args) -> dict:
    vi, group, family, n, seed, index, model = args
    variant = VARIANTS[vi]
    case = _cases(family, n, seed)[(index, model)]
    t0 = time.perf_counter()
    try:
        row = rendered_row(variant, case) if group == "rendered" else plant_row(variant, case, _rigs(), _config())
    except Exception as exc:  # noqa: BLE001 - a failing episode is a row with its reason
        row = {"family": family, "index": index, "model": model, "status": "error", "error": f"{type(exc).__name__}: {exc}",
               "p95_mm": None, "max_mm": None, "speed_mm_s": None, "coverage": None, "false_completion": False,
               "false_alarm": False}
    row.update(variant=variant.name, group=group, task_s=time.perf_counter() - t0)
    return row


def _rendered_cases(n_per_model: int, seed: int) -> list[tuple[str, int, int, str]]:
    """The first reachable closed curves, lines and splines of the family (half, a third, a
    sixth of ``n_per_model``), per model: (family, n drawn, index, model)."""
    from stereo_servo.errors import StereoServoError
    from stereo_servo.family import case_scene

    want = {"closed": max(n_per_model // 2, 1), "line": max(n_per_model // 3, 1)}
    want["spline"] = max(n_per_model - want["closed"] - want["line"], 0)
    out = []
    for family, k in want.items():
        n = 4 * k + 4
        for model in SCENES:
            got = 0
            for (index, m), case in sorted(_cases(family, n, seed).items()):
                if m != model or got >= k:
                    continue
                try:
                    case_scene(case, SCENES[model]).start  # the arm reaches the start and the contour
                except StereoServoError:
                    continue
                out.append((family, n, index, model))
                got += 1
    return out


def merge(run_path: Path, into: Path) -> int:
    """Put a run's variants into the recorded ablation (same cases: refused otherwise), in the
    table's order; the recorded JSON keeps its own provenance and lists each merged variant's
    under ``merged``."""
    import json

    base, run = json.loads(into.read_text()), json.loads(run_path.read_text())
    key = lambda r: (r["group"], r["family"], r["index"], r["model"])  # noqa: E731
    cases = {key(r) for r in base["rows"] if r["variant"] == base["variants"][0]["name"]}
    names = [v["name"] for v in run["variants"]]
    for name in names:
        got = {key(r) for r in run["rows"] if r["variant"] == name}
        if got != cases:
            raise SystemExit(f"{run_path}: variant {name!r} ran {len(got)} cases, not the {len(cases)} of {into}; "
                             "run it with the recorded JSON's case counts")
    order = [v.name for v in VARIANTS]
    variants = {v["name"]: v for v in base["variants"]} | {v["name"]: v for v in run["variants"]}
    base["variants"] = sorted(variants.values(), key=lambda v: order.index(v["name"]))
    base["rows"] = [r for r in base["rows"] if r["variant"] not in names] + run["rows"]
    base["summary"] = {v["name"]: (run["summary"] if v["name"] in names else base["summary"])[v["name"]]
                       for v in base["variants"]}
    # the recorded run's wall time stays its own; each merged variant's run keeps its own
    base.setdefault("merged", {}).update({name: {**run["provenance"], "wall_s": run["total_wall_s"],
                                                 "episodes": len(run["rows"])} for name in names})
    write_json(into, base)
    print(f"merged {', '.join(names)} from {run_path} into {into}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--closed", type=int, default=30, help="closed contours per model (plant)")
    ap.add_argument("--knot", type=int, default=6)
    ap.add_argument("--line", type=int, default=20)
    ap.add_argument("--spline", type=int, default=10)
    ap.add_argument("--held-out", type=int, default=26, help="contours per model of the held-out draw (seed 1)")
    ap.add_argument("--rendered", type=int, default=20,
                    help="rendered contours per model (half closed curves, a third lines, the rest splines)")
    ap.add_argument("--variants", nargs="*", default=None, help="variant names (default: all)")
    ap.add_argument("--workers", type=int, default=min(os.cpu_count() or 1, 2))
    ap.add_argument("-o", "--output", type=Path, default=REPO_ROOT / "docs" / "results" / "ablation.json")
    ap.add_argument("--merge", type=Path, default=None, metavar="RUN",
                    help="run nothing: put RUN's variants (a run of the same cases) into -o, replacing theirs, "
                         "each merged variant's own provenance kept under 'merged'")
    args = ap.parse_args(argv)
    if args.merge is not None:
        return merge(args.merge, args.output)
    # the tree as it is when the run starts (files edited while it runs are not its code)
    prov = provenance("python scripts/ablation.py " + " ".join(sys.argv[1:] if argv is None else argv))
    names = [v.name for v in VARIANTS]
    chosen = args.variants or names
    bad = [v for v in chosen if v not in names]
    if bad:
        ap.error(f"unknown variants {bad}; allowed: {', '.join(names)}")
    vis = [names.index(v) for v in chosen]
    cases: list[tuple[str, str, int, int, int, str]] = []
    for family in ("closed", "knot", "line", "spline"):
        n = getattr(args, family)
        for (index, model) in sorted(_cases(family, n, 0)) if n else ():
            cases.append(("plant", family, n, 0, index, model))
    if args.held_out:
        h = args.held_out
        mix = {"closed": h // 2, "knot": max(h // 13, 1), "line": h // 3}
        mix["spline"] = max(h - sum(mix.values()), 0)
        for family, n in mix.items():
            for (index, model) in sorted(_cases(family, n, 1)) if n else ():
                cases.append(("held_out", family, n, 1, index, model))
    if args.rendered:
        for family, n, index, model in _rendered_cases(args.rendered, 0):
            cases.append(("rendered", family, n, 0, index, model))
    tasks = [(vi, group, family, n, seed, index, model) for vi in vis
             for group, family, n, seed, index, model in cases]
    # the slow rendered tasks first, so the two processes finish together
    tasks.sort(key=lambda t: t[1] != "rendered")
    t0 = time.time()
    rows = []
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for i, row in enumerate(pool.map(_task, tasks, chunksize=1)):
            rows.append(row)
            if (i + 1) % 50 == 0 or row["group"] == "rendered":
                print(f"{i + 1}/{len(tasks)} {time.time() - t0:.0f} s: {row['variant']} {row['group']} {row['family']}"
                      f"{row['index']} {row['model']} {row['status']} p95={row['p95_mm']}", flush=True)
    summary = {name: {g: summarize([r for r in rows if r["variant"] == name and r["group"] == g])
                      for g in GROUPS if any(r["group"] == g for r in rows)}
               for name in chosen}
    for name, groups in summary.items():
        if "plant" in groups:
            for model in SCENES:
                groups[f"plant_{model}"] = summarize(
                    [r for r in rows if r["variant"] == name and r["group"] == "plant" and r["model"] == model])
    write_json(args.output, {
        "provenance": prov,
        "variants": [{"name": VARIANTS[i].name, "kind": VARIANTS[i].kind, "layers": VARIANTS[i].layers} for i in vis],
        "summary": summary, "rows": rows, "total_wall_s": time.time() - t0})
    for name, groups in summary.items():
        print(name, {g: (s["n"], s["completed"], s["false_completions"], s["false_alarms"],
                         None if s["p95_mm_median"] is None else round(s["p95_mm_median"], 3)) for g, s in groups.items()})
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
