"""Nothing lost: the output directory is checked before an episode, files are written
atomically, and a second run replaces the first one's results as a set."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from stereo_servo import records
from stereo_servo.cli import main
from stereo_servo.errors import OutputError
from stereo_servo.records import OutputDir, atomic_path, write_json


def test_output_dir_that_cannot_be_created_is_refused_before_the_episode(tmp_path, capsys, monkeypatch):
    import stereo_servo.episode as episode

    def no_episode(*a, **k):
        raise AssertionError("the episode must not start")

    monkeypatch.setattr(episode, "build_stages", no_episode)
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    rc = main(["run", "circle", "-o", str(blocker / "sub"), "--no-video"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert str(blocker / "sub") in err and "cannot be created" in err


def test_output_dir_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(OutputError, match="is not a directory"):
        OutputDir(f).check()


def test_render_to_a_bad_directory_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    assert main(["render", "circle", "-o", str(blocker / "renders")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot be created" in err


def test_atomic_write_keeps_the_old_file_when_interrupted(tmp_path, monkeypatch):
    path = tmp_path / "metrics.json"
    write_json(path, {"run": 1})

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(records.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_json(path, {"run": 2, "big": list(range(1000))})
    assert json.loads(path.read_text()) == {"run": 1}
    assert sorted(os.listdir(tmp_path)) == ["metrics.json"]  # no temporary left behind


def test_atomic_path_removes_its_temporary_on_error(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "log.npz") as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("crash while writing")
    assert os.listdir(tmp_path) == []


def test_stale_temporaries_of_a_dead_run_are_removed(tmp_path):
    dead = tmp_path / ".log.npz.tmp-999999999-0.npz"  # no such process
    dead.write_bytes(b"truncated")
    mine = tmp_path / f".log.npz.tmp-{os.getpid()}-7.npz"  # a live process's: kept
    mine.write_bytes(b"in progress")
    user = tmp_path / "notes.txt"
    user.write_text("mine")
    OutputDir(tmp_path).check()
    assert not dead.exists() and mine.exists() and user.exists()


def _short_run(out, **kw):
    from stereo_servo.episode import run_episode
    from stereo_servo.scene import load_scene

    return run_episode(load_scene("circle", check_reach=False), out_dir=out, max_steps=4, **kw)


@pytest.mark.slow
def test_second_run_replaces_the_first_completely(tmp_path, monkeypatch):
    monkeypatch.setenv("STEREO_SERVO_NO_VIDEO", "0")
    (tmp_path / "notes.txt").write_text("the user's own file")
    first = _short_run(tmp_path, video=True, figure=True)
    assert set(first.files) == {"video", "figure", "metrics", "log"}
    assert sorted(os.listdir(tmp_path)) == ["figure.png", "log.npz", "metrics.json", "notes.txt", "video.mp4"]

    second = _short_run(tmp_path, video=False, figure=False)
    assert set(second.files) == {"metrics", "log"}
    # no video or figure of the first run is left to be mistaken for the second's
    assert sorted(os.listdir(tmp_path)) == ["log.npz", "metrics.json", "notes.txt"]
    assert json.loads((tmp_path / "metrics.json").read_text())["steps"] == second.metrics["steps"]
    with np.load(tmp_path / "log.npz") as log:
        assert len(log["t"]) == second.metrics["steps"]


@pytest.mark.slow
def test_crash_while_writing_results_leaves_the_previous_set_whole(tmp_path, monkeypatch):
    first = _short_run(tmp_path, video=False, figure=False)
    before = {n: (tmp_path / n).read_bytes() for n in ("metrics.json", "log.npz")}
    assert first.status == "timeout"

    real = np.savez_compressed

    def crash(f, **arrays):
        real(f, **{k: arrays[k] for k in list(arrays)[:2]})  # half the log, then Ctrl-C
        raise KeyboardInterrupt

    import stereo_servo.episode as episode

    monkeypatch.setattr(episode.np, "savez_compressed", crash)
    with pytest.raises(KeyboardInterrupt):
        _short_run(tmp_path, video=False, figure=True)
    assert sorted(os.listdir(tmp_path)) == ["log.npz", "metrics.json"]  # temporaries removed
    assert {n: (tmp_path / n).read_bytes() for n in before} == before


@pytest.mark.slow
def test_the_progress_bar_ends_at_its_total(monkeypatch):
    """The episode's bar counts its records (t = 0 and one per step): it used to count one past
    its total. (tqdm is swapped for a subclass that draws into a buffer even without a TTY.)"""
    import io

    import tqdm as tqdm_module

    from stereo_servo.episode import run_episode

    bars = []

    class Drawn(tqdm_module.tqdm):
        def __init__(self, *args, **kwargs):
            kwargs.update(disable=False, file=io.StringIO())
            super().__init__(*args, **kwargs)
            bars.append(self)

    monkeypatch.setattr(tqdm_module, "tqdm", Drawn)
    r = run_episode("line", video=False, figure=False, progress=True, max_steps=5)
    assert len(bars) == 1
    assert bars[0].n == bars[0].total == len(r.log["t"]) == 6
