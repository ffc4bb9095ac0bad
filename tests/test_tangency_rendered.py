"""scripts/tangency_rendered.py turns the plant family's closed contours into scenes of the
shipped rigs without changing them: the scene's contour is the family's, point for point, with
the family's start."""

from __future__ import annotations

import importlib.util

import numpy as np

from stereo_servo.family import make_family
from stereo_servo.robot import REPO_ROOT
from stereo_servo.scene import load_scene


def _script():
    spec = importlib.util.spec_from_file_location("tangency_rendered", REPO_ROOT / "scripts" / "tangency_rendered.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_family_cases_become_scenes_with_the_same_contour_and_start():
    tr = _script()
    rigs = {m: (load_scene(s).rig, load_scene(s).model_rig) for m, s in tr.SCENES.items()}
    cases = make_family("closed", 6, rigs)
    kinds = set()
    for case in cases:
        sc = tr.case_scene(case, controller={"max_exit_jump_mm": 1.0})
        kinds.add(sc.contour.kind)
        s = np.linspace(0.0, case.contour.length, 50)
        np.testing.assert_allclose(sc.contour.point(s), case.contour.point(s), atol=1e-9)
        np.testing.assert_allclose(sc.settings["arm"]["initial_tip_m"], case.r0)
        assert sc.rig is not None and sc.settings["controller"]["max_exit_jump_mm"] == 1.0
        assert (sc.model_rig.cameras[0].rotation != sc.rig.cameras[0].rotation).any() == (case.model == "rotated")
    assert kinds == {"circle", "ellipse"}  # both kinds are covered by the first cases
