"""The ``arm_jacobian`` layer (issue 28's rotation band): J_q at the arm's own tip. The loop hands
the arm's forward-kinematics tip over in the measurement; the layer refuses to run without it;
on the plant it closes the band where both cameras are verged 10° more than G_q assumes."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.controllers import default_settings, get_controller_kind
from stereo_servo.controllers.chang.config import ControllerConfig
from stereo_servo.errors import ControllerError
from stereo_servo.plant import image_contours, simulate
from stereo_servo.scene import load_scene
from stereo_servo.status import Status

BAND = ["model_error.left.rotation_deg=-10", "model_error.right.rotation_deg=10"]


def _chang(scene, **layers):
    c = default_settings("chang", **layers)
    return get_controller_kind("chang").build(scene.model_rig, c, scene.epsilon_px)


def test_the_dynamic_arms_kinematic_tip_is_its_tip():
    """What the loop hands over: Pinocchio's forward kinematics at MuJoCo's joint positions."""
    from stereo_servo.plants import ArmPlant, KinematicPlant
    from stereo_servo.world import build_world

    sc = load_scene("circle")
    world = build_world(sc)
    plant = ArmPlant.for_scene(sc, world)
    assert np.linalg.norm(plant.kinematic_tip - world.tip_position) < 1e-9
    kp = KinematicPlant(np.array([0.1, 0.2, 0.3]))
    assert np.array_equal(kp.kinematic_tip, kp.tip_position) and kp.kinematic_tip is not kp.r


def test_the_layer_refuses_a_loop_without_the_arms_tip_and_a_malformed_one():
    sc = load_scene("circle", BAND, check_reach=False)
    ctrl = _chang(sc, arm_jacobian={"enabled": True})
    c = sc.contour
    ctrl.start(image_contours(sc.rig, c.dense(5e-4), c.closed))
    y = sc.rig.project(np.asarray(c.dense(5e-3))[0] + np.array([0.0, 0.0, 0.02]))
    with pytest.raises(ControllerError, match="arm_jacobian is enabled"):
        ctrl.step(y, 0.0)
    with pytest.raises(ControllerError, match="arm_tip"):
        ctrl.step(y, 0.0, arm_tip=np.array([0.0, np.nan, 0.0]))
    off = _chang(sc)  # the layer off: the arm's tip is not needed, and not used
    off.start(image_contours(sc.rig, c.dense(5e-4), c.closed))
    u0 = off.step(y, 0.0).u
    off2 = _chang(sc)
    off2.start(image_contours(sc.rig, c.dense(5e-4), c.closed))
    assert np.array_equal(off2.step(y, 0.0, arm_tip=np.array([9.0, 9.0, 9.0])).u, u0)


def test_the_jacobian_is_g_qs_at_the_arms_tip():
    """Its J_q is G_q's Jacobian evaluated at the arm's tip, not at G_q⁻¹(y) (metres off in the band)."""
    sc = load_scene("circle", BAND, check_reach=False)
    ctrl = _chang(sc, arm_jacobian={"enabled": True})
    c = sc.contour
    ctrl.start(image_contours(sc.rig, c.dense(5e-4), c.closed))
    r = np.asarray(c.dense(5e-3))[0] + np.array([0.0, 0.0, 0.02])
    y = sc.rig.project(r)
    ctrl.step(y, 0.0, arm_tip=r)
    r_model, Jq = ctrl._model_jacobian(y)
    assert np.allclose(Jq, sc.model_rig.jacobian(r))
    assert np.linalg.norm(r_model - r) > 0.1  # G_q's own triangulation of the tip: far off


def test_the_verdicts_depth_per_pixel_is_at_the_arms_tip_with_or_without_the_layer():
    """The verdict reads its tangency-zone evidence in mm through the depth per pixel: G_q's at
    the arm's tip whenever the loop hands it over, layer or not (at G_q⁻¹(y), metres off in the
    band, it was several times off both ways: the 20°-rotated circle cried wolf at 5.6 mm/px
    against 2.6); G_q⁻¹(y)'s only where the loop gives no tip."""
    sc = load_scene("circle", BAND, check_reach=False)
    c = sc.contour
    r = np.asarray(c.dense(5e-3))[0] + np.array([0.0, 0.0, 0.02])
    y = sc.rig.project(r)
    d = r - sc.model_rig.cameras[0].position
    at_tip = 1.0 / np.linalg.norm(sc.model_rig.jacobian(r)[2:] @ (d / np.linalg.norm(d)))
    for layers in ({}, {"arm_jacobian": {"enabled": True}}):
        ctrl = _chang(sc, **layers)
        ctrl.start(image_contours(sc.rig, c.dense(5e-4), c.closed))
        ctrl.step(y, 0.0, arm_tip=r)
        assert ctrl.follower.depth_per_px(y) == pytest.approx(at_tip, rel=1e-9)
    ctrl = _chang(sc)
    ctrl.start(image_contours(sc.rig, c.dense(5e-4), c.closed))
    ctrl.step(y, 0.0)  # no arm tip: G_q's own triangulation of the tip
    assert ctrl.follower.depth_per_px(y) != pytest.approx(at_tip, rel=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle", "line"])
def test_the_layer_follows_the_verged_band_on_the_plant(name):
    """Both cameras verged 10° more than G_q assumes: without the layer the tip follows at 8-9 mm/s
    (the depth-gain guard holding k down) and 0.75 mm p95; with it at ≥ 15 mm/s within 0.5 mm and
    ``completed`` (measured: circle 0.09 mm at 16.1 mm/s, line 0.02 mm at 15.9 mm/s)."""
    from stereo_servo.metrics import following_stats
    from stereo_servo.robot import load_pinocchio_arm

    sc = load_scene(name, BAND, check_reach=False)
    r0 = load_pinocchio_arm(robot=sc.robot).tip_position(sc.initial_q)
    out = {}
    for on in (False, True):
        run = simulate(sc.rig, sc.model_rig, sc.contour, r0, controller="chang",
                       settings={"arm_jacobian": {"enabled": on}}, config=ControllerConfig(epsilon_px=sc.epsilon_px),
                       duration_s=2 * sc.settings["episode"]["duration_s"])
        out[on] = (run.final_status, following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour))
    status, st = out[True]
    assert status is Status.COMPLETED and st["p95_mm"] <= 0.5 and st["speed_mm_s"] >= 15.0 and st["coverage"] >= 0.99, st
    _, before = out[False]
    assert before["speed_mm_s"] < 12.0 and before["p95_mm"] > 0.5, before  # the band this layer closes


def test_a_gymnasium_policy_hands_the_arms_tip_to_the_layer():
    """The environment's info carries the arm's forward-kinematics tip, and ChangPolicy passes it
    on: the layer runs under a policy as in an episode (without it, the first step would raise)."""
    import gymnasium

    import stereo_servo.gym_env as gym_env
    from stereo_servo.policies import ChangPolicy

    env = gymnasium.make(gym_env.ENV_ID, scene="circle",
                         overrides=["episode.duration_s=0.3", "controller.arm_jacobian.enabled=true"])
    obs, info = env.reset()
    assert np.linalg.norm(info["arm_tip"] - env.unwrapped.stages.world.tip_position) < 1e-9
    policy = ChangPolicy(env.unwrapped.scene)
    policy.reset(obs, info)
    for _ in range(5):
        obs, _, terminated, truncated, info = env.step(policy(obs, info))
        assert np.all(np.isfinite(policy.last_command.u))
        if terminated or truncated:
            break
    env.close()
