"""The package's camera model matches MuJoCo's renderer: the projected 3-D tip lands within
0.5 px of the rendered tip's centroid, across the field of view and for both rigs."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import tip_poses_across_view
from stereo_servo.render import StereoRenderer
from stereo_servo.scene import load_scene
from stereo_servo.world import build_world


def centroid(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["line", "circle_rotated"])
def test_projected_tip_matches_rendered_centroid(name):
    scene = load_scene(name)
    world = build_world(scene)
    errors = []
    with StereoRenderer(world) as r:
        for _ in tip_poses_across_view(scene, world):
            for cam, img in zip(scene.rig.cameras, r.render()):
                mask = (img[..., 0] > 180) & (img[..., 1] < 90) & (img[..., 2] < 90)
                assert mask.sum() > 30
                errors.append(np.linalg.norm(centroid(mask) - cam.project(world.tip_position)))
    errors = np.array(errors)
    # A crude colour-mask centroid: a pose whose disk the tool's edge clips errs by a few tenths
    # of a 640×480 pixel (as many more pixels of a finer image); the rest agree to a tenth.
    assert errors.max() < 0.5 * scene.resolution[0] / 640, errors.round(3)
    assert np.median(errors) < 0.1, errors.round(3)
