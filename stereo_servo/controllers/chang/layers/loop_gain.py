"""Layer ``loop_gain``: k divided by the loop gain the images measure.

Answers: a G_q whose depth per pixel is too large (true cameras verged 20° more than G_q
assumes: 1.3–1.66×) makes the tip's images move farther than G_q predicts for each command, so
the sampled loop runs at that many times its design gain: faster, and nearer its stability
limit. The layer measures ρ ≥ 1, the ratio of the measured to the predicted image motion (least
squares over the last second, :class:`~stereo_servo.controllers.chang.law.LoopGain`), and
divides k by it while following. An exact model measures 1. Ablation row: ``chang − loop_gain``.

Disabled: the paper's fixed k.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from . import Layer

__all__ = ["LoopGain"]


@dataclass(frozen=True)
class LoopGain(Layer):
    """The measured loop gain (no settings beyond ``enabled``)."""

    name: ClassVar[str] = "loop_gain"

    def overrides(self) -> dict[str, Any]:
        return {"normalise_gain": self.enabled}
