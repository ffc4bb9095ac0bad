"""``render.exposure_ms``: motion blur from renders over the exposure's physics sub-steps."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.errors import SceneError
from stereo_servo.exposure import KINEMATICS_FIELDS, QposHistory, exposed, exposure_samples, exposure_weights
from stereo_servo.ik import solve_tip_ik
from stereo_servo.plants import ArmPlant
from stereo_servo.render import StereoRenderer, window_around
from stereo_servo.robot import load_pinocchio_arm
from stereo_servo.scene import load_scene
from stereo_servo.vision import segment_tip
from stereo_servo.world import build_world


def test_samples_and_weights():
    assert exposure_samples(0.0, 0.002) == 1
    assert exposure_samples(8.0, 0.002) == 5
    w = exposure_weights(5)
    assert w.sum() == pytest.approx(1.0) and w[0] == w[-1] == pytest.approx(w[1] / 2)
    h = QposHistory(3, np.zeros(2))
    h.push(np.ones(2))
    assert [s[0] for s in h.states] == [0.0, 0.0, 1.0]


def test_rendering_the_exposure_leaves_the_physics_bit_identical():
    """The detour through past states touches qpos and its kinematics only, and restores them."""
    scene = load_scene("line", ["render.exposure_ms=8"])
    runs = []
    for detour in (False, True):
        world = build_world(scene)
        world.qpos_history = QposHistory(5, world.data.qpos)
        plant = ArmPlant.for_scene(scene, world)
        renderer = exposed(StereoRenderer)(world, samples=0) if detour else None
        qs = []
        for k in range(12):
            plant.command(np.array([0.0, 0.04, 0.02]))
            plant.advance(plant.dt)
            if renderer is not None:
                renderer.render_windows([window_around(c.project(world.tip_position), 64, scene.resolution)
                                         for c in scene.rig.cameras])
            qs.append({f: getattr(world.data, f).copy() for f in ("qpos", "qvel", "qacc_warmstart", "ctrl",
                                                                    *KINEMATICS_FIELDS)})
        if renderer is not None:
            renderer.close()
        runs.append(qs)
    for a, b in zip(*runs):
        for f in a:
            assert np.array_equal(a[f], b[f]), f


def test_a_moving_tip_is_smeared_along_its_path_and_measured_at_its_middle():
    scene = load_scene("line", ["render.exposure_ms=10"])
    world = build_world(scene)
    arm = load_pinocchio_arm(robot=scene.robot)
    cam = scene.rig.cameras[0]
    start = world.tip_position
    path = [start + np.array([0.0, 1.0, 0.0]) * 2e-3 * i for i in range(6)]  # 10 mm in 10 ms: 1 m/s
    q = world.q
    qs = []
    for p in path:
        q = solve_tip_ik(arm, p, tool_axis=scene.tool_axis, q0=q)
        world.set_q(q)
        qs.append(world.data.qpos.copy())
    world.qpos_history = QposHistory(len(qs), qs[0])
    for s in qs[1:]:
        world.qpos_history.push(s)
    pix = np.array([cam.project(p) for p in path])
    win = window_around(pix.mean(axis=0), 128, scene.resolution)
    with StereoRenderer(world, samples=4) as sharp, exposed(StereoRenderer)(world, samples=4) as blurred:
        still = sharp.render_camera(cam.name, win)
        smear = blurred.render_camera(cam.name, win)

    def red(img):  # any of the tip's light: red above green and blue (the background is grey)
        r, g, b = (img[..., i].astype(int) for i in range(3))
        return r - np.maximum(g, b) > 8

    cols = lambda m: np.flatnonzero(m.any(axis=0))  # noqa: E731  (the path runs along u)
    motion_px = float(np.linalg.norm(pix[-1] - pix[0]))
    assert motion_px > 8.0
    assert len(cols(red(smear))) > len(cols(red(still))) + 0.6 * motion_px
    assert np.array_equal(world.data.qpos, qs[-1])  # the world is back at the capture's state
    w = exposure_weights(len(path))
    middle = (w[:, None] * pix).sum(axis=0) - np.array(win[:2])
    obs = segment_tip(smear, camera=cam.name)
    assert obs.center_px is not None
    along = (pix[-1] - pix[0]) / motion_px
    assert abs((obs.center_px - middle) @ along) < 0.25  # at the exposure's middle along the motion
    # across it the circle fit to a 17-px smear is off by about half a pixel: at 1 m/s the tip's
    # outline is no disk (its fitted arc under the weak-tip limit), at the episodes' 16 mm/s the
    # smear is 0.3 px
    assert np.linalg.norm(obs.center_px - middle) < 1.0
    assert obs.arc_deg < 300


def test_exposure_out_of_range_is_refused_naming_the_key():
    with pytest.raises(SceneError, match=r"render\.exposure_ms: must be in \[0, 33\.3+\d*\] ms"):
        load_scene("line", ["render.exposure_ms=40"])
    with pytest.raises(SceneError, match=r"render\.exposure_ms: 1 ms is shorter than one physics step"):
        load_scene("line", ["render.exposure_ms=1"])


@pytest.mark.slow
def test_the_line_completes_with_an_8ms_exposure():
    from stereo_servo.episode import run_episode

    m = run_episode("line", overrides=["render.exposure_ms=8"], video=False, figure=False).metrics
    assert m["status"] == "completed", m.get("ambiguous_reason")
    assert m["following_error_mm"]["p95"] < 0.5
    assert m["settings"]["render"]["exposure_ms"] == 8.0
