"""The README's generated blocks (scene list, scene-key reference) are up to date."""

from __future__ import annotations

import importlib.util

from stereo_servo.robot import REPO_ROOT


def test_readme_scene_blocks_match_the_schema_and_scenes():
    spec = importlib.util.spec_from_file_location("scene_reference", REPO_ROOT / "scripts" / "scene_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = (REPO_ROOT / "README.md").read_text()
    for marker, body in {"scene-list": mod.scene_list(), "scene-reference": mod.reference_table()}.items():
        assert mod.replace_block(text, marker, body) == text, f"README block {marker!r} is stale: run scripts/scene_reference.py --write"


def test_readme_result_tables_match_the_recorded_benchmarks():
    spec = importlib.util.spec_from_file_location("readme_results", REPO_ROOT / "scripts" / "readme_results.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = (REPO_ROOT / "README.md").read_text()
    for marker, fn in mod.BLOCKS.items():
        assert mod.replace_block(text, marker, fn()) == text, f"README block {marker!r} is stale: run scripts/readme_results.py --write"


def test_readme_comparison_block_is_the_recorded_comparison():
    """The controllers-side-by-side table is generated, and the recorded summary aggregates the
    recorded rows (scripts/compare_controllers.py's own summarize)."""
    import json

    text = (REPO_ROOT / "README.md").read_text()
    assert "<!-- comparison-table:begin -->" in text and "<!-- comparison-table:end -->" in text
    spec = importlib.util.spec_from_file_location("compare_controllers", REPO_ROOT / "scripts" / "compare_controllers.py")
    cc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cc)
    d = json.loads((REPO_ROOT / "docs" / "bench" / "comparison.json").read_text())
    ladder = {et: v["levels"] for et, v in d["ladder"].items()}
    assert cc.summarize(d["rows"], ladder, d["controllers"]) == d["summary"]
