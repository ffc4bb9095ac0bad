"""Bad scene input gets a SceneError naming the file, the key and what is allowed."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from stereo_servo.errors import SceneError
from stereo_servo.robot import SCENES_DIR
from stereo_servo.scene import load_scene

BASE = (SCENES_DIR / "line.toml").read_text()


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def expect(tmp_path: Path, text: str, *patterns: str) -> str:
    p = write(tmp_path, text)
    with pytest.raises(SceneError) as info:
        load_scene(p).start  # loading, then the named start step (IK, view and reach checks)
    msg = str(info.value)
    assert str(p) in msg
    for pat in patterns:
        assert re.search(pat, msg), f"{pat!r} not in {msg!r}"
    return msg


def test_misspelt_key_names_key_and_suggests(tmp_path):
    msg = expect(tmp_path, BASE.replace("focal_length_mm = 12.0", "focal_lenght_mm = 12.0"),
                 r"rig\.focal_lenght_mm", r"did you mean 'focal_length_mm'", r"allowed: .*resolution")
    assert "Traceback" not in msg


def test_unknown_top_level_table(tmp_path):
    expect(tmp_path, BASE + "\n[controler]\nk = 3\n", r"controler", r"did you mean 'controller'")


def test_wrong_type(tmp_path):
    expect(tmp_path, BASE.replace("resolution = [1280, 960]", 'resolution = "1280x960"'),
           r"rig\.resolution", r"expected a list of 2 numbers")
    assert 'duration_s = "auto"' in BASE
    expect(tmp_path, BASE.replace('duration_s = "auto"', "duration_s = true"),
           r"episode\.duration_s", r'expected a finite number or "auto"')
    expect(tmp_path, BASE.replace('duration_s = "auto"', 'duration_s = "long"'),
           r"episode\.duration_s", r'expected a finite number or "auto"')


def test_unknown_contour_kind_lists_the_kinds(tmp_path):
    expect(tmp_path, BASE.replace('kind = "line"', 'kind = "spiral"'),
           r"contour\.kind", r"'spiral'", r"line, circle, ellipse, helix, points")


def test_missing_required_contour_key(tmp_path):
    expect(tmp_path, BASE.replace("end_m = [0.53, 0.06, 0.50]\n", ""), r"contour\.end_m", r"missing")


def test_contour_out_of_view_names_camera_and_amount(tmp_path):
    msg = expect(tmp_path, BASE.replace("end_m = [0.53, 0.06, 0.50]", "end_m = [0.53, 0.30, 0.50]"),
                 r"contour", r"camera '(left|right)'", r"by \d+\.\d px")
    assert "along the curve" in msg


def test_contour_out_of_reach(tmp_path):
    text = BASE.replace("position_m = [1.45, -0.2, 0.40]", "position_m = [2.45, -0.2, 0.40]")
    text = text.replace("position_m = [1.45, 0.2, 0.40]", "position_m = [2.45, 0.2, 0.40]")
    text = text.replace("start_m = [0.47, -0.07, 0.30]", "start_m = [1.47, -0.07, 0.30]")
    text = text.replace("end_m = [0.53, 0.06, 0.50]", "end_m = [1.53, 0.06, 0.50]")
    expect(tmp_path, text, r"contour", r"out of the UR5's reach")


def test_unknown_robot_lists_the_registry(tmp_path):
    expect(tmp_path, BASE.replace("[arm]\n", '[arm]\nrobot = "ur10"\n'),
           r"arm\.robot", r"unknown robot 'ur10'", r"allowed: ur5, panda")


def test_initial_q_needs_one_angle_per_joint_of_the_scenes_robot(tmp_path):
    text = (SCENES_DIR / "circle_panda.toml").read_text()
    text = text.replace("initial_tip_m = [0.56, 0.12, 0.57]", "initial_q_rad = [0.0, -1.9, 1.9, 0.0, 1.5708, 0.0]")
    expect(tmp_path, text, r"arm\.initial_q_rad", r"expected 7 joint angles \(the Panda\), got 6")


def test_bad_values(tmp_path):
    expect(tmp_path, BASE.replace("epsilon_mm = 0.01", "epsilon_mm = 0.01\nv_max_mm_s = -5"), r"controller\.v_max_mm_s", r"> 0")
    expect(tmp_path, BASE.replace("[arm]\n", "[arm]\ninitial_q_rad = [0, 0, 0, 0, 0, 0]\n"),
           r"arm", r"exactly one of initial_tip_m or initial_q_rad")
    expect(tmp_path, "rig = 3\n", r"rig", r"expected a table")
    expect(tmp_path, "this is = not toml", r"not valid TOML")


def test_model_error_for_unknown_camera(tmp_path):
    expect(tmp_path, BASE + "\n[model_error.middle]\nrotation_deg = 2\n", r"model_error\.middle", r"left, right")


def test_unknown_scene_name_lists_shipped_scenes():
    with pytest.raises(SceneError, match=r"shipped scenes: .*circle"):
        load_scene("no_such_scene")


def test_overrides_are_validated_like_file_keys():
    s = load_scene("line", ["controller.k=10", "episode.duration_s=3"])
    assert s.settings["controller"]["k"] == 10.0 and s.settings["episode"]["duration_s"] == 3.0
    with pytest.raises(SceneError, match=r"controller\.kk.*did you mean 'k'"):
        load_scene("line", ["controller.kk=10"])


def test_load_scene_takes_the_tables_as_a_dict():
    """``ss.load_scene(dict)``: the same scene as the file; a bad key names ``<dict>``; a
    source of another type is a SceneError saying what a source may be (it was a TypeError)."""
    import tomllib

    import numpy as np

    raw = tomllib.loads((SCENES_DIR / "circle.toml").read_text())
    a, b = load_scene(raw, check_reach=False), load_scene("circle", check_reach=False)
    assert a.name == "scene" and load_scene({**raw, "name": "mine"}, check_reach=False).name == "mine"
    assert {**a.settings, "name": "circle"} == b.settings
    assert np.allclose(a.contour.dense(1e-3), b.contour.dense(1e-3))
    assert raw["contour"]["kind"] == "circle"  # the caller's dict is not changed by overrides
    load_scene(raw, {"contour.radius_m": 0.05}, check_reach=False)
    assert raw["contour"]["radius_m"] == 0.07
    with pytest.raises(SceneError, match=r"<dict>: controller.k: expected a finite number") as info:
        load_scene(raw, ["controller.k=abc"], check_reach=False)
    assert info.value.key == "controller.k"
    with pytest.raises(SceneError, match="a file path, a shipped scene's name or a dict"):
        load_scene(42)


@pytest.mark.parametrize("normal", ["[0,0,1]", "[0,0.05,1]"])
def test_a_contour_seen_edge_on_is_refused_at_load_naming_the_camera(normal, capsys):
    """A circle whose plane holds (nearly) both cameras' centres images as a segment traced
    twice: it loaded, then the episode ended ``error`` blaming the arm. Now a SceneError (exit
    2) names the camera, the folded share and what to change."""
    from stereo_servo.cli import main

    with pytest.raises(SceneError, match=r"image in camera 'left' folds onto itself: \d+% .*contour\.normal") as info:
        load_scene("circle", [f"contour.normal={normal}"], check_reach=False)
    assert info.value.key == "contour"
    assert main(["keys", "circle", "--set", f"contour.normal={normal}"]) == 2
    assert "folds onto itself" in capsys.readouterr().err
    load_scene("circle", ["contour.normal=[0,0.2,1]"], check_reach=False)  # 11° off edge-on: fine


def test_a_contour_too_small_to_segment_is_refused_at_load():
    with pytest.raises(SceneError, match=r"image in camera 'left' is \d+\.\d px long, under 20 px") as info:
        load_scene("circle", ["contour.radius_m=0.001"], check_reach=False)
    assert info.value.key == "contour"


@pytest.mark.slow
def test_export_is_portable_its_meshes_beside_it_by_relative_path(tmp_path):
    """``stereo-servo export SCENE -o DIR/`` writes world.xml and meshes/; nothing in the file
    points at this machine (it named the site-packages mesh directory); moved elsewhere, the
    directory opens in plain MuJoCo and compiles to the same model."""
    import shutil

    import mujoco
    import numpy as np

    from stereo_servo.cli import main

    assert main(["export", "circle", "-o", str(tmp_path / "w") + "/"]) == 0
    xml = (tmp_path / "w" / "world.xml").read_text()
    assert 'meshdir="meshes"' in xml and "site-packages" not in xml and str(tmp_path) not in xml
    moved = tmp_path / "elsewhere" / "copy"
    shutil.move(str(tmp_path / "w"), moved)
    model = mujoco.MjModel.from_xml_path(str(moved / "world.xml"))
    from stereo_servo.world import build_spec

    spec = build_spec(load_scene("circle", check_reach=False))
    spec.compile()
    here = mujoco.MjModel.from_xml_string(spec.to_xml())  # the same MJCF, meshes from the installation
    assert (model.ncam, model.nmesh, model.nbody, model.nu) == (here.ncam, here.nmesh, here.nbody, here.nu)
    assert np.array_equal(model.mesh_vert, here.mesh_vert)  # the same meshes, read from the copies
    assert main(["export", "circle", "-o", str(tmp_path / "one.xml")]) == 0  # a file name: meshes/ beside it
    assert mujoco.MjModel.from_xml_path(str(tmp_path / "one.xml")).nmesh == model.nmesh


@pytest.mark.parametrize("sensor", ["[9.2e-285, 6.6]", "[8.8, 1e300]", "[400.0, 6.6]"])
def test_field_of_view_out_of_range_names_key_and_range(tmp_path, sensor):
    """A sensor (or focal length) whose field of view no pinhole describes is refused at load:
    the hypothesis fuzz found a denormal width overflowing the image-degeneracy check."""
    text = BASE.replace("sensor_size_mm = [8.8, 6.6]", f"sensor_size_mm = {sensor}", 1)
    assert text != BASE
    expect(tmp_path, text, r"rig\.sensor_size_mm", r"field of view",
           r"allowed: 0\.5° to 150°")


@pytest.mark.parametrize("value", ["0", "-0.04", "11", '"none"'])
def test_a_stated_noise_out_of_range_names_the_key_and_what_is_allowed(value):
    """``vision.stated_noise_px`` is ``"auto"`` or a positive number of pixels: 0 would claim
    exact images (matching down to the floor), and only "auto" is a word."""
    with pytest.raises(SceneError, match=r"vision\.stated_noise_px.*(auto|finite number)") as info:
        load_scene("circle", [f"vision.stated_noise_px={value}"], check_reach=False)
    assert info.value.key == "vision.stated_noise_px"


def test_the_stated_noise_follows_the_anti_aliasing_and_a_stated_number_is_kept():
    """``auto`` resolves at load (metrics.json's settings then hold the number) to the
    pipeline's measured error: 0.04 px with 4× anti-aliased renders, 0.07 px with crisp ones."""
    from stereo_servo.vision import STATED_NOISE_ALIASED_PX, STATED_NOISE_PX

    assert load_scene("circle", check_reach=False).settings["vision"]["stated_noise_px"] == STATED_NOISE_PX == 0.04
    for crisp in ("render.samples=0", "render.capture_samples=1"):
        assert load_scene("circle", [crisp], check_reach=False).config.vision.stated_noise_px == STATED_NOISE_ALIASED_PX
    assert load_scene("circle", ["vision.stated_noise_px=0.05"], check_reach=False).config.vision.stated_noise_px == 0.05
