"""MuJoCo's tip site and Pinocchio's tip frame agree (positions and Jacobians)."""

from __future__ import annotations

import mujoco
import numpy as np

from stereo_servo.robot import JOINT_NAMES, TOOL, load_pinocchio_arm
from stereo_servo.world import robot_spec


def test_tip_position_and_jacobian_agree_over_random_configurations():
    model = robot_spec().compile()
    data = mujoco.MjData(model)
    arm = load_pinocchio_arm()
    site = model.site("tip").id
    dofs = [model.joint(n).dofadr[0] for n in JOINT_NAMES]
    qadr = [model.joint(n).qposadr[0] for n in JOINT_NAMES]
    rng = np.random.default_rng(0)
    jacp = np.zeros((3, model.nv))
    worst_p = worst_j = 0.0
    for _ in range(100):
        q = rng.uniform(arm.lower, arm.upper)
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, jacp, None, site)
        p_pin = arm.tip_position(q)
        J_pin = arm.tip_jacobian(q)[:3]
        worst_p = max(worst_p, np.abs(data.site_xpos[site] - p_pin).max())
        worst_j = max(worst_j, np.abs(jacp[:, dofs] - J_pin).max())
    assert worst_p < 1e-9, worst_p
    assert worst_j < 1e-8, worst_j


def test_tip_frame_is_the_tool_geometry():
    arm = load_pinocchio_arm()
    q = np.zeros(6)
    arm.forward(q)
    M0 = arm.data.oMf[arm.tool0_frame]
    tip = arm.tip_position(q)
    np.testing.assert_allclose(tip, M0.translation + M0.rotation[:, 2] * TOOL.tip_offset, atol=1e-12)


def test_pinocchio_tip_jacobian_matches_finite_differences():
    arm = load_pinocchio_arm()
    q = np.array([0.3, -1.7, 1.6, -0.2, 1.4, 0.5])
    J = arm.tip_jacobian(q)[:3]
    h = 1e-6
    Jfd = np.column_stack(
        [(arm.tip_position(q + h * e) - arm.tip_position(q - h * e)) / (2 * h) for e in np.eye(6)]
    )
    np.testing.assert_allclose(J, Jfd, atol=1e-8)


def test_robot_file_carries_urdf_limits_and_home_keyframe():
    model = robot_spec().compile()
    arm = load_pinocchio_arm()
    lo = np.array([model.joint(n).range[0] for n in JOINT_NAMES])
    hi = np.array([model.joint(n).range[1] for n in JOINT_NAMES])
    np.testing.assert_allclose(lo, arm.lower, atol=1e-5)
    np.testing.assert_allclose(hi, arm.upper, atol=1e-5)
    np.testing.assert_allclose(model.numeric("velocity_limit").data, arm.velocity_limit)
    assert model.nu == 6
    home = model.key("home").qpos
    p = arm.tip_position(home)
    _, R = arm.tip_pose(home)
    assert R[:, 2] @ np.array([1.0, 0.0, 0.0]) > 0.999  # tool points towards the cameras (+x)
    assert 0.3 < p[0] < 0.7 and p[2] > 0.2


def test_robot_file_is_what_the_generator_writes(tmp_path):
    """models/ur5.xml is generated, not edited: regenerating it gives the same file."""
    import subprocess
    import sys

    from stereo_servo.robot import REPO_ROOT, ROBOT_XML

    out = tmp_path / "ur5.xml"
    subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "make_ur5_model.py"), "-o", str(out)], check=True,
                   capture_output=True)
    assert out.read_text() == ROBOT_XML.read_text(), "re-run scripts/make_ur5_model.py"
