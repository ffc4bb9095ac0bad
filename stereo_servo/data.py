"""Shipped data: robot files (``models/``) and scene files (``scenes/``).

The repository keeps both folders at its top level; ``pyproject.toml`` maps them onto the
packages ``stereo_servo.models`` and ``stereo_servo.scenes`` (setuptools ``package-dir``), so
a wheel, a plain ``pip install .`` and an editable install all carry them, and this module
finds them with :mod:`importlib.resources` wherever the package was installed.

Everything else that needs a shipped file asks this module (``robot.ROBOT_XML``,
``robot.MODELS_DIR`` and ``robot.SCENES_DIR`` are aliases of what it returns).
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

__all__ = ["models_dir", "model_path", "scenes_dir", "scene_files"]

_SOURCE_ROOT = Path(__file__).resolve().parents[1]


@lru_cache(maxsize=None)
def _data_dir(name: str) -> Path:
    try:
        root = resources.files(f"stereo_servo.{name}")
    except ModuleNotFoundError:
        # A source checkout used without installing it (PYTHONPATH=.), or an editable install
        # made before the data became packages: the repository's own folder.
        folder = _SOURCE_ROOT / name
        if (_SOURCE_ROOT / "pyproject.toml").is_file() and folder.is_dir():
            return folder
        raise
    if not isinstance(root, Path):  # e.g. imported from a zip: MuJoCo needs real files
        raise RuntimeError(f"stereo_servo.{name} is not on the file system ({root!r}); install the package unzipped")
    return root


def models_dir() -> Path:
    """Directory of the shipped robot files (MJCF)."""
    return _data_dir("models")


def model_path(filename: str) -> Path:
    """Path of the shipped robot file ``filename`` (e.g. ``"ur5.xml"``)."""
    p = models_dir() / filename
    if not p.is_file():
        have = ", ".join(sorted(q.name for q in models_dir().glob("*.xml")))
        raise FileNotFoundError(f"no shipped model file {filename!r} in {models_dir()} (shipped: {have})")
    return p


def scenes_dir() -> Path:
    """Directory of the shipped scene files."""
    return _data_dir("scenes")


def scene_files() -> list[Path]:
    """The shipped scene files (``*.toml``), sorted by name."""
    return sorted(scenes_dir().glob("*.toml"))
