"""Chang's verdict refuses `completed` when the following itself went wrong, whatever M(t) says:
the law chattering about the contour (G_q's depth gain far off), or the tip's images staying
off the contour's images. Found by the controller comparison: at 7–17° of vergence error the
tip followed 1.2 mm off the contour and the episode said `completed`. The depth-gain guard
(``controller.gain_guard``) now stops that chatter; with the paper's fixed k
(``gain_backoff = 1``) the verdict still has to catch it."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import verged

from stereo_servo.controllers.chang.config import ControllerConfig
from stereo_servo.status import Status
from stereo_servo.errors import ControllerError
from stereo_servo.metrics import false_completion, following_stats
from stereo_servo.controllers import build_controller
from stereo_servo.plant import simulate, simulate_scene

pytestmark = pytest.mark.slow  # full episodes (the fast tier: pytest -m "not slow")


@pytest.mark.parametrize("name", ["line_rotated", "circle_rotated", "helix_rotated"])
@pytest.mark.parametrize("deg", [10.0, 15.0])
def test_chattering_about_the_contour_is_not_a_completion(name, deg):
    # the paper's fixed k: neither the depth-gain guard nor the measured loop gain lowers it
    sc = verged(name, deg, gain_guard={"enabled": False}, loop_gain={"enabled": False})
    run = simulate_scene(sc)
    st = following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour)
    assert st["p95_mm"] > 1.0 or st["coverage"] < 0.95  # it really went wrong (ground truth)
    assert run.final_status is not Status.COMPLETED
    fol = run.status == "following"
    U = run.u[fol]
    assert np.mean(np.einsum("ij,ij->i", U[1:], U[:-1]) < 0) > 0.4  # the signature: every command reverses


@pytest.mark.parametrize("name", ["line_rotated", "circle_rotated", "helix_rotated"])
@pytest.mark.parametrize("deg", [10.0, 15.0])
def test_the_depth_gain_guard_stops_the_chatter(name, deg):
    """The same rigs with the guard (the default): the depth error's alternation backs k off,
    and the tip follows the contour (0.68–0.76 mm p95, at 8–16 mm/s) instead of bouncing about
    it at v_max (1.0–1.25 mm p95 with 73–100% of the commands reversing, under the fixed k);
    nothing ends falsely `completed`."""
    sc = verged(name, deg)
    ctrl = build_controller(sc)
    ep = sc.config.episode
    run = simulate(sc.rig, sc.model_rig, sc.contour, sc.start.tip_m, controller=ctrl, duration_s=ep.duration_s,
                   rate_hz=ep.control_rate_hz)
    st = following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour)
    assert ctrl.gain_backoffs > 0  # the guard acted
    assert st["p95_mm"] < 0.8  # it followed on C
    fol = run.status == "following"
    U = run.u[fol]
    # the fixed k reverses 73-100% of the commands here
    assert np.mean(np.einsum("ij,ij->i", U[1:], U[:-1]) < 0) < 0.6
    assert not false_completion(run.final_status.value, st["p95_mm"], st["coverage"])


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


def test_a_tangency_zone_across_a_polygons_corner_is_not_a_completion():
    """Polyline family #19 (a closed hexagon, exact model): a side runs along the epipolar lines;
    the zone's interpolation agreed with the matches at both corners but was 4.5 mm off in
    between, and the verdict said completed (p95 3.4 mm). A zone that meets a corner of the
    contour's image now counts as unverified."""
    from stereo_servo.episode import controller_config
    from stereo_servo.family import make_family
    from stereo_servo.plant import simulate
    from stereo_servo.scene import load_scene

    rigs = {"exact": (load_scene("circle").rig, load_scene("circle").model_rig)}
    case = [c for c in make_family("polyline", 20, rigs) if c.index == 19][0]
    assert case.description == "closed polygon, 6 corners"
    run = simulate(*rigs["exact"], case.contour, case.r0, config=controller_config(load_scene("circle")),
                   duration_s=60.0, seed=19)
    assert run.final_status.value == "ambiguous"
    assert run.controller.unverified_parts["zone_corner"] > 0.05
    assert "meet a corner" in run.controller.ambiguous_reason


def test_an_open_chain_ending_along_one_cameras_rays_is_followed_to_its_end():
    """Polyline family #22 (an open chain of 3 segments, exact model): its last segment runs
    nearly along the right camera's rays, 5.6 mm that project to about 1 px there and 4 px
    in the left image. The right image's chain reached its end first, and a 2ε slack on
    the left's remainder (in pixels) let the verdict say `completed` 5.6 mm short of the end
    (coverage 95%). The remainder is now let go only where it holds under 1 mm of contour,
    at the tip's own G_q length per pixel there (1.4 mm/px): the follower finishes the left
    image with the right one's set-point held at its end, to within about ε of it (2 mm
    here; the test allows 3)."""
    from stereo_servo.episode import controller_config
    from stereo_servo.family import make_family
    from stereo_servo.metrics import following_stats
    from stereo_servo.plant import simulate
    from stereo_servo.scene import load_scene

    rigs = {m: (load_scene(s).rig, load_scene(s).model_rig) for m, s in (("exact", "circle"), ("rotated", "circle_rotated"))}
    case = [c for c in make_family("polyline", 30, rigs) if c.index == 22 and c.model == "exact"][0]
    assert case.description == "open polyline, 3 segments"
    cfg = controller_config(load_scene("circle"))
    # the trap is still there: the last 5 mm foreshortened to under ε in one image, over 2ε in the other
    rig = rigs["exact"][0]
    c = case.contour
    tail = [np.linalg.norm(cam.project(c.point(c.length)) - cam.project(c.point(c.length - 0.005))) for cam in rig.cameras]
    assert min(tail) < cfg.epsilon_px and max(tail) > 2.0 * cfg.epsilon_px, tail
    run = simulate(*rigs["exact"], c, case.r0, config=cfg, duration_s=60.0, seed=22)
    stats = following_stats(c, run.t, run.r, run.distance, run.s_contour)
    assert run.final_status is Status.COMPLETED
    assert stats["coverage"] >= 0.97 and stats["p95_mm"] <= 0.5, stats
    assert c.length - run.s_contour.max() < 3e-3  # the tip reached the chain's end, to within ε


# Two draws of the Monte Carlo (scripts/monte_carlo.py at 696bc53, plant part: episodes
# 9d7455bcca1ac236 and 746a590ac2e27d1e), the sweep's overrides of the shipped knot as recorded.
_MC_KNOT_GHOSTS = {
    "chang": {
        "episode.duration_s": 80.0,
        "controller.kind": "chang",
        "model_error.left.rotation_deg": -0.5120649038659755,
        "model_error.left.rotation_axis": [0.4689671435774587, 0.4222857559794997, 0.9320596866133782],
        "model_error.left.focal_pct": -3.8506736671909483,
        "model_error.left.principal_px": [9.160604683052377, 17.096957144982397],
        "model_error.left.position_mm": [14.037785697739391, -14.55881085103892, 10.909202707367271],
        "model_error.right.rotation_deg": 2.8871702403980652,
        "model_error.right.rotation_axis": [0.9144203592219271, -0.7024719755350042, 0.972628813822955],
        "model_error.right.focal_pct": 3.8993555572052063,
        "model_error.right.principal_px": [12.89495310172282, -0.8004830476867113],
        "model_error.right.position_mm": [-8.028812410820885, 9.056417361549236, 12.705904793504086],
        "episode.plant_noise_px": 0.07983908168768777,
    },
    "chang_adaptive": {
        "episode.duration_s": 80.0,
        "controller.kind": "chang_adaptive",
        "model_error.left.rotation_deg": -1.357612978599622,
        "model_error.left.rotation_axis": [0.8760526392756081, -0.949534487790731, 0.18482401447839825],
        "model_error.left.focal_pct": -2.58097028852865,
        "model_error.left.principal_px": [9.28320333479537, 1.0467212200648603],
        "model_error.left.position_mm": [-1.068737763178012, -8.323999836834496, 7.6940133107883355],
        "model_error.right.rotation_deg": -2.2973615516904426,
        "model_error.right.rotation_axis": [-0.5053175591902883, 0.6127206391499522, 0.451047464466092],
        "model_error.right.focal_pct": 3.76817736599609,
        "model_error.right.principal_px": [4.066564169290242, 11.581785878335282],
        "model_error.right.position_mm": [-9.377901812126368, -5.513343969705996, -3.698818445979521],
        "episode.plant_noise_px": 0.1482597617646104,
    },
}


@pytest.mark.parametrize("kind", list(_MC_KNOT_GHOSTS))
def test_a_tip_that_followed_a_map_its_weak_matches_contradicted_is_not_a_completion(kind):
    """Under joint calibration errors the knot's pairing strayed 1.5–3 px inside tangency zones:
    the weak matches there said so (in-zone inconsistency past max_exit_jump_mm) while the exit
    match agreed. The tip followed that map onto a ghost of C 2.4 mm off, its images on both
    contour images within 0.15 px, and its own samples, measured against the same map, stayed
    under max_tip_deviation_mm: they forgave the zones and the episodes said ``completed`` at
    p95 1.03 and 1.28 mm. The tip's samples no longer forgive a zone its own weak matches
    contradict."""
    from stereo_servo.scene import load_scene

    sc = load_scene("knot", _MC_KNOT_GHOSTS[kind])
    run = simulate_scene(sc)
    st = following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour)
    assert false_completion("completed", st["p95_mm"], st["coverage"])  # it really went off C (ground truth)
    assert run.final_status is Status.AMBIGUOUS
    parts = run.controller.unverified_parts
    assert parts["zone_evidence"] > 0 and parts["zone_recovery"] > 0  # the zones, and the way back past them
    assert "without the images confirming it" in run.controller.ambiguous_reason


@pytest.mark.parametrize("noise_px", [0.3, 0.0])
def test_a_zone_exited_on_the_map_while_the_tips_images_put_it_off_is_not_a_completion(noise_px):
    """A draw of the rotation band: the circle, G_q's left camera turned +6.9° and its right
    −7.0° about their image-down axes. With σ 0.3 px the zone at the seam exited 1.25 mm off,
    within max_exit_jump_mm, while the tip's own images put it 2 mm off the zone's map; the tip
    was up to 3.9 mm off C (p95 2.1 mm, coverage 92%) and the episode said `completed`. The
    tip's evidence now accuses the zone whatever its exit said. Without the noise the same
    rotation follows at p95 0.13 mm and still completes."""
    from stereo_servo.scene import load_scene

    ov = ["model_error.left.rotation_deg=6.9", "model_error.right.rotation_deg=-7.0",
          "model_error.left.rotation_axis=[0, 1, 0]", "model_error.right.rotation_axis=[0, 1, 0]",
          f"episode.plant_noise_px={noise_px}"]
    sc = load_scene("circle", ov, check_reach=False)
    run = simulate_scene(sc)
    st = following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour)
    parts = run.controller.unverified_parts
    if noise_px > 0:
        assert st["p95_mm"] > 1.0 and st["coverage"] < 0.95  # it really went wrong (ground truth)
        assert run.final_status is Status.AMBIGUOUS
        assert parts["zone_evidence"] > 0 and parts["zone_recovery"] == pytest.approx(parts["zone_evidence"])
    else:
        assert st["p95_mm"] < 0.5 and st["coverage"] > 0.99
        assert run.final_status is Status.COMPLETED and parts["zone_evidence"] == 0.0
    assert not false_completion(run.final_status.value, st["p95_mm"], st["coverage"])
