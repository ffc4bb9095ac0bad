"""notebooks/quickstart.ipynb runs top to bottom (video encoding off under test)."""

from __future__ import annotations

import pytest
import os

import nbformat
from nbclient import NotebookClient

from stereo_servo.robot import REPO_ROOT

pytestmark = pytest.mark.slow  # full episodes (the fast tier: pytest -m "not slow")


def test_quickstart_notebook_executes(tmp_path, monkeypatch):
    monkeypatch.setenv("STEREO_SERVO_NO_VIDEO", "1")
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))
    nb = nbformat.read(REPO_ROOT / "notebooks" / "quickstart.ipynb", as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the figures were shown
    assert (tmp_path / "runs" / "notebook_exact" / "metrics.json").is_file()


def test_gym_notebook_executes_and_chang_follows_where_the_naive_law_stays(tmp_path, monkeypatch):
    """notebooks/gym.ipynb: ChangPolicy and a naive proportional policy side by side through
    the Gymnasium environment; Chang's falsifier moves the tip along C, the naive law stays."""
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))
    nb = nbformat.read(REPO_ROOT / "notebooks" / "gym.ipynb", as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs)
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    rows = {line.split("  ")[0].strip(): line for line in text.splitlines() if "coverage" in line}
    assert set(rows) == {"ChangPolicy", "naive proportional"}, text

    def figure(row, name):
        import re

        return float(re.search(rf"{name} +(-?[\d.]+)", row).group(1))

    assert figure(rows["ChangPolicy"], "coverage") >= 10 > figure(rows["naive proportional"], "coverage")
    assert figure(rows["ChangPolicy"], "return") > figure(rows["naive proportional"], "return")
