"""Layer ``learning``: the true epipolar geometry, learnt from the tip's own pixel pairs.

Answers: G_q's epipolar coordinate is wrong where G_q is (20° of vergence error: pixels at a
tangency zone's far side), and the tip's epipolar error δ measured at the tip only corrects it
near the tip. The tip's two pixels always correspond, so a fundamental matrix fitted to them
(:class:`~stereo_servo.fundamental.EpipolarLearner`, checked on the newest 60 px of travel held
out of each refit) gives the tangency pair and the pair past a zone where it predicts the
contour ahead and G_q measurably does not. An exact model is never replaced. Acts only with
the ``pairing`` layer. Ablation row: ``chang − learning``.

Disabled: G_q's epipolar coordinate with δ extrapolated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from . import Layer

__all__ = ["Learning"]


@dataclass(frozen=True)
class Learning(Layer):
    """The learnt epipolar geometry (no settings beyond ``enabled``)."""

    name: ClassVar[str] = "learning"

    def overrides(self) -> dict[str, Any]:
        return {"learn_epipolar": self.enabled}
