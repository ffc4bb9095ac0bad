"""The arm plant realises the commanded tip velocity within the control period it was commanded
for: the loop's per-step gain is the controller's, not the servos' (a lagging arm turns a model
whose depth gain is too high into a ringing loop)."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.plants import ArmPlant
from stereo_servo.scene import load_scene
from stereo_servo.world import build_world


def _velocity_response(scene_name: str, seed: int = 0) -> np.ndarray:
    """Least-squares (a, b, c) of v_k = a u_k + b u_{k-1} + c u_{k-2}: the tip's mean velocity
    over control period k against the commands, for random piecewise-constant commands."""
    scene = load_scene(scene_name)
    plant = ArmPlant.for_scene(scene, build_world(scene))
    dt = plant.dt
    rng = np.random.default_rng(seed)
    U, V = [], []
    u = np.zeros(3)
    for k in range(90):  # 3 s, a new command every 3 steps (up to 30 mm/s per axis)
        if k % 3 == 0:
            u = rng.uniform(-0.03, 0.03, 3)
        r0 = plant.tip_position.copy()
        plant.command(u)
        plant.advance(dt)
        U.append(u.copy())
        V.append((plant.tip_position - r0) / dt)
    U, V = np.array(U), np.array(V)
    X = np.stack([U[2:].ravel(), U[1:-1].ravel(), U[:-2].ravel()], axis=1)
    coef, *_ = np.linalg.lstsq(X, V[2:].ravel(), rcond=None)
    return coef


@pytest.mark.slow
@pytest.mark.parametrize("scene_name", ["circle", "circle_panda"])
def test_arm_realises_each_command_within_its_period(scene_name):
    a, b, c = _velocity_response(scene_name)
    # Measured: UR5 a = 0.88, b = 0.24; Panda 0.87, 0.27. The 4× softer servos of the first
    # version gave a = 0.69 / 0.63, b = 0.45 / 0.59: half a frame late.
    assert 0.8 < a < 1.1, (a, b, c)
    assert abs(b) < 0.35 and abs(c) < 0.2, (a, b, c)
    assert 0.9 < a + b + c < 1.1  # no steady lag either (the velocity feed-forward)
