"""MuJoCo's tip site and Pinocchio's tip frame agree (positions and Jacobians), for every
robot of the registry."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from stereo_servo.robot import JOINT_NAMES, TOOL, load_pinocchio_arm
from stereo_servo.robots import ROBOTS
from stereo_servo.world import robot_spec

ROBOT_NAMES = list(ROBOTS)


@pytest.mark.parametrize("robot", ROBOT_NAMES)
def test_tip_position_and_jacobian_agree_over_random_configurations(robot):
    model = robot_spec(robot).compile()
    data = mujoco.MjData(model)
    arm = load_pinocchio_arm(robot=robot)
    site = model.site("tip").id
    names = ROBOTS[robot].joint_names
    assert model.nq == model.nv == len(names) == arm.model.nq  # fingers and the like are locked
    dofs = [model.joint(n).dofadr[0] for n in names]
    qadr = [model.joint(n).qposadr[0] for n in names]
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


@pytest.mark.parametrize("robot", ROBOT_NAMES)
def test_tip_frame_is_the_tool_geometry(robot):
    arm = load_pinocchio_arm(robot=robot)
    q = arm.home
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


def test_ur5_names_of_robot_py_are_the_registry_entry():
    assert JOINT_NAMES == ROBOTS["ur5"].joint_names
    np.testing.assert_array_equal(load_pinocchio_arm().home, ROBOTS["ur5"].home)


@pytest.mark.parametrize("robot", ROBOT_NAMES)
def test_robot_file_carries_urdf_limits_and_home_keyframe(robot):
    model = robot_spec(robot).compile()
    arm = load_pinocchio_arm(robot=robot)
    names = ROBOTS[robot].joint_names
    lo = np.array([model.joint(n).range[0] for n in names])
    hi = np.array([model.joint(n).range[1] for n in names])
    np.testing.assert_allclose(lo, arm.lower, atol=1e-5)
    np.testing.assert_allclose(hi, arm.upper, atol=1e-5)
    np.testing.assert_allclose(model.numeric("velocity_limit").data, arm.velocity_limit)
    assert model.nu == len(names)
    home = model.key("home").qpos
    np.testing.assert_array_equal(home, ROBOTS[robot].home)
    p = arm.tip_position(home)
    _, R = arm.tip_pose(home)
    # The tool points towards the cameras of the shipped scenes: along +x (UR5), or along +x
    # and 45° down (the Panda, whose wrist cannot hold a horizontal tool low in front of it).
    axis = {"ur5": [1.0, 0.0, 0.0], "panda": [np.sqrt(0.5), 0.0, -np.sqrt(0.5)]}[robot]
    assert R[:, 2] @ np.array(axis) > 0.999
    assert 0.3 < p[0] < 0.7 and p[2] > 0.2


@pytest.mark.slow
@pytest.mark.parametrize("robot", ROBOT_NAMES)
def test_robot_file_is_what_the_generator_writes(tmp_path, robot):
    """models/<robot>.xml is generated, not edited: regenerating it gives the same file."""
    import subprocess
    import sys

    from stereo_servo.robot import REPO_ROOT

    out = tmp_path / f"{robot}.xml"
    subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "make_robot_model.py"), robot, "-o", str(out)],
                   check=True, capture_output=True)
    assert out.read_text() == ROBOTS[robot].mjcf_path.read_text(), f"re-run scripts/make_robot_model.py {robot}"
