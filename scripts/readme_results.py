"""Fill the result tables of the README and of the docs/ pages from the recorded benchmark JSON files.

    python scripts/readme_results.py            # print the tables
    python scripts/readme_results.py --write    # replace them between their markers

Sources: docs/results/paper.json (scripts/reproduce_paper.py), docs/results/accuracy.json and
accuracy_adaptive.json (scripts/accuracy_table.py), docs/results/tangency.json and
tangency_adaptive.json (scripts/tangency_family.py), tangency_rendered.json and
tangency_rendered_adaptive.json (scripts/tangency_rendered.py), the same three without the learnt epipolar
geometry (tangency_gq.json, tangency_rendered_gq.json, accuracy_gq.json: their scripts with
`--set` learn_epipolar=false, the scene key controller.learning.enabled = false), docs/results/rigs.json
(scripts/rig_family.py), docs/results/comparison.json
(scripts/compare_controllers.py), docs/results/circle.json (stereo-servo bench) and
docs/results/vision.json (scripts/bench_vision.py), docs/results/targets.json
(scripts/target_family.py; it carries its provenance, and the table refuses a file without).
"""

from __future__ import annotations

import argparse
import json
import textwrap
import sys
from pathlib import Path

import numpy as np

from stereo_servo.robot import REPO_ROOT

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scene_reference import replace_block, stale_blocks, write_blocks  # noqa: E402,F401  (one block writer for both scripts)

BENCH = REPO_ROOT / "docs" / "results"


def _load(name: str) -> dict:
    """A recorded result, ``docs/results/<name>``; refused (ValueError naming the file) without
    its provenance block."""
    from stereo_servo.provenance import check_provenance

    path = BENCH / name
    d = json.loads(path.read_text())
    check_provenance(d, str(path.relative_to(REPO_ROOT)))
    return d


def _f(v, fmt: str) -> str:
    return "—" if v is None else format(v, fmt)


def paper_table() -> str:
    rows = ["| scene | status | contact [s] | approach [mm/s] | p95 [mm] | max [mm] | speed [mm/s] | coverage |",
            "|---|---|---|---|---|---|---|---|"]
    for s in _load("paper.json")["results"]:
        rows.append(f"| {s['scene']} | {s['status']} | {_f(s.get('contact_s'), '.2f')} | {_f(s.get('approach_mm_s'), '.1f')} | "
                    f"{_f(s.get('p95_mm'), '.3f')} | {_f(s.get('max_mm'), '.3f')} | {_f(s.get('speed_mm_s'), '.1f')} | "
                    f"{_f(100 * s['coverage'] if s.get('coverage') is not None else None, '.1f')}% |")
    return "\n".join(rows)


def accuracy_table(name: str = "accuracy.json") -> str:
    return _load(name)["table"]


def tangency_table(name: str = "tangency.json") -> str:
    from stereo_servo.family import summarize

    d = _load(name)
    rows = ["| family | model | n | completed | false completions | other statuses | p95 median [mm] | p95 90th pct [mm] "
            "| p95 ≤ 0.3 / ≤ 0.5 mm | completed: worst p95 [mm] | coverage median | speed median [mm/s] |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in d["summary"]:
        fam, model = key.split("/")
        g = summarize([r for r in d["episodes"] if r["family"] == fam and r["model"] == model])
        other = ", ".join(f"{k} {v}" for k, v in g["statuses"].items() if k != "completed") or "—"
        rows.append(f"| {fam} | {model} | {g['n']} | {g['completed']} | **{g['false_completions']}** | {other} | "
                    f"{_f(g['p95_mm_median'], '.3f')} | {_f(g['p95_mm_90th'], '.3f')} | "
                    f"{100 * g['share_p95_le_0.3']:.0f}% / {100 * g['share_p95_le_0.5']:.0f}% | "
                    f"{_f(g['completed_p95_mm_max'], '.2f')} | "
                    f"{_f(100 * g['coverage_median'] if g['coverage_median'] is not None else None, '.1f')}% | "
                    f"{_f(g['speed_mm_s_median'], '.1f')} |")
    rows += ["", f"`{d['command']}`, noise {d['noise_px']} px: {sum(g['n'] for g in d['summary'].values())} episodes."]
    return "\n".join(rows)


def _verdict(targets: dict, key: str) -> str:
    """A bench target's verdict as the README prints it."""
    return "met" if targets[key]["met"] else "**missed**"


def _bench_main_rows(b: dict) -> list[str]:
    """The step's cost and split, full frames against windows, and the targets."""
    off, on = b["step_ms"], b["step_video_ms"]
    split_off, split_on, split_full = b["split_ms"], b["split_video_ms"], b["split_full_ms"]
    m = b["machine"]
    load = f"{m['load_average'][0]:.1f} → {m['load_average_end'][0]:.1f}"
    roi = b["roi"]
    rows = [f"Scene `{b['scene']}`, {b['resolution'][0]}×{b['resolution'][1]}, {m['cpu']}, {m['cores']} cores, "
            f"MuJoCo {m['mujoco']}, {m['gl_renderer']}, 1-min load {load}; windows of {roi['roi_px']} px, "
            f"video at {roi['video_scale']:g}× resolution.",
            "", "| figure | full frames, video off | windows, video off | windows, video on | target |",
            "|---|---|---|---|---|",
            f"| two bare renders | {b['render2_ms']:.2f} ms (floor) | {b['roi_render2_ms']:.2f} ms | | |",
            f"| closed-loop step (median) | {b['step_full_ms']:.2f} ms | {off:.2f} ms | {on:.2f} ms | |"]
    for k in split_off:
        rows.append(f"| · {k} | {split_full[k]:.2f} ms | {split_off[k]:.2f} ms | {split_on[k]:.2f} ms | |")
    t = b["targets"]

    epv, ep0 = b["episode_video"], b["episode"]  # the video in a process of its own (issue 31)
    rows += [f"| step, video on / off | | | {b['video_step_ratio']:.2f}× | ≤ 1.5×: {_verdict(t, 'video_step_ratio')} |",
             f"| whole episode's wall, the video file finished | | {ep0['run_wall_s']:.1f} s | "
             f"{epv['run_wall_s']:.1f} s ({b['episode_wall_ratio']:.2f}×; {epv['video_close_wait_s']:.1f} s after "
             f"the loop) | |"]
    rows += [f"| step / two full renders | {b['full_overhead_ratio']:.3f} | {b['overhead_ratio']:.3f} | "
             f"{b['video_ratio']:.3f} | ≤ 0.35 off: {_verdict(t, 'overhead_ratio')}, ≤ 0.5 on: {_verdict(t, 'video_ratio')} |",
             f"| speedup over full frames | | {b['speedup']:.2f}× | | |",
             f"| realtime factor | {1.0 / (b['control_rate_hz'] * 1e-3 * b['step_full_ms']):.2f} | "
             f"{b['realtime_factor']:.2f} | {b['realtime_factor_video']:.2f} | ≥ 3 off: {_verdict(t, 'realtime_factor')} |",
             f"| both tips / controller step | | {split_off['vision']:.2f} / {split_off['control']:.2f} ms | | "
             f"≤ 1 / ≤ 0.3 ms: {_verdict(t, 'vision_ms')}, {_verdict(t, 'control_ms')} |"]
    if "step_serial_ms" in b:  # the two cameras' windows one after the other (render.parallel = off)
        rows += [f"| cameras one after the other (`render.parallel = off`): renders / step | | "
                 f"{b['roi_render2_serial_ms']:.2f} / {b['step_serial_ms']:.2f} ms | | |",
                 f"| speedup of rendering both cameras at once | | {b['parallel_speedup']:.2f}× | | |"]
    ep = b.get("episode")
    if ep:
        mean, med = ep["split_mean_ms"], ep["split_median_ms"]
        parts = ", ".join(f"{k} {mean[k]:.2f}" for k in mean)
        rows += ["", f"One whole episode as a user runs it (video off, `{ep['status']}` after {ep['simulated_s']:.1f} s "
                 f"simulated, {ep['timed_steps']} timed steps, {ep['refits']} refits of the learnt epipolar geometry, "
                 f"{ep['unfitted_refits']} of them without fitting): mean step {ep['step_mean_ms']:.2f} ms (median "
                 f"{ep['step_median_ms']:.2f}, 99th percentile {ep['step_p99_ms']:.2f}), of which {parts} ms; "
                 f"real-time factor on the mean {ep['realtime_factor']:.2f}; both tips / controller step, means "
                 f"{mean['vision']:.2f} / {mean['control']:.2f} ms (medians {med['vision']:.2f} / {med['control']:.2f})."]
    return rows


def bench_table() -> str:
    """The shipped scene's bench (docs/results/circle.json) and, where recorded, the same at
    640×480 (docs/results/circle_640.json: issue 11's targets were set against its full frames)."""
    b = _load("circle.json")
    rows = _bench_main_rows(b)
    t = b["targets"]
    small = BENCH / "circle_640.json"
    if small.exists():
        rows += ["", "The same at 640×480 (`stereo-servo bench circle --set rig.resolution=[640,480] -o "
                 "docs/results/circle_640.json`), the resolution the targets were set at:", ""]
        rows += _bench_main_rows(_load(small.name))
    if b.get("roi_scaling"):
        rows += ["", "| `render.roi_px` | two window renders [ms] | step, video off [ms] |", "|---|---|---|"]
        rows += [f"| {z['roi_px']} | {z['roi_render2_ms']:.2f} | {z['step_ms']:.2f} |" for z in b["roi_scaling"]]
    if b.get("resolution_scaling"):
        rows += ["", "| resolution | window [px] | two full renders [ms] | two window renders [ms] | step, windows [ms] "
                 "| step, full frames [ms] |", "|---|---|---|---|---|---|"]
        rows += [f"| {z['resolution'][0]}×{z['resolution'][1]} | {z['roi_px']} | {z['render2_ms']:.2f} | "
                 f"{z['roi_render2_ms']:.2f} | {z['step_ms']:.2f} | {z['step_full_ms']:.2f} |" for z in b["resolution_scaling"]]
    rows += ["", "| vertices per image | controller step, following [ms] | approach [ms] | nearest point [µs] |", "|---|---|---|---|"]
    sc = b["controller_scaling"]
    for z in sc["sizes"]:
        rows.append(f"| {z['vertices']} | {z['controller_step_ms']:.3f} | {z['controller_approach_ms']:.3f} | {z['nearest_us']:.1f} |")
    rows.append(f"| growth exponent | {sc['controller_exponent']:.2f} | {sc['controller_approach_exponent']:.2f} | "
                f"{sc['nearest_exponent']:.2f} |")
    rows.append(f"| target at 5,000 | ≤ 0.5 ms: {_verdict(t, 'controller_follow_ms_at_5000')} | ≤ 0.5 ms: "
                f"{_verdict(t, 'controller_approach_ms_at_5000')} | |")
    mem = b["memory"]
    rows += ["", f"Peak memory with video on (control process + video process + ffmpeg): 10-s episode {mem['short']['total_peak_mib']:.0f} MiB, "
             f"60-s episode {mem['long']['total_peak_mib']:.0f} MiB ({100 * mem['growth']:+.1f}%; targets ≤ 10% and "
             f"< 1 GiB: {_verdict(t, 'memory_growth')}, {_verdict(t, 'memory_peak_mib')})."]
    return "\n".join(rows)


def vision_table(name: str = "vision.json") -> str:
    """The vision bench (scripts/bench_vision.py): its timings on one scene, then per shipped
    scene the contour's and the tip's errors against the true projection. Refuses a JSON
    without provenance."""
    from stereo_servo.provenance import check_provenance

    path = RESULTS / name
    d = json.loads(path.read_text())
    prov = check_provenance(d, str(path.relative_to(REPO_ROOT)))
    t, m = d["timing"], prov["machine"]
    rows = [f"`{prov['command']}` at {str(prov['commit'])[:10]} on {m['cpu']} ({m['cores']} cores, load "
            f"{m.get('load_average')}), {prov['date'][:10]}: scene `{t['scene']}` at {t['resolution'][0]}×"
            f"{t['resolution'][1]}", "",
            "| what | time |", "|---|---|",
            f"| tip, both frames per control step (tracked window) | {t['tip_tracked_ms']:.3f} ms |",
            f"| tip, both frames, cold whole-frame search | {t['tip_cold_ms']:.3f} ms |",
            f"| contour extraction at t = 0, both frames | {t['contour_extraction_ms']:.1f} ms |",
            f"| nearest point on a 5,000-vertex polyline | {t['nearest_point_ms']:.4f} ms |", "",
            "Errors against the true projection, both cameras pooled (coverage: the worse camera; the tip: 40 arm "
            "poses around the start, whole disks only):", "",
            "| scene | contour rms [px] | contour p95 [px] | contour max [px] | coverage | tip rms [px] | tip median [px] "
            "| tip p95 [px] | tip max [px] |",
            "|---|---|---|---|---|---|---|---|---|"]
    for sc, a in d["accuracy"].items():
        rows.append(f"| {sc} | {a['contour_rms_px']:.3f} | {a['contour_p95_px']:.3f} | {a['contour_max_px']:.3f} | "
                    f"{100 * a['coverage']:.1f}% | {a['tip_rms_px']:.3f} | {a['tip_median_px']:.3f} | "
                    f"{a['tip_p95_px']:.3f} | {a['tip_max_px']:.3f} |")
    return "\n".join(rows)


BLOCKS = {"paper-table": paper_table, "accuracy-table": accuracy_table, "tangency-table": tangency_table, "bench-table": bench_table, "vision-table": vision_table}



def resolution_table() -> str:
    """The resolution study (scripts/resolution_study.py): the same episodes at 640×480 with full
    frames and with windows, and at 1280×960 with windows."""
    d = _load("resolution.json")
    c = d["configs"]
    keys = [k for k in ("full_640", "roi_640", "roi_1280") if k in c]
    names = list(dict.fromkeys(n for k in keys for n in c[k]["results"]))  # a configuration may hold more scenes

    def cell(k, name, fn):
        m = c[k]["results"].get(name)
        return "—" if m is None else fn(m)

    def p95(m):
        fe = m.get("following_error_mm") or {}
        return _f(fe.get("p95"), ".2f")

    def status(m):
        return m["status"] + (" (false)" if m.get("false_completion") else "")

    head = {"full_640": "640 full", "roi_640": "640 ROI", "roi_1280": "1280 ROI"}
    cols = " / ".join(head[k] for k in keys)
    rows = [f"| scene | status ({cols}) | p95 [mm] ({cols}) | speed [mm/s] | coverage | wall [s] |",
            "|---|---|---|---|---|---|"]
    for name in names:
        rows.append("| " + " | ".join([
            name,
            " / ".join(cell(k, name, status) for k in keys),
            " / ".join(cell(k, name, p95) for k in keys),
            " / ".join(cell(k, name, lambda m: _f(m.get("mean_speed_mm_s"), ".1f")) for k in keys),
            " / ".join(cell(k, name, lambda m: f"{100 * m['coverage']:.1f}%") for k in keys),
            " / ".join(cell(k, name, lambda m: f"{m['wall_s']:.1f}") for k in keys),
        ]) + " |")
    ag = d.get("agreement_640") or {}

    def spread(key):
        v = sorted(abs(x[key]) for x in ag.values() if x.get(key) is not None)
        return f"median {v[len(v) // 2]:.3f} mm, max {v[-1]:.3f} mm over {len(v)} scenes" if v else "—"
    if ag:
        rows += ["", f"|Δp95| at 640×480, windows against full frames: {spread('p95_diff_mm')}; windows against "
                 f"windows with the start tip moved 1 µm: {spread('p95_diff_moved_mm')}."]
    return "\n".join(rows)


BLOCKS["resolution-table"] = resolution_table


def comparison_table() -> str:
    """The controllers side by side (scripts/compare_controllers.py): per error type, the median
    p95 over scenes, completions and false completions per controller and level on the plant;
    then the rendered closed-loop subset."""
    d = _load("comparison.json")
    summ = d["summary"]
    kinds = d["controllers"]

    def cell(g):
        p95 = "no contact" if g["p95_mm_median"] is None else f"{g['p95_mm_median']:.2f}"
        false = f", **{g['false_completions']} false**" if g["false_completions"] else ""
        return f"{p95} ({g['completed']}/{g['n']}{false})"
    rows = [f"Kinematic plant, {len(d['scenes'])} scenes ({', '.join(d['scenes'])}): median p95 over the scenes [mm] "
            "(a scene without contact counts as worst), in brackets completed / scenes and false completions."]
    for et, lad in d["ladder"].items():
        levels = lad["levels"]
        rows += ["", f"**{et}** [{lad['unit']}]: {lad['description']}", "",
                 "| controller | " + " | ".join(f"{lv:g}" for lv in levels) + " |",
                 "|---|" + "---|" * len(levels)]
        for k in kinds:
            by = {s["level"]: s for s in summ if s["controller"] == k and s["error_type"] == et}
            rows.append(f"| {k} | " + " | ".join(cell(by[float(lv)]) if float(lv) in by else "—" for lv in levels) + " |")
    rs = d.get("rendered_summary") or []
    if rs:
        cases = list(dict.fromkeys(s["case"] for s in rs))
        rows += ["", f"Closed loop (rendered, {d['rendered']['duration_factor']:g}× the scene's duration): status, p95 [mm].", "",
                 "| controller | scene | " + " | ".join(c.replace("exact 0", "exact") for c in cases) + " |",
                 "|---|---|" + "---|" * len(cases)]
        by = {(s["controller"], s["scene"], s["case"]): s for s in rs}
        for k in kinds:
            for sc in d["rendered"]["scenes"]:
                cells = []
                for c in cases:
                    g = by.get((k, sc, c))
                    if g is None:
                        cells.append("—")
                        continue
                    st = next(iter(g["statuses"]))
                    st = f"**{st} (false)**" if g["false_completions"] else st
                    cells.append(st + ("" if g["p95_mm_median"] is None else f" {g['p95_mm_median']:.2f}"))
                rows.append(f"| {k} | {sc} | " + " | ".join(cells) + " |")
    m, w = d["machine"], d["wall_s"]
    rendered = f", rendered {w['rendered']:.0f} s" if w.get("rendered") is not None else ""
    rows += ["", f"`{d['command']}`: {sum(r['mode'] == 'plant' for r in d['rows'])} plant cases in {w['plant']:.0f} s"
             f"{rendered} ({m['cpu']}, {m['cores']} cores, 2 workers) at {str(d['provenance'].get('commit'))[:7]}."]
    runs: dict = {}  # merged controllers, grouped by the run that re-recorded them
    for k, v in d.get("merged", {}).items():
        runs.setdefault((v.get("commit"), v.get("command")), []).append((k, v))
    for (commit, command), ks in runs.items():
        v = ks[0][1]
        rend = f", {v['cases']['rendered']} rendered in {v['wall_s']['rendered']:.0f} s" if v["wall_s"].get("rendered") else ""
        rows.append(f"The rows of {', '.join(f'`{k}`' for k, _ in ks)} were re-run at {str(commit)[:7]} and merged "
                    f"(`{command}`: {v['cases']['plant']} plant cases in {v['wall_s']['plant']:.0f} s{rend}; "
                    "`--merge`).")
    return "\n".join(rows)


BLOCKS["comparison-table"] = comparison_table


def tangency_rendered_table(name: str = "tangency_rendered.json") -> str:
    """The family's closed-loop subset on rendered images (scripts/tangency_rendered.py)."""
    d = _load(name)
    rows = ["| model | episodes | completed | false completions | other statuses | p95 median [mm] "
            "| completed: median / worst p95 [mm] | speed median [mm/s] |", "|---|---|---|---|---|---|---|---|"]
    for model, g in d["summary"].items():
        sub = [r for r in d["episodes"] if r["model"] == model]
        done = [r["p95_mm"] for r in sub if r["status"] == "completed" and r["p95_mm"] is not None]
        other = ", ".join(f"{k} {v}" for k, v in g["statuses"].items() if k != "completed") or "—"
        rows.append(f"| {model} | {g['n']} | {g['completed']} | **{g['false_completions']}** | {other} | "
                    f"{_f(g['median_p95_mm'], '.2f')} | {_f(float(np.median(done)) if done else None, '.2f')} / "
                    f"{_f(max(done) if done else None, '.2f')} | {_f(g['median_speed_mm_s'], '.1f')} |")
    rows += ["", f"`{d['command'].strip()}`: {len(d['episodes'])} rendered episodes ({len(d['skipped'])} cases "
             f"skipped: start or contour out of the arm's reach), {d['total_wall_s'] / 60:.0f} min."]
    return "\n".join(rows)


BLOCKS["tangency-rendered-table"] = tangency_rendered_table
# The same benchmarks with controller.kind = chang_adaptive (the Jacobian learnt online).
BLOCKS["tangency-adaptive-table"] = lambda: tangency_table("tangency_adaptive.json")
BLOCKS["tangency-rendered-adaptive-table"] = lambda: tangency_rendered_table("tangency_rendered_adaptive.json")
BLOCKS["accuracy-adaptive-table"] = lambda: accuracy_table("accuracy_adaptive.json")
# Without the learnt epipolar geometry (controller.learning.enabled = false), for comparison
BLOCKS["tangency-gq-table"] = lambda: tangency_table("tangency_gq.json")
BLOCKS["polyline-table"] = lambda: tangency_table("polyline.json")
BLOCKS["tangency-rendered-gq-table"] = lambda: tangency_rendered_table("tangency_rendered_gq.json")
BLOCKS["accuracy-gq-table"] = lambda: accuracy_table("accuracy_gq.json")


def rigs_table(name: str = "rigs.json") -> str:
    """docs/results/rigs.json (scripts/rig_family.py): one row per rig and model, the families
    side by side (p95 ≤ 0.5 mm share; completed; false completions)."""
    d = _load(name)
    fams = ("closed", "knot", "line", "spline")
    rows = ["| rig | model | " + " | ".join(f"{f}: ≤ 0.5 mm / completed / n" for f in fams)
            + " | false completions | p95 median, closed [mm] | speed median [mm/s] |",
            "|---|---|" + "---|" * len(fams) + "---|---|---|"]
    rigs = list(dict.fromkeys(r["rig"] for r in d["episodes"]))
    for rig in rigs:
        for model in ("exact", "approx"):
            sel = [r for r in d["episodes"] if r["rig"] == rig and r["model"] == model]
            cells = []
            for f in fams:
                g = [r for r in sel if r["family"] == f]
                ok = sum(r["p95_mm"] is not None and r["p95_mm"] <= 0.5 for r in g)
                cells.append(f"{ok} / {sum(r['status'] == 'completed' for r in g)} / {len(g)}")
            closed = [r["p95_mm"] for r in sel if r["family"] == "closed" and r["p95_mm"] is not None]
            speed = [r["speed_mm_s"] for r in sel if r["speed_mm_s"] is not None]
            rows.append(f"| {rig} | {model} | " + " | ".join(cells) + f" | **{sum(bool(r['false_completion']) for r in sel)}** | "
                        f"{_f(float(np.median(closed)) if closed else None, '.3f')} | "
                        f"{_f(float(np.median(speed)) if speed else None, '.1f')} |")
    rows += ["", f"`{d['command']}`: {len(d['episodes'])} episodes."]
    return "\n".join(rows)


BLOCKS["rigs-table"] = rigs_table

RESULTS = REPO_ROOT / "docs" / "results"


def target_table(name: str = "targets.json") -> str:
    """The target family (scripts/target_family.py): set-points chosen in one image and held, on
    the plant (exact and 20°) and rendered; half of them at an epipolar tangency. Refuses a JSON
    without provenance."""
    from stereo_servo.provenance import check_provenance

    path = RESULTS / name
    d = json.loads(path.read_text())
    prov = check_provenance(d, str(path.relative_to(REPO_ROOT)))
    rows = ["| where | model | targets | reached | **false reached** | ambiguous | stuck | reached error median / max [mm] "
            "| at a tangency: reached / ambiguous |", "|---|---|---|---|---|---|---|---|---|"]
    groups = [("plant", m, g) for m, g in d["summary"]["plant"].items()]
    if "rendered" in d["summary"]:
        groups.append(("rendered", "both", d["summary"]["rendered"]))
    for where, model, g in groups:
        a, t = g["all"], g["near_tangency"]
        rows.append(f"| {where} | {model} | {a['n']} | {a['reached']} | **{a['false_reached']}** | "
                    f"{a['statuses'].get('ambiguous', 0)} | {a['statuses'].get('stuck', 0)} | "
                    f"{_f(a['reached_target_error_mm_median'], '.3f')} / {_f(a['reached_target_error_mm_max'], '.3f')} | "
                    f"{t['reached']} / {t['statuses'].get('ambiguous', 0)} |")
    cpu = prov["machine"].get("cpu")
    rows += ["", f"`{prov['command']}` at {str(prov['commit'])[:10]} on {cpu} ({prov['date'][:10]})."]
    return "\n".join(rows)


BLOCKS["target-table"] = target_table


def ablation_table(name: str = "ablation.json") -> str:
    """The ablation (scripts/ablation.py): per variant, on the plant family (exact and 20°), its
    held-out draw and the rendered subset: completed, false completions, false alarms, the share
    within 0.5 mm, the median p95 and speed. Refuses a JSON without provenance."""
    from stereo_servo.provenance import check_provenance

    path = RESULTS / name
    d = json.loads(path.read_text())
    prov = check_provenance(d, str(path.relative_to(REPO_ROOT)))
    groups = [g for g in ("plant_exact", "plant_rotated", "held_out", "rendered")
              if any(g in v for v in d["summary"].values())]
    label = {"plant_exact": "plant exact", "plant_rotated": "plant 20°", "held_out": "held-out (seed 1)",
             "rendered": "rendered"}
    head = "| variant | " + " | ".join(f"{label[g]}: done / **false** / alarms / ≤0.5 / p95 / mm/s" for g in groups) + " |"
    rows = [head, "|---|" + "---|" * len(groups)]

    def cell(s):
        if s is None:
            return "—"
        return (f"{s['completed']}/{s['n']} / **{s['false_completions']}** / {s['false_alarms']} / "
                f"{100 * s['share_p95_le_0.5']:.0f}% / {_f(s['p95_mm_median'], '.3f')} / {_f(s['speed_mm_s_median'], '.1f')}")

    for v in d["variants"]:
        summ = d["summary"][v["name"]]
        rows.append(f"| `{v['name']}` | " + " | ".join(cell(summ.get(g)) for g in groups) + " |")
    cpu = prov["machine"].get("cpu")
    rows += ["", f"`{prov['command']}` at {str(prov['commit'])[:10]} on {cpu} ({prov['date'][:10]}), "
                 f"{len(d['rows'])} episodes in {d['total_wall_s'] / 60:.0f} min."]
    for name, mp in (d.get("merged") or {}).items():
        took = (f", {mp['episodes']} episodes in {mp['wall_s'] / 60:.0f} min" if "wall_s" in mp else "")
        rows[-1] += (f" Row `{name}`: `{mp['command']}` at {str(mp['commit'])[:10]} ({mp['date'][:10]}{took}), "
                     "merged in with `--merge` (the same cases; they replaced the recorded run's).")
    return "\n".join(rows)


BLOCKS["ablation-table"] = ablation_table


def ablation_reading(name: str = "ablation.json") -> str:
    """The method page's reading of the ablation table, per layer, every figure from the JSON
    (the prose around the figures says what a layer is for; where a figure moves the other way,
    the sentence says so)."""
    from stereo_servo.provenance import check_provenance

    path = RESULTS / name
    d = json.loads(path.read_text())
    check_provenance(d, str(path.relative_to(REPO_ROOT)))
    S = d["summary"]
    pa, ch = "chang_paper", "chang"

    def g(v, grp, key):
        return S[v][grp][key]

    def off(layer):
        return f"chang − {layer}" if f"chang − {layer}" in S else None

    n_p, n_h, n_r = g(ch, "plant", "n"), g(ch, "held_out", "n"), g(ch, "rendered", "n")
    fa = g(ch, "plant", "false_alarms") + g(ch, "held_out", "false_alarms")
    fa_share = fa / (n_p + n_h)
    out = [
        f"- **The paper's law alone** completes most contours, and most of those completions are false: "
        f"{g(pa, 'plant', 'false_completions')} of its {g(pa, 'plant', 'completed')} plant completions, "
        f"{g(pa, 'held_out', 'false_completions')} of {g(pa, 'held_out', 'completed')} held-out and "
        f"{g(pa, 'rendered', 'false_completions')} of {g(pa, 'rendered', 'completed')} rendered ones end with the tip "
        f"millimetres off C while both images show it on the curves. That is eq. 7's two nearest points ceasing to "
        f"correspond near the epipolar tangencies, which every closed curve has.",
    ]
    if off("pairing"):
        v = off("pairing")
        out.append(f"- **`pairing`** is what makes the following correct: without it `chang` completes "
                   f"{g(v, 'plant', 'completed')} of {n_p} plant contours ({g(v, 'plant', 'false_completions')} falsely), "
                   f"against {g(ch, 'plant', 'completed')} ({g(ch, 'plant', 'false_completions')} falsely).")
    if off("approach"):
        v = off("approach")
        out.append(f"- **`approach`** removes the ghost pairs: without it {g(v, 'plant', 'false_completions')} plant, "
                   f"{g(v, 'held_out', 'false_completions')} held-out and {g(v, 'rendered', 'false_completions')} rendered "
                   f"completions are false (with it {g(ch, 'plant', 'false_completions')}, "
                   f"{g(ch, 'held_out', 'false_completions')} and {g(ch, 'rendered', 'false_completions')}).")
    if off("verdict"):
        v = off("verdict")
        met = "met" if fa_share <= 0.02 else "**not met**"
        out.append(f"- **`verdict`** turns the rest of the false completions into `ambiguous`: without it "
                   f"{g(v, 'plant', 'completed')} of {n_p} plant contours \"complete\", "
                   f"{g(v, 'plant', 'false_completions')} of them falsely ({g(v, 'rendered', 'false_completions')} of {n_r} "
                   f"rendered). It costs the false alarms ({g(ch, 'plant', 'false_alarms')} of {n_p} plant, "
                   f"{g(ch, 'held_out', 'false_alarms')} of {n_h} held-out, {g(ch, 'rendered', 'false_alarms')} of {n_r} "
                   f"rendered): the stated goal of at most 2% is {met} ({100 * fa_share:.1f}% of the plant and held-out "
                   f"family, {100 * g(ch, 'rendered', 'false_alarms') / n_r:.1f}% rendered).")
    if off("tangent_weight"):
        v = off("tangent_weight")
        out.append(f"- **`tangent_weight`** (γ = 0.1): without it the 20° plant rows complete "
                   f"{g(v, 'plant_rotated', 'completed')} (against {g(ch, 'plant_rotated', 'completed')}), "
                   f"{g(v, 'plant_rotated', 'false_completions')} of them falsely, and the 20° share within 0.5 mm is "
                   f"{100 * g(v, 'plant_rotated', 'share_p95_le_0.5'):.0f}% against "
                   f"{100 * g(ch, 'plant_rotated', 'share_p95_le_0.5'):.0f}%.")
    if off("loop_gain"):
        v = off("loop_gain")
        sp = lambda var: "/".join(f"{g(var, grp, 'speed_mm_s_median'):.1f}" for grp in ("plant_rotated", "held_out", "rendered"))
        out.append(f"- **`loop_gain`** keeps a model whose depth per pixel is too large at the design speed: the median "
                   f"speeds (20° plant / held-out / rendered) are {sp(v)} mm/s without it against {sp(ch)} with it, "
                   f"the commands of such a G_q being 1.4–1.5× too long.")
    if off("gain_guard"):
        v = off("gain_guard")
        keys = ("completed", "false_completions", "false_alarms", "share_p95_le_0.5", "p95_mm_median")
        same = all(S[v][grp][k] == S[ch][grp][k] for grp in ("plant", "held_out") for k in keys)
        moved = ("moves no plant figure of this family (its plant rows equal `chang`'s)" if same else
                 f"moves the plant rows little (20° median p95 {g(v, 'plant_rotated', 'p95_mm_median'):.3f} against "
                 f"{g(ch, 'plant_rotated', 'p95_mm_median'):.3f} mm)")
        out.append(f"- **`gain_guard`** {moved}: the family's 20° model is a 20° rotation of parallel cameras. It "
                   f"answers the cameras verged 7–17° inwards under a parallel G_q, where the depth gain is tens of times "
                   f"too high: on the shipped `line_rotated` verged 10° (rendered, 40 s) the tip follows within 1 mm "
                   f"with it (p95 0.58 mm, too slowly to finish: `timeout`) and more than 1 mm off without, where the "
                   f"verdict says `ambiguous` (`tests/test_episode.py` defends both). That band is not in the "
                   f"ablation's family; adding it is the comparison's rotation band.")
    if off("learning"):
        v = off("learning")
        out.append(f"- **`learning`** moves the family's figures little (20° plant median p95 "
                   f"{g(ch, 'plant_rotated', 'p95_mm_median'):.3f} mm with it, {g(v, 'plant_rotated', 'p95_mm_median'):.3f} "
                   f"without; rendered {g(ch, 'rendered', 'completed')} against {g(v, 'rendered', 'completed')} completed). "
                   f"It is kept for what the shipped rendered `circle_rotated` shows: it ends `completed` because its far "
                   f"pairs come from the epipolar geometry learnt from the tip's pixel pairs, and `ambiguous` without "
                   f"(`tests/test_episode.py`).")
    if "chang + integral" in S:
        v = "chang + integral"
        out.append(f"- **`integral`** (off by default) moves the 20° median p95 from "
                   f"{g(ch, 'plant_rotated', 'p95_mm_median'):.3f} to {g(v, 'plant_rotated', 'p95_mm_median'):.3f} mm "
                   f"(held-out {g(ch, 'held_out', 'p95_mm_median'):.3f} → {g(v, 'held_out', 'p95_mm_median'):.3f} mm), "
                   f"with {g(v, 'plant', 'false_alarms') + g(v, 'held_out', 'false_alarms')} false alarms against {fa}; "
                   f"it stays an option.")
    if "chang + arm_jacobian" in S:
        v = "chang + arm_jacobian"
        cells = "; ".join(f"{lab} {g(v, grp, 'completed')}/{g(v, grp, 'n')} completed ({g(ch, grp, 'completed')} "
                          f"without), {g(v, grp, 'false_completions')} false, {g(v, grp, 'false_alarms')} false alarms "
                          f"({g(ch, grp, 'false_alarms')}), median p95 {g(v, grp, 'p95_mm_median'):.3f} mm "
                          f"({g(ch, grp, 'p95_mm_median'):.3f}) at {g(v, grp, 'speed_mm_s_median'):.1f} mm/s "
                          f"({g(ch, grp, 'speed_mm_s_median'):.1f})"
                          for lab, grp in (("20° plant", "plant_rotated"), ("held-out", "held_out"), ("rendered", "rendered")))
        out.append(f"- **`arm_jacobian`** (off by default: J_q at the arm's forward-kinematics tip): {cells}. The "
                   f"family's 20° model is not the verged band it answers; that is the comparison's "
                   f"rotation rungs ([comparison](results/comparison.md)).")
    return "\n".join(textwrap.fill(b, width=95, subsequent_indent="  ", break_on_hyphens=False,
                                    break_long_words=False) for b in out)


BLOCKS["ablation-reading"] = ablation_reading



def headline_table() -> str:
    """The README's short table: the shipped scenes (resolution study, 1280×960 windows), the
    plant family (tangency.json), the one-image targets (targets.json) and, once recorded, the
    paper's law against ``chang`` on the ablation's plant family (ablation.json)."""
    rows = ["| what | where | result |", "|---|---|---|"]
    res = _load("resolution.json")["configs"]["roi_1280"]["results"]
    p95 = [m["following_error_mm"]["p95"] for m in res.values()]
    speed = [m["mean_speed_mm_s"] for m in res.values()]
    done = sum(m["status"] == "completed" for m in res.values())
    others = sorted(f"`{n}` {m['status']}" for n, m in res.items() if m["status"] != "completed")
    from stereo_servo.scene import list_scenes

    shipped = len(list_scenes())
    label = f"the {len(res)} shipped scenes" if len(res) == shipped else \
        f"{len(res)} of the {shipped} shipped scenes (the study predates `{'`, `'.join(sorted(set(n for n, _ in list_scenes()) - set(res)))}`)"
    rows.append(f"| {label} | rendered 1280×960, OpenCV vision, dynamic UR5/Panda | "
                f"{done} `completed`{' (' + ', '.join(others) + ')' if others else ''}; p95 {min(p95):.2f}–{max(p95):.2f} mm "
                f"at {min(speed):.1f}–{max(speed):.1f} mm/s ([closed loop](docs/results/resolution.md)) |")
    tan = _load("tangency.json")["summary"]
    for model, label in (("exact", "exact model"), ("rotated", "both cameras 20° off in G_q")):
        g = [v for k, v in tan.items() if k.endswith("/" + model)]
        n, c, f = sum(v["n"] for v in g), sum(v["completed"] for v in g), sum(v["false_completions"] for v in g)
        ok = sum(round(v["share_p95_le_0.5"] * v["n"]) for v in g)
        rows.append(f"| {n} random contours (closed, knots, lines, splines) | kinematic plant, {label} | "
                    f"{c} `completed`, **{f} false**; p95 ≤ 0.5 mm on {ok} ([tangency family](docs/results/tangency.md)) |")
    t = _load("targets.json")["summary"]
    n = sum(v["all"]["n"] for v in t["plant"].values()) + t.get("rendered", {}).get("all", {}).get("n", 0)
    r = sum(v["all"]["reached"] for v in t["plant"].values()) + t.get("rendered", {}).get("all", {}).get("reached", 0)
    fr = sum(v["all"]["false_reached"] for v in t["plant"].values()) + t.get("rendered", {}).get("all", {}).get("false_reached", 0)
    rows.append(f"| {n} set-points chosen in one image, half at tangencies | plant and rendered | "
                f"{r} `reached`, **{fr} false** (the rest `ambiguous` or `stuck`) ([targets](docs/results/targets.md)) |")
    mc = RESULTS / "monte_carlo.json"
    if mc.exists():
        summ = _load("monte_carlo.json")["summary"].get("plant", {})
        cells = [f"`{k}` {g['completed']} `completed`, **{g['false_completions']} false**" for k, g in summ.items()]
        n = next(iter(summ.values()))["n"] if summ else 0
        rows.append(f"| {n} draws of a hand-measured G_q (all its parts at once, and pixel noise) per controller | "
                    f"kinematic plant | {'; '.join(cells)} ([Monte Carlo](docs/results/monte_carlo.md)) |")
    band = RESULTS / "rotation_band.json"
    if band.exists():
        d = json.loads(band.read_text())
        parts = []
        for part in ("plant", "rendered"):
            summ = d["summary"].get(part, {})
            if summ:
                n = next(iter(summ.values()))["n"]
                cells = ", ".join(f"`{k}` {g['in_goal']}" for k, g in summ.items())
                parts.append(f"{part} ({n} each): {cells}")
        fc = sum(g["false_completions"] for v in d["summary"].values() for g in v.values())
        rows.append(f"| both cameras' G_q turned 0–{d['max_deg']:g}° either way (the rotation band) | plant and rendered | "
                    f"within {d['goal']['p95_mm']:g} mm at ≥ {d['goal']['speed_mm_s']:g} mm/s: {'; '.join(parts)}; "
                    f"**{fc} false** ([rotation band](docs/results/rotation_band.md)) |")
    abl = RESULTS / "ablation.json"
    if abl.exists():
        summ = json.loads(abl.read_text())["summary"]
        cells = []
        for name in ("chang_paper", "chang"):
            g = summ.get(name, {}).get("plant")
            if g:
                cells.append(f"`{name}` {g['completed']}/{g['n']} `completed`, **{g['false_completions']} false**")
        if cells:
            rows.append(f"| the paper's law alone against `chang` | the ablation's plant family | {'; '.join(cells)} "
                        f"([method](docs/method.md)) |")
    real = RESULTS / "realism.json"
    if real.exists():
        d = json.loads(real.read_text())
        goal = [r for r in d["rows"] if r["factor"] == "all" and r["level"] == "calibrated"
                and r["scene"] in ("circle", "knot", "part_rim")]
        p95 = [r["p95_mm"] for r in goal if r["status"] == "completed"]
        rows.append(f"| lens, sensor noise, motion blur, lighting change, clutter: alone and together "
                    f"({len(d['rows'])} episodes) | rendered, a real part (`part_rim`), a calibrated G_q | "
                    f"**{d['false_completions']} false**; all together, calibrated: `circle`, `knot`, `part_rim` "
                    f"p95 {min(p95):.2f}–{max(p95):.2f} mm ([realism](docs/results/realism.md)) |")
    cal = RESULTS / "calibration.json"
    if cal.exists():
        d = json.loads(cal.read_text())
        sc = d["scenes"]
        rend = [r["rendered_calibrated"] for r in sc if "rendered_calibrated" in r]
        done = sum(r["status"] == "completed" for r in rend)
        fc = d["false_completions"]
        rows.append(f"| {len({r['scene'] for r in sc})} shipped scenes calibrated with a ChArUco board on the arm "
                    f"({len(sc)} calibrations) | plant, and rendered | model within {max(r['contour_px'] for r in sc):.2f} px "
                    f"of the true cameras over the contour; {done}/{len(rend)} rendered `completed`, **{fc} false** "
                    f"([calibration](docs/results/calibration.md)) |")
    return "\n".join(rows)


BLOCKS["headline-table"] = headline_table



def _other_statuses(g: dict) -> str:
    """A summary's statuses other than ``completed``, "status count, …" ("—" for none)."""
    return ", ".join(f"{st} {c}" for st, c in g["statuses"].items() if st != "completed") or "—"


def monte_carlo_table(name: str = "monte_carlo.json") -> str:
    """The Monte Carlo comparison (scripts/monte_carlo.py): per part (plant, rendered) and
    controller, the median and 90th percentile of p95 (no contact counted as worst), the
    completion and false-completion rates with their 95% Wilson intervals."""
    d = _load(name)
    rows = ["| part | controller | episodes | p95 median / 90th pct [mm] | within 0.5 mm | completed [95% CI] "
            "| **false completions** [95% CI] | other statuses |", "|---|---|---|---|---|---|---|---|"]
    for part, summ in d["summary"].items():
        for k, g in summ.items():
            lo, hi = g["completion_ci95"]
            flo, fhi = g["false_completion_ci95"]
            other = _other_statuses(g)
            rows.append(f"| {part} | `{k}` | {g['n']} | {_f(g['p95_mm_median'], '.2f')} / {_f(g['p95_mm_p90'], '.2f')} | "
                        f"{g['within_0_5mm']} | {g['completed']} = {100 * g['completion_rate']:.0f}% "
                        f"[{100 * lo:.0f}–{100 * hi:.0f}%] | **{g['false_completions']}** = "
                        f"{100 * g['false_completion_rate']:.1f}% [{100 * flo:.1f}–{100 * fhi:.1f}%] | {other} |")
    prov = d["provenance"]
    # the command without its --note (the note, a resumed run's account of the rows it kept,
    # is said below in a sentence of its own)
    command = prov["command"].split(" --note ")[0]
    n_rows = sum(len(v) for v in d["rows"].values())
    n_ran = sum(sum(v.values()) for v in d["ran"].values())
    kept = ""
    if n_ran < n_rows:
        kept = (f" This run ran {n_ran} of them and kept {n_rows - n_ran} from an earlier one in its work directory "
                "(`ran` in the JSON, per part and controller; the provenance's `note` says why they stand).")
    rows += ["", f"`{command}` at {str(prov['commit'])[:10]} on {prov['machine']['cpu']} "
             f"({prov['date'][:10]}), {n_rows} episodes, "
             f"{sum(r.get('wall_s') or 0.0 for v in d['rows'].values() for r in v) / 60:.0f} min of episode time "
             f"(on 2 worker processes).{kept} '—' in the p95 columns: more than that share of the episodes made no contact."]
    return "\n".join(rows)


BLOCKS["monte-carlo-table"] = monte_carlo_table


def rotation_band_table(name: str = "rotation_band.json") -> str:
    """The rotation band (scripts/rotation_band.py): per part and controller label, the
    completion, goal and false-completion counts with their 95% Wilson intervals, p95 and speed,
    then the goal's count by the larger of the two cameras' angles."""
    d = _load(name)
    goal = d["goal"]
    rows = [f"| part | controller | draws | completed [95% CI] | in the goal (p95 ≤ {goal['p95_mm']:g} mm, "
            f"≥ {goal['speed_mm_s']:g} mm/s) [95% CI] | **false completions** | p95 median / 90th pct [mm] | "
            "speed median [mm/s] | other statuses |", "|---|---|---|---|---|---|---|---|---|"]
    for part, summ in d["summary"].items():
        for k, g in summ.items():
            lo, hi = g["completion_ci95"]
            glo, ghi = g["in_goal_ci95"]
            other = _other_statuses(g)
            rows.append(f"| {part} | `{k}` | {g['n']} | {g['completed']} [{100 * lo:.0f}–{100 * hi:.0f}%] | "
                        f"{g['in_goal']} = {100 * g['in_goal'] / g['n']:.0f}% [{100 * glo:.0f}–{100 * ghi:.0f}%] | "
                        f"**{g['false_completions']}** | {_f(g['p95_mm_median'], '.2f')} / {_f(g['p95_mm_p90'], '.2f')} | "
                        f"{_f(g['speed_mm_s_median'], '.1f')} | {other} |")
    bins = list(next(iter(next(iter(d["by_angle"].values())).values())))
    rows += ["", "In the goal by the larger of the two angles [deg]:", "",
             "| part | controller | " + " | ".join(bins) + " |", "|---|---|" + "---|" * len(bins)]
    for part, by in d["by_angle"].items():
        for k, b in by.items():
            rows.append(f"| {part} | `{k}` | " + " | ".join(f"{b[x]['in_goal']}/{b[x]['n']}" for x in bins) + " |")
    from rotation_band import by_noise, by_verge  # the script's own bins, applied to the recorded rows

    def cells(b: dict, keys) -> str:  # "in the goal/n", and "(completed)" where more completed
        return " | ".join(f"{b[x]['in_goal']}/{b[x]['n']}" + (f" ({b[x]['completed']})" if b[x]["completed"] > b[x]["in_goal"]
                                                              else "") for x in keys)

    verge = {part: {k: by_verge([r for r in rs if r["controller"] == k]) for k in d["summary"][part]}
             for part, rs in d["rows"].items()}
    vbins = list(next(iter(next(iter(verge.values())).values())))
    rows += ["", "In the goal by the verge, (right − left) / 2 [deg]: how much more the true cameras verge "
             "inwards than G_q assumes (negative: outwards); completed in brackets where more completed:", "",
             "| part | controller | " + " | ".join(vbins) + " |", "|---|---|" + "---|" * len(vbins)]
    for part, by in verge.items():
        for k, b in by.items():
            rows.append(f"| {part} | `{k}` | {cells(b, vbins)} |")
    plant = d["rows"].get("plant", [])
    noise = {k: by_noise([r for r in plant if r["controller"] == k]) for k in d["summary"].get("plant", {})}
    if noise:
        nbins = list(next(iter(noise.values())))
        rows += ["", "On the plant, in the goal by the pixel noise σ [px] of the draw (completed in brackets "
                 "where more completed):", "", "| controller | " + " | ".join(nbins) + " |", "|---|" + "---|" * len(nbins)]
        for k, b in noise.items():
            rows.append(f"| `{k}` | {cells(b, nbins)} |")
    prov = d["provenance"]
    rows += ["", f"`{prov['command']}` at {str(prov['commit'])[:10]} on {prov['machine']['cpu']} ({prov['date'][:10]}), "
             f"{sum(len(v) for v in d['rows'].values())} episodes in {sum(d['wall_s'].values()) / 60:.0f} min (2 worker processes)."]
    return "\n".join(rows)


if (RESULTS / "rotation_band.json").exists():  # recorded by scripts/rotation_band.py
    BLOCKS["rotation-band-table"] = rotation_band_table


def lens_table(name: str = "lens.json") -> str:
    """The k1 ladder (scripts/lens_ladder.py): per scene and k1 on the kinematic plant, p95 [mm]
    with a pinhole G_q and with the lens in G_q; a cell that did not complete shows its status.
    Refuses a JSON without provenance."""
    from stereo_servo.provenance import check_provenance

    path = RESULTS / name
    d = json.loads(path.read_text())
    prov = check_provenance(d, str(path.relative_to(REPO_ROOT)))
    cells = {(r["scene"], r["k1"], r["pinhole_gq"]): r for r in d["rows"]}
    scenes = list(dict.fromkeys(r["scene"] for r in d["rows"]))

    def show(r):
        if r["false_completion"]:
            return "**false**"
        if r["status"] != "completed":
            return r["status"]
        return _f(r["p95_mm"], ".3f")

    rows = ["| scene | G_q | " + " | ".join(f"k1 {k:+.2f}" for k in d["k1"]) + " |",
            "|---|---|" + "---|" * len(d["k1"])]
    for sc in scenes:
        for pin in (True, False):
            rows.append(f"| `{sc}` | {'pinhole' if pin else 'with the lens'} | "
                        + " | ".join(show(cells[(sc, k, pin)]) for k in d["k1"]) + " |")
    fails = "; ".join(f"`{sc}` {v['barrel'] if v['barrel'] is not None else 'none'} / "
                      f"{v['pincushion'] if v['pincushion'] is not None else 'none'}"
                      for sc, v in d["pinhole_gq_fails_at"].items())
    rows += ["", f"p95 [mm] after contact on the kinematic plant (the ideal sensor projects through the lens). "
             f"**{d['false_completions']} false completions.** The k1 nearest zero at which a pinhole G_q stops "
             f"completing, barrel / pincushion (none: not within the ladder): {fails}.", "",
             f"`{prov['command']}` at {str(prov['commit'])[:10]} on {prov['machine']['cpu']} ({prov['date'][:10]}), "
             f"{len(d['rows'])} runs in {d['wall_s'] / 60:.1f} min."]
    return "\n".join(rows)


BLOCKS["lens-table"] = lens_table


def calibration_table(name: str = "calibration.json") -> str:
    """The calibration study (scripts/calibration_study.py): per shipped scene, the calibrated
    model's worst errors over its seeds and the episodes it drives, then the number of poses.
    Refuses a JSON without provenance."""
    from stereo_servo.provenance import check_provenance

    path = RESULTS / name
    d = json.loads(path.read_text())
    prov = check_provenance(d, str(path.relative_to(REPO_ROOT)))
    scenes = list(dict.fromkeys(r["scene"] for r in d["scenes"]))

    def ep(c):
        if c is None:
            return "—"
        if c["false_completion"]:
            return "**false**"
        return _f(c["p95_mm"], ".3f") if c["status"] == "completed" else c["status"]

    rows = ["| scene | seeds | RMS px | rotation ° | position mm | focal % | contour px | plant, shipped G_q | "
            "plant, calibrated | rendered, calibrated |", "|---|---|---|---|---|---|---|---|---|---|"]
    for sc in scenes:
        rs = [r for r in d["scenes"] if r["scene"] == sc]
        worst = {k: max(r[k] for r in rs) for k in ("rms_px", "rotation_deg", "position_mm", "focal_pct", "contour_px")}
        plant = " / ".join(ep(r["plant_calibrated"]) for r in rs)
        rend = next((ep(r["rendered_calibrated"]) for r in rs if "rendered_calibrated" in r), "—")
        rows.append(f"| `{sc}` | {len(rs)} | {worst['rms_px']:.3f} | {worst['rotation_deg']:.3f} | "
                    f"{worst['position_mm']:.2f} | {worst['focal_pct']:.3f} | {worst['contour_px']:.3f} | "
                    f"{ep(rs[0]['plant_shipped_gq'])} | {plant} | {rend} |")
    rows += ["", "Errors: the worst camera of the worst seed, against the true rig. Episodes: p95 [mm] after "
             "contact (a status where it did not complete); the plant column lists each seed. "
             f"**{d['false_completions']} false completions; {len(d['failures'])} calibrations failed.**", ""]
    poses = [r for r in d["poses"] if "failed" not in r]
    ns = sorted({r["poses"] for r in d["poses"]})
    rows += ["| poses (`circle_distorted`) | rotation ° | position mm | principal px | k1 error | contour px |",
             "|---|---|---|---|---|---|"]
    for n in ns:
        rs = [r for r in poses if r["poses"] == n]
        failed = sum(1 for r in d["poses"] if r["poses"] == n and "failed" in r)
        if not rs:
            rows.append(f"| {n} | failed ({failed}) | | | | |")
            continue
        med = {k: float(np.median([r[k] for r in rs])) for k in ("rotation_deg", "position_mm", "principal_px",
                                                                   "k1_error", "contour_px")}
        rows.append(f"| {n}{f' ({failed} failed)' if failed else ''} | {med['rotation_deg']:.3f} | "
                    f"{med['position_mm']:.2f} | {med['principal_px']:.2f} | {med['k1_error']:.4f} | "
                    f"{med['contour_px']:.3f} |")
    rows += ["", "Medians over the seeds; the worst camera of each calibration.", "",
             f"`{prov['command']}` at {str(prov['commit'])[:10]} on {prov['machine']['cpu']} ({prov['date'][:10]}), "
             f"{len(d['scenes']) + len(d['poses'])} calibrations in {d['wall_s'] / 60:.1f} min."]
    return "\n".join(rows)


BLOCKS["calibration-table"] = calibration_table


def realism_table(name: str = "realism.json") -> str:
    """The realism study (scripts/realism_study.py): per factor and level (rows) and scene
    (columns), p95 [mm] (or the status), and the vision's own p95 error [px]; then the goals.
    Refuses a JSON without provenance."""
    from stereo_servo.provenance import check_provenance

    path = RESULTS / name
    d = json.loads(path.read_text())
    prov = check_provenance(d, str(path.relative_to(REPO_ROOT)))
    scenes = list(dict.fromkeys(r["scene"] for r in d["rows"]))

    def level(r):  # part_rim is cluttered already: its clutter cell takes the clutter away
        return "on (`part_rim`: off)" if r["factor"] == "clutter" else r["level"]

    cells = {(r["factor"], level(r), r["scene"]): r for r in d["rows"]}
    order = list(dict.fromkeys((r["factor"], level(r)) for r in d["rows"]))

    def show(r):
        if r is None:
            return "—"
        if r.get("false_completion"):
            return "**false**"
        v = (r.get("vision_error_px") or {}).get("p95")
        vis = f" ({v:.2f} px)" if v is not None else ""
        if r["status"] != "completed":
            return f"{r['status']}{vis}"
        return f"{_f(r['p95_mm'], '.3f')}{vis}"

    rows = ["| factor | level | " + " | ".join(f"`{s}`" for s in scenes) + " |", "|---|---|" + "---|" * len(scenes)]
    for f, lv in order:
        rows.append(f"| {f} | {lv} | " + " | ".join(show(cells.get((f, lv, s))) for s in scenes) + " |")
    done = [r for r in d["rows"] if r["factor"] == "all" and r["level"] == "calibrated"]
    goal = [r for r in done if r["scene"] in ("circle", "knot", "part_rim")]
    met = [r for r in goal if r["status"] == "completed" and (r.get("p95_mm") or 9) <= 0.5 and (r.get("speed_mm_s") or 0) >= 15]
    ratio = [r["step_over_two_full_renders"] for r in d["rows"]
             if r["factor"] in ("lens", "noise") and "step_over_two_full_renders" in r]
    fails = []
    for sc in scenes:
        if cells[("base", "shipped", sc)]["status"] != "completed":
            fails.append(f"`{sc}` — (it ends {cells[('base', 'shipped', sc)]['status']} without a lens too)")
            continue
        bad = [float(lv.split()[1]) for (f, lv, s), r in cells.items()
               if s == sc and f == "lens" and (r["status"] != "completed" or r.get("false_completion"))]
        fails.append(f"`{sc}` {min(bad, key=abs):+.1f}" if bad else f"`{sc}` none")
    speeds = ", ".join(f"`{r['scene']}` {_f(r['p95_mm'], '.3f')} mm at {_f(r['speed_mm_s'], '.1f')} mm/s" for r in goal)
    rows += ["", "p95 [mm] after contact, rendered at 1280×960 (a status where the episode did not complete), and "
             "in brackets the vision's own error: the p95 over the steps of the measured tip centre against the true "
             "tip's projection [px]. `lens` cells run a pinhole G_q (the lens is an unmodelled error).", "",
             f"**{d['false_completions']} false completions in {len(d['rows'])} episodes.** Goal (every factor at the "
             f"typical level, the calibrated model, p95 ≤ 0.5 mm at ≥ 15 mm/s on `circle`, `knot`, `part_rim`): "
             f"{len(met)} of {len(goal)} met ({speeds}). A pinhole G_q stops completing at k1 (nearest zero; none: not within "
             f"-0.3…+0.1): {'; '.join(fails)}. The step with a lens or sensor noise costs "
             f"{min(ratio):.2f}–{max(ratio):.2f}× two full-frame renders of the same scene (ROI kept; goal ≤ 0.5)."
             if ratio else "", "",
             f"`{prov['command']}` at {str(prov['commit'])[:10]} on {prov['machine']['cpu']} ({prov['date'][:10]}), "
             f"{len(d['rows'])} episodes in {d['wall_s'] / 60:.0f} min (2 worker processes)."]
    return "\n".join(rows)


BLOCKS["realism-table"] = realism_table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args(argv)
    blocks = {marker: fn() for marker, fn in BLOCKS.items()}
    if not args.write:
        for body in blocks.values():
            print(body, end="\n\n")
        return 0
    for page in write_blocks(blocks):
        print(f"updated {page.relative_to(REPO_ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
