"""Layer ``integral`` (off by default): integral action on each image's cross-track error.

Answers: a model error leaves a steady offset while following (the lead, mapped through G_q's
wrong Jacobian, pushes the tip off the curves). The integral of each image's cross-track error,
learnt where the set-points are a matched pair and capped at ε/4 per image, times the gain, is
added across the contour to e (:class:`~stereo_servo.controllers.chang.law.CrossTrackIntegral`).
On the kinematic plant with the 20° model k/2 helps most; the dynamic arm's lag allows about
3 s⁻¹. Off in ``chang``: it is an option whose row is ``chang + integral``.

Disabled: the paper's law (no integral).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from . import Layer, finite_in, setting

__all__ = ["Integral"]


@dataclass(frozen=True)
class Integral(Layer):
    """The cross-track integral."""

    name: ClassVar[str] = "integral"
    default_enabled: ClassVar[bool] = False
    enabled: bool = False
    gain_per_s: float = setting(3.0, "float", "the integral's gain while enabled", unit="1/s",
                                check=finite_in(0.0, 1e3), allowed="a finite number in (0, 1000]")

    def overrides(self) -> dict[str, Any]:
        return {"integral_gain": self.gain_per_s if self.enabled else 0.0}
