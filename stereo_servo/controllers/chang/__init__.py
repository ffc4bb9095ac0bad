"""``controller.kind = "chang"``: the paper's correspondence-free law (the default).

The implementation is :class:`stereo_servo.controller.StereoServoController`; this module is its
registry entry: its scene keys, their value checks and the scene → :class:`ControllerConfig`
conversion (mm → m, ε mm → px).
"""

from __future__ import annotations

import math

from typing import Any, Iterable, Mapping

from .. import ControllerKind

__all__ = ["KIND", "SCENE_KEYS", "config_from_settings", "check"]

#: Chang's own ``[controller]`` keys (the common ones are in :data:`..COMMON_KEYS`).
SCENE_KEYS: dict[str, tuple[str, Any, str]] = {
    "tangent_weight": ("float", 0.1, "weight γ ∈ (0, 1] of the along-contour error components in the law (1: the paper's law)"),
    "open_approach": ("str", "end", "open contours: approach the nearer end pair (`end`; the farther one where only the nearer end is within `min_epipolar_angle_deg` of an epipolar plane) or eq. 4's nearest point (`nearest`)"),
    "window_px": ("float", 30.0, "length of the local set-point search window beyond the falsified chain [px]"),
    "min_epipolar_angle_deg": ("float", 5.0, "contact with the contour closer than this to an epipolar plane ends `degenerate` [deg]"),
    "avoid_ghosts": ("bool", True, "approach: prefer the nearest pair whose orientations agree (whole-curve correspondence)"),
    "pairing": ("str", "epipolar", "how image 2's set-point is paired with image 1's: `epipolar` (G_q's epipolar coordinate, corrected by the tip's own epipolar error, interpolated across tangencies) or `frontier` (equal pixel leads, for comparison)"),
    "min_conditioning": ("float", 0.2, "sine of the smallest contour-to-epipolar-line angle at which the epipolar match is trusted where the sensor states no measurement noise (the rendered vision), in (0, 1); whatever it states, the approach's threshold and the base of the 2× a zone's exit pair and the contact anchor need"),
    "min_conditioning_floor": ("float", 0.1, "where the sensor states its measurement noise σ (the kinematic plant's ideal sensor does, with contour images `simulate` projected itself; the rendered vision does not), the epipolar match is trusted down to the sine σ / 0.25 px (a match errs by about σ over the sine), but not below this nor above `min_conditioning`, in (0, 1); at or above `min_conditioning`: a fixed threshold"),
    "max_exit_jump_mm": ("float", 1.5, "a tangency zone is verified when its observed pairing uncertainty (the exit jump, or the drift of the pair past it while crossing), in G_q's depth per pixel, stays below this [mm]"),
    "max_unverified_fraction": ("float", 0.05, "more of the contour than this followed through unverified zones ends `ambiguous`, not `completed`"),
    "max_zone_fraction": ("float", 0.15, "a tangency zone longer than this fraction of the contour's image is unverified (its interpolated pairing cannot be checked)"),
    "max_offset_eps": ("float", 0.25, "M(t) exhausted with the tip's images off the contour's images while following (the median of the larger image distance) by more than this many ε, and more than 0.25 px, ends `ambiguous`: the tip followed off C"),
    "max_chatter_fraction": ("float", 0.4, "M(t) exhausted after more than this fraction of the following commands reversed the previous one (the law chattering about C: G_q's depth gain far off) ends `ambiguous`"),
    "gain_backoff": ("float", 0.5, "k is multiplied by this each time the error along the depth (e along the image motion of J_q's weakest direction) swings sign by more than 0.3 px on two consecutive steps (the sampled loop overshooting: G_q's depth gain too high); it grows back by e per 0.7 s, up to k. 1: the paper's fixed k"),
    "integral_gain": ("float", 0.0, "integral action on each image's cross-track error while following [1/s]: its integral (learnt where the set-points are a matched pair, capped at ε/4 per image) times this is added across the contour to e, driving out the steady offset a model error leaves (the lead, mapped through G_q's wrong Jacobian, pushing the tip off the curves). On the kinematic plant 10 (k/2) helps most; the dynamic arm's lag allows about 3. 0: the paper's law"),
    "normalise_gain": ("bool", True, "while following, divide k by the loop-gain ratio ρ ≥ 1 the images measure: how much farther the tip's images move than G_q predicts for the commands (least squares over the last second). An exact model measures 1 (the paper's law); a model whose depth per pixel is too large (20° rotated cameras: 1.3–1.66×) gets its loop gain, and with it the following speed, back to the design's. false: the paper's fixed k"),
    "learn_epipolar": ("bool", True, "fit the true epipolar geometry (a fundamental matrix) to the tip's own pixel pairs, which always correspond, and, while it predicts the contour ahead (checked on the newest 60 px of travel, held out of a refit) and G_q measurably does not, take the tangency pair and the pair past a tangency zone from it instead of from G_q's epipolar coordinate with δ extrapolated (`pairing = \"epipolar\"`). An exact model is never replaced (its episodes are the same to the bit). false: G_q only"),
    "target_camera": ("str", "", "a set-point chosen in one image: the camera (its name) whose pixel `target_px` picks the contour point the tip goes to (the contour point whose image there is nearest); that camera's error is taken to the fixed pixel, the other keeps the encoded error (`\"\"`: the paper's approach)"),
    "target_px": ("vec2", None, "the target pixel [u, v] in `target_camera` [px], at most 2% of the image diagonal from the contour's image there (farther is refused at load)"),
    "after_target": ("str", "follow", "at the target: `follow` the contour from there, or `hold` (the episode ends `reached` where the other image confirms the tip's place along the target's viewing ray, else `ambiguous`)"),
}


def check(c: Mapping[str, Any]) -> Iterable[tuple[str, str]]:
    """The (key, message) of each value Chang's controller rejects."""
    for key in ("k", "v_max_mm_s", "epsilon_mm", "window_px", "stuck_time_s"):
        if not c[key] > 0:
            yield key, f"must be > 0, got {c[key]}"
    if not 0 < c["tangent_weight"] <= 1:
        yield "tangent_weight", f"must be in (0, 1], got {c['tangent_weight']}"
    if c["open_approach"] not in ("end", "nearest"):
        yield "open_approach", f"must be 'end' or 'nearest', got {c['open_approach']!r}"
    if c["pairing"] not in ("epipolar", "frontier"):
        yield "pairing", f"must be 'epipolar' or 'frontier', got {c['pairing']!r}"
    if not 0 < c["min_conditioning"] < 1:
        yield "min_conditioning", f"must be in (0, 1), got {c['min_conditioning']}"
    if not 0 < c["min_conditioning_floor"] < 1:
        yield "min_conditioning_floor", f"must be in (0, 1), got {c['min_conditioning_floor']}"
    if not c["max_exit_jump_mm"] > 0:
        yield "max_exit_jump_mm", f"must be > 0, got {c['max_exit_jump_mm']}"
    if not 0 < c["max_zone_fraction"] <= 1:
        yield "max_zone_fraction", f"must be in (0, 1], got {c['max_zone_fraction']}"
    if not 0 <= c["max_unverified_fraction"] < 1:
        yield "max_unverified_fraction", f"must be in [0, 1), got {c['max_unverified_fraction']}"
    if not 0 <= c["min_epipolar_angle_deg"] < 90:
        yield "min_epipolar_angle_deg", f"must be in [0, 90), got {c['min_epipolar_angle_deg']}"
    if not 0 < c["max_chatter_fraction"] <= 1:
        yield "max_chatter_fraction", f"must be in (0, 1], got {c['max_chatter_fraction']}"
    if not (c["integral_gain"] >= 0 and math.isfinite(c["integral_gain"])):
        yield "integral_gain", f"must be a finite number ≥ 0 [1/s] (0: the paper's law), got {c['integral_gain']}"
    if not 0 < c["gain_backoff"] <= 1:
        yield "gain_backoff", f"must be in (0, 1] (1: the paper's fixed k), got {c['gain_backoff']}"
    if not c["max_offset_eps"] > 0:
        yield "max_offset_eps", f"must be > 0, got {c['max_offset_eps']}"
    if c["after_target"] not in ("follow", "hold"):
        yield "after_target", f"must be 'follow' or 'hold', got {c['after_target']!r}"
    if bool(c["target_camera"]) != (c["target_px"] is not None):
        yield ("target_px" if c["target_camera"] else "target_camera",
               "target_camera and target_px go together: give both (a camera name and [u, v]) or neither")


def config_from_settings(c: Mapping[str, Any], epsilon_px: float, camera_names: tuple[str, ...] = ()):
    """The :class:`~stereo_servo.controller.ControllerConfig` of a scene's ``[controller]`` table
    (``camera_names``: the rig's, in order, to turn ``target_camera`` into an index)."""
    from ...controller import ControllerConfig
    from ...errors import ControllerError

    target = None
    if c.get("target_camera"):
        if c["target_camera"] not in camera_names:
            raise ControllerError(f"controller.target_camera {c['target_camera']!r} is not a camera of the rig; "
                                  f"allowed: {', '.join(camera_names)}")
        target = list(camera_names).index(c["target_camera"])

    return ControllerConfig(
        k=c["k"],
        v_max=c["v_max_mm_s"] * 1e-3,
        epsilon_px=epsilon_px,
        tangent_weight=c["tangent_weight"],
        open_approach=c["open_approach"],
        window_px=c["window_px"],
        stuck_time_s=c["stuck_time_s"],
        min_epipolar_angle_deg=c["min_epipolar_angle_deg"],
        avoid_ghosts=c["avoid_ghosts"],
        pairing=c["pairing"],
        min_conditioning=c["min_conditioning"],
        min_conditioning_floor=c["min_conditioning_floor"],
        max_exit_jump_mm=c["max_exit_jump_mm"],
        max_unverified_fraction=c["max_unverified_fraction"],
        max_zone_fraction=c["max_zone_fraction"],
        target_camera=target,
        target_px=tuple(c["target_px"]) if target is not None else None,
        after_target=c["after_target"],
        max_offset_eps=c["max_offset_eps"],
        max_chatter_fraction=c["max_chatter_fraction"],
        gain_backoff=c["gain_backoff"],
        integral_gain=c["integral_gain"],
        normalise_gain=c["normalise_gain"],
        learn_epipolar=c["learn_epipolar"],
    )


def build(model_rig, c: Mapping[str, Any], epsilon_px: float):
    from ...controller import StereoServoController

    names = tuple(cam.name for cam in model_rig.cameras)
    return StereoServoController(model_rig, config=config_from_settings(c, epsilon_px, names))


KIND = ControllerKind(
    name="chang",
    description="Chang's encoded error, falsifier and saturated law, image 2's set-point paired through epipolar tangencies",
    build=build,
    scene_keys=SCENE_KEYS,
    check=check,
)
