"""Layer ``arm_jacobian`` (off by default): J_q at the arm's own tip, not at G_q⁻¹(y).

Answers: the rotation band (issue 28). With both true cameras verged 7-17° more than G_q
assumes, G_q's rays nearly meet at infinity near the contour: G_q⁻¹(y) puts the tip metres
away, and J_q there, whose inverse the law applies (eq. 10), has a depth gain tens of times too
high. The sampled loop overshoots along the depth; the depth-gain guard makes it honest and slow
(8-11 mm/s at 10°), not accurate (p95 0.75 mm). The tip's position is known to the controller
otherwise: the arm's joint sensors and its kinematic model give it in the robot's base frame,
the frame G_q's cameras are given in, to the robot's accuracy (the kinematic plant: exactly).
J_q evaluated there is G_q's Jacobian at the right depth; the error it multiplies is still the
image error, so nothing else changes: no correspondence, no 3-D target, G_q's camera errors
still in J_q. That error is then a rotation of J_q against J, which slows the loop by about its
cosine (the images move 0.71 of what G_q predicts with both cameras 30° off, and the tip
followed at 10 mm/s): the layer lets the measured loop gain (``loop_gain``) raise k by 1/ρ too,
down to ρ = :data:`RHO_FLOOR`, which restores the design's loop gain and no more. The
verdict's depth per pixel is taken at the arm's tip as well (G_q's at G_q⁻¹(y) is tens of times
too large in the band, and called the circle's tangency zones unconfirmed at 10° and 15°).
Measured on the plant (circle, line and helix, both cameras verged ±20-30°): all completed at
p95 0.01-0.30 mm and 15.8-21 mm/s. Ablation row: ``chang + arm_jacobian``.

The loop hands the arm's tip to the controller each step (``Plant.kinematic_tip``); a loop
without one (the bench's replay, a Gymnasium policy) is refused with a ControllerError when the
layer is on, never a silent fall-back to G_q⁻¹(y).

Disabled: the paper's J_q, at G_q⁻¹(y).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from . import Layer

__all__ = ["ArmJacobian", "RHO_FLOOR"]

#: The least loop gain ρ for which k is raised (by 1/ρ ≤ 1.67): below the cosine of a 45° rotation
#: of J_q against J, what is left is not a rotation the raised gain should chase.
RHO_FLOOR = 0.6


@dataclass(frozen=True)
class ArmJacobian(Layer):
    """J_q at the arm's forward-kinematics tip (no settings beyond ``enabled``)."""

    name: ClassVar[str] = "arm_jacobian"
    default_enabled: ClassVar[bool] = False
    enabled: bool = False

    def overrides(self) -> dict[str, Any]:
        return {"jacobian_at_arm": bool(self.enabled), "loop_gain_floor": RHO_FLOOR if self.enabled else 1.0}
