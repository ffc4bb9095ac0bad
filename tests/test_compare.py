"""scripts/compare_controllers.py's own logic on a tiny ladder: the rungs' overrides, the rows'
keys and values (finite numbers, or None without contact) and the summary's aggregation."""

from __future__ import annotations

import importlib.util
import math
import statistics

import pytest

from stereo_servo.robot import REPO_ROOT
from stereo_servo.scene import load_scene, parse_override

# Under pytest-xdist (scripts/test.sh --dist loadgroup) one worker runs all of this module's
# tests, so its module-scoped fixtures (episodes, runs) are computed once, not once per worker.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("test_compare")]

spec = importlib.util.spec_from_file_location("compare_controllers", REPO_ROOT / "scripts" / "compare_controllers.py")
cc = importlib.util.module_from_spec(spec)
spec.loader.exec_module(cc)

TINY = {"rotation": [0, 10]}
KINDS = ("chang", "pbvs")
NUMERIC = ("level", "contact_s", "p95_mm", "max_mm", "speed_mm_s", "coverage", "duration_s", "completion_s", "step_ms",
           "wall_s")


@pytest.fixture(scope="module")
def rows():
    # 1 scene × 2 controllers × (exact, rotation 10) at 12 s, plus one case stopped before contact.
    out = cc.run_all(cc.plant_jobs(["line"], KINDS, TINY, duration_s=12.0), workers=1)
    out.append(cc.run_plant_case("line", "chang", "rotation", 10, duration_s=0.5))
    return out


def test_the_rotation_rung_is_circle_rotated_s_model_error():
    """Both cameras verged inwards the way scenes/circle_rotated.toml writes the paper's 20°."""
    me = load_scene("circle_rotated").settings["model_error"]
    got = dict(parse_override(o) for o in cc.overrides_for("rotation", 20))
    assert got == {"model_error.left.rotation_deg": me["left"]["rotation_deg"],
                   "model_error.right.rotation_deg": me["right"]["rotation_deg"]}
    assert cc.overrides_for("focal", 0) == [] and cc.overrides_for("exact", 0) == []
    assert cc.cases(TINY) == [("exact", 0.0), ("rotation", 10.0)]
    for et, levels in cc.LADDER.items():  # every rung loads as a scene
        for lv in levels:
            load_scene("line", cc.overrides_for(et, lv, "line"), check_reach=False)


def test_the_geometric_rungs_move_the_model_cameras_as_described():
    """Issue 28's ladders: each rung changes G_q the way its description says, on the scene's own rig."""
    import numpy as np

    def rigs(et, lv, name="circle"):
        sc = load_scene(name, cc.overrides_for(et, lv, name), check_reach=False)
        return sc.rig.cameras, sc.model_rig.cameras

    (tl, tr), (ml, mr) = rigs("baseline", 20)
    assert np.linalg.norm(mr.position - ml.position) - np.linalg.norm(tr.position - tl.position) == pytest.approx(0.020)
    assert np.allclose((ml.position + mr.position) / 2, (tl.position + tr.position) / 2)
    for et, col in (("position_across", 1), ("position_along", 2)):
        (tl, tr), (ml, mr) = rigs(et, -25)
        assert np.allclose(mr.position - tr.position, -0.025 * tr.rotation[:, col]) and np.allclose(ml.position, tl.position)
    for et, col in (("rotation_right_tilt", 0), ("rotation_right_pan", 1), ("rotation_right_roll", 2)):
        (tl, tr), (ml, mr) = rigs(et, 5)
        R = mr.rotation @ tr.rotation.T  # the error rotation, in the world
        w, v = np.linalg.eig(R)
        axis = np.real(v[:, np.argmin(np.abs(w - 1))])
        assert abs(abs(axis @ tr.rotation[:, col]) - 1) < 1e-9  # about the camera's own axis
        assert np.degrees(np.arccos((np.trace(R) - 1) / 2)) == pytest.approx(5.0)
        assert np.allclose(ml.rotation, tl.rotation)
    (tl, tr), (ml, mr) = rigs("focal_right", -10)
    assert mr.focal_length == pytest.approx(0.9 * tr.focal_length) and ml.focal_length == tl.focal_length
    assert load_scene("line", cc.overrides_for("noise", 0.3), check_reach=False).settings["episode"]["plant_noise_px"] == 0.3
    with pytest.raises(ValueError, match="scene_name"):
        cc.overrides_for("baseline", 20)


def test_pbvs_exact_is_pbvs_with_the_true_rig_on_its_own_rungs():
    """The calibrated upper bound: every model error zeroed (ellipse_tilted's own too), and only
    the rungs its model sees (exact and pixel noise)."""
    import numpy as np

    assert cc.cases(cc.LADDER, "pbvs_exact") == [("exact", 0.0)] + [("noise", float(v)) for v in cc.LADDER["noise"] if v]
    kind, ov = cc.case_overrides("pbvs_exact", "noise", 0.3, "ellipse_tilted")
    sc = load_scene("ellipse_tilted", ov, check_reach=False)
    assert kind == "pbvs" and sc.settings["episode"]["plant_noise_px"] == 0.3
    for t, m in zip(sc.rig.cameras, sc.model_rig.cameras):
        assert np.allclose(t.rotation, m.rotation) and np.allclose(t.position, m.position)
        assert t.focal_length == m.focal_length and t.principal_offset == m.principal_offset
    own = load_scene("ellipse_tilted", check_reach=False)  # the scene's own G_q is off (2% focal, mm, 1°)
    assert own.model_rig.cameras[0].focal_length != own.rig.cameras[0].focal_length
    with pytest.raises(ValueError, match="exact model"):
        cc.case_overrides("pbvs_exact", "rotation", 10, "line")


def test_rows_have_the_keys_and_finite_numbers_or_none(rows):
    assert len(rows) == 5
    for r in rows:
        assert tuple(r) == cc.ROW_KEYS
        assert r["error"] is None, r["error"]
        assert r["mode"] == "plant" and r["scene"] == "line"
        for k in NUMERIC:
            assert r[k] is None or (isinstance(r[k], float) and math.isfinite(r[k])), (k, r[k])
        assert r["completed"] == (r["status"] == "completed")
        assert (r["p95_mm"] is None) == (r["contact_s"] is None) == (r["max_mm"] is None)
        assert r["coverage"] is not None and 0.0 <= r["coverage"] <= 1.0
    short = rows[-1]
    assert short["contact_s"] is None and short["p95_mm"] is None and short["speed_mm_s"] is None
    assert short["status"] != "completed" and short["false_completion"] is False
    exact = [r for r in rows if r["error_type"] == "exact"]
    assert {r["controller"] for r in exact} == set(KINDS) and all(r["p95_mm"] is not None for r in exact)


def test_summary_aggregates_the_rows(rows):
    ladder_rows = rows[:-1]
    summary = cc.summarize(ladder_rows, TINY, KINDS)
    assert [(s["controller"], s["level"]) for s in summary] == [(k, lv) for k in KINDS for lv in (0.0, 10.0)]
    for s in summary:
        et = "exact" if s["level"] == 0 else "rotation"
        g = [r for r in ladder_rows if r["controller"] == s["controller"] and r["error_type"] == et]
        assert s["n"] == len(g) == 1
        assert s["completed"] == sum(r["status"] == "completed" for r in g)
        assert s["false_completions"] == sum(r["false_completion"] for r in g)
        assert s["completion_rate"] == s["completed"] / s["n"]
        assert s["p95_mm_median"] == g[0]["p95_mm"]
        assert s["statuses"] == {g[0]["status"]: 1}


def test_rung_median_counts_no_contact_as_worst():
    def row(p95, status="completed", false=False):
        return {"p95_mm": p95, "max_mm": None if p95 is None else 2 * p95, "speed_mm_s": None, "coverage": 1.0,
                "status": status, "completed": status == "completed", "false_completion": false}
    g = [row(0.1), row(0.3), row(None, "stuck"), row(2.0, "completed", True)]
    s = cc.summarize_rows(g)
    assert s["n"] == 4 and s["contact"] == 3 and s["completed"] == 3 and s["completion_rate"] == 0.75
    assert s["false_completions"] == 1 and s["true_completions"] == 2
    assert s["p95_mm_median"] == statistics.median([0.1, 0.3, 2.0, math.inf]) == 1.15
    assert s["max_mm_median"] == 0.6 and s["speed_mm_s_median"] is None
    assert s["statuses"] == {"completed": 3, "stuck": 1}
    assert cc.summarize_rows([row(None, "stuck"), row(None, "stuck"), row(0.2)])["p95_mm_median"] is None


def _recorded(controllers, rows):
    return {"provenance": {"commit": "base"}, "controllers": list(controllers),
            "ladder": {"rotation": {"levels": [0, 10]}}, "wall_s": {"plant": 1.0, "rendered": None, "total": 1.0},
            "rows": rows}


def test_merge_replaces_a_controllers_rows_and_keeps_both_provenances(rows, tmp_path):
    import json

    base = _recorded(KINDS, rows)
    (tmp_path / "c.json").write_text(json.dumps(base))
    again = [dict(r, status="ambiguous", completed=False) for r in rows if r["controller"] == "chang"]
    run = _recorded(["chang"], again) | {"provenance": {"commit": "run"}}
    (tmp_path / "run.json").write_text(json.dumps(run))
    assert cc.merge(tmp_path / "run.json", tmp_path / "c.json", None) == 0
    got = json.loads((tmp_path / "c.json").read_text())
    assert got["provenance"] == {"commit": "base"} and got["wall_s"] == base["wall_s"]
    assert got["merged"]["chang"]["commit"] == "run" and got["merged"]["chang"]["cases"]["plant"] == len(again)
    assert [r for r in got["rows"] if r["controller"] == "chang"] == again
    assert [r for r in got["rows"] if r["controller"] == "pbvs"] == [r for r in rows if r["controller"] == "pbvs"]
    chang = [s for s in got["summary"] if s["controller"] == "chang"]
    assert chang and all(s["completed"] == 0 for s in chang)  # the summary is the merged rows'
    # a run with other cases than the recorded ones is refused
    (tmp_path / "run.json").write_text(json.dumps(run | {"rows": again[:1]}))
    with pytest.raises(SystemExit, match="ran 1 cases"):
        cc.merge(tmp_path / "run.json", tmp_path / "c.json", None)
