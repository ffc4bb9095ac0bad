"""A built wheel carries the shipped data: installed outside the repository (``pip install
--target``) and imported from another directory, it lists the shipped scenes, loads one, and
finds and compiles the robot file, all from the installed copy."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from stereo_servo.robot import REPO_ROOT

pytestmark = pytest.mark.slow  # full episodes (the fast tier: pytest -m "not slow")

SOURCES = ["pyproject.toml", "setup.py", "README.md", "stereo_servo", "models", "scenes"]

CHECK = r"""
import json, sys
import mujoco
import stereo_servo
from stereo_servo import data, robot
from stereo_servo.scene import list_scenes, load_scene

spec = mujoco.MjSpec.from_file(str(robot.ROBOT_XML))
spec.meshdir = str(robot.ur5_mesh_dir())
model = spec.compile()
scene = load_scene("line")
print(json.dumps({
    "package": stereo_servo.__file__,
    "models": str(data.models_dir()),
    "scenes_dir": str(data.scenes_dir()),
    "robot_xml": str(robot.ROBOT_XML),
    "robot_xml_exists": robot.ROBOT_XML.is_file(),
    "njnt": model.njnt,
    "scenes": [name for name, _ in list_scenes()],
    "scene_path": str(scene.path),
}))
"""


def _setuptools_version() -> tuple[int, ...]:
    try:
        import setuptools
    except ImportError:
        return (0,)
    return tuple(int(p) for p in setuptools.__version__.split(".")[:2] if p.isdigit())


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, **kw)
    assert r.returncode == 0, f"{' '.join(map(str, cmd))} failed:\n{r.stdout}\n{r.stderr}"
    return r


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built offline (no build isolation) from a copy of the sources, so the build
    writes nothing into the checkout."""
    if _setuptools_version() < (77,):
        pytest.skip("building the wheel offline needs setuptools>=77 here: pip install -e .[test]")
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    for name in SOURCES:
        p = REPO_ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            src.mkdir(exist_ok=True)
            shutil.copy2(p, src / name)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
          "-w", str(tmp / "dist"), str(src)])
    (whl,) = (tmp / "dist").glob("stereo_servo-*.whl")
    return whl


def test_wheel_has_every_package_and_data_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {f"stereo_servo/{p.relative_to(REPO_ROOT / 'stereo_servo').as_posix()}"
                for p in (REPO_ROOT / "stereo_servo").rglob("__init__.py")}
    for folder in ("models", "scenes"):
        expected |= {f"stereo_servo/{folder}/{p.relative_to(REPO_ROOT / folder).as_posix()}"
                     for p in (REPO_ROOT / folder).rglob("*") if p.is_file() and "__pycache__" not in p.parts}
    missing = sorted(expected - names)
    assert not missing, f"not in the wheel (add them to setup.py / package-data in pyproject.toml): {missing}"


def test_installed_wheel_finds_its_data_outside_the_repository(wheel, tmp_path):
    target = tmp_path / "site"
    _run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q", "--target", str(target), str(wheel)])
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    out = json.loads(_run([sys.executable, "-c", CHECK], cwd=elsewhere, env=env).stdout.strip().splitlines()[-1])

    site = str(target.resolve())
    for key in ("package", "models", "scenes_dir", "robot_xml", "scene_path"):
        assert str(Path(out[key]).resolve()).startswith(site), f"{key} not from the installed copy: {out[key]}"
    assert out["robot_xml_exists"] and out["njnt"] >= 6
    shipped = sorted(p.stem for p in (REPO_ROOT / "scenes").glob("*.toml"))
    assert out["scenes"] == shipped
