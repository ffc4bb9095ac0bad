"""`stereo-servo calibrate`: a ChArUco board on the arm, OpenCV's detection and calib3d, a
camera model file that a scene loads with ``model.file``, and failures that write nothing."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from stereo_servo.calibration import Board, CalibrationOptions, _angle_deg, choose_poses, detect, true_mount
from stereo_servo.camera_model import FORMAT, dumps_toml, read_model
from stereo_servo.cli import main
from stereo_servo.errors import SceneError
from stereo_servo.plant import simulate_scene
from stereo_servo.robot import SCENES_DIR
from stereo_servo.scene import load_scene


@pytest.fixture(scope="module")
def circle_model(tmp_path_factory) -> Path:
    """`stereo-servo calibrate circle` with 12 poses (the mount 2 mm and 1° off nominal)."""
    out = tmp_path_factory.mktemp("cal") / "model.toml"
    assert main(["-q", "calibrate", "circle", "-o", str(out), "--poses", "12"]) == 0
    return out


def test_the_model_file_records_the_fit_and_the_errors_against_the_true_rig(circle_model):
    doc = tomllib.loads(circle_model.read_text())
    assert doc["format"] == FORMAT
    assert doc["calibration"]["poses"] == 12
    assert doc["calibration"]["rms_px"] < 0.2  # anti-aliased renders, sub-pixel corners
    truth = load_scene("circle").rig
    for cam, true in zip(doc["camera"], truth.cameras):
        assert cam["name"] == true.name and cam["views"] >= 10
        e = cam["error"]
        # the true rig recovered, each error within a few of its own σ (and absolute bounds)
        assert e["rotation_deg"] < max(0.2, 4 * cam["sigma"]["rotation_deg"])
        assert e["position_mm"] < max(2.0, 4 * cam["sigma"]["position_mm"])
        assert max(map(abs, e["focal_pct"])) < 0.3
        assert e["contour_px"] < 0.1  # where the servo looks, the model is right to a tenth of a pixel
        assert cam["pixel_size_um"] == pytest.approx(true.pixel_size[0] * 1e6)
    mount = doc["calibration"]["mount"]
    assert mount["error"]["position_mm"] < 0.5 and mount["error"]["rotation_deg"] < 0.1
    # the true mount was off nominal by the tolerance: the solve did not just keep the nominal
    R0, t0 = CalibrationOptions().board.nominal_mount()
    assert np.linalg.norm(np.array(mount["position_m"]) - t0) > 0.9e-3
    assert doc["provenance"]["command"].startswith("stereo-servo calibrate")


def test_a_scene_with_the_calibrated_model_loads_it_and_follows_on_the_plant(circle_model):
    scene = load_scene("circle", [f"model.file={circle_model}"])
    true = scene.rig.cameras[0]
    model = scene.model_rig.cameras[0]
    assert model is not true and not np.array_equal(model.position, true.position)
    assert np.linalg.norm(model.position - true.position) < 2e-3
    assert scene.epsilon_px == pytest.approx(load_scene("circle").epsilon_px, rel=1e-9)  # the datasheet pitch
    run = simulate_scene(scene)
    assert run.final_status.value == "completed"
    assert np.percentile(run.distance[run.contact_index():], 95) < 0.5e-3


def test_a_relative_model_file_is_the_scene_files_and_an_override_the_working_directorys(circle_model, tmp_path, monkeypatch):
    text = (SCENES_DIR / "circle.toml").read_text() + '\n[model]\nfile = "cams/model.toml"\n'
    (tmp_path / "cams").mkdir()
    (tmp_path / "cams" / "model.toml").write_bytes(circle_model.read_bytes())
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(text)
    monkeypatch.chdir(circle_model.parent)
    assert load_scene(scene_file).model_rig.cameras[0].fx == pytest.approx(
        read_model(circle_model, ("left", "right"), (1280, 960))[0].fx)
    assert load_scene("circle", ["model.file=model.toml"]).model_rig.cameras[1].name == "right"


def _edit(path: Path, tmp_path: Path, old: str, new: str) -> Path:
    """The model file with the first ``old`` of its first [[camera]] (or of its head) replaced."""
    text = path.read_text()
    head, sep, cams = text.partition("\n[[camera]]\n")
    if old in cams:
        text = head + sep + cams.replace(old, new, 1)
    else:
        assert old in head
        text = head.replace(old, new, 1) + sep + cams
    out = tmp_path / "edited.toml"
    out.write_text(text)
    return out


@pytest.mark.parametrize("old,new,key,why", [
    ('name = "left"', 'name = "centre"', r"camera", r"named 'left'.*has 'centre', 'right'"),
    ("resolution = [1280, 960]", "resolution = [640, 480]", r"camera\[0\]\.resolution", r"not the scene's resolution"),
    ("fx_px = ", "fx_px = -", r"camera\[0\]\.fx_px", r"must be > 0"),
    ("rotation = [[", "rotation = [[2.0, ", r"camera\[0\]\.rotation", r"expected a list of 3 numbers"),
    ('format = "stereo_servo.camera_model/1"', 'format = "opencv"', r"format", r"stereo_servo.camera_model/1"),
    ("pixel_size_um = ", "pixel_size_um = 1e3 + ", r"", r"not valid TOML"),
])
def test_a_bad_model_file_names_the_scene_key_the_file_and_its_key(circle_model, tmp_path, old, new, key, why):
    import re

    bad = _edit(circle_model, tmp_path, old, new)
    with pytest.raises(SceneError) as info:
        load_scene("circle", [f"model.file={bad}"])
    msg = str(info.value)
    assert "model.file" in msg and str(bad) in msg
    assert re.search(key, msg) and re.search(why, msg), msg


def test_model_file_and_model_error_together_are_refused(circle_model):
    with pytest.raises(SceneError, match=r"model\.file: replaces model_error, but the scene also sets "
                                         r"model_error\.left\.rotation_deg"):
        load_scene("circle", [f"model.file={circle_model}", "model_error.left.rotation_deg=2"])
    with pytest.raises(SceneError, match=r"model\.file: .*camera model file not found"):
        load_scene("circle", ["model.file=/nonexistent/model.toml"])


def test_too_few_poses_fail_with_the_reason_and_write_nothing(tmp_path, capsys):
    out = tmp_path / "model.toml"
    assert main(["-q", "calibrate", "circle", "-o", str(out), "--poses", "4"]) == 1
    err = capsys.readouterr().err
    assert "too few boards seen" in err and "in 4 of 4 poses" in err and "nothing written" in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_a_degenerate_pose_set_fails_and_writes_nothing(tmp_path, capsys):
    """Boards all facing the cameras (no tilt): Zhang's method cannot separate focal length and
    depth, and the hand-eye solve has no rotation to work with."""
    out = tmp_path / "model.toml"
    assert main(["-q", "calibrate", "circle", "-o", str(out), "--max-tilt-deg", "0", "--poses", "10"]) == 1
    err = capsys.readouterr().err
    assert "degenerate pose set" in err and "nothing written" in err
    assert "/io/opencv" not in err and "Traceback" not in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args,why", [
    (["--poses", "1"], r"--poses must be in \[3, 500\]"),
    (["--max-tilt-deg", "80"], r"--max-tilt-deg must be in \[0, 60\]"),
    (["-o", "model.txt"], r"must end in \.toml"),
])
def test_bad_options_exit_2_naming_the_option(tmp_path, capsys, monkeypatch, args, why):
    import re

    monkeypatch.chdir(tmp_path)
    argv = ["calibrate", "circle", *args]
    if "-o" not in args:
        argv += ["-o", "model.toml"]
    assert main(argv) == 2
    assert re.search(why, capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_the_lens_is_recovered_and_its_model_follows_better_than_a_pinhole(tmp_path):
    out = tmp_path / "model.toml"
    assert main(["-q", "calibrate", "circle_distorted", "-o", str(out), "--poses", "12"]) == 0
    doc = tomllib.loads(out.read_text())
    truth = load_scene("circle_distorted").rig
    for cam, true in zip(doc["camera"], truth.cameras):
        assert true.distortion[0] == pytest.approx(-0.2)
        assert cam["distortion"][0] == pytest.approx(true.distortion[0], abs=0.01)
        assert cam["error"]["contour_px"] < 0.1
    scene = load_scene("circle_distorted", [f"model.file={out}", "model_error.left.pinhole=false",
                                            "model_error.right.pinhole=false"])
    assert all(c.has_distortion for c in scene.model_rig.cameras)
    run = simulate_scene(scene)
    assert run.final_status.value == "completed"


def test_poses_are_chosen_from_the_approximate_model_reachable_and_varied():
    """The chooser sees model_rig only: a true camera 5 cm away, with the model where it was,
    leaves the poses as they are; moving the model moves them."""
    opt = CalibrationOptions(poses=8)
    a = choose_poses(load_scene("circle"), opt)
    assert len(a) == 8 and len({tuple(np.round(q, 6)) for q in a}) == 8
    assert all(np.array_equal(x, y) for x, y in zip(a, choose_poses(load_scene("circle"), opt)))  # deterministic
    true_moved = load_scene("circle", ["rig.camera.left.position_m=[1.45,-0.25,0.40]",
                                       "model_error.left.position_mm=[0,50,0]"])
    assert np.allclose(true_moved.model_rig.cameras[0].position, [1.45, -0.2, 0.4])
    assert all(np.allclose(x, y, atol=1e-9) for x, y in zip(a, choose_poses(true_moved, opt)))
    model_moved = load_scene("circle", ["model_error.left.position_mm=[0,-50,0]"])
    assert not all(np.allclose(x, y) for x, y in zip(a, choose_poses(model_moved, opt)))


def test_true_mount_is_within_the_tolerance_and_seeded():
    opt = CalibrationOptions(mount_tolerance_mm=3.0, mount_tolerance_deg=2.0, seed=7)
    R0, t0 = opt.board.nominal_mount()
    R, t = true_mount(opt)
    assert 1.5e-3 <= np.linalg.norm(t - t0) <= 3e-3 + 1e-12
    assert 1.0 - 1e-9 <= _angle_deg(R, R0) <= 2.0 + 1e-9
    assert np.array_equal(true_mount(opt)[1], t)


def test_the_board_is_found_in_its_own_printed_image():
    """The texture is the board OpenCV generates: every inner corner detected, on its place."""
    board = Board()
    img = board.image()
    det = detect(np.repeat(img[:, :, None], 3, axis=2), board)
    assert det is not None and len(det.ids) == (board.squares[0] - 1) * (board.squares[1] - 1)
    ppm = board.texture_px_per_square / board.square_m
    m = round(board.margin_m * ppm)
    expected = board.corners[det.ids, :2] * ppm + m - 0.5  # pixel centres at integers
    assert np.abs(det.pixels - expected).max() < 0.6


def test_model_toml_round_trips():
    data = {"format": FORMAT, "a": 1, "b": [1.5, -2.0e-9], "s": 'quote " and ü',
            "t": {"x": [[1.0, 2.0], [3.0, 4.0]], "u": {"deep": True}},
            "camera": [{"name": "left", "error": {"r": 0.1}}, {"name": "right", "error": {"r": 0.2}}]}
    assert tomllib.loads(dumps_toml(data, ["header line"], {"t.x": "a comment"})) == data
