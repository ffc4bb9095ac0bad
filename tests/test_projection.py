"""The package's camera model matches MuJoCo's renderer: the projected 3-D tip lands within
0.5 px of the rendered tip's centroid, across the field of view and for both rigs."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.ik import solve_tip_ik
from stereo_servo.render import StereoRenderer
from stereo_servo.robot import load_pinocchio_arm
from stereo_servo.scene import load_scene
from stereo_servo.world import build_world


def centroid(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


@pytest.mark.parametrize("name", ["line", "circle_rotated"])
def test_projected_tip_matches_rendered_centroid(name):
    scene = load_scene(name)
    world = build_world(scene)
    arm = load_pinocchio_arm()
    targets = [
        np.array([x, y, z])
        for x in (0.45, 0.55)
        for y in (-0.08, 0.0, 0.08)
        for z in (0.30, 0.45)
    ]
    errors = []
    q = scene.initial_q
    with StereoRenderer(world) as r:
        for target in targets:
            q = solve_tip_ik(arm, target, tool_axis=scene.tool_axis, q0=q)
            world.set_q(q)
            for cam, img in zip(scene.rig.cameras, r.render()):
                mask = (img[..., 0] > 180) & (img[..., 1] < 90) & (img[..., 2] < 90)
                assert mask.sum() > 30
                errors.append(np.linalg.norm(centroid(mask) - cam.project(world.tip_position)))
    errors = np.array(errors)
    assert errors.max() < 0.5, errors.round(3)
