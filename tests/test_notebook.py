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
