"""Fill the README's result tables from the recorded benchmark JSON files.

    python scripts/readme_results.py            # print the tables
    python scripts/readme_results.py --write    # replace them between the README markers

Sources: docs/bench/paper.json (scripts/reproduce_paper.py), docs/bench/accuracy.json
(scripts/accuracy_table.py), docs/bench/circle.json (stereo-servo bench) and
docs/bench/vision.md (scripts/bench_vision.py --accuracy).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from stereo_servo.robot import REPO_ROOT

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scene_reference import replace_block  # noqa: E402  (one README-block writer for both scripts)

BENCH = REPO_ROOT / "docs" / "bench"


def _f(v, fmt: str) -> str:
    return "—" if v is None else format(v, fmt)


def paper_table() -> str:
    rows = ["| scene | status | contact [s] | approach [mm/s] | p95 [mm] | max [mm] | speed [mm/s] | coverage |",
            "|---|---|---|---|---|---|---|---|"]
    for s in json.loads((BENCH / "paper.json").read_text())["results"]:
        rows.append(f"| {s['scene']} | {s['status']} | {_f(s.get('contact_s'), '.2f')} | {_f(s.get('approach_mm_s'), '.1f')} | "
                    f"{_f(s.get('p95_mm'), '.3f')} | {_f(s.get('max_mm'), '.3f')} | {_f(s.get('speed_mm_s'), '.1f')} | "
                    f"{_f(100 * s['coverage'] if s.get('coverage') is not None else None, '.1f')}% |")
    return "\n".join(rows)


def accuracy_table() -> str:
    return json.loads((BENCH / "accuracy.json").read_text())["table"]


def bench_table() -> str:
    b = json.loads((BENCH / "circle.json").read_text())
    off, on = b["step_ms"], b["step_video_ms"]
    split_off, split_on = b["split_ms"], b["split_video_ms"]
    m = b["machine"]
    load = f"{m['load_average'][0]:.1f} → {m['load_average_end'][0]:.1f}"
    rows = [f"Scene `{b['scene']}`, {b['resolution'][0]}×{b['resolution'][1]}, {m['cpu']}, {m['cores']} cores, "
            f"MuJoCo {m['mujoco']}, {m['gl_renderer']}, 1-min load {load}.",
            "", "| figure | video off | video on | target |", "|---|---|---|---|",
            f"| two bare renders (floor) | {b['render2_ms']:.2f} ms | | |",
            f"| closed-loop step (median) | {off:.2f} ms | {on:.2f} ms | |"]
    for k in split_off:
        rows.append(f"| · {k} | {split_off[k]:.2f} ms | {split_on[k]:.2f} ms | |")
    t = b["targets"]
    def verdict(key):
        return "met" if t[key]["met"] else "**missed**"
    rows += [f"| overhead_ratio | {b['overhead_ratio']:.3f} | | ≤ 1.2: {verdict('overhead_ratio')} |",
             f"| video adds | | {100 * b['video_overhead']:.1f}% | ≤ 30%: {verdict('video_overhead')} |",
             f"| realtime factor | {b['realtime_factor']:.2f} | {b['realtime_factor_video']:.2f} | |"]
    rows += ["", "| vertices per image | controller step, following [ms] | approach [ms] | nearest point [µs] |", "|---|---|---|---|"]
    sc = b["controller_scaling"]
    for z in sc["sizes"]:
        rows.append(f"| {z['vertices']} | {z['controller_step_ms']:.3f} | {z['controller_approach_ms']:.3f} | {z['nearest_us']:.1f} |")
    rows.append(f"| growth exponent | {sc['controller_exponent']:.2f} | {sc['controller_approach_exponent']:.2f} | "
                f"{sc['nearest_exponent']:.2f} |")
    rows.append(f"| target at 5,000 | ≤ 0.5 ms: {verdict('controller_follow_ms_at_5000')} | ≤ 0.5 ms: "
                f"{verdict('controller_approach_ms_at_5000')} | |")
    mem = b["memory"]
    rows += ["", f"Peak memory with video on (Python + ffmpeg): 10-s episode {mem['short']['total_peak_mib']:.0f} MiB, "
             f"60-s episode {mem['long']['total_peak_mib']:.0f} MiB ({100 * mem['growth']:+.1f}%; targets ≤ 10% and "
             f"< 1 GiB: {verdict('memory_growth')}, {verdict('memory_peak_mib')})."]
    return "\n".join(rows)


def vision_table() -> str:
    return (BENCH / "vision.md").read_text().strip()


BLOCKS = {"paper-table": paper_table, "accuracy-table": accuracy_table, "bench-table": bench_table, "vision-table": vision_table}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args(argv)
    readme = REPO_ROOT / "README.md"
    text = readme.read_text()
    for marker, fn in BLOCKS.items():
        body = fn()
        if args.write:
            text = replace_block(text, marker, body)
        else:
            print(body, end="\n\n")
    if args.write:
        readme.write_text(text)
        print(f"updated {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
