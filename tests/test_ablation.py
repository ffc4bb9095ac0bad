"""The ablation's variants, its false-alarm rule and its summary (stereo_servo.ablation); the
episodes themselves are the family's and the rendered episode's, tested there."""

from __future__ import annotations

from types import SimpleNamespace

from stereo_servo.ablation import FALSE_ALARM_COVERAGE, FALSE_ALARM_P95_MM, VARIANTS, is_false_alarm, summarize, variant_row
from stereo_servo.controllers.chang.layers import LAYERS


def test_one_row_for_the_paper_one_for_chang_and_one_per_layer():
    names = [v.name for v in VARIANTS]
    assert names[:2] == ["chang_paper", "chang"]
    assert len(names) == 2 + len(LAYERS) and len(set(names)) == len(names)
    for v in VARIANTS[2:]:
        (layer, table), = v.layers.items()
        assert layer in LAYERS and table == {"enabled": not LAYERS[layer].default_enabled}
        assert v.controller_table() == {"kind": "chang", layer: table}


def test_a_false_alarm_is_a_refusal_with_the_tip_on_c():
    on_c = (FALSE_ALARM_P95_MM, FALSE_ALARM_COVERAGE)
    assert all(is_false_alarm(s, *on_c) for s in ("ambiguous", "stuck", "timeout"))
    assert not is_false_alarm("completed", *on_c)  # not a refusal
    assert not is_false_alarm("ghost", *on_c) and not is_false_alarm("degenerate", *on_c)
    assert not is_false_alarm("ambiguous", FALSE_ALARM_P95_MM + 1e-6, 1.0)  # off C: a fair refusal
    assert not is_false_alarm("ambiguous", 0.1, FALSE_ALARM_COVERAGE - 1e-6)
    assert not is_false_alarm("stuck", None, None)  # never followed


def test_the_summary_counts_each_column():
    case = SimpleNamespace(family="closed", index=0, model="exact")
    rows = [variant_row(case, "completed", {"p95_mm": 0.2, "coverage": 1.0, "speed_mm_s": 18.0}),
            variant_row(case, "completed", {"p95_mm": 3.0, "coverage": 0.7, "speed_mm_s": 20.0}),  # false
            variant_row(case, "ambiguous", {"p95_mm": 0.3, "coverage": 1.0, "speed_mm_s": 16.0}),  # alarm
            variant_row(case, "following", {"p95_mm": None, "coverage": 0.1, "speed_mm_s": None})]  # ran out
    assert rows[3]["status"] == "timeout"
    s = summarize(rows)
    assert (s["n"], s["completed"], s["false_completions"], s["false_alarms"]) == (4, 2, 1, 1)
    assert s["share_p95_le_0.5"] == 0.5 and s["p95_mm_median"] == 0.3 and s["speed_mm_s_median"] == 18.0
    assert s["statuses"] == {"ambiguous": 1, "completed": 2, "timeout": 1}


def _script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "ablation.py"
    spec = importlib.util.spec_from_file_location("ablation_script", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_merge_replaces_a_variants_rows_and_keeps_each_runs_provenance_and_time(tmp_path):
    import json

    import pytest

    def rows(variant, status):
        return [{"group": "plant", "family": "closed", "index": i, "model": "exact", "variant": variant,
                 "status": status} for i in range(2)]

    base = {"provenance": {"commit": "base"}, "variants": [{"name": "chang_paper"}, {"name": "chang"}],
            "rows": rows("chang_paper", "stuck") + rows("chang", "completed"),
            "summary": {"chang_paper": {"plant": "old paper"}, "chang": {"plant": "old chang"}}, "total_wall_s": 100.0}
    run = {"provenance": {"commit": "run"}, "variants": [{"name": "chang"}], "rows": rows("chang", "ambiguous"),
           "summary": {"chang": {"plant": "new chang"}}, "total_wall_s": 10.0}
    (tmp_path / "a.json").write_text(json.dumps(base))
    (tmp_path / "run.json").write_text(json.dumps(run))
    ab = _script()
    assert ab.merge(tmp_path / "run.json", tmp_path / "a.json") == 0
    got = json.loads((tmp_path / "a.json").read_text())
    assert got["provenance"] == {"commit": "base"} and got["total_wall_s"] == 100.0  # the recorded run's own
    assert got["merged"]["chang"]["commit"] == "run"
    assert got["merged"]["chang"]["wall_s"] == 10.0 and got["merged"]["chang"]["episodes"] == 2
    assert [r["status"] for r in got["rows"] if r["variant"] == "chang"] == ["ambiguous", "ambiguous"]
    assert [r["status"] for r in got["rows"] if r["variant"] == "chang_paper"] == ["stuck", "stuck"]
    assert got["summary"] == {"chang_paper": {"plant": "old paper"}, "chang": {"plant": "new chang"}}
    (tmp_path / "run.json").write_text(json.dumps(run | {"rows": run["rows"][:1]}))
    with pytest.raises(SystemExit, match="ran 1 cases"):
        ab.merge(tmp_path / "run.json", tmp_path / "a.json")
