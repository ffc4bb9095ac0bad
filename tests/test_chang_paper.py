"""``controller.kind = "chang_paper"``: eq. 3-10 alone, on the kinematic plant. It reproduces
the paper's result on the circle (contact at about v_max, then within 1 mm at about 15-25 mm/s,
exact and with the cameras verged 20° more than G_q assumes), and fails where the paper's rule
fails (the tilted ellipse), which is what ``chang``'s repairs are measured against."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.controllers import CONTROLLERS, COMMON_KEYS
from stereo_servo.controllers.chang.paper import ChangPaperController
from stereo_servo.errors import ControllerError
from stereo_servo.metrics import CONTACT_M, following_stats
from stereo_servo.plant import simulate_scene
from stereo_servo.scene import load_scene
from stereo_servo.status import Status


def _run(name: str):
    sc = load_scene(name, {"controller.kind": "chang_paper"})
    run = simulate_scene(sc)
    return sc, run, following_stats(sc.contour, run.t, run.r, run.distance, run.s_contour)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle", "circle_rotated"])
def test_the_paper_law_follows_the_circle_within_a_millimetre(name):
    sc, run, st = _run(name)
    assert run.final_status is Status.COMPLETED
    assert st["p95_mm"] < 1.0 and st["coverage"] >= 0.95, st
    assert 12.0 <= st["speed_mm_s"] <= 30.0, st
    # the approach at almost constant v_max (the saturation): the median speed before contact
    i0 = int(np.flatnonzero(run.distance < CONTACT_M)[0])
    v = np.linalg.norm(run.u[:i0], axis=1)
    assert np.median(v) >= 0.95 * sc.settings["controller"]["v_max_mm_s"] * 1e-3
    assert np.all(np.isfinite(run.u)) and np.all(np.linalg.norm(run.u, axis=1) <= 0.05 + 1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["line", "line_rotated"])
def test_the_paper_law_follows_the_line_within_a_millimetre_to_its_end(name):
    """The paper's figures 2-3: contact at about v_max, then along the line within 1 mm to the
    end the traversal heads for (0.78 mm exact, 0.14 mm under the 20° model). The way back
    across the visited half to the other frontier is not in those figures: the falsified
    stretch leaves each image's nearest admissible point 30 mm away, and eq. 10 carries the tip
    there on G_q's straight line, which under the 20° model bows 3.4 mm off C (``chang``
    stays within 0.73 mm over the whole episode: docs/method.md)."""
    sc, run, st = _run(name)
    assert run.final_status is Status.COMPLETED and st["coverage"] >= 0.99, st
    fol = np.flatnonzero(run.status == "following")
    s = run.s_contour / sc.contour.length
    i0 = fol[0]
    heading = np.sign(s[i0 + 30] - s[i0])
    i_end = i0 + int(np.argmax(heading * (s[i0:] - s[i0])))
    assert min(s[i_end], 1.0 - s[i_end]) < 0.01  # the pass reached the line's end
    assert 1e3 * run.distance[i0 : i_end + 1].max() < 1.0
    speed = 1e3 * sc.contour.length * abs(s[i_end] - s[i0]) / (run.t[i_end] - run.t[i0])  # [mm/s]
    assert 12.0 <= speed <= 30.0, speed


@pytest.mark.slow
@pytest.mark.parametrize("name", ["line", "circle"])
def test_the_paper_law_completes_the_rendered_line_and_circle(name):
    """Rendered images, OpenCV segmentation and the dynamic UR5: the paper's law alone completes
    the shipped line (p95 0.16 mm) and circle (0.86 mm) and stays within 1 mm."""
    from stereo_servo.episode import run_episode

    m = run_episode(name, overrides={"controller.kind": "chang_paper"}, video=False, figure=False).metrics
    assert m["status"] == "completed", (m["status"], m.get("error"))
    assert m["following_error_mm"]["p95"] < 1.0 and m["coverage"] >= 0.99, m["following_error_mm"]
    assert m["false_completion"] is False


@pytest.mark.slow
def test_the_paper_law_fails_on_the_tilted_ellipse():
    """The trap the layers answer: the elongated ellipse hugs the epipolar planes, eq. 7's two
    nearest points stop corresponding, and the tip follows millimetres off C while both images
    show it on the curves (the paper's own verdict, M(t) exhausted, calls that completed)."""
    _, run, st = _run("ellipse_tilted")
    assert st["p95_mm"] > 5.0, st


def test_the_paper_law_has_no_keys_of_its_own():
    kind = CONTROLLERS["chang_paper"]
    assert kind.scene_keys == {}
    assert set(load_scene("circle", {"controller.kind": "chang_paper"}).settings["controller"]) == set(COMMON_KEYS)


def test_bad_parameters_and_inputs_are_controller_errors():
    rig = load_scene("circle").model_rig
    with pytest.raises(ControllerError, match=r"chang_paper parameter 'k' = -1 is invalid"):
        ChangPaperController(rig, k=-1)
    c = ChangPaperController(rig)
    with pytest.raises(ControllerError, match="start"):
        c.step(np.zeros(4), 0.0)
