"""The benchmark's code path on a tiny configuration: keys, positive and consistent figures.

No timing assertions: only the JSON's shape and its internal consistency.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from stereo_servo import bench
from stereo_servo.bench import PHASES, fit_exponent, run_bench
from stereo_servo.scene import load_scene

# Under pytest-xdist (scripts/test.sh --dist loadgroup) one worker runs all of this module's
# tests, so its module-scoped fixtures (episodes, runs) are computed once, not once per worker.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("test_bench")]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    r = run_bench("circle", output=out, frames=8, sizes=(300, 600), controller_steps=20, approach_steps=10,
                  memory_durations=(0.3, 0.6), roi_sizes=(32, 64), resolutions=((320, 240),), scaling_frames=4,
                  episode_s=0.5, quiet=True)
    return r, out


def test_json_written_with_all_keys(tiny):
    r, out = tiny
    data = json.loads(out.read_text())
    for key in ("scene", "resolution", "frames", "control_rate_hz", "physics_substeps", "render2_ms", "step_ms",
                "step_video_ms", "split_ms", "split_video_ms", "overhead_ratio", "video_overhead",
                "realtime_factor", "realtime_factor_video", "controller_scaling", "memory", "machine", "targets",
                "step_full_ms", "roi_render2_ms", "speedup", "video_ratio", "split_full_ms", "roi_scaling",
                "resolution_scaling", "roi_render2_serial_ms", "step_serial_ms", "split_serial_ms",
                "parallel_speedup", "episode", "episode_video", "episode_wall_ratio", "video_step_ratio"):
        assert key in data, key
    assert set(data["split_ms"]) == set(PHASES) == set(data["split_video_ms"])
    for key in ("cpu", "cores", "mujoco", "numpy", "MUJOCO_GL"):
        assert data["machine"][key], key
    assert data["scene"] == "circle" and data["resolution"] == list(load_scene("circle").resolution)
    assert set(data["targets"]) == {"overhead_ratio", "video_ratio", "realtime_factor", "vision_ms", "control_ms",
                                    "controller_follow_ms_at_5000",
                                    "controller_approach_ms_at_5000", "controller_exponent", "memory_growth",
                                    "memory_peak_mib", "video_step_ratio"}
    assert all(isinstance(t["met"], bool) for t in data["targets"].values())


def test_figures_positive_and_consistent(tiny):
    r, _ = tiny
    for key in ("render2_ms", "step_ms", "step_video_ms", "overhead_ratio", "realtime_factor"):
        assert r[key] > 0, key
    for split, step in (("split_ms", "step_ms"), ("split_video_ms", "step_video_ms")):
        parts = r[split]
        assert all(v >= 0 for v in parts.values()), parts
        assert parts["render"] > 0 and parts["physics"] > 0
        # the median of the sums against the sum of the medians: a step that reads windows is
        # short and each of its parts swings with the load (a busy machine put them 29% apart
        # in a CI run); a phase left out of the split would still show as half the step or less
        assert sum(parts.values()) == pytest.approx(r[step], rel=0.5)
    assert r["overhead_ratio"] == pytest.approx(r["step_ms"] / r["render2_ms"])
    assert r["speedup"] == pytest.approx(r["step_full_ms"] / r["step_ms"])
    assert r["parallel_speedup"] == pytest.approx(r["step_serial_ms"] / r["step_ms"])
    assert r["roi_render2_serial_ms"] > 0 and set(r["split_serial_ms"]) == set(PHASES)
    assert r["roi"]["parallel"] is True  # render.parallel = auto under MUJOCO_GL=egl
    assert {e["timed_steps"] for e in r["episodes"]["serial"]} and sum(e["timed_steps"] for e in r["episodes"]["serial"]) == 8
    assert r["video_step_ratio"] == pytest.approx(r["step_video_ms"] / r["step_ms"])
    epv = r["episode_video"]  # the same whole episode with video, its wall until the file is finished
    assert epv["video"] is True and r["episode"]["video"] is False and epv["steps"] == r["episode"]["steps"]
    assert epv["run_wall_s"] > epv["video_close_wait_s"] >= 0 and r["episode"]["video_close_wait_s"] is None
    assert r["episode_wall_ratio"] == pytest.approx(epv["run_wall_s"] / r["episode"]["run_wall_s"])
    ep = r["episode"]  # the whole (here 0.5-s) episode: 15 steps after the 3 warm-up ones
    assert ep["steps"] == 16 and ep["timed_steps"] == 12 and ep["simulated_s"] == pytest.approx(16 / r["control_rate_hz"])
    assert set(ep["split_mean_ms"]) == set(PHASES) == set(ep["split_median_ms"])
    assert sum(ep["split_mean_ms"].values()) == pytest.approx(ep["step_mean_ms"], rel=1e-9)  # means add up exactly
    assert ep["realtime_factor"] == pytest.approx(1.0 / (r["control_rate_hz"] * 1e-3 * ep["step_mean_ms"]))
    assert ep["step_p99_ms"] >= ep["step_median_ms"] > 0 and ep["roi"]["parallel"] is True
    assert 0 < r["roi_render2_ms"] and r["step_full_ms"] > 0 and r["roi"]["roi_px"] == r["resolution"][0] // 10
    assert [row["roi_px"] for row in r["roi_scaling"]] == [32, 64]
    assert [row["resolution"] for row in r["resolution_scaling"]] == [[320, 240]]
    for row in (*r["roi_scaling"], *r["resolution_scaling"]):
        assert row["roi_render2_ms"] > 0 and row["step_ms"] > 0
    assert r["realtime_factor"] == pytest.approx(1.0 / (r["control_rate_hz"] * 1e-3 * r["step_ms"]))
    cs = r["controller_scaling"]
    assert [row["vertices"] for row in cs["sizes"]] == [300, 600]
    for row in cs["sizes"]:
        assert row["controller_step_ms"] > 0 and row["controller_approach_ms"] > 0 and row["nearest_us"] > 0
    assert np.isfinite(cs["controller_exponent"]) and np.isfinite(cs["nearest_exponent"])
    mem = r["memory"]
    for key in ("short", "long"):
        assert mem[key]["peak_rss_mib"] > 0 and mem[key]["steps"] > 1
        assert mem[key]["status"] != "error", mem[key].get("error")
        # the video's processes' own peaks, sampled while they ran: the video process and ffmpeg
        assert mem[key]["video_peak_source"].startswith("VmHWM")
        names = [p["name"] for p in mem[key]["video_processes"]]
        assert any("stereo_servo._video_process" in n for n in names) and any("ffmpeg" in n for n in names), names
        assert 0 < mem[key]["video_peak_rss_mib"] == pytest.approx(sum(p["peak_rss_mib"] for p in mem[key]["video_processes"]))
        assert mem[key]["total_peak_mib"] == pytest.approx(mem[key]["peak_rss_mib"] + mem[key]["video_peak_rss_mib"])
    assert mem["long"]["steps"] > mem["short"]["steps"]


def test_per_step_phases_come_from_the_loop_timer():
    """The benchmark reads the loop's own phase times: warm-up rows and the last row (no
    physics) are dropped, a phase that did not run counts 0, the step is the phases' sum."""
    nan = np.nan
    times = np.array([[9, 9, 9, 9, 9, 9],  # warm-up
                      [1, 2, 3, 4, 5, 6],
                      [1, 2, nan, nan, 5, 6],  # the tip not seen: no controller, no IK
                      [1, 2, 3, 4, 5, nan]])  # the last step: no physics
    per = bench._per_step(times, warmup=1)
    assert len(per["step"]) == 2
    np.testing.assert_allclose([per[k][0] for k in PHASES], [1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(per["step"], [21, 14])


def test_phase_timer_partitions_a_step():
    from stereo_servo.loop import PhaseTimer

    clock = iter([0.0, 1.0, 3.0, 6.0, 10.0, 15.0, 21.0]).__next__
    timer = PhaseTimer(2, clock=clock)
    timer.begin()
    for phase in range(6):
        timer.lap(phase)
    timer.commit(0)
    np.testing.assert_allclose(timer.times[0], [1, 2, 3, 4, 5, 6])
    assert np.isnan(timer.times[1]).all()


def test_fit_exponent():
    n = np.array([500, 1000, 5000, 20000])
    assert fit_exponent(n, 3e-6 * n) == pytest.approx(1.0)
    assert fit_exponent(n, 2e-3 * np.sqrt(n)) == pytest.approx(0.5)


def test_targets_table_mentions_every_target(tiny):
    r, _ = tiny
    table = bench.format_table(r)
    for key in r["targets"]:
        assert key in table


def test_the_encoders_peak_is_its_own_not_the_forked_pythons():
    """imageio-ffmpeg starts ffmpeg with a preexec_fn, so Python forks; the kernel keeps the
    forked child's pre-exec high-water mark (all of Python's pages, shared) in ru_maxrss. The
    sampled peak is the child's own after exec."""
    import os
    import resource
    import subprocess

    ballast = np.ones(200 * 2**20 // 8)  # 200 MiB resident in this process
    kids = bench._ChildPeaks(period_s=0.02)
    subprocess.run(["sleep", "0.5"], preexec_fn=os.setpgrp, check=True)  # forked, as imageio-ffmpeg does
    peak = kids.stop()
    assert peak is not None and 0 < peak < 20  # sleep's own few MiB
    assert resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024 > 200  # what ru_maxrss says
    assert ballast.sum() == ballast.size


def test_the_replay_bench_reproduces_the_episodes_commands(tmp_path):
    """scripts/bench_replay.py on a short episode: it records windows and controller steps, and
    the replayed controller gives the episode's commands to the bit (else it exits 1)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "bench_replay.py"
    spec = importlib.util.spec_from_file_location("bench_replay", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "replay.json"
    assert mod.main(["line", "--steps", "20", "--repeats", "1", "-o", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["controller"]["same_commands"] is True and d["controller"]["steps"] == 21
    assert d["tip"]["windows"] == 2 * 20 and d["tip"]["ms_per_window"] > 0  # t = 0 reads full frames
    assert d["episode"]["steps"] == 21 and d["in_loop_vs_alone"]["control"] > 0
    from stereo_servo.tip import TipTracker

    assert "update_window" not in vars(TipTracker()) and TipTracker.update_window.__module__ == "stereo_servo.tip"  # no patch outlives the stages it spied on
