"""Differential IK (QP with limits) and static tip IK on the UR5's Pinocchio model."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from stereo_servo.errors import IKError
from stereo_servo.ik import (
    HOME,
    DifferentialIK,
    reachable,
    solve_box_qp,
    solve_tip_ik,
    solve_tip_ik_path,
)
from stereo_servo.robot import load_pinocchio_arm

DT = 1.0 / 30.0  # [s] control period
STRETCHED = np.array([0.0, -1.9, 0.0, 0.0, 1.5708, 0.0])  # elbow straight
WRIST_SINGULAR = np.array([0.0, -1.9, 1.9, 0.0, 0.0, 0.0])  # q5 = 0: wrist axes 4 and 6 aligned
UPRIGHT = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])  # everything on the base axis

BOX = dict(x=(0.4, 0.6), y=(-0.15, 0.15), z=(0.25, 0.55))  # [m] workspace of the scenes


@pytest.fixture(scope="module")
def arm():
    return load_pinocchio_arm()


@pytest.fixture(scope="module")
def workspace_q(arm):
    """Configurations reaching a 3×3×3 grid in the workspace box, tool +z along world +x."""
    pts = _grid(3)
    res = solve_tip_ik_path(arm, pts)
    assert res.all_ok
    return res.q


def _grid(n: int) -> np.ndarray:
    axes = [np.linspace(*BOX[k], n) for k in "xyz"]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def _random_u(rng, speed):
    u = rng.normal(size=3)
    return speed * u / np.linalg.norm(u)


def _angle(R0, R1) -> float:
    c = (np.trace(R0.T @ R1) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def _tight_arm(half_range: float):
    """An arm whose joint ranges are HOME ± half_range, so every command soon meets a limit."""
    arm = load_pinocchio_arm()
    arm.model.lowerPositionLimit = HOME - half_range
    arm.model.upperPositionLimit = HOME + half_range
    return arm


# --------------------------------------------------------------------------------------------
# The box QP itself
# --------------------------------------------------------------------------------------------


def _brute_force_box_qp(H, g, lb, ub):
    """Enumerate every (free / at lower / at upper) pattern; return the KKT point."""
    n = len(g)
    best = None
    for pattern in itertools.product((0, -1, 1), repeat=n):
        pattern = np.array(pattern)
        x = np.where(pattern < 0, lb, np.where(pattern > 0, ub, 0.0))
        free = pattern == 0
        if free.any():
            rhs = -(g[free] + H[np.ix_(free, ~free)] @ x[~free])
            x[free] = np.linalg.solve(H[np.ix_(free, free)], rhs)
        if np.any(x < lb - 1e-12) or np.any(x > ub + 1e-12):
            continue
        f = 0.5 * x @ H @ x + g @ x
        if best is None or f < best[0]:
            best = (f, x)
    return best[1]


@pytest.mark.slow
def test_box_qp_matches_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(30):
        n = 6
        M = rng.normal(size=(n, n))
        H = M @ M.T + 1e-3 * np.eye(n)
        g = rng.normal(size=n) * 3.0
        lb = -rng.uniform(0.0, 1.0, n)
        ub = rng.uniform(0.0, 1.0, n)
        lb[0] = ub[0] = 0.3 * rng.normal()  # a fixed variable
        x, iters = solve_box_qp(H, g, lb, ub)
        assert np.all(x >= lb) and np.all(x <= ub)
        np.testing.assert_allclose(x, _brute_force_box_qp(H, g, lb, ub), atol=1e-9)
        assert iters <= 20


# --------------------------------------------------------------------------------------------
# Differential IK: tracking
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("orientation", ["full", "axis", "none"])
def test_tip_velocity_tracks_command(arm, workspace_q, orientation):
    """Away from limits and singularities J_v dq = u within 1 %, checked both with the arm's
    Jacobian and by stepping q + dq·dt and finite-differencing the tip position."""
    rng = np.random.default_rng(1)
    for q in workspace_q:
        ik = DifferentialIK(arm, dt=DT, orientation=orientation)
        for speed in (0.01, 0.05):  # [m/s]
            u = _random_u(rng, speed)
            res = ik.solve_detailed(q, u)
            assert not res.saturated
            v = arm.tip_jacobian(q)[:3] @ res.dq
            assert np.linalg.norm(v - u) <= 0.01 * speed
            v_fd = (arm.tip_position(q + res.dq * DT) - arm.tip_position(q)) / DT
            assert np.linalg.norm(v_fd - u) <= 0.01 * speed


def test_zero_command_at_reference_is_zero(arm):
    ik = DifferentialIK(arm, dt=DT)
    np.testing.assert_allclose(ik.solve(HOME, np.zeros(3)), 0.0, atol=1e-9)


@pytest.mark.parametrize("orientation", ["full", "axis"])
def test_orientation_drift_small_while_following(arm, orientation):
    """Follow a 10 cm-radius circle at 63 mm/s for 20 s: the tool keeps its start
    orientation (axis) within 0.2° (Euler-integration drift, corrected by the gain), and every
    step tracks u within 1 %."""
    ik = DifferentialIK(arm, dt=DT, orientation=orientation)
    q = HOME.copy()
    _, R0 = arm.tip_pose(q)
    w, r = 2 * np.pi / 10.0, 0.10
    worst_axis = worst_rot = 0.0
    for k in range(600):
        t = k * DT
        u = r * w * np.array([0.0, -np.sin(w * t), np.cos(w * t)])
        res = ik.solve_detailed(q, u)
        assert res.relative_tracking_error < 0.01
        q = q + res.dq * DT
        _, R = arm.tip_pose(q)
        worst_axis = max(worst_axis, float(np.arccos(np.clip(R[:, 2] @ R0[:, 2], -1, 1))))
        worst_rot = max(worst_rot, _angle(R0, R))
    assert np.degrees(worst_axis) < 0.2
    if orientation == "full":
        assert np.degrees(worst_rot) < 0.2
    # Posture settles the roll in "axis" mode: the last wrist joint does not wander.
    assert abs(q[5] - HOME[5]) < 0.05


def test_orientation_drift_is_corrected(arm):
    """A tool orientation off its reference converges back (orientation gain)."""
    ik = DifferentialIK(arm, dt=DT)
    ik.reset(HOME)
    q = HOME + np.array([0.0, 0.0, 0.0, 0.05, -0.05, 0.05])
    angles = []
    for _ in range(90):
        res = ik.solve_detailed(q, np.zeros(3))
        angles.append(res.orientation_error)
        q = q + res.dq * DT
    assert angles[-1] < 0.05 * angles[0]
    assert np.all(np.diff(angles) <= 1e-12)


def test_default_references_from_first_q(arm, workspace_q):
    ik = DifferentialIK(arm, dt=DT)
    q = workspace_q[5]
    ik.solve(q, np.zeros(3))
    np.testing.assert_allclose(ik.q_ref, q)
    np.testing.assert_allclose(ik.R_ref, arm.tip_pose(q)[1])


# --------------------------------------------------------------------------------------------
# Differential IK: limits
# --------------------------------------------------------------------------------------------


def _assert_within(arm, ik, q, dq):
    assert np.all(np.isfinite(dq))
    assert np.all(np.abs(dq) <= ik.v_max * (1 + 1e-12))
    q_next = q + dq * DT
    assert np.all(q_next >= arm.lower) and np.all(q_next <= arm.upper)
    return q_next


@pytest.mark.slow
@pytest.mark.parametrize("speed", [0.05, 10.0])  # [m/s]; 10 m/s saturates every joint
def test_limits_hold_when_pushed_into(speed):
    """Joint ranges of ±0.15 rad around HOME: commands in many directions run every joint into
    its limits; q never leaves the range and |dq| ≤ v_max at every step."""
    arm = _tight_arm(0.15)
    rng = np.random.default_rng(3)
    touched = np.zeros(6, bool)
    for _ in range(6):
        ik = DifferentialIK(arm, dt=DT)
        q = HOME.copy()
        u = _random_u(rng, speed)
        for _ in range(120):
            res = ik.solve_detailed(q, u)
            q = _assert_within(arm, ik, q, res.dq)
        touched |= (q - arm.lower < 1e-3) | (arm.upper - q < 1e-3)
    assert touched.sum() >= 3  # the commands did reach limits


def test_limits_hold_from_random_configurations(arm):
    """Random q anywhere in the range (some exactly at a limit) and huge random commands."""
    rng = np.random.default_rng(4)
    lo, hi = arm.lower, arm.upper
    for i in range(200):
        q = rng.uniform(lo, hi)
        j = rng.integers(6)
        q[j] = lo[j] if i % 2 else hi[j]
        mode = ("full", "axis", "none")[i % 3]
        ik = DifferentialIK(arm, dt=DT, q_ref=rng.uniform(lo, hi), orientation=mode)
        res = ik.solve_detailed(q, _random_u(rng, 10.0 ** rng.uniform(-3, 2)))
        _assert_within(arm, ik, q, res.dq)


def test_velocity_limit_and_scale(arm, workspace_q):
    ik = DifferentialIK(arm, dt=DT, velocity_scale=0.25)
    res = ik.solve_detailed(workspace_q[0], np.array([5.0, -5.0, 5.0]))
    assert res.saturated
    assert np.all(np.abs(res.dq) <= 0.25 * arm.velocity_limit * (1 + 1e-12))
    ratio = np.abs(res.dq) / (0.25 * arm.velocity_limit)
    assert np.isclose(ratio.max(), 1.0)  # it does use the scaled limit


def test_out_of_range_joint_is_flagged_and_driven_back():
    arm = _tight_arm(0.15)
    ik = DifferentialIK(arm, dt=DT)
    q = HOME.copy()
    q[2] = arm.upper[2] + 0.2  # outside (e.g. the plant overshot)
    res = ik.solve_detailed(q, np.array([0.0, 0.0, 0.02]))
    assert res.out_of_range[2] and res.out_of_range.sum() == 1
    assert res.dq[2] < 0.0 and abs(res.dq[2]) <= ik.v_max[2]
    for _ in range(60):
        q = q + ik.solve(q, np.zeros(3)) * DT
    assert arm.lower[2] <= q[2] <= arm.upper[2]


def test_limit_margin(arm):
    ik = DifferentialIK(arm, dt=DT, limit_margin=0.1)
    q = HOME.copy()
    q[2] = arm.upper[2] - 0.1
    res = ik.solve_detailed(q, np.array([-0.3, 0.0, -0.3]))
    assert res.dq[2] <= 1e-12


# --------------------------------------------------------------------------------------------
# Differential IK: singularities
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "q", [STRETCHED, WRIST_SINGULAR, UPRIGHT], ids=["stretched", "wrist", "upright"]
)
@pytest.mark.parametrize("orientation", ["full", "axis"])
def test_no_nan_and_bounded_near_singularities(arm, q, orientation):
    rng = np.random.default_rng(5)
    p = arm.tip_position(q)
    commands = [0.05 * p / np.linalg.norm(p)] + [_random_u(rng, 0.05) for _ in range(10)]
    for dq_off in (0.0, 1e-3):  # at and just off the singularity
        q1 = q + dq_off
        ik = DifferentialIK(arm, dt=DT, orientation=orientation)
        for u in commands:
            res = ik.solve_detailed(q1, u)
            _assert_within(arm, ik, q1, res.dq)
            assert np.abs(res.dq).max() < 1.0  # [rad/s] for a 50 mm/s command
            assert res.tracking_error <= np.linalg.norm(u) * (1 + 1e-9)


def test_wrist_singularity_keeps_position_tracking(arm):
    """Selective damping acts on the singular wrist direction only: the tip still follows u."""
    rng = np.random.default_rng(6)
    ik = DifferentialIK(arm, dt=DT)
    for _ in range(10):
        u = _random_u(rng, 0.03)
        assert ik.solve_detailed(WRIST_SINGULAR, u).relative_tracking_error < 0.01


def test_driving_out_to_full_reach_stays_bounded(arm):
    """Command the tip radially outwards for 20 s: the arm stretches to its reach, slows down
    smoothly, and never produces NaN or a joint-velocity burst."""
    ik = DifferentialIK(arm, dt=DT)
    q = HOME.copy()
    prev = None
    for _ in range(600):
        p = arm.tip_position(q)
        u = 0.05 * np.array([p[0], p[1], 0.0]) / np.linalg.norm(p[:2])
        dq = ik.solve(q, u)
        q = _assert_within(arm, ik, q, dq)
        assert np.abs(dq).max() < 1.0
        if prev is not None:
            assert np.abs(dq - prev).max() < 0.1  # [rad/s] no jumps between steps
        prev = dq
    assert np.linalg.norm(arm.tip_position(q)[:2]) > 0.8  # it did get out there


def test_bad_inputs_raise(arm):
    ik = DifferentialIK(arm, dt=DT)
    with pytest.raises(IKError, match="v_tip"):
        ik.solve(HOME, [np.nan, 0.0, 0.0])
    with pytest.raises(IKError, match="q"):
        ik.solve(HOME[:5], [0.0, 0.0, 0.0])
    with pytest.raises(IKError, match="orientation must be one of"):
        DifferentialIK(arm, dt=DT, orientation="roll")
    with pytest.raises(IKError, match="dt"):
        DifferentialIK(arm, dt=0.0)
    with pytest.raises(IKError, match="limit_gain"):
        DifferentialIK(arm, dt=DT, limit_gain=1.5)


# --------------------------------------------------------------------------------------------
# Static IK
# --------------------------------------------------------------------------------------------


def test_static_ik_reaches_workspace_box(arm):
    axis = np.array([1.0, 0.0, 0.0])
    for target in _grid(4):
        q = solve_tip_ik(arm, target, tool_axis=axis)
        p, R = arm.tip_pose(q)
        assert np.linalg.norm(p - target) <= 1e-6
        assert np.arccos(np.clip(R[:, 2] @ axis, -1, 1)) <= 1e-5
        assert np.all(q >= arm.lower) and np.all(q <= arm.upper)


def test_static_ik_other_axis_and_free_axis(arm):
    target = np.array([0.5, 0.0, 0.4])
    axis = np.array([1.0, 0.3, -0.2]) / np.linalg.norm([1.0, 0.3, -0.2])
    q = solve_tip_ik(arm, target, tool_axis=axis)
    p, R = arm.tip_pose(q)
    assert np.linalg.norm(p - target) <= 1e-6 and R[:, 2] @ axis > np.cos(1e-5)
    q = solve_tip_ik(arm, target, tool_axis=None)
    assert np.linalg.norm(arm.tip_position(q) - target) <= 1e-6


def test_static_ik_home_is_fixed_point(arm):
    p = arm.tip_position(HOME)
    q = solve_tip_ik(arm, p, tool_axis=arm.tip_pose(HOME)[1][:, 2])
    np.testing.assert_allclose(q, HOME, atol=1e-9)


def test_static_ik_unreachable_raises_with_residual(arm):
    with pytest.raises(IKError, match=r"residual \d+\.\d+ mm") as info:
        solve_tip_ik(arm, [2.0, 0.0, 0.4])
    assert "from the shoulder" in str(info.value)


def test_reachable_along_curve_flags_far_points(arm):
    t = np.linspace(0.0, 2 * np.pi, 100, endpoint=False)
    circle = np.column_stack((np.full_like(t, 0.5), 0.1 * np.cos(t), 0.4 + 0.1 * np.sin(t)))
    circle[[10, 60]] = [[1.8, 0.0, 0.4], [0.0, 0.0, 3.0]]  # two points out of reach
    mask = reachable(arm, circle, (1.0, 0.0, 0.0), HOME)
    expected = np.ones(100, bool)
    expected[[10, 60]] = False
    np.testing.assert_array_equal(mask, expected)


def test_path_ik_is_continuous(arm):
    t = np.linspace(0.0, 2 * np.pi, 60)
    helix = np.column_stack((0.45 + 0.1 * t / (2 * np.pi), 0.1 * np.cos(t), 0.4 + 0.1 * np.sin(t)))
    res = solve_tip_ik_path(arm, helix)
    assert res.all_ok
    assert np.abs(np.diff(res.q, axis=0)).max() < 0.1  # [rad] neighbouring samples, same branch


# --------------------------------------------------------------------------------------------
# A redundant arm: the Panda's 7 joints (6 task rows in "full" mode leave one self-motion)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def panda():
    return load_pinocchio_arm(robot="panda")


def test_redundant_arm_is_sized_from_its_model(panda):
    ik = DifferentialIK(panda, dt=DT)
    res = ik.solve_detailed(panda.home, [0.0, 0.02, 0.0])
    assert res.dq.shape == res.at_lower.shape == res.out_of_range.shape == (7,)
    assert res.relative_tracking_error < 1e-3
    with pytest.raises(IKError, match="7 joint values"):
        ik.solve(panda.home[:6], [0.0, 0.0, 0.0])


def test_redundant_self_motion_is_settled_by_the_posture_task(panda):
    """Off the posture reference along the task's null space (a self-motion that keeps the
    tip and the tool still), a zero command brings the arm back to q_ref at the posture gain,
    without moving the tip: the posture term alone decides the redundant direction."""
    ik = DifferentialIK(panda, dt=DT)
    ik.reset(panda.home)
    J = panda.tip_jacobian(panda.home)
    null = np.linalg.svd(J)[2][-1]  # J (6×7) null-space direction
    q = panda.home + 0.05 * null
    p0, R0 = panda.tip_pose(q)
    dist0 = np.linalg.norm(q - panda.home)
    for _ in range(60):  # 2 s at k_q = 1/s
        res = ik.solve_detailed(q, np.zeros(3))
        assert np.linalg.norm(panda.tip_jacobian(q) @ res.dq) < 1e-3  # the tip does not move
        q = q + res.dq * DT
    p, R = panda.tip_pose(q)
    assert np.linalg.norm(q - panda.home) < 0.2 * dist0
    assert np.linalg.norm(p - p0) < 2e-4 and _angle(R0, R) < 2e-3


def test_redundant_arm_follows_a_circle_keeping_the_tool(panda):
    ik = DifferentialIK(panda, dt=DT)
    q = panda.home.copy()
    _, R0 = panda.tip_pose(q)
    w, r = 2 * np.pi / 10.0, 0.07
    for k in range(300):
        t = k * DT
        u = r * w * np.array([0.0, -np.sin(w * t), np.cos(w * t)])
        res = ik.solve_detailed(q, u)
        assert res.relative_tracking_error < 0.01
        q = q + res.dq * DT
    assert np.degrees(_angle(R0, panda.tip_pose(q)[1])) < 0.2
    assert np.all(q >= panda.lower) and np.all(q <= panda.upper)


def test_static_ik_defaults_to_the_arms_home(panda):
    p, R = panda.tip_pose(panda.home)
    np.testing.assert_allclose(solve_tip_ik(panda, p, tool_axis=R[:, 2]), panda.home, atol=1e-9)
    with pytest.raises(IKError, match="the Panda reaches about 0.855 m"):
        solve_tip_ik(panda, [2.0, 0.0, 0.4])
