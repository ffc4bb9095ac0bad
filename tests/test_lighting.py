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


@pytest.mark.parametrize("key, value, words", [
    ("render.light_level_end", 4.0, "0 (no change) or in (0, 3]"),
    ("render.light_direction_end", [0.5, 0.0, 1.0], "opposite to light_direction"),
])
def test_bad_lighting_change_names_the_key(key, value, words):
    with pytest.raises(SceneError) as info:
        ss.load_scene("circle", {key: value})
    assert key in str(info.value) and words in str(info.value)


def test_the_lighting_changes_slowly_from_start_to_end():
    """Linear in the level, uniform in the angle; a world set to the midpoint renders as a
    world built at the midpoint's lighting renders."""
    from stereo_servo.render import StereoRenderer
    from stereo_servo.world import build_world, lighting_at, set_lighting

    ov = {"render.light_level_end": 0.4, "render.light_direction_end": [0.3, 0.8, -0.4], "episode.duration_s": 10.0}
    scene = ss.load_scene("circle", ov)
    level0, d0 = lighting_at(scene, 0.0)
    level5, d5 = lighting_at(scene, 5.0)
    level10, d10 = lighting_at(scene, 12.0)  # held after the duration
    assert (level0, level5, level10) == pytest.approx((1.0, 0.7, 0.4))
    e0 = np.array([-0.5, 0.0, -1.0]) / np.linalg.norm([-0.5, 0.0, -1.0])
    e1 = np.array([0.3, 0.8, -0.4]) / np.linalg.norm([0.3, 0.8, -0.4])
    assert np.allclose(d0, e0) and np.allclose(d10, e1)
    assert np.degrees(np.arccos(d0 @ d5)) == pytest.approx(np.degrees(np.arccos(d5 @ d10)), abs=1e-9)
    world = build_world(scene)
    set_lighting(world, 5.0)
    mid = ss.load_scene("circle", {"render.light_level": level5, "render.light_direction": d5.tolist()})
    with StereoRenderer(world) as a, StereoRenderer(build_world(mid)) as b:
        img_a, img_b = a.render_camera("left"), b.render_camera("left")
    assert np.abs(img_a.astype(int) - img_b.astype(int)).max() <= 1
    with StereoRenderer(build_world(scene)) as c:
        assert np.abs(c.render_camera("left").astype(int) - img_a.astype(int)).max() > 5  # it did change


@pytest.mark.slow
def test_the_line_completes_while_its_light_dims_by_half():
    from stereo_servo.episode import run_episode

    # the light's change is scheduled over episode.duration_s: 20 s, about the line's episode
    m = run_episode("line", overrides={"render.light_level_end": 0.5, "render.light_direction_end": [0.3, 0.8, -0.4],
                                       "episode.duration_s": 20.0},
                    video=False, figure=False).metrics
    assert m["status"] == "completed", m.get("ambiguous_reason")
    assert m["following_error_mm"]["p95"] < 0.5
