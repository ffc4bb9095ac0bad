"""Sweep throughput on this machine (issue 13): episodes per minute with 1 and 2 Dask workers,
for ``--plant`` episodes and for rendered closed-loop episodes, and the scheduler's overhead.

Plant: 16 episodes (circle and circle_rotated × a ladder of 8 left-camera rotation errors,
0-17.5°, whole episodes: they end when the circle is completed, within the scenes' 30 s), in-process without Dask, then on a LocalCluster of 1 and of 2 worker
processes. Closed loop: 4 rendered episodes of ``closed_s`` seconds, on 1 and 2 workers, and on
2 workers with ``LP_NUM_THREADS=1`` (llvmpipe's render threads: by default each process starts
one per core, so two workers on two cores oversubscribe them).

Overhead per episode = (workers × elapsed − Σ the tasks' own wall time) / episodes: everything
Dask adds between the first submission and the last result (scheduling, transfers, idle workers
waiting for the next task, the client writing rows); the cluster's start-up is reported apart.
``task_cpu_share`` (the tasks' CPU time over their wall time) and ``cores_used`` (their CPU time
over the elapsed time) tell Dask's overhead from a CPU shared with other processes: on a busy
2-core machine two workers get less than two cores, whatever the scheduler does.

    python scripts/bench_sweep.py                    # writes docs/results/sweep.json
    python scripts/bench_sweep.py --quick -o /tmp/sweep.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("STEREO_SERVO_NO_VIDEO", "1")

ROOT = Path(__file__).resolve().parents[1]


def plant_spec(duration_s: float, n_rot: int) -> dict:
    spec = {"scenes": ["circle", "circle_rotated"], "seeds": [0], "plant": True,
            "grid": {"model_error.left.rotation_deg": [float(2.5 * i) for i in range(n_rot)]}}
    if duration_s > 0:
        spec["set"] = {"episode.duration_s": duration_s}
    return spec


def closed_spec(duration_s: float, n: int) -> dict:
    return {"scenes": ["circle"], "seeds": list(range(n)), "set": {"episode.duration_s": duration_s}}


def run_on_cluster(spec: dict, workers: int, env: dict | None = None) -> dict:
    from stereo_servo import sweeps as sw

    t0 = time.perf_counter()
    client = sw.local_client(workers, env=env)
    startup = time.perf_counter() - t0
    try:
        with tempfile.TemporaryDirectory() as d:
            df = sw.sweep(spec, d, client, figures=False)
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
    t = df.attrs["timing"]
    n, el, task = t["episodes"], t["elapsed_s"], t["task_s"]
    overhead = (workers * el - task) / n
    # CPU time / wall time of the tasks: 1 when each worker had a core to itself; below 1 the
    # workers waited for the CPU (each other, llvmpipe's threads, or other processes). And the
    # cores the episodes actually got: their CPU time over the elapsed time (2 at best here).
    return {"workers": workers, "env": env or {}, "episodes": n, "errors": int((df["status"] == "error").sum()),
            "cluster_startup_s": round(startup, 3), "elapsed_s": round(el, 3),
            "episodes_per_min": round(60 * n / el, 1), "task_s_mean": round(task / n, 4),
            "overhead_per_episode_s": round(overhead, 4), "overhead_fraction": round(overhead / (task / n), 4),
            "task_cpu_share": round(t["cpu_s"] / task, 3), "cores_used": round(t["cpu_s"] / el, 3),
            "gl_renderer": sorted({str(x) for x in df["gl_renderer"]})}


def run_in_process(spec: dict) -> dict:
    from stereo_servo import sweeps as sw

    eps = sw.prepare(spec)
    t0 = time.perf_counter()
    for ep in eps:
        sw.run_task(ep.task())
    el = time.perf_counter() - t0
    return {"workers": 0, "episodes": len(eps), "elapsed_s": round(el, 3), "episodes_per_min": round(60 * len(eps) / el, 1),
            "task_s_mean": round(el / len(eps), 4)}


def readme_paragraph(d: dict) -> str:
    """The README's throughput paragraph from a recorded JSON (wrapped at 96 columns)."""
    import textwrap

    return textwrap.fill(_paragraph(d), width=96, break_on_hyphens=False)


def _paragraph(d: dict) -> str:
    p, c = d["plant"], d["closed_loop"]
    p1, p2, c1, c2, c3 = p["workers_1"], p["workers_2"], c["workers_1"], c["workers_2"], c["workers_2_lp1"]
    return (
        f"Throughput (`python scripts/bench_sweep.py`, recorded in `docs/results/sweep.json`; this 2-core machine "
        f"was shared with other jobs, 1-min load {d['load_1min_start']} → {d['load_1min_end']}): **plant**, 16 whole "
        f"episodes (circle and circle_rotated × 8 left-camera rotation errors; {p1['task_s_mean']:.2f} s each on 1 "
        f"worker), {p1['episodes_per_min']:.0f} episodes/min on 1 "
        f"worker and {p2['episodes_per_min']:.0f} on 2, **{p['speedup_2_vs_1']:.2f}×** (goal ≥ 1.8×: "
        f"{'met' if p['speedup_2_vs_1'] >= 1.8 else 'missed'}); in-process without Dask "
        f"{p['in_process']['episodes_per_min']:.0f}/min (the runs differ by the CPU they got). Dask's overhead per episode is "
        f"{1e3 * p2['overhead_per_episode_s']:.0f} ms, {100 * p2['overhead_fraction']:.1f}% of an episode on 2 "
        f"workers ({100 * p1['overhead_fraction']:.1f}% on 1; goal < 5%: "
        f"{'met' if p2['overhead_fraction'] < 0.05 else 'missed'}). What limits the speed-up is the CPU the "
        f"workers got, not the scheduler: the episodes' CPU time over the elapsed time was {p1['cores_used']:.2f} "
        f"cores with 1 worker and {p2['cores_used']:.2f} with 2 ({p2['cores_used'] / p1['cores_used']:.2f}× the "
        f"CPU), and per core received 2 workers ran {p2['episodes_per_min'] / p2['cores_used']:.0f} episodes per "
        f"core-minute against {p1['episodes_per_min'] / p1['cores_used']:.0f} for 1. **Closed loop** ({d['closed_loop']['episode_s']:g}-s rendered episodes): "
        f"{c1['episodes_per_min']:.0f}/min on 1 worker, {c2['episodes_per_min']:.0f} on 2 "
        f"({c['speedup_2_vs_1']:.2f}×; {c1['cores_used']:.2f} → {c2['cores_used']:.2f} cores used; with 4 episodes the "
        f"overhead, {100 * c2['overhead_fraction']:.0f}%, is mostly the last episode's worker waiting alone), {c3['episodes_per_min']:.0f} on 2 with "
        f"`LP_NUM_THREADS=1` ({c['speedup_2_lp1_vs_1']:.2f}×): llvmpipe renders on the CPU, so two workers' "
        f"renderers compete for the same two cores with the physics, the vision and the controller; one render "
        f"thread per worker did not help in this run. With a GPU, EGL would take the rendering off the CPU (not "
        f"measured here: the `gl_renderer` column shows which renderer each row had)."
    )


def load() -> float:
    return round(os.getloadavg()[0], 2)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plant-s", type=float, default=0.0, help="plant episode length [s] (default: the scene's)")
    ap.add_argument("--closed-s", type=float, default=2.0, help="closed-loop episode length [s] (default 2)")
    ap.add_argument("--quick", action="store_true", help="fewer episodes (a smoke run)")
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "results" / "sweep.json")
    ap.add_argument("--readme", type=Path, metavar="JSON", help="print the README's paragraph from a recorded JSON")
    args = ap.parse_args(argv)
    from stereo_servo.provenance import provenance

    # the tree as it is when the run starts (a recorded result's provenance)
    prov = provenance("python scripts/bench_sweep.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv)))
    if args.readme:
        print(readme_paragraph(json.loads(args.readme.read_text())))
        return 0
    import mujoco

    n_rot, n_closed = (2, 2) if args.quick else (8, 4)
    out: dict = {"command": "python scripts/bench_sweep.py" + "".join(f" {a}" for a in (argv if argv is not None else sys.argv[1:])),
                 "machine": {"cpu": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                             "python": platform.python_version(), "mujoco": mujoco.__version__,
                             "MUJOCO_GL": os.environ.get("MUJOCO_GL")},
                 "load_1min_start": load()}
    ps, cs = plant_spec(args.plant_s, n_rot), closed_spec(args.closed_s, n_closed)
    plant = {"episode_s": args.plant_s, "in_process": run_in_process(ps)}
    for w in (1, 2):
        plant[f"workers_{w}"] = run_on_cluster(ps, w)
        print(f"plant, {w} worker(s): {plant[f'workers_{w}']}", flush=True)
    plant["speedup_2_vs_1"] = round(plant["workers_2"]["episodes_per_min"] / plant["workers_1"]["episodes_per_min"], 3)
    plant["goal_speedup"] = 1.8
    plant["goal_overhead_fraction"] = 0.05
    out["plant"] = plant
    closed = {"episode_s": args.closed_s}
    for name, w, env in (("workers_1", 1, None), ("workers_2", 2, None), ("workers_2_lp1", 2, {"LP_NUM_THREADS": "1"})):
        closed[name] = run_on_cluster(cs, w, env)
        print(f"closed loop, {name}: {closed[name]}", flush=True)
    closed["speedup_2_vs_1"] = round(closed["workers_2"]["episodes_per_min"] / closed["workers_1"]["episodes_per_min"], 3)
    closed["speedup_2_lp1_vs_1"] = round(closed["workers_2_lp1"]["episodes_per_min"] / closed["workers_1"]["episodes_per_min"], 3)
    out["closed_loop"] = closed
    out["load_1min_end"] = load()
    print(f"plant: {plant['workers_1']['episodes_per_min']} → {plant['workers_2']['episodes_per_min']} episodes/min "
          f"({plant['speedup_2_vs_1']}×), overhead {100 * plant['workers_2']['overhead_fraction']:.1f}% of an episode; "
          f"closed loop: {closed['workers_1']['episodes_per_min']} → {closed['workers_2']['episodes_per_min']} "
          f"({closed['speedup_2_vs_1']}×), LP_NUM_THREADS=1: {closed['workers_2_lp1']['episodes_per_min']} "
          f"({closed['speedup_2_lp1_vs_1']}×)")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps({"provenance": prov, **out}, indent=2) + "\n")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
