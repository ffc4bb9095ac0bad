"""Package conventions: the version from the installed metadata, the licence and citation files."""

from __future__ import annotations

from importlib import metadata

import pytest

import stereo_servo
from stereo_servo.cli import main
from stereo_servo.robot import REPO_ROOT


def test_version_is_the_installed_metadata(capsys):
    v = metadata.version("stereo_servo")
    assert stereo_servo.__version__ == v
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"stereo-servo {v}"


def test_licence_citation_and_changelog_are_shipped_with_the_source():
    text = (REPO_ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "WITHOUT WARRANTY OF ANY KIND" in text
    cff = (REPO_ROOT / "CITATION.cff").read_text()
    assert "cff-version: 1.2.0" in cff and "preferred-citation:" in cff and "Chang" in cff
    assert "## Unreleased" in (REPO_ROOT / "CHANGELOG.md").read_text()


def test_list_paths_and_show_give_the_shipped_files(capsys):
    """``stereo-servo list --paths`` prints each shipped scene's file; ``show NAME`` prints its
    TOML verbatim (comments included), and that text loads as the same scene."""
    import tomllib

    from stereo_servo.scene import list_scenes

    assert main(["list", "--paths"]) == 0
    paths = capsys.readouterr().out.split()
    assert [p.rsplit("/", 1)[-1] for p in paths] == [f"{n}.toml" for n, _ in list_scenes()]
    assert main(["show", "circle"]) == 0
    shown = capsys.readouterr().out
    assert shown == (REPO_ROOT / "scenes" / "circle.toml").read_text() and shown.lstrip().startswith("#")
    assert tomllib.loads(shown)["contour"]["kind"] == "circle"
    assert main(["show", "no_such_scene"]) == 2
    assert "no shipped scene 'no_such_scene'; allowed: circle" in capsys.readouterr().err


def _readme_first_scene(tmp_path, capsys):
    """The README's walkthrough: ``show circle`` into a file, its ``[contour]`` table replaced
    by the README's ellipse block."""
    import re

    readme = (REPO_ROOT / "README.md").read_text()
    block = re.search(r"```toml\n(\[contour\].*?)```", readme, re.S).group(1)
    assert main(["show", "circle"]) == 0
    text = capsys.readouterr().out
    new = re.sub(r"^\[contour\]\n.*?(?=^\[)", lambda m: block + "\n", text, count=1, flags=re.S | re.M)
    assert new != text and 'kind = "ellipse"' in new
    path = tmp_path / "my_scene.toml"
    path.write_text(new)
    return path


def test_the_readme_first_scene_loads_and_lists_its_contour_keys(tmp_path, capsys):
    path = _readme_first_scene(tmp_path, capsys)
    assert main(["keys", str(path)]) == 0
    keys = [line.split("\t")[0] for line in capsys.readouterr().out.splitlines()]
    assert {"contour.semi_axes_m", "contour.major_axis", "contour.normal"} <= set(keys)
    assert "contour.radius_m" not in keys


@pytest.mark.slow
def test_the_readme_first_scene_runs_to_completion(tmp_path, capsys):
    """``stereo-servo run my_scene.toml -o runs/mine`` as the README has it (video off): exit 0,
    and the metrics line the README prints reads ``completed`` on the contour."""
    import json

    path = _readme_first_scene(tmp_path, capsys)
    out = tmp_path / "mine"
    assert main(["run", str(path), "-o", str(out), "--no-video"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "completed" and m["following_error_mm"]["p95"] <= 0.5 and m["coverage"] >= 0.99


def test_sweep_without_its_extra_says_what_to_install(monkeypatch, capsys, tmp_path):
    """dask, distributed, bokeh, pandas and pyarrow are the ``sweep`` extra: without them
    ``stereo-servo sweep`` and ``sweep-plot`` exit 2 naming what is missing and the pip line
    (the modules are hidden here by blocking their import)."""
    import sys

    for name in ("pandas", "pyarrow"):
        monkeypatch.setitem(sys.modules, name, None)
    spec = tmp_path / "s.toml"
    spec.write_text('scenes = ["circle"]\n')
    for argv in (["sweep", str(spec), "-o", str(tmp_path / "out")], ["sweep-plot", str(tmp_path / "out")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "needs the sweep extra, and pandas, pyarrow are not installed" in err
        assert "pip install 'stereo_servo[sweep]'" in err
    assert not (tmp_path / "out").exists()  # nothing written


def test_the_library_logs_and_the_cli_shows_it_unless_quiet(capsys):
    """Library code logs (``logging``), it does not print: the sweep's note that the plant
    ignores a key reaches stderr through the CLI's handler, and ``-q`` keeps INFO lines out."""
    import logging

    from stereo_servo.sweeps import prepare

    assert main(["list"]) == 0  # installs the CLI's handler at INFO
    capsys.readouterr()
    prepare({"scenes": ["circle"], "set": {"render.samples": 0}}, plant=True)
    assert "stereo-servo: the kinematic plant ignores render.samples" in capsys.readouterr().err
    assert main(["-q", "list"]) == 0
    logging.getLogger("stereo_servo.sweeps").info("an info line")
    assert "an info line" not in capsys.readouterr().err
    assert main(["-v", "list"]) == 0
    logging.getLogger("stereo_servo.sweeps").debug("a debug line")
    assert "stereo-servo: a debug line" in capsys.readouterr().err
    assert main(["list"]) == 0  # back to INFO for the tests after this one
