"""The generated blocks of the README and the documentation pages (scene list, scene-key
reference, result tables) are up to date, and the site builds."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys

import pytest

from stereo_servo.robot import REPO_ROOT


def _script(name):
    spec = importlib.util.spec_from_file_location(name, REPO_ROOT / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_scene_blocks_match_the_schema_and_scenes():
    mod = _script("scene_reference")
    blocks = {"scene-list": mod.scene_list(), "scene-reference": mod.reference_table()}
    assert mod.stale_blocks(blocks) == [], "stale: run scripts/scene_reference.py --write"


def test_result_tables_match_the_recorded_benchmarks():
    mod = _script("readme_results")
    assert mod.stale_blocks({m: fn() for m, fn in mod.BLOCKS.items()}) == [], "stale: run scripts/readme_results.py --write"


def test_a_block_must_live_in_exactly_one_page():
    mod = _script("scene_reference")
    with pytest.raises(SystemExit, match="no-such-block"):
        mod.block_file("no-such-block")


def test_comparison_block_is_the_recorded_comparison():
    """The controllers-side-by-side table is generated, and the recorded summary aggregates the
    recorded rows (scripts/compare_controllers.py's own summarize)."""
    page = (REPO_ROOT / "docs" / "results" / "comparison.md").read_text()
    assert "<!-- comparison-table:begin -->" in page and "<!-- comparison-table:end -->" in page
    cc = _script("compare_controllers")
    d = json.loads((REPO_ROOT / "docs" / "results" / "comparison.json").read_text())
    ladder = {et: v["levels"] for et, v in d["ladder"].items()}
    assert cc.summarize(d["rows"], ladder, d["controllers"]) == d["summary"]


def test_readme_is_short_and_points_at_pages_that_exist():
    """A newcomer's README: at most 250 lines; every docs/ page it links to exists."""
    import re

    text = (REPO_ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    links = re.findall(r"\]\((docs/[^)#]+)", text)
    assert links, "the README points at the documentation pages"
    assert [p for p in links if not (REPO_ROOT / p).exists()] == []


def test_api_page_lists_the_flat_public_api():
    mod = _script("api_reference")
    assert (REPO_ROOT / "docs" / "api.md").read_text() == mod.page(), "stale: run scripts/api_reference.py --write"


@pytest.mark.slow
def test_the_documentation_site_builds_strict(tmp_path):
    """``mkdocs build --strict`` (mkdocs.yml at the root, from the ``docs`` extra): a broken link,
    a missing anchor or an API docstring griffe cannot read fails it."""
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
                       cwd=REPO_ROOT, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    assert 'id="stereo_servo.episode.run_episode"' in api and 'id="stereo_servo.scene.load_scene"' in api
    assert (tmp_path / "site" / "method" / "index.html").exists()


def test_every_recorded_result_carries_its_provenance():
    """Every JSON under docs/results/ says its command, commit, machine, date and packages (the
    older ones reconstructed from git, and marked so); the generator refuses one without."""
    from stereo_servo.provenance import check_provenance

    files = sorted((REPO_ROOT / "docs" / "results").glob("*.json"))
    assert len(files) >= 20
    for path in files:
        prov = check_provenance(json.loads(path.read_text()), path.name)
        assert prov["date"] and (prov["commit"] or prov.get("recorded_in")), path.name
    mod = _script("readme_results")
    with pytest.raises(ValueError, match="no 'provenance' block"):
        check_provenance({"results": []}, "x.json")
    assert mod._load("paper.json")["provenance"]["command"].startswith("python scripts/reproduce_paper.py")
