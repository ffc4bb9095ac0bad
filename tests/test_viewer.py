"""``stereo-servo view``: refused cleanly without a display; under Xvfb it runs the episode to
``run``'s metrics and its window shows the arm."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stereo_servo.cli import main

ARGS = ["line", "--set", "episode.duration_s=1"]
TIMING = {"wall_s", "timing_ms", "realtime_factor", "viewer", "roi", "figure_error"}


def test_without_a_display_view_exits_2_pointing_at_rerun_and_the_video(monkeypatch, capsys, tmp_path):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rc = main(["view", *ARGS, "-o", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "needs a display" in err and "--rerun" in err and "video" in err
    assert not (tmp_path / "metrics.json").exists()


@pytest.fixture(scope="module")
def xvfb():
    """A virtual X display (Debian's xvfb, installed by the test command): its DISPLAY."""
    exe = shutil.which("Xvfb")
    assert exe, "Xvfb is not installed: apt-get install xvfb (scripts/setup.sh does it as root)"
    r, w = os.pipe()
    proc = subprocess.Popen([exe, "-displayfd", str(w), "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                            pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    assert number, "Xvfb did not report its display"
    yield f":{number}"
    proc.terminate()
    proc.wait(timeout=10)


def _cli(args, env, cwd):
    return subprocess.run([sys.executable, "-m", "stereo_servo.cli", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_under_xvfb_view_runs_to_runs_metrics_and_its_window_shows_the_arm(xvfb, tmp_path):
    env = {**os.environ, "DISPLAY": xvfb, "STEREO_SERVO_NO_VIDEO": "1"}
    env.pop("WAYLAND_DISPLAY", None)
    shot = tmp_path / "view.png"
    viewed = _cli(["view", *ARGS, "-o", str(tmp_path / "view"), "--no-realtime", "--screenshot", str(shot)], env,
                  tmp_path)
    assert viewed.returncode == 1, viewed.stderr  # one second: timeout, not completed
    assert "status: timeout" in viewed.stdout and "GLFWError" not in viewed.stderr
    ran = _cli(["run", *ARGS, "-o", str(tmp_path / "run"), "--no-video"], env, tmp_path)
    assert ran.returncode == 1, ran.stderr
    a = json.loads((tmp_path / "view" / "metrics.json").read_text())
    b = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert a["steps"] == b["steps"] == 31
    assert a["viewer"]["realtime"] is False and a["viewer"]["behind_steps"] >= 0 and "viewer" not in b
    assert {k: v for k, v in a.items() if k not in TIMING} == {k: v for k, v in b.items() if k not in TIMING}
    assert np.array_equal(np.load(tmp_path / "view" / "log.npz")["tip"], np.load(tmp_path / "run" / "log.npz")["tip"])

    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    lit_grey = (img.min(axis=2) > 170) & (np.ptp(img, axis=2) < 25)  # the arm's links (rgba 0.72, lit)
    floor = (img.min(axis=2) > 60) & (img.max(axis=2) < 140)  # the chequered floor
    assert lit_grey.sum() > 2000, lit_grey.sum()  # the arm is in the window
    assert floor.mean() > 0.05  # and so is the scene around it
