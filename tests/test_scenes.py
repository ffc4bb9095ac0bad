"""Every shipped scene loads, compiles, steps without MuJoCo warnings and renders both
cameras with the tip and the contour visible; the contour fits both views with margin."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from stereo_servo.render import StereoRenderer
from stereo_servo.robot import SCENES_DIR
from stereo_servo.scene import list_scenes, load_scene
from stereo_servo.world import build_world

SCENES = sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def red_mask(img: np.ndarray) -> np.ndarray:
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return (r > 180) & (g < 90) & (b < 90)


def green_mask(img: np.ndarray) -> np.ndarray:
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return (g > 160) & (r < 110) & (b < 110)


def test_the_paper_scenes_and_a_helix_are_shipped():
    assert {"line", "circle", "line_rotated", "circle_rotated", "helix"} <= set(SCENES)
    assert all(desc for _, desc in list_scenes())


@pytest.mark.parametrize("name", SCENES)
def test_scene_loads_steps_and_renders(name):
    scene = load_scene(name)
    world = build_world(scene)
    m, d = world.model, world.data
    tip0 = world.tip_position
    for _ in range(int(round(0.1 / m.opt.timestep))):
        mujoco.mj_step(m, d)
    assert not np.any(d.warning.number), [mujoco.mjtWarning(i).name for i in np.flatnonzero(d.warning.number)]
    # The servos hold the arm against gravity: the tip stays put (< 0.1 mm).
    assert np.linalg.norm(world.tip_position - tip0) < 1e-4
    with StereoRenderer(world) as r:
        images = r.render()
    for cam, img in zip(scene.rig.cameras, images):
        assert img.shape == (scene.resolution[1], scene.resolution[0], 3) and img.dtype == np.uint8
        assert red_mask(img).sum() > 40, f"tip not visible in camera {cam.name}"
        assert green_mask(img).sum() > 200, f"contour not visible in camera {cam.name}"
        # No scene colour other than the tip is tip-red, and the red blob sits on the tip.
        ys, xs = np.nonzero(red_mask(img))
        uv = cam.project(world.tip_position)
        assert np.hypot(xs.mean() - uv[0], ys.mean() - uv[1]) < 1.0


@pytest.mark.parametrize("name", SCENES)
def test_both_cameras_see_the_whole_contour_with_margin(name):
    scene = load_scene(name)
    W, H = scene.resolution
    pts = scene.contour.dense(1e-3)
    for cam in scene.rig.cameras:
        uv = cam.project(pts)
        margin = min(uv[:, 0].min(), W - 1 - uv[:, 0].max(), uv[:, 1].min(), H - 1 - uv[:, 1].max())
        assert margin > 30, f"{name}: contour only {margin:.0f} px inside camera {cam.name}"
        assert np.all(cam.depth(pts) > 0.6) and np.all(cam.depth(pts) < 1.1)  # 0.6–1.0 m workspace


@pytest.mark.parametrize("name", ["line", "line_rotated"])
def test_shipped_lines_stay_out_of_the_epipolar_planes(name):
    scene = load_scene(name)
    c1, c2 = (c.position for c in scene.rig.cameras)
    line = scene.contour
    mid = line.point(line.length / 2)
    n = np.cross(c2 - c1, mid - c1)
    n /= np.linalg.norm(n)
    angle = np.degrees(np.arcsin(abs(line.direction @ n)))
    assert angle > 30.0, angle


def test_rotated_scenes_have_inward_cameras_and_a_parallel_model():
    scene = load_scene("circle_rotated")
    k_true = [c.rotation[:, 2] for c in scene.rig.cameras]
    k_model = [c.rotation[:, 2] for c in scene.model_rig.cameras]
    angle = np.degrees(np.arccos(np.clip(k_true[0] @ k_true[1], -1, 1)))
    assert abs(angle - 40.0) < 1e-6  # each camera 20° inwards
    np.testing.assert_allclose(k_model[0], k_model[1], atol=1e-12)  # model: parallel axes
    # Inwards: the optical axes converge in front of the cameras.
    c1, c2 = (c.position for c in scene.rig.cameras)
    assert np.linalg.norm((c1 + 0.5 * k_true[0]) - (c2 + 0.5 * k_true[1])) < np.linalg.norm(c1 - c2)
