"""stereo_servo.vision is a facade: it re-exports, as the very same objects, the public names of
the modules that do the work (vision_base, tip, centreline), and nothing else is lost."""
from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

import stereo_servo
from stereo_servo import centreline, tip, vision, vision_base

PARTS = (vision_base, tip, centreline)


def test_facade_exports_the_modules_objects():
    exported = {name: mod for mod in PARTS for name in mod.__all__}
    assert sorted(vision.__all__) == sorted(exported)  # every public name, once
    for name, mod in exported.items():
        assert getattr(vision, name) is getattr(mod, name), name


def test_lazy_api_names_come_from_the_facade():
    for name, module in stereo_servo._LAZY.items():
        if module == "vision":
            assert getattr(stereo_servo, name) is getattr(vision, name), name


@pytest.mark.slow
@pytest.mark.parametrize("mod", ["stereo_servo.tip", "stereo_servo.centreline", "stereo_servo.vision_base"])
def test_parts_import_on_their_own(mod):
    """No import cycle: each part imports first, in a fresh interpreter."""
    subprocess.run([sys.executable, "-c", f"import {mod}"], check=True)


def test_every_config_field_is_documented():
    doc = vision_base.VisionConfig.__doc__
    missing = [f.name for f in dataclasses.fields(vision_base.VisionConfig) if f"{f.name}:" not in doc]
    assert not missing
