"""notebooks/sweep.ipynb runs top to bottom: a tiny calibration-error ladder on the plant."""

from __future__ import annotations

import pytest
import os

import nbformat
import pandas as pd
from nbclient import NotebookClient

from stereo_servo.robot import REPO_ROOT

pytestmark = pytest.mark.slow  # full episodes (the fast tier: pytest -m "not slow")


def test_sweep_notebook_executes(tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))
    nb = nbformat.read(REPO_ROOT / "notebooks" / "sweep.ipynb", as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the ladder's figures were shown
    table = pd.read_parquet(tmp_path / "sweeps" / "ladder" / "results.parquet")
    assert len(table) == 4 and not (table["status"] == "error").any()
