"""Determinism and process boundaries, with real subprocesses: the same scene and seed give
bit-identical results in two processes; SIGINT to the process group (what Ctrl-C and
``timeout -s INT`` send) ends a run `interrupted` with valid log, metrics and partial video."""

from __future__ import annotations

import pytest
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

pytestmark = pytest.mark.slow  # full episodes (the fast tier: pytest -m "not slow")

#: metrics that measure the machine, not the episode
WALL_KEYS = ("wall_s", "realtime_factor", "timing_ms")


def _as_from_a_terminal() -> None:
    """In the child before exec: SIGINT at its default and unblocked, as a shell starts a
    command. An ignored SIGINT is inherited across exec (and Python then keeps ignoring it):
    a test process that had it ignored (something earlier in the same pytest worker) made the
    CLI run through the signal and exit 0."""
    import signal

    signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _run_cli(args, out, *, env_extra=None, **popen):
    env = {**os.environ, "MUJOCO_GL": "egl", "STEREO_SERVO_NO_VIDEO": "1", **(env_extra or {})}
    cmd = [sys.executable, "-m", "stereo_servo.cli", "run", *args, "-o", str(out)]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_as_from_a_terminal, **popen)


def _without_wall_times(m: dict) -> dict:
    m = {k: v for k, v in m.items() if k not in WALL_KEYS}
    for k in ("roi", "video"):  # readout/encoder statistics may carry their own timings
        if isinstance(m.get(k), dict):
            m[k] = {kk: vv for kk, vv in m[k].items() if not any(w in kk for w in ("_s", "_ms", "wall"))}
    return m


def test_same_scene_and_seed_are_bit_identical_across_processes(tmp_path):
    args = ["circle", "--set", "episode.duration_s=1.0", "--set", "vision.noise_sigma=2.0", "--seed", "7", "--no-video"]
    procs = [_run_cli(args, tmp_path / f"run{i}") for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 1, err  # 1 s is not enough to complete: status timeout
    m = [json.loads((tmp_path / f"run{i}" / "metrics.json").read_text()) for i in range(2)]
    assert m[0]["status"] == "timeout" and m[0]["steps"] == 31
    assert _without_wall_times(m[0]) == _without_wall_times(m[1])
    logs = [np.load(tmp_path / f"run{i}" / "log.npz") for i in range(2)]
    assert set(logs[0].files) == set(logs[1].files)
    for k in logs[0].files:
        if k != "step_time_s":
            a, b = logs[0][k], logs[1][k]
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), k


def test_sigint_to_the_process_group_ends_interrupted_with_valid_outputs(tmp_path):
    from stereo_servo.records import read_video

    out = tmp_path / "run"
    # its own session, so the signal goes to its whole process group, as from a terminal or `timeout`
    p = _run_cli(["circle", "--set", "episode.duration_s=30"], out, env_extra={"STEREO_SERVO_NO_VIDEO": "0"},
                 start_new_session=True)
    deadline = time.monotonic() + 240
    # until the encoder has opened its file (its first frame came: the loop runs), then 2 s more.
    # Waiting for 2 kB of it raced the loop: a mostly still view compresses so well that, on a
    # loaded machine, the 30-s circle completed before the file held 2 kB (exit 0).
    while time.monotonic() < deadline and p.poll() is None:
        if out.is_dir() and any(out.glob(".video.mp4.tmp-*")):
            break
        time.sleep(0.1)
    assert p.poll() is None, p.communicate()
    time.sleep(2.0)
    os.killpg(p.pid, signal.SIGINT)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 1, stderr
    assert "status: interrupted" in stdout and "Traceback" not in stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and m["steps"] > 5
    with np.load(out / "log.npz") as log:
        assert len(log["t"]) == m["steps"] and np.isfinite(log["tip"]).all()
    frames, fps = read_video(out / "video.mp4")
    assert len(frames) == m["steps"] and fps == 30
    assert sorted(f.name for f in out.iterdir()) == ["figure.png", "log.npz", "metrics.json", "video.mp4"]
