"""``render.sensor_noise``: shot noise, read noise and the ADC's quantisation on the renders."""

from __future__ import annotations

import numpy as np
import pytest

import stereo_servo as ss
from stereo_servo.errors import SceneError
from stereo_servo.sensors import add_sensor_noise

#: A typical machine-vision sensor (a 2/3-inch global-shutter CMOS of today): about 10 000 e-
#: full well, 3 e- read noise, a 12-bit ADC.
INDUSTRIAL = {"render.sensor_noise.full_well_e": 10000.0, "render.sensor_noise.read_noise_e": 3.0,
              "render.sensor_noise.bits": 12}


def test_the_noise_is_shot_plus_read_noise_in_grey_levels():
    rng = np.random.default_rng(0)
    for grey, full_well, read in ((128, 2000.0, 0.0), (40, 2000.0, 20.0), (200, 500.0, 5.0)):
        img = np.full((200, 300, 3), grey, np.uint8)
        out = add_sensor_noise((img,), full_well, read, 16, rng)[0].astype(float)
        e = grey / 255 * full_well
        sigma = np.sqrt(e + read**2) * 255 / full_well  # in grey levels
        assert out.mean() == pytest.approx(grey, abs=0.1)
        assert out.std() == pytest.approx(np.sqrt(sigma**2 + 1 / 12), rel=0.05)  # + the 8-bit output's rounding


def test_the_adc_quantises_to_its_bits_and_the_same_seed_gives_the_same_image():
    ramp = np.tile(np.arange(256, dtype=np.uint8), (64, 1))[..., None].repeat(3, axis=2)
    out = add_sensor_noise((ramp,), 1e9, 0.0, 3, np.random.default_rng(1))[0]  # ~noise-free, 8 levels
    assert len(np.unique(out)) == 8
    a = add_sensor_noise((ramp,), 3000.0, 2.0, 10, np.random.default_rng(7))[0]
    b = add_sensor_noise((ramp,), 3000.0, 2.0, 10, np.random.default_rng(7))[0]
    assert np.array_equal(a, b) and not np.array_equal(a, ramp)
    assert add_sensor_noise((ramp,), 0.0, 5.0, 8, np.random.default_rng(7))[0] is ramp  # off


@pytest.mark.parametrize("key, value, words", [
    ("render.sensor_noise.bits", 0, "must be in [1, 16]"),
    ("render.sensor_noise.full_well_e", 5.0, "≥ 10 e-"),
    ("render.sensor_noise.read_noise_e", -1.0, "must be ≥ 0"),
    ("render.sensor_noise.gain", 1.0, "unknown key"),
    ("render.sensor_noise", 3, "expected a table"),
])
def test_bad_sensor_settings_name_the_key(key, value, words):
    with pytest.raises(SceneError) as info:
        ss.load_scene("line", {key: value})
    assert words in str(info.value) and "render.sensor_noise" in str(info.value)


def test_the_keys_list_the_sensor():
    from stereo_servo.scene import scene_keys

    keys = {k for k, *_ in scene_keys(ss.load_scene("line"))}
    assert {"render.sensor_noise.full_well_e", "render.sensor_noise.read_noise_e", "render.sensor_noise.bits"} <= keys


@pytest.mark.slow
def test_an_industrial_sensor_still_follows_the_line_within_half_a_millimetre():
    r = ss.run_episode("line", overrides=INDUSTRIAL, video=False)
    m = r.metrics
    assert m["status"] == "completed" and m["false_completion"] is False, (m["status"], m.get("error"))
    assert m["following_error_mm"]["p95"] <= 0.5 and m["mean_speed_mm_s"] >= 15.0, m["following_error_mm"]
