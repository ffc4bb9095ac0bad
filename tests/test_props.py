"""``[part]``, ``[[prop]]`` and ``render.clutter``: a cell that is not a black void, checked so it
never hides the contour and never looks like the tip or the contour to the vision."""

from __future__ import annotations

import numpy as np
import pytest

import stereo_servo as ss
from stereo_servo.errors import SceneError
from stereo_servo.render import StereoRenderer
from stereo_servo.robot import SCENES_DIR
from stereo_servo.tip import TipTracker
from stereo_servo.vision import DEFAULT_VISION_CONFIG, capture_contours
from stereo_servo.world import build_world

PROP = '\n[[prop]]\nname = "{name}"\nkind = "box"\nsize_m = [0.03, 0.03, 0.03]\nposition_m = {pos}\nrgb = {rgb}\n'


def _scene(tmp_path, base: str, extra: str, name: str = "s.toml"):
    p = tmp_path / name
    p.write_text((SCENES_DIR / f"{base}.toml").read_text() + extra)
    return p


@pytest.mark.parametrize("name", [n for n, _ in ss.list_scenes() if n != "part_rim"])
def test_the_standard_clutter_fits_every_shipped_scene(name):
    """Placed from the contour's and the cameras' geometry: it hides none of the contour (the
    ray check in build_world), the background is no longer black."""
    world = build_world(ss.load_scene(name, {"render.clutter": True}))
    names = {world.model.geom(i).name for i in range(world.model.ngeom)}
    assert {"prop_bench", "prop_wall", "prop_bin", "prop_box", "prop_can"} <= names


def test_in_the_clutter_the_vision_still_measures_tip_and_contour():
    scene = ss.load_scene("part_rim")
    world = build_world(scene)
    with StereoRenderer(world) as r:
        images = r.render()
    contours = capture_contours({c.name: im for c, im in zip(scene.rig.cameras, images)}, DEFAULT_VISION_CONFIG,
                                closed_hint=True)
    for cam, img in zip(scene.rig.cameras, images):
        assert img[: img.shape[0] // 4].mean() > 60  # the wall: not a black background
        obs = TipTracker(camera=cam.name).update(img)
        assert obs.visible and np.linalg.norm(obs.center_px - cam.project(world.tip_position)) < 0.1
        true = ss.Polyline(cam.project(scene.contour.dense(5e-4)), closed=True)
        pieces = contours[cam.name].pieces
        assert len(pieces) == 1
        d = [true.nearest(p).distance for p in pieces[0].polyline().vertices]
        assert np.percentile(d, 95) < 0.2 and max(d) < 0.3  # the part's wall does not bias the rim's centreline


def test_a_prop_that_hides_the_contour_is_refused_naming_it_and_the_camera(tmp_path):
    # a box between the left camera and the circle's top
    p = _scene(tmp_path, "circle", PROP.format(name="crate", pos="[0.9, -0.08, 0.44]", rgb="[0.2, 0.3, 0.7]"))
    with pytest.raises(SceneError, match=r"prop: 'crate' hides \d+% of the contour from camera 'left'"):
        build_world(ss.load_scene(p))


@pytest.mark.parametrize("rgb, what", [("[0.1, 0.8, 0.1]", "the contour's green"), ("[0.9, 0.1, 0.1]", "the tip's red")])
def test_a_prop_in_the_visions_colours_is_refused(tmp_path, rgb, what):
    p = _scene(tmp_path, "circle", PROP.format(name="x", pos="[0.5, 0.4, 0.1]", rgb=rgb))
    with pytest.raises(SceneError, match=rf"prop\[0\]\.rgb: .*{what}"):
        ss.load_scene(p)


def test_grey_and_other_hues_are_allowed(tmp_path):
    for rgb in ("[0.5, 0.5, 0.5]", "[0.1, 0.2, 0.8]", "[0.9, 0.8, 0.1]", "[1.0, 1.0, 1.0]"):
        p = _scene(tmp_path, "circle", PROP.format(name="x", pos="[0.5, 0.4, 0.1]", rgb=rgb))
        assert ss.load_scene(p).config.props[0].rgb == tuple(float(v) for v in rgb.strip("[]").split(","))


@pytest.mark.parametrize("extra, key, why", [
    ('\n[part]\nkind = "flare"\n', r"part\.kind", r"must be closed"),
    ('\n[part]\nkind = "dish"\n', r"part\.kind", r"allowed: none, flare"),
    ('\n[[prop]]\nkind = "cone"\nposition_m = [0.5, 0.4, 0.1]\n', r"prop\[0\]\.kind", r"allowed: box, cylinder, sphere"),
    ('\n[[prop]]\nposition_m = [0.5, 0.4, 0.1]\ntexture = "wood"\n', r"prop\[0\]\.texture", r"checker, speckle"),
    ('\n[[prop]]\nkind = "box"\n', r"prop\[0\]\.position_m", r"missing"),
    ('\n[[prop]]\nposition_m = [0.5, 0.4, 0.1]\nsize_m = [0.1, 0.0, 0.1]\n', r"prop\[0\]\.size_m", r"first 3 sizes"),
])
def test_bad_props_and_parts_name_the_key(tmp_path, extra, key, why):
    base = "line" if "flare" in extra else "circle"
    with pytest.raises(SceneError) as info:
        ss.load_scene(_scene(tmp_path, base, extra))
    import re

    assert re.search(key, str(info.value)) and re.search(why, str(info.value)), str(info.value)


@pytest.mark.slow
def test_part_rim_completes_rendered():
    m = ss.run_episode("part_rim", video=False, figure=False).metrics
    assert m["status"] == "completed", m.get("ambiguous_reason")
    assert m["following_error_mm"]["p95"] < 0.5 and m["coverage"] > 0.99
