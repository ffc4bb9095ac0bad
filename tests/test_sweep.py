"""Sweeps on Dask (issue 13): the table, resume, bad keys before any worker, dead workers, and
bit-identical episodes in a worker and in-process. The cluster tests use the kinematic plant
on one 2-worker LocalCluster shared by the module."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pytest
from distributed.diagnostics.plugin import WorkerPlugin

from stereo_servo import cli
from stereo_servo import sweeps as sw

pytestmark = pytest.mark.slow  # full episodes (the fast tier: pytest -m "not slow")

COLUMNS = ["episode_id", "scene", "seed", "model_error.left.rotation_deg", "status", "following_error_mm.p95",
           "following_error_mm.max", "coverage", "mean_speed_mm_s", "time_to_contact_s", "false_completion",
           "target_error_mm", "false_reached", "wall_s", "error", "gl_renderer", "worker"]

#: 2 scenes × 3 calibration errors on the plant, 1.5 s each (about 0.1-0.3 s of CPU per episode).
SPEC6 = {
    "scenes": ["circle", "line"],
    "seeds": [0],
    "grid": {"model_error.left.rotation_deg": [0.0, 10.0, 20.0]},
    "set": {"episode.duration_s": 1.5},
    "plant": True,
}

# Keys that hold timings or the sweep's own bookkeeping: everything else must match exactly.
_VOLATILE = {"wall_s", "realtime_factor", "timing_ms", "sweep"}


@pytest.fixture(scope="module")
def client():
    c = sw.local_client(2)
    yield c
    cluster = c.cluster
    c.close()
    cluster.close()


def _stable(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in _VOLATILE}


def _jsonable(metrics: dict) -> dict:
    from stereo_servo.records import to_jsonable

    return json.loads(json.dumps(to_jsonable(metrics)))


def test_workers_run_without_dasks_profiler(client):
    """The statistical profiler (every 10 ms, under the GIL) is off on the workers: it feeds
    only the dashboard's Profile page and slowed the episodes by about a tenth."""
    import dask

    on = client.run(lambda: dask.config.get("distributed.worker.profile.enabled"))
    assert len(on) == 2 and not any(on.values())


def test_a_sweep_without_the_dashboard_leaves_port_8787_free(client):
    """With the dashboard off the scheduler's plain HTTP routes (health) are on a free local
    port, not Dask's 8787 (where a cluster of the user's, or a second sweep, would clash), and
    no dashboard page is served."""
    import urllib.error
    import urllib.request

    port = client.scheduler_info()["services"]["dashboard"]  # Dask's name for the HTTP server
    host = "127.0.0.1"
    assert port != 8787
    assert urllib.request.urlopen(f"http://{host}:{port}/health", timeout=10).status == 200
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(f"http://{host}:{port}/status", timeout=10)
    assert err.value.code == 404


def test_plant_sweep_writes_six_rows_with_the_columns(client, tmp_path):
    df = sw.sweep(SPEC6, tmp_path, client)
    assert len(df) == 6 and list(df.columns) == COLUMNS
    assert df["episode_id"].is_unique and not (df["status"] == "error").any(), df[["status", "error"]]
    for table in (pd.read_parquet(tmp_path / "results.parquet"), pd.read_csv(tmp_path / "results.csv")):
        assert list(table.columns) == COLUMNS and len(table) == 6
    assert sorted(set(df["scene"])) == ["circle", "line"]
    assert sorted(set(df["model_error.left.rotation_deg"])) == [0.0, 10.0, 20.0]
    # spec.toml is the spec: it expands to the same episodes.
    assert [e.episode_id for e in sw.prepare(tmp_path / "spec.toml")] == list(df["episode_id"])
    for eid in df["episode_id"]:
        assert (tmp_path / "episodes" / eid / "metrics.json").is_file()
    assert (tmp_path / "figures" / "model_error.left.rotation_deg.png").is_file()
    # Bit-identical in a worker and in-process, for every episode of the sweep.
    ran_in = {w.split(":")[1] for w in df["worker"]}
    assert str(os.getpid()) not in ran_in
    for ep in sw.prepare(SPEC6):
        here = _jsonable(sw.run_task(ep.task())["metrics"])
        there = json.loads((tmp_path / "episodes" / ep.episode_id / "metrics.json").read_text())
        assert _stable(here) == _stable(there), ep.swept
    # sweep-plot redraws the figures from the table alone.
    (tmp_path / "figures" / "model_error.left.rotation_deg.png").unlink()
    assert cli.main(["sweep-plot", str(tmp_path)]) == 0
    assert (tmp_path / "figures" / "model_error.left.rotation_deg.png").is_file()


def test_resume_reruns_exactly_the_deleted_rows(client, tmp_path):
    first = sw.sweep(SPEC6, tmp_path, client, figures=False)
    gone = list(first["episode_id"].iloc[[1, 4]])
    kept = first[~first["episode_id"].isin(gone)]
    kept.to_parquet(tmp_path / "results.parquet", index=False)
    with pytest.raises(sw.StereoServoError, match="resume"):
        sw.sweep(SPEC6, tmp_path, client)
    again = sw.sweep(SPEC6, tmp_path, client, resume=True, figures=False)
    assert sorted(again.attrs["ran"]) == sorted(gone)
    assert list(again["episode_id"]) == list(first["episode_id"])  # same order, all six
    old = kept.set_index("episode_id")["wall_s"]
    assert (again.set_index("episode_id").loc[old.index, "wall_s"] == old).all()  # not rerun
    assert sw.sweep(SPEC6, tmp_path, client, resume=True, figures=False).attrs["ran"] == []


def test_unknown_key_exits_2_before_starting_workers(tmp_path, monkeypatch, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text('scenes = ["circle"]\n[grid]\n"controller.kind" = ["chang", "no_such_law"]\n')

    def no_workers(*a, **k):
        raise AssertionError("workers were started")

    monkeypatch.setattr(sw, "local_client", no_workers)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "-o", str(out), "--plant"]) == 2
    err = capsys.readouterr().err
    assert "controller.kind: unknown controller kind 'no_such_law'; allowed:" in err and "chang" in err and "circle.toml" in err
    assert not (out / "results.parquet").exists()
    spec.write_text('scenes = ["circle"]\n[grid]\n"controller.gain" = [1.0, 2.0]\n')
    assert cli.main(["sweep", str(spec), "-o", str(out), "--plant"]) == 2
    err = capsys.readouterr().err
    assert "controller.gain: unknown key" in err and "circle.toml" in err


@pytest.mark.parametrize("spec, match", [
    ({"scenes": ["circle"], "gird": {}}, "gird: unknown entry"),
    ({"scenes": []}, "scenes: expected a non-empty list"),
    ({"scenes": ["circle"], "grid": {"episode.seed": [1, 2]}}, "seeds"),
    ({"scenes": ["circle"], "random": {"samples": 3, "controller.k": [30.0, 10.0]}}, r"lo ≤ hi"),
    ({"scenes": ["circle"], "random": {"controller.k": [10.0, 30.0]}}, "random.samples"),
    ({"scenes": ["circle"], "grid": {"controller.k": [1.0]}, "set": {"controller.k": 2.0}}, "one table"),
])
def test_bad_specs_name_the_entry(spec, match):
    with pytest.raises(sw.SceneError, match=match):
        sw.prepare(spec)


def test_random_draws_are_in_range_and_stable():
    spec = {"scenes": ["circle"], "seeds": [0, 1],
            "random": {"samples": 4, "seed": 3, "controller.k": [10.0, 30.0],
                       # about the shipped circle's normal [1, 0, 0.3] (a normal near z puts the
                       # cameras' centres in the circle's plane: edge-on, refused at load)
                       "contour.normal": [[0.9, 1.0], [-0.1, 0.1], [0.2, 0.4]]}}
    eps = sw.prepare(spec)
    assert len(eps) == 8 and [e.episode_id for e in eps] == [e.episode_id for e in sw.prepare(spec)]
    for e in eps:
        assert 10.0 <= e.swept["controller.k"] <= 30.0
        n = e.swept["contour.normal"]
        assert len(n) == 3 and 0.9 <= n[0] <= 1.0 and -0.1 <= n[1] <= 0.1 and 0.2 <= n[2] <= 0.4
    assert len({e.episode_id for e in eps}) == 8


def test_an_episode_that_raises_is_an_error_row():
    spec = dict(SPEC6, scenes=["circle"], grid={})
    ep = sw.prepare(spec)[0]
    task = ep.task()
    task["overrides"]["contour.radius_m"] = -0.01  # fails inside the worker's load_scene
    payload = sw.run_task(task)
    row = sw.make_row(ep, payload)
    assert row["status"] == "error" and "radius" in row["error"] and row["wall_s"] >= 0


class KillWorker(WorkerPlugin):
    """Kill the worker process as a task whose key contains ``match`` starts: once
    (when ``marker`` does not exist yet), or every time (``marker`` None)."""

    def __init__(self, match: str, marker: str | None) -> None:
        self.match, self.marker = match, marker

    def transition(self, key, start, finish, **kwargs):
        if finish != "executing" or self.match not in str(key):
            return
        if self.marker is not None:
            if os.path.exists(self.marker):
                return
            Path(self.marker).touch()
        os._exit(1)  # at once: a timer raced short plant episodes, which could finish first


def test_a_killed_worker_loses_no_episode(client, tmp_path):
    client.register_plugin(KillWorker("episode-", str(tmp_path / "killed")), name="kill-once")
    try:
        df = sw.sweep(SPEC6, tmp_path / "out", client, figures=False)
    finally:
        client.unregister_worker_plugin("kill-once")
    assert (tmp_path / "killed").exists()  # a worker did die
    assert len(df) == 6 and not (df["status"] == "error").any(), df[["status", "error"]]


def test_an_episode_that_kills_two_workers_is_recorded(client, tmp_path):
    victim = sw.prepare(SPEC6)[2].episode_id
    client.register_plugin(KillWorker(victim, None), name="kill-always")
    try:
        df = sw.sweep(SPEC6, tmp_path, client, figures=False)
    finally:
        client.unregister_worker_plugin("kill-always")
    row = df.set_index("episode_id").loc[victim]
    assert row["status"] == "error" and row["error"] == sw.WORKER_DIED
    assert len(df) == 6 and (df["status"] != "error").sum() == 5


def test_rendered_episode_through_the_sweep_equals_stereo_servo_run(client, tmp_path, monkeypatch):
    monkeypatch.setenv("STEREO_SERVO_NO_VIDEO", "1")
    sets = {"episode.duration_s": 1.0, "vision.noise_sigma": 1.0}
    df = sw.sweep({"scenes": ["circle"], "seeds": [3], "set": sets}, tmp_path / "sweep", client, figures=False)
    assert len(df) == 1 and df["status"].iloc[0] != "error", df["error"].iloc[0]
    assert df["gl_renderer"].iloc[0]  # the worker's GL renderer string is reported
    argv = ["run", "circle", "--seed", "3", "--no-video", "-o", str(tmp_path / "run")]
    for k, v in sets.items():
        argv += ["--set", f"{k}={v}"]
    cli.main(argv)
    direct = json.loads((tmp_path / "run" / "metrics.json").read_text())
    swept = json.loads((tmp_path / "sweep" / "episodes" / df["episode_id"].iloc[0] / "metrics.json").read_text())
    assert _stable(swept) == _stable(direct)


def test_a_plant_sweep_over_controller_kind_runs_each_kind():
    """Each episode runs the scene's own controller.kind (a plant sweep once ran chang for all):
    the row equals that kind run directly on the plant, and the kinds differ."""
    import numpy as np

    from stereo_servo.metrics import following_stats
    from stereo_servo.plant import simulate_scene
    from stereo_servo.scene import load_scene

    spec = {"scenes": ["line"], "seeds": [0], "grid": {"controller.kind": ["chang", "pbvs"]},
            "set": {"episode.duration_s": 6.0}, "plant": True}
    speeds = {}
    for ep in sw.prepare(spec):
        kind = dict(ep.swept)["controller.kind"]
        m = sw.run_task(ep.task())["metrics"]
        run = simulate_scene(load_scene("line", {"controller.kind": kind, "episode.duration_s": 6.0}))
        direct = following_stats(load_scene("line").contour, run.t, run.r, run.distance, run.s_contour)
        assert m["mean_speed_mm_s"] == pytest.approx(direct["speed_mm_s"], rel=0.05), kind
        speeds[kind] = m["mean_speed_mm_s"]
    assert speeds["pbvs"] == pytest.approx(15.0, abs=0.5)  # pbvs follows at exactly follow_speed_mm_s
    assert not np.isclose(speeds["chang"], speeds["pbvs"], atol=0.05)


def test_the_dashboard_listens_on_this_machine_only_unless_a_host_is_named():
    """Dask's dashboard of a sweep's LocalCluster binds 127.0.0.1 by default (it bound every
    interface with ``dashboard_address=":0"``); a host the user names is used, ``":0"`` too."""
    for dashboard, bound in ((True, {"127.0.0.1"}), (":0", {"0.0.0.0", "::"})):
        c = sw.local_client(1, dashboard=dashboard)
        try:
            server = c.cluster.scheduler.http_server  # tornado's HTTPServer: its listening sockets
            hosts = {sock.getsockname()[0] for sock in server._sockets.values()}
            assert hosts and hosts <= bound, (dashboard, hosts)
            assert c.dashboard_link.startswith("http://")
        finally:
            cluster = c.cluster
            c.close()
            cluster.close()
