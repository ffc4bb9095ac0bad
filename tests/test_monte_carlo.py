"""The Monte Carlo comparison's statistics and its sweep spec (stereo_servo.monte_carlo)."""

from __future__ import annotations

import math

import numpy as np

import pytest

from stereo_servo.monte_carlo import CONTROLLERS, DRAWS, MAGNITUDES, SCENES, spec, summarize, wilson


def test_wilson_interval_matches_known_values():
    """Against the closed form's published values (Newcombe 1998, Table I: 81/263 → 0.2553–0.3662;
    15/148 → 0.0624–0.1605) and its edge cases."""
    lo, hi = wilson(81, 263)
    assert lo == pytest.approx(0.2553, abs=5e-4) and hi == pytest.approx(0.3662, abs=5e-4)
    lo, hi = wilson(15, 148)
    assert lo == pytest.approx(0.0624, abs=5e-4) and hi == pytest.approx(0.1605, abs=5e-4)
    lo, hi = wilson(0, 200)
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.01884, abs=1e-4)  # "0 of 200" still allows ~1.9%
    lo, hi = wilson(200, 200)
    assert hi == 1.0 and lo == pytest.approx(1 - 0.01884, abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)


def test_summarize_counts_no_contact_as_worst():
    rows = [{"status": "completed", "p95_mm": 0.1, "false_completion": False},
            {"status": "completed", "p95_mm": 0.3, "false_completion": False},
            {"status": "completed", "p95_mm": 5.0, "false_completion": True},
            {"status": "error", "p95_mm": None, "false_completion": False}]
    s = summarize(rows)
    assert s["n"] == 4 and s["completed"] == 3 and s["false_completions"] == 1 and s["no_contact"] == 1
    assert s["p95_mm_median"] == 0.3 and s["p95_mm_p90"] is None  # the 90th percentile has no contact
    assert s["within_0_5mm"] == 2 and s["statuses"] == {"completed": 3, "error": 1}
    assert s["completion_ci95"] == list(wilson(3, 4)) and s["false_completion_ci95"] == list(wilson(1, 4))
    assert summarize([]) == {"n": 0}


def test_the_spec_perturbs_every_part_of_both_cameras_and_loads_on_the_sweep_engine():
    """The draws cover rotation, focal length, principal point and position of each camera
    (and the plant's pixel noise), within the stated magnitudes; the sweep engine accepts
    the spec for every scene and controller kind (it loads each key's range midpoint)."""
    from stereo_servo.sweeps import prepare

    for cam in ("left", "right"):
        for key in ("rotation_deg", "rotation_axis", "focal_pct", "principal_px", "position_mm"):
            assert f"model_error.{cam}.{key}" in DRAWS
    assert DRAWS["model_error.left.focal_pct"] == [-MAGNITUDES["focal_pct"][0], MAGNITUDES["focal_pct"][0]]
    sp = spec(2, controllers=("chang_paper", "pbvs"), scenes=("line", "circle"))
    eps = prepare(sp)
    assert len(eps) == 2 * 2 * 2 and all(e.plant for e in eps)
    rendered = spec(1, rendered=True)
    assert "episode.plant_noise_px" not in rendered["random"] and rendered["plant"] is False
    assert set(spec(1)["grid"]["controller.kind"]) == set(CONTROLLERS) and spec(1)["scenes"] == list(SCENES)
    # the same draws for every controller (a paired comparison)
    by = {}
    for e in eps:
        by.setdefault(e.overrides["controller.kind"], []).append(
            tuple(e.overrides["model_error.left.rotation_deg"] for _ in [0]))
    assert by["chang_paper"] == by["pbvs"]
    assert all(math.isfinite(v[0]) for v in by["pbvs"])


def test_the_exact_model_part_zeroes_every_model_error_and_draws_only_the_noise():
    """pbvs's calibrated upper bound: G_q is the true rig (ellipse_tilted's own three model errors
    zeroed too) and the draws differ in the plant's pixel noise only."""
    from stereo_servo.sweeps import prepare

    sp = spec(3, controllers=("pbvs",), scenes=("ellipse_tilted",), exact_model=True)
    assert set(sp["random"]) == {"samples", "seed", "episode.plant_noise_px"}
    for e in prepare(sp):
        for cam in ("left", "right"):
            assert e.overrides[f"model_error.{cam}.rotation_deg"] == 0.0
            assert e.overrides[f"model_error.{cam}.position_mm"] == [0.0, 0.0, 0.0]
    from stereo_servo.scene import load_scene

    e = prepare(sp)[0]
    scene = load_scene("ellipse_tilted", {k: v for k, v in e.overrides.items() if k.startswith("model_error.")})
    for true, model in zip(scene.rig.cameras, scene.model_rig.cameras):
        assert np.allclose(true.rotation, model.rotation) and np.allclose(true.position, model.position)
        assert true.focal_length == model.focal_length and true.principal_offset == model.principal_offset


@pytest.mark.slow
def test_a_resumed_run_says_which_rows_it_ran_and_keeps_the_others(tmp_path):
    """scripts/monte_carlo.py with --resume reruns only the episodes its work directory lacks,
    and the JSON says so per part and controller (``ran``), with the user's --note in the
    provenance: a reader can tell a row run at the recorded commit from one kept."""
    import importlib.util
    import json

    from stereo_servo.robot import REPO_ROOT

    s = importlib.util.spec_from_file_location("monte_carlo_script", REPO_ROOT / "scripts" / "monte_carlo.py")
    mc = importlib.util.module_from_spec(s)
    s.loader.exec_module(mc)
    work, out = tmp_path / "work", tmp_path / "mc.json"
    common = ["--samples", "1", "--rendered", "0", "--workers", "1", "--work", str(work), "--figures", str(tmp_path)]
    assert mc.main([*common, "--controllers", "chang_paper", "-o", str(out)]) == 0
    first = json.loads(out.read_text())
    assert first["ran"]["plant"] == {"chang_paper": len(SCENES)} and "note" not in first["provenance"]
    note = "chang_paper's rows kept from the first run"
    assert mc.main([*common, "--controllers", "chang_paper", "ibvs_stereo", "--resume", "--note", note,
                    "-o", str(out)]) == 0
    second = json.loads(out.read_text())
    assert second["ran"]["plant"] == {"chang_paper": 0, "ibvs_stereo": len(SCENES)}
    assert second["provenance"]["note"] == note
    kept = {r["episode_id"]: r for r in first["rows"]["plant"]}
    again = [r for r in second["rows"]["plant"] if r["controller"] == "chang_paper"]
    assert again and all(r == kept[r["episode_id"]] for r in again)  # the kept rows as they were
