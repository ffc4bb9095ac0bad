"""Layer ``verdict``: every test that can turn the paper's ``completed`` into something else.

Answers: the paper's only verdict is M(t) exhausted, which says ``completed`` whenever the
falsifier has swept both images, however far from C the tip went (``chang_paper`` on
``ellipse_tilted``: ``completed`` 17.6 mm off). The layer refuses a verdict the images did not
support:

- at contact, a contour within :data:`MIN_EPIPOLAR_ANGLE_DEG` of an epipolar plane ends
  ``degenerate``; an open contour whose image ends in one image while the other still has more
  than a fifth ahead ends ``ghost``;
- with M(t) exhausted, ``ambiguous`` when more than ``max_unverified_fraction`` of the contour was
  followed through tangency zones whose pairing the images did not confirm (zones longer than
  :data:`MAX_ZONE_FRACTION` of the contour, or whose exit jump or drift exceeds
  :data:`MAX_EXIT_JUMP_MM` while the tip's own images put it more than
  :data:`MAX_TIP_DEVIATION_MM` off, or whose weak matches inside contradict the interpolated
  map by more than :data:`MAX_EXIT_JUMP_MM`), across occluded stretches, or over arcs the chain skipped; when the
  tip's images stayed off the contour's images (median above :data:`MAX_OFFSET_EPS` ε and
  0.25 px); when over more than :data:`MAX_RESIDUAL_OFFSET_FRACTION` of the following the tip's
  images rested off the curves by a residual that puts the tip more than
  :data:`MAX_RESIDUAL_OFFSET_MM` off C (G_q's Jacobian at the arm's tip, corrected by the motion); when the law chattered (more than :data:`MAX_CHATTER_FRACTION` of the commands
  reversed the previous one);
- at a target held in one image, ``ambiguous`` where the other image cannot place the tip along
  the target's ray;
- in the rendered episode, ``ambiguous`` when the tip's centre rested on a partly hidden disk
  over more than ``vision.max_weak_tip_fraction`` of the following.

Ablation row: ``chang − verdict``. Disabled: the paper's verdict (M(t) exhausted: ``completed``;
a held target: ``reached``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from . import Layer, finite_in, setting

__all__ = ["Verdict", "MIN_EPIPOLAR_ANGLE_DEG", "MAX_EXIT_JUMP_MM", "MAX_TIP_DEVIATION_MM", "MAX_ZONE_FRACTION", "MAX_OFFSET_EPS",
           "MAX_CHATTER_FRACTION", "MAX_RESIDUAL_OFFSET_MM", "MAX_RESIDUAL_OFFSET_FRACTION", "RESIDUAL_CHUNKS",
           "MIN_RESIDUAL_CONDITIONING"]

#: A contact closer than this to an epipolar plane ends ``degenerate`` [deg]: below it the two
#: back-projected tangent planes meet at less than the measured images' angular noise.
MIN_EPIPOLAR_ANGLE_DEG = 5.0
#: A tangency zone is verified when its observed pairing uncertainty stays below this [mm]
#: (exit jump, drift or in-zone inconsistency of the set-point pair, at G_q's depth per
#: pixel); beyond it the zone counts twice (the zone and the tip's way back to C) ...
MAX_EXIT_JUMP_MM = 1.5
#: ... unless the tip's own two images (its feet on both contour images, against the zone's map
#: re-fitted with its exit match, through the zone and as far again past it, at G_q's depth per
#: pixel over the loop gain ρ the images measure) kept it within this [mm] in depth: the law weights the pair's error along the contour's images by
#: ``tangent_weight``, so a pair off need not take the tip off. The bound of a false completion
#: (p95 > 1 mm); the measure is a depth along camera 1's ray at G_q's scale, 1.4–2.6× the true
#: distance in the plant cases looked at, 0.7× in a rendered one whose tip had left C before
#: the zone (which stays ``ambiguous`` all the same, its tip measured past the bound). Family:
#: false alarms 9 → 5 of 184, no false completion.
MAX_TIP_DEVIATION_MM = 1.0
#: A tangency zone longer than this fraction of the contour's image is unverified whatever its
#: exit evidence: an 87 × 44 mm ellipse at 55° hugs the epipolar planes over 23% and ended
#: 1.5 mm off with a clean exit.
MAX_ZONE_FRACTION = 0.15
#: The tip's images off the contour's images by more than this many ε (median, and 0.25 px)
#: while following is ``ambiguous``: healthy following stays at the vision's noise (≤ 0.17 px).
MAX_OFFSET_EPS = 0.25
#: More than this share of the following commands reversing the previous one is chatter
#: (healthy following reverses at most 15%; a 40× depth gain reverses every command).
MAX_CHATTER_FRACTION = 0.4
#: The tip's offset from C that its mean residual off the two curves measures over a chunk of
#: the following (less three standard errors; G_q's Jacobian at the arm's tip with each image's
#: map corrected by the rotation and scale the chunk's motion measured; the minimum-norm offset)
#: may be at most this [mm]: the accuracy the README claims. The residual is a fraction of a
#: pixel where G_q's equilibrium sits off C (20° outward verge, 10° roll of one camera about its
#: axis: 0.15–0.3 px for 0.6–0.8 mm, within :data:`MAX_OFFSET_EPS`).
MAX_RESIDUAL_OFFSET_MM = 0.5
#: ... over at most this fraction of the chunks (a fifth: "within 0.5 mm" needs four fifths of the following) ...
MAX_RESIDUAL_OFFSET_FRACTION = 0.2
#: ... of the following, cut into this many chunks of equal step count ...
RESIDUAL_CHUNKS = 16
#: ... leaving out the chunks whose two G_q rows have σ_min below this fraction of σ_max (the
#: curve within about 1° of an epipolar plane: a tangency, where the images resolve no depth;
#: the tangency-zone tests judge those).
MIN_RESIDUAL_CONDITIONING = 0.02


@dataclass(frozen=True)
class Verdict(Layer):
    """The evidence tests of the verdict."""

    name: ClassVar[str] = "verdict"
    max_unverified_fraction: float = setting(
        0.05, "float", "more of the contour than this followed without the images confirming the pairing "
        "(unverified tangency zones, occluded or skipped arcs) ends `ambiguous`, not `completed`",
        check=finite_in(0.0, 1.0, lo_open=False, hi_open=True), allowed="in [0, 1)")

    def overrides(self) -> dict[str, Any]:
        return {"verdict": self.enabled, "max_unverified_fraction": self.max_unverified_fraction,
                "min_epipolar_angle_deg": MIN_EPIPOLAR_ANGLE_DEG, "max_exit_jump_mm": MAX_EXIT_JUMP_MM, "max_tip_deviation_mm": MAX_TIP_DEVIATION_MM,
                "max_zone_fraction": MAX_ZONE_FRACTION, "max_offset_eps": MAX_OFFSET_EPS,
                "max_chatter_fraction": MAX_CHATTER_FRACTION, "max_residual_offset_mm": MAX_RESIDUAL_OFFSET_MM,
                "max_residual_offset_fraction": MAX_RESIDUAL_OFFSET_FRACTION, "residual_chunks": RESIDUAL_CHUNKS,
                "min_residual_conditioning": MIN_RESIDUAL_CONDITIONING}
