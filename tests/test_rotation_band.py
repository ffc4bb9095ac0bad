"""scripts/rotation_band.py's own logic: its draws (seeded, both senses, per camera), the
overrides each draw loads as, the goal test and the summary's counts."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from stereo_servo.robot import REPO_ROOT
from stereo_servo.scene import load_scene

spec = importlib.util.spec_from_file_location("rotation_band", REPO_ROOT / "scripts" / "rotation_band.py")
rb = importlib.util.module_from_spec(spec)
spec.loader.exec_module(rb)


def test_the_draws_are_seeded_per_camera_in_both_senses():
    a, b = rb.draws(200, 30.0, 0, noise=True), rb.draws(200, 30.0, 0, noise=True)
    assert a == b and a != rb.draws(200, 30.0, 1, noise=True)
    left = np.array([d["left_deg"] for d in a])
    right = np.array([d["right_deg"] for d in a])
    assert np.all(np.abs(left) <= 30) and left.min() < -20 and left.max() > 20
    assert abs(np.corrcoef(left, right)[0, 1]) < 0.2  # independent per camera
    assert all(0 <= d["noise_px"] <= 0.3 for d in a) and all(d["noise_px"] == 0 for d in rb.draws(5, 30, 0, noise=False))


def test_a_draw_turns_each_model_camera_about_its_own_j_axis_and_nothing_else():
    d = {"left_deg": -12.0, "right_deg": 7.5, "noise_px": 0.2}
    sc = load_scene("ellipse_tilted", list(rb.overrides(d, plant=True)), check_reach=False)
    assert sc.settings["episode"]["plant_noise_px"] == pytest.approx(0.2)
    for cam, model, deg in zip(sc.rig.cameras, sc.model_rig.cameras, (-12.0, 7.5)):
        R = model.rotation @ cam.rotation.T
        assert np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))) == pytest.approx(abs(deg))
        assert np.allclose(R @ cam.rotation[:, 1], cam.rotation[:, 1])  # about j
        assert np.allclose(model.position, cam.position) and model.focal_length == cam.focal_length
    assert "episode.plant_noise_px" not in " ".join(rb.overrides(d, plant=False))


def test_the_goal_and_the_summary_count_what_they_say():
    def row(status, p95, speed, false=False, deg=5.0):
        return {"status": status, "p95_mm": p95, "speed_mm_s": speed, "false_completion": false, "max_abs_deg": deg}
    rows = [row("completed", 0.3, 16.0), row("completed", 0.6, 16.0), row("completed", 0.3, 12.0, deg=15.0),
            row("ambiguous", 0.4, 16.0, deg=25.0), row("completed", 2.0, 16.0, false=True, deg=30.0)]
    assert [rb.in_goal(r) for r in rows] == [True, False, False, False, False]
    s = rb.summarize(rows)
    assert (s["n"], s["completed"], s["in_goal"], s["false_completions"]) == (5, 4, 1, 1)
    assert s["statuses"] == {"ambiguous": 1, "completed": 4}
    bins = rb.by_angle(rows)
    assert [bins[k]["n"] for k in ("0-10", "10-20", "20-30")] == [2, 1, 2]


def test_the_verge_is_the_comparisons_inward_rotation_rung_and_bins_both_senses():
    # the comparison's `rotation` rung of +10°: the true cameras verged 10° inwards relative to G_q
    ov = dict(o.split("=") for o in rb.cc.overrides_for("rotation", 10.0))
    d = {"left_deg": float(ov["model_error.left.rotation_deg"]), "right_deg": float(ov["model_error.right.rotation_deg"])}
    assert rb.verge_deg(d) == pytest.approx(10.0)
    assert rb.verge_deg({"left_deg": 5.0, "right_deg": 5.0}) == 0.0  # both turned the same way: no verge

    def row(left, right, status="completed"):
        return {"status": status, "p95_mm": 0.2, "speed_mm_s": 20.0, "false_completion": False,
                "left_deg": left, "right_deg": right}
    rows = [row(30, -30), row(-10, 10), row(-20, 0, "ambiguous"), row(3, 3), row(-30, 30)]
    bins = rb.by_verge(rows)
    assert list(bins) == ["-30 to -15", "-15 to -5", "-5 to 5", "5 to 15", "15 to 30"]
    assert [bins[k]["n"] for k in bins] == [1, 0, 1, 2, 1]  # ±30 land in the closed end bins
    assert (bins["5 to 15"]["completed"], bins["5 to 15"]["in_goal"]) == (1, 1)
    noise = rb.by_noise([{**r, "noise_px": n} for r, n in zip(rows, (0.0, 0.05, 0.1, 0.25, 0.3))])
    assert list(noise) == ["0-0.1", "0.1-0.2", "0.2-0.3"] and [noise[k]["n"] for k in noise] == [2, 1, 2]


def test_the_figure_marks_every_outcome(tmp_path):
    def row(k, left, right, status, p95, false=False):
        return {"controller": k, "scene": "circle", "status": status, "p95_mm": p95, "speed_mm_s": 20.0, "false_completion": false,
                "left_deg": left, "right_deg": right}
    rows = [row("chang", -10, 10, "completed", 0.2), row("chang", 20, -20, "completed", 0.9),
            row("chang", 0, 25, "ambiguous", 3.0), row("chang_arm", 5, 5, "completed", 4.0, false=True)]
    assert [rb.outcome(r) for r in rows] == ["goal", "completed", "honest", "false"]
    doc = {"rows": {"plant": rows, "rendered": rows[:1]}, "max_deg": 30.0, "goal": {"p95_mm": 0.5, "speed_mm_s": 15.0},
           "provenance": {"commit": "0123456789"}}
    out = rb.figure(doc, tmp_path / "band.png")
    import matplotlib.image as mpimg

    img = mpimg.imread(out)
    assert img.shape[0] > 500 and img.shape[1] > 500 and img[..., :3].std() > 0.01  # drawn, not blank
