"""``--rerun PATH.rrd``: the recording read back with Rerun's own Python API (``rerun.chunk``)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from stereo_servo import run_episode
from stereo_servo.cli import main
from stereo_servo.errors import MissingExtraError
from stereo_servo.rerun_recording import ENTITIES

SHORT = ["episode.duration_s=2"]  # 61 steps


def _read(path):
    """Per entity path: rows, and the columns' values concatenated over its chunks."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    columns: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        batch = chunk.to_record_batch()
        cols = columns.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            cols.setdefault(name, []).extend(batch.column(name).to_pylist())
    return rows, columns


@pytest.mark.slow
def test_the_recording_holds_every_entity_one_row_per_step_and_changes_nothing(tmp_path):
    path = tmp_path / "circle.rrd"
    recorded = run_episode("circle", overrides=SHORT, video=False, figure=False, rerun=path)
    plain = run_episode("circle", overrides=SHORT, video=False, figure=False)
    for key in ("tip", "y", "u", "q"):  # the recording renders on its own model: the episode is the same
        assert np.array_equal(recorded.log[key], plain.log[key], equal_nan=True), key

    rows, cols = _read(path)
    steps = len(recorded.log["t"])
    cams = [c.name for c in recorded.scene.rig.cameras]
    from stereo_servo.rerun_recording import arm_mesh_geoms
    from stereo_servo.world import build_world

    links = [link for link, _ in arm_mesh_geoms(build_world(recorded.scene).model)]
    assert len(links) == 7  # the UR5's links, each with its mesh
    expected = {"/" + e.replace("<cam>", c).replace("<link>", k) for e in ENTITIES for c in cams for k in links}
    assert expected <= set(rows), sorted(expected - set(rows))
    static = {"/world/contour", *(f"/world/cameras/{c}" for c in cams), *(f"/world/cameras/{c}/image/contour" for c in cams),
              *(f"/world/arm/{k}/mesh" for k in links)}
    for entity in expected - static:
        assert rows[entity] == steps, (entity, rows[entity], steps)
        assert cols[entity]["step"] == list(range(steps)), entity  # one row per control step, in order
    # the links' poses are the arm's at each step: the last one, from the log's joint angles
    world = build_world(recorded.scene)
    world.set_q(recorded.log["q"][-1])
    g = dict(arm_mesh_geoms(world.model))["forearm_link"]
    last = cols["/world/arm/forearm_link"]["Transform3D:translation"][-1]
    np.testing.assert_allclose(np.array(last).reshape(-1)[:3], world.data.geom_xpos[g], atol=1e-6)
    distance = np.array([v[0] for v in cols["/scalars/distance_mm"]["Scalars:scalars"]])
    np.testing.assert_allclose(distance, recorded.log["distance"] * 1e3)
    status = [v[0] for v in cols["/status"]["TextLog:text"]]
    assert status[0] == "approaching" and set(status) <= {"approaching", "following", "tip not seen"}
    tips = cols[f"/world/cameras/{cams[0]}/image/tip"]["Points2D:positions"]
    scale = recorded.scene.config.render.video_scale
    np.testing.assert_allclose(np.array(tips[-1][0]), recorded.log["y"][-1, :2] * scale, rtol=1e-6)


@pytest.mark.slow
def test_the_cli_writes_the_recording_and_names_it(tmp_path, capsys):
    path = tmp_path / "rec" / "run.rrd"
    rc = main(["run", "line", "-o", str(tmp_path / "out"), "--no-video", "--set", "episode.duration_s=0.5",
               "--rerun", str(path)])
    out = capsys.readouterr().out
    assert rc == 1 and "status: timeout" in out  # half a second: not completed
    assert path.is_file() and f"rerun: {path}" in out
    rows, _ = _read(path)
    assert rows["/scalars/distance_mm"] == 16


@pytest.mark.parametrize("args, words", [
    (["--rerun", "episode.mp4"], "must end in .rrd"),
    (["--rerun-spawn"], "needs a display"),
])
def test_bad_rerun_options_are_refused_before_the_episode(tmp_path, monkeypatch, capsys, args, words):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rc = main(["run", "line", "-o", str(tmp_path), "--no-video", *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and words in err and "Traceback" not in err
    assert not (tmp_path / "metrics.json").exists()  # no episode ran


def test_without_the_viewer_extra_the_recording_says_what_to_install(monkeypatch):
    from stereo_servo.rerun_recording import require_viewer_extra

    monkeypatch.setitem(sys.modules, "rerun", None)  # as if rerun-sdk were not installed
    with pytest.raises(MissingExtraError, match=r"pip install 'stereo_servo\[viewer\]'"):
        require_viewer_extra()
