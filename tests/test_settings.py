"""Typed settings: frozen dataclasses built once by the loader from the one schema; loading
runs no IK; the start configuration is resolved in one named step, once."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import stereo_servo.ik as ik_mod
from stereo_servo.errors import SceneError
from stereo_servo.scene import SCHEMA, load_scene, resolve_start


def test_every_table_is_a_frozen_typed_view_of_the_resolved_settings():
    sc = load_scene("circle", ["episode.duration_s=12", "controller.tangent_weight.weight=0.25"])
    cfg, raw = sc.config, sc.settings
    assert cfg.episode.duration_s == 12.0 == raw["episode"]["duration_s"]
    assert cfg.controller.kind == "chang" and cfg.controller.tangent_weight.weight == 0.25
    assert raw["controller"]["tangent_weight"] == {"enabled": True, "weight": 0.25}
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.controller.tangent_weight.weight = 0.5  # a layer's settings are frozen too
    for table in ("rig", "arm", "vision", "episode", "render"):
        view = getattr(cfg, table)
        sub = {"sensor_noise"} if table == "render" else set()  # render's sub-table, a dataclass of its own
        assert {f.name for f in dataclasses.fields(view)} == set(SCHEMA[table]) | sub
        for key in SCHEMA[table]:
            v = raw[table][key]
            assert getattr(view, key) == (tuple(v) if isinstance(v, list) else v), (table, key)
    sn = cfg.render.sensor_noise
    assert dataclasses.asdict(sn) == raw["render"]["sensor_noise"] == {"full_well_e": 0.0, "read_noise_e": 0.0, "bits": 8}
    with pytest.raises(dataclasses.FrozenInstanceError):
        sn.bits = 10
    assert cfg.contour.kind == "circle" and isinstance(cfg.contour.center_m, tuple)
    assert [c.name for c in cfg.cameras] == [c["name"] for c in raw["rig"]["camera"]]
    assert set(cfg.model_error) == {c.name for c in cfg.cameras}
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.episode.duration_s = 1.0
    with pytest.raises(AttributeError):
        cfg.episode.durration_s  # noqa: B018 - a misspelt name is an error, not a silent default


def test_loading_runs_no_ik_and_the_start_is_resolved_once(monkeypatch):
    calls = []
    real = ik_mod.solve_tip_ik

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(ik_mod, "solve_tip_ik", counting)
    sc = load_scene("circle")
    assert calls == []  # no IK at load
    q = sc.initial_q
    assert len(calls) == 1
    assert sc.initial_q is q and len(calls) == 1  # cached: resolved once
    pose = resolve_start(sc, check_reach=False)
    np.testing.assert_allclose(pose.q, q)
    assert np.linalg.norm(pose.tip_m - np.array(sc.config.arm.initial_tip_m)) < 1e-4


def test_an_unreachable_start_is_a_scene_error_at_the_start_step_naming_the_key():
    sc = load_scene("circle", ["arm.initial_tip_m=[3.0, 0.0, 0.5]"])  # loads: no IK yet
    with pytest.raises(SceneError, match=r"circle\.toml: arm\.initial_tip_m: the UR5 cannot reach it"):
        sc.start


def test_a_scene_pickles_with_its_typed_view_rebuilt():
    """The video process gets the scene pickled: the typed view (classes built per key set)
    is rebuilt from the resolved settings, equal to the original's."""
    import pickle

    scene = load_scene("helix_rotated", ["controller.k=0.8"])
    back = pickle.loads(pickle.dumps(scene))
    assert back.settings == scene.settings and back.name == scene.name
    assert dataclasses.asdict(back.config) == dataclasses.asdict(scene.config)
    assert back.config.controller.k == 0.8
    np.testing.assert_array_equal(back.rig.cameras[1].project(np.array([0.4, 0.1, 0.3])),
                                  scene.rig.cameras[1].project(np.array([0.4, 0.1, 0.3])))


def test_an_auto_duration_follows_from_the_start_and_the_contour():
    """``episode.duration_s = "auto"`` (every shipped scene): the start tip's distance to the
    contour plus its length at 10 mm/s, plus 5 s, resolved at load; a number stays as given."""
    import tomllib

    from stereo_servo.robot import SCENES_DIR
    from stereo_servo.scene import AUTO_DURATION_MARGIN_S, AUTO_DURATION_SPEED_M_S

    assert AUTO_DURATION_SPEED_M_S == 0.010 and AUTO_DURATION_MARGIN_S == 5.0
    seen = set()
    for name in ("line", "circle", "knot"):
        raw = tomllib.loads((SCENES_DIR / f"{name}.toml").read_text())
        assert raw["episode"]["duration_s"] == "auto"
        s = load_scene(name)
        tip = np.array(s.settings["arm"]["initial_tip_m"])
        d = float(np.min(np.linalg.norm(s.contour.point(np.linspace(0, s.contour.length, 40001)) - tip, axis=1)))
        want = np.ceil((d + s.contour.length) / 0.010 + 5.0)
        assert s.config.episode.duration_s == want == s.settings["episode"]["duration_s"]
        seen.add(want)
    assert len(seen) == 3  # each contour its own
    assert load_scene("line", ["episode.duration_s=12"]).config.episode.duration_s == 12.0
    assert load_scene("line", ["episode.duration_s=auto"]).config.episode.duration_s == load_scene("line").config.episode.duration_s


def test_an_auto_duration_from_a_start_in_joint_angles_is_the_same_as_from_its_tip():
    import tomllib

    from stereo_servo.robot import SCENES_DIR

    scene = load_scene("line")
    raw = tomllib.loads((SCENES_DIR / "line.toml").read_text())
    del raw["arm"]["initial_tip_m"]
    raw["arm"]["initial_q_rad"] = [float(v) for v in scene.start.q]
    by_q = load_scene(raw)
    np.testing.assert_allclose(by_q.start.tip_m, scene.start.tip_m, atol=1e-6)
    assert by_q.config.episode.duration_s == scene.config.episode.duration_s
