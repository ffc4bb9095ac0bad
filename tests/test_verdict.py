"""Chang's verdict refuses `completed` when the following itself went wrong, whatever M(t) says:
the law chattering about the contour (G_q's depth gain far off), or the tip's images staying
off the contour's images. Found by the controller comparison: at 7–17° of vergence error the
tip followed 1.2 mm off the contour and the episode said `completed`."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import verged

from stereo_servo.controller import ControllerConfig, Status
from stereo_servo.errors import ControllerError
from stereo_servo.metrics import following_stats
from stereo_servo.plant import simulate_scene


@pytest.mark.parametrize("name", ["line_rotated", "circle_rotated", "helix_rotated"])
@pytest.mark.parametrize("deg", [10.0, 15.0])
def test_chattering_about_the_contour_is_not_a_completion(name, deg):
    sc = verged(name, deg)
    run = simulate_scene(sc)
    st = following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour)
    assert st["p95_mm"] > 1.0 or st["coverage"] < 0.95  # it really went wrong (ground truth)
    assert run.final_status is not Status.COMPLETED
    fol = run.status == "following"
    U = run.u[fol]
    assert np.mean(np.einsum("ij,ij->i", U[1:], U[:-1]) < 0) > 0.4  # the signature: every command reverses


@pytest.mark.parametrize("name", ["line_rotated", "circle_rotated", "helix_rotated"])
@pytest.mark.parametrize("deg", [0.0, 5.0, 20.0])
def test_healthy_following_still_completes(name, deg):
    run = simulate_scene(verged(name, deg))
    assert run.final_status is Status.COMPLETED
    fol = run.status == "following"
    U = run.u[fol]
    assert np.mean(np.einsum("ij,ij->i", U[1:], U[:-1]) < 0) < 0.2


def test_verdict_keys_are_checked():
    with pytest.raises(ControllerError, match="max_chatter_fraction"):
        ControllerConfig(max_chatter_fraction=0.0)
    with pytest.raises(ControllerError, match="max_offset_eps"):
        ControllerConfig(max_offset_eps=-1.0)
