"""A new controller is one module plus one registry line: a minimal controller defined here,
registered, then run by name on the kinematic plant and in a rendered episode; the scene
loader checks its own keys and rejects another kind's."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from stereo_servo.controllers.chang.law import model_left_inverse, saturated_law
from stereo_servo.status import Status
from stereo_servo.controllers import (
    COMMON_KEYS,
    CONTROLLERS,
    ControllerKind,
    build_controller,
    default_settings,
    register_controller,
    unregister_controller,
)
from stereo_servo.errors import SceneError, StereoServoError
from stereo_servo.loop import Command, Controller
from stereo_servo.plant import simulate
from stereo_servo.scene import load_scene


# --- the "module": a controller that drives the tip to eq. (4)'s nearest points and stops ---
@dataclass
class Cmd:
    u: np.ndarray
    status: Status
    info: dict = field(default_factory=dict)


class NearestPoint:
    """Eq. (4) alone: each image's nearest contour point, the saturated law, COMPLETED once
    within ``reach_px`` in both images (no following)."""

    def __init__(self, rig, k: float, v_max: float, reach_px: float) -> None:
        self.rig, self.k, self.v_max, self.reach_px = rig, k, v_max, reach_px
        self.contours = None

    def start(self, contours) -> None:
        self.contours = contours

    def step(self, y, t) -> Cmd:
        n = [c.nearest(y[2 * i : 2 * i + 2]) for i, c in enumerate(self.contours)]
        yd = np.concatenate([n[0].point, n[1].point])
        e = y - yd
        gap = max(n[0].distance, n[1].distance)
        if gap < self.reach_px:
            return Cmd(np.zeros(3), Status.COMPLETED, {"yd": yd, "e": e, "gap_px": gap})
        J = self.rig.jacobian(model_left_inverse(self.rig, y))
        return Cmd(saturated_law(e, J, self.k, self.v_max), Status.APPROACHING, {"yd": yd, "e": e, "gap_px": gap})


def _build(rig, c, epsilon_px):
    return NearestPoint(rig, c["k"], c["v_max_mm_s"] * 1e-3, c["reach_eps"] * epsilon_px)


KIND = ControllerKind(
    name="test_nearest",
    description="eq. (4) only, for the registry test",
    build=_build,
    scene_keys={"reach_eps": ("float", 2.0, "contact radius in ε")},
    check=lambda c: [("reach_eps", f"must be > 0, got {c['reach_eps']}")] if not c["reach_eps"] > 0 else [],
)


@pytest.fixture
def registered():
    register_controller(KIND)  # the "registry line"
    yield KIND
    unregister_controller(KIND.name)


def test_the_minimal_controller_satisfies_the_loop_protocols(registered):
    ctrl = _build(None, default_settings("test_nearest"), 1.0)
    assert isinstance(ctrl, Controller)
    assert isinstance(Cmd(np.zeros(3), Status.APPROACHING), Command)
    assert "test_nearest" in CONTROLLERS and set(KIND.scene_keys).isdisjoint(COMMON_KEYS)


@pytest.mark.slow
def test_a_registered_kind_runs_by_name_on_the_kinematic_plant(registered):
    sc = load_scene("circle", ["controller.kind=test_nearest"])
    assert sc.settings["controller"]["reach_eps"] == 2.0  # its own key, defaulted
    from stereo_servo.robot import load_pinocchio_arm

    r0 = load_pinocchio_arm(robot=sc.robot).tip_position(sc.initial_q)
    run = simulate(sc.rig, sc.model_rig, sc.contour, r0, controller="test_nearest",
                   settings={"reach_eps": 1.0}, duration_s=10)
    assert run.final_status is Status.COMPLETED
    assert run.distance[-1] < 1e-3  # the tip sits on the circle (exact model)
    assert np.all(np.isfinite(run.u))


@pytest.mark.slow
def test_a_registered_kind_runs_a_rendered_episode(registered):
    from stereo_servo.episode import run_episode

    r = run_episode("line", overrides=["controller.kind=test_nearest", "controller.reach_eps=0.5", "episode.duration_s=8"], video=False,
                    figure=False)
    assert r.status == "completed", r.metrics.get("error")
    assert r.log["distance"][-1] < 1.5e-3
    assert r.metrics["settings"]["controller"]["kind"] == "test_nearest"
    assert r.metrics["settings"]["controller"]["reach_eps"] == 0.5  # its own key
    # its own scalar info is logged as info_<key>; the log's yd is the info's
    gap = r.log["info_gap_px"]
    assert gap.shape == r.log["t"].shape and gap[-1] < 0.5 * 0.73 and gap[0] > 10
    np.testing.assert_allclose(r.log["e"], r.log["y"] - r.log["yd"])


def test_scene_keys_are_checked_per_kind(registered):
    sc = load_scene("circle", ["controller.kind=test_nearest", "controller.reach_eps=3"])
    assert build_controller(sc).reach_px == pytest.approx(3 * sc.epsilon_px)
    with pytest.raises(SceneError, match=r"controller\.tangent_weight.*not a key of controller\.kind = 'test_nearest'.*chang"):
        load_scene("circle", ["controller.kind=test_nearest", "controller.tangent_weight=0.5"])
    with pytest.raises(SceneError, match=r"controller\.reach_eps: must be > 0.*test_nearest"):
        load_scene("circle", ["controller.kind=test_nearest", "controller.reach_eps=0"])
    with pytest.raises(SceneError, match=r"controller\.reach_eps.*not a key of controller\.kind = 'chang'"):
        load_scene("circle", ["controller.reach_eps=3"])


def test_unknown_kinds_and_clashing_keys_are_refused():
    with pytest.raises(SceneError, match=r"controller\.kind: unknown controller kind 'nope'; allowed: chang"):
        load_scene("circle", ["controller.kind=nope"])
    with pytest.raises(StereoServoError, match="common to every kind"):
        register_controller(ControllerKind("clash", "", _build, scene_keys={"k": ("float", 1.0, "")}))
    with pytest.raises(StereoServoError, match="already registered"):
        register_controller(CONTROLLERS["chang"])
    with pytest.raises(StereoServoError, match="has no keys"):
        default_settings("chang", reach_eps=1.0)
