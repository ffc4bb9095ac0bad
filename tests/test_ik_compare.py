"""scripts/ik_compare.py's metrics, on our differential IK only (pink and qpsolvers blocked)."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

from stereo_servo.robot import REPO_ROOT

pytestmark = pytest.mark.slow  # full episodes (the fast tier: pytest -m "not slow")


@pytest.fixture(scope="module")
def ic():
    """The script as a module, imported with pink and qpsolvers made unimportable."""
    blocked = ("pink", "qpsolvers")
    saved = {name: sys.modules.get(name) for name in (*blocked, "ik_compare")}
    for name in blocked:
        sys.modules[name] = None  # import raises ImportError
    try:
        spec = importlib.util.spec_from_file_location("ik_compare", REPO_ROOT / "scripts" / "ik_compare.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules["ik_compare"] = mod  # dataclasses look their module up there
        spec.loader.exec_module(mod)
        yield mod
    finally:
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module


@pytest.fixture(scope="module")
def setups(ic):
    return {name: ic.Setup.load(name) for name in ic.ARM_SCENES}


def test_metric_functions(ic):
    u = np.array([[0.01, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.02, 0.0]])
    v = np.array([[0.01, 0.0, 0.0], [0.0, 0.001, 0.0], [0.0, 0.01, 0.0]])
    np.testing.assert_allclose(ic.tracking_error(v, u), [0.0, 0.001, 0.5])
    lower, upper = np.array([-1.0, -2.0]), np.array([1.0, 2.0])
    q = np.array([[0.0, 0.0], [1.0, -2.0], [1.0 + 1e-12, 0.0]])
    assert ic.limit_violations(q, lower, upper) == (0, pytest.approx(1e-12))  # round-off only
    count, worst = ic.limit_violations(np.vstack((q, [[0.5, -2.25], [1.1, 2.0]])), lower, upper)
    assert count == 2 and worst == pytest.approx(0.25)
    with pytest.raises(ImportError):
        import pink  # noqa: F401 - the fixture blocks it: the script ran without it


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_slow_reachable_command_is_tracked(ic, setups, arm):
    """15 mm/s along the scene's contour from a pose on it: J dq = u to 1e-3, the tip stays on
    the contour, no limit is touched, and the drift from Σ u dt is sub-millimetre."""
    s = setups[arm]
    command = ic.contour_command(s.scene.contour, 0.015)
    run = ic.run_case(s.arm, ic.OursIK(s.arm, s.dt, s.q_ref, s.scene.tool_axis), s.q_contour, command, 45, s.dt)
    m = ic.case_metrics(run, s.arm, s.scene.tool_axis, s.scene.contour)
    assert m["errors"] == [] and m["steps"] == 45
    assert m["tracking_rel"]["max"] < 1e-3
    assert m["contour_error_mm"]["max"] < 0.1
    assert m["drift_mm"]["max"] < 0.5
    assert m["axis_deviation_deg_max"] < 0.5
    assert m["joint_limit_violations"] == 0 and m["velocity_limit_violations"] == 0
    assert m["tip_travel_mm"] == pytest.approx(15.0 * 45 / 30, rel=0.05)
    assert m["solve_us_in_run"]["median"] > 0.0


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_push_into_a_joint_limit_is_held(ic, setups, arm):
    """Circling the base at 0.3 m/s drives the base joint into its limit (±2π UR5, ±2.9 Panda):
    our IK stops it there, with no position or velocity limit violated."""
    s = setups[arm]
    base = ic.joint_position(s.arm, s.q_ref, s.arm.robot.joint_names[0])
    steps = {"ur5": 270, "panda": 190}[arm]  # the limit is met after about 250 / 177 steps
    run = ic.run_case(s.arm, ic.OursIK(s.arm, s.dt, s.q_ref, s.scene.tool_axis), s.q_ref,
                      ic.spin_command(base, ic.SPIN_SPEED), steps, s.dt)
    m = ic.case_metrics(run, s.arm, s.scene.tool_axis)
    assert m["errors"] == []
    gap = np.minimum(run.q - s.arm.lower, s.arm.upper - run.q).min(axis=0)
    assert gap.min() < 1e-3, "the run never reached a joint limit"
    assert m["joint_limit_violations"] == 0 and m["joint_limit_worst_rad"] == 0.0
    assert m["velocity_limit_violations"] == 0
