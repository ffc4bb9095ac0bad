"""The package list, which pyproject.toml cannot compute: every ``stereo_servo`` package found
in the source tree plus the shipped-data packages that pyproject.toml's ``package-dir`` maps
onto the top-level ``models/`` and ``scenes/`` folders. All other settings are in pyproject.toml."""

from setuptools import find_packages, setup

DATA_PACKAGES = ["stereo_servo.models", "stereo_servo.scenes"]

setup(packages=[*find_packages(include=["stereo_servo", "stereo_servo.*"]), *DATA_PACKAGES])
