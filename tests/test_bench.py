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


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    r = run_bench("circle", output=out, frames=8, sizes=(300, 600), controller_steps=20, approach_steps=10,
                  memory_durations=(0.3, 0.6), roi_sizes=(32, 64), resolutions=((320, 240),), scaling_frames=4,
                  quiet=True)
    return r, out


def test_json_written_with_all_keys(tiny):
    r, out = tiny
    data = json.loads(out.read_text())
    for key in ("scene", "resolution", "frames", "control_rate_hz", "physics_substeps", "render2_ms", "step_ms",
                "step_video_ms", "split_ms", "split_video_ms", "overhead_ratio", "video_overhead",
                "realtime_factor", "realtime_factor_video", "controller_scaling", "memory", "machine", "targets",
                "step_full_ms", "roi_render2_ms", "speedup", "video_ratio", "split_full_ms", "roi_scaling",
                "resolution_scaling"):
        assert key in data, key
    assert set(data["split_ms"]) == set(PHASES) == set(data["split_video_ms"])
    for key in ("cpu", "cores", "mujoco", "numpy", "MUJOCO_GL"):
        assert data["machine"][key], key
    assert data["scene"] == "circle" and data["resolution"] == list(load_scene("circle").resolution)
    assert set(data["targets"]) == {"overhead_ratio", "video_ratio", "realtime_factor", "vision_ms", "control_ms",
                                    "controller_follow_ms_at_5000",
                                    "controller_approach_ms_at_5000", "controller_exponent", "memory_growth",
                                    "memory_peak_mib"}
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
        # short and each of its parts swings with the load
        assert sum(parts.values()) == pytest.approx(r[step], rel=0.25)
    assert r["overhead_ratio"] == pytest.approx(r["step_ms"] / r["render2_ms"])
    assert r["speedup"] == pytest.approx(r["step_full_ms"] / r["step_ms"])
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
