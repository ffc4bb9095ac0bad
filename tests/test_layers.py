"""``chang`` = ``chang_paper`` + layers: each layer's schema, its switch, what it sets when off,
the ≤ 15 user keys, and what switching the verdict layer off costs (a false `reached`)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from stereo_servo.cli import main
from stereo_servo.controllers.chang.config import ControllerConfig
from stereo_servo.controllers.chang.layers import LAYERS, config_overrides, layers_from_settings
from stereo_servo.episode import controller_config
from stereo_servo.errors import ControllerError
from stereo_servo.scene import load_scene
from stereo_servo.status import Status

#: What each layer sets when it is switched off: the paper's behaviour.
PAPER = {
    "approach": {"avoid_ghosts": False, "open_approach": "nearest"},
    "pairing": {"pairing": "frontier"},
    "learning": {"learn_epipolar": False},
    "tangent_weight": {"tangent_weight": 1.0},
    "loop_gain": {"normalise_gain": False},
    "gain_guard": {"gain_backoff": 1.0},
    "arm_jacobian": {"jacobian_at_arm": False, "loop_gain_floor": 1.0},
    "integral": {"integral_gain": 0.0},
    "verdict": {"verdict": False},
}


def test_every_layer_has_a_schema_a_switch_and_a_docstring():
    assert list(LAYERS) == ["approach", "pairing", "learning", "tangent_weight", "loop_gain", "gain_guard",
                            "arm_jacobian", "integral", "verdict"]
    for name, cls in LAYERS.items():
        keys = cls.keys()
        assert keys["enabled"][0] == "bool" and keys["enabled"][1] is cls.default_enabled
        assert all(desc for _, _, desc in keys.values())
        assert "Ablation row" in (sys.modules[cls.__module__].__doc__ or "") or name == "integral"
        layer = cls.from_table({k: v[1] for k, v in keys.items()})
        with pytest.raises(dataclasses.FrozenInstanceError):
            layer.enabled = not layer.enabled


@pytest.mark.parametrize("name", list(LAYERS))
def test_a_layer_switched_off_gives_the_papers_behaviour(name):
    cls = LAYERS[name]
    off = cls.from_table({**{k: v[1] for k, v in cls.keys().items()}, "enabled": False}).overrides()
    for field, value in PAPER[name].items():
        assert off[field] == value, (name, field)
    sc = load_scene("circle", {f"controller.{name}.enabled": False})
    cfg = controller_config(sc)
    for field, value in PAPER[name].items():
        assert getattr(cfg, field) == value


def test_the_default_chang_is_the_configuration_it_always_was():
    """The layers only reshape the settings: the default scene builds the ControllerConfig of
    the paper's k, v_max, ε with every repair at its former default."""
    sc = load_scene("circle")
    assert controller_config(sc) == ControllerConfig(epsilon_px=sc.epsilon_px)


def test_a_layers_setting_is_checked_and_named():
    with pytest.raises(ControllerError, match=r"controller\.tangent_weight\.weight: must be in \(0, 1\]"):
        LAYERS["tangent_weight"].from_table({"enabled": True, "weight": 0.0})
    c = load_scene("circle", {"controller.integral.enabled": True, "controller.integral.gain_per_s": 5.0})
    assert controller_config(c).integral_gain == 5.0
    assert config_overrides(layers_from_settings(c.settings["controller"]))["integral_gain"] == 5.0


def test_keys_lists_at_most_15_user_keys_for_chang(capsys):
    assert main(["keys", "circle"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert all(len(line.split("\t")) == 4 for line in lines)
    keys = [line.split("\t")[0] for line in lines]
    assert len(keys) == len(set(keys))
    user = [k for k in keys if k.startswith("controller.") and k != "controller.kind" and not k.endswith(".enabled")]
    assert len(user) <= 15, user
    assert {"controller.pairing.min_conditioning", "controller.verdict.max_unverified_fraction"} <= set(user)
    assert "contour.radius_m" in keys and "model_error.left.rotation_deg" in keys
    # it follows the chosen kind
    assert main(["keys", "circle", "--set", "controller.kind=chang_paper"]) == 0
    paper = [line.split("\t")[0] for line in capsys.readouterr().out.splitlines() if line.startswith("controller.")]
    assert paper == ["controller.kind", "controller.k", "controller.v_max_mm_s", "controller.epsilon_mm",
                     "controller.stuck_time_s"]


@pytest.mark.slow
def test_without_the_verdict_layer_a_target_at_a_tangency_is_a_false_reached():
    """What the verdict layer buys, on one case: the circle's top held in the right image ends
    `ambiguous` with the layer and `reached` ~1 mm off C without it (the paper's verdict)."""
    sys.path.insert(0, str(Path(__file__).parent))
    from test_target import _tangency_target, run_target

    px = _tangency_target("circle", 1)
    over = ["controller.target_camera=right", f"controller.target_px=[{px[0]:.3f}, {px[1]:.3f}]",
            "controller.after_target=hold"]
    with_layer, err, _ = run_target(load_scene("circle", over), 1, px)
    without, err2, _ = run_target(load_scene("circle", [*over, "controller.verdict.enabled=false"]), 1, px)
    assert with_layer.final_status is Status.AMBIGUOUS
    assert without.final_status is Status.REACHED and err2 > 0.5
    assert np.all(without.u[-1] == 0)
