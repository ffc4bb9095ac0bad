"""``render.light_level`` and ``render.light_direction``: the scene lit differently, the vision
unchanged (the tip's colour mask is hue-based; the contour's tube glows by itself)."""

from __future__ import annotations

import numpy as np
import pytest

import stereo_servo as ss
from stereo_servo.errors import SceneError


@pytest.mark.parametrize("key, value, words", [
    ("render.light_level", 0.0, "(0, 3]"),
    ("render.light_level", 3.5, "(0, 3]"),
    ("render.light_direction", [0.0, 0.0, 0.0], "zero vector"),
])
def test_bad_lighting_names_the_key(key, value, words):
    with pytest.raises(SceneError) as info:
        ss.load_scene("circle", {key: value})
    assert key in str(info.value) and words in str(info.value)


@pytest.mark.slow
def test_the_tip_is_measured_alike_in_dim_bright_and_side_light():
    """Measured: 0.02-0.05 px from the tip's projection at levels 0.4, 1 and 1.8 and a light
    from the side, while the images' mean brightness runs 18 → 46 → 59 grey levels."""
    from stereo_servo.render import StereoRenderer
    from stereo_servo.tip import TipTracker
    from stereo_servo.world import build_world

    brightness = {}
    for ov in ({"render.light_level": 0.4}, {}, {"render.light_level": 1.8},
               {"render.light_direction": [0.3, 0.8, -0.4]}):
        scene = ss.load_scene("circle", ov)
        world = build_world(scene)
        with StereoRenderer(world) as r:
            images = r.render()
        for cam, img in zip(scene.rig.cameras, images):
            obs = TipTracker(camera=cam.name).update(img)
            assert obs.visible and np.linalg.norm(obs.center_px - cam.project(world.tip_position)) <= 0.1, (ov, cam.name)
        brightness[ov.get("render.light_level", 1.0) if "render.light_direction" not in ov else "side"] = images[0].mean()
    assert brightness[0.4] < brightness[1.0] < brightness[1.8]
    assert abs(brightness["side"] - brightness[1.0]) > 3  # the side light lights the scene otherwise
