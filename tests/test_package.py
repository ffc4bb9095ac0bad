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
