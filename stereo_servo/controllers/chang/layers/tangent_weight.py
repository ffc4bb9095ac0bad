"""Layer ``tangent_weight``: the along-contour error components weighted by γ < 1.

Answers: while following, the error's components along each contour image only carry the lead
that drives the tip forwards, and they are the ones a non-corresponding pair of set-points puts
into J_q's depth direction. Weighting them by γ (u = −η̂ Q J_q' W e, Q = (J_q' W J_q)⁻¹, W = nnᵀ
+ γ ttᵀ) keeps the cross-contour error at full weight and the lead's depth error small
(:func:`~stereo_servo.controllers.chang.law.along_contour_weight`). Ablation row:
``chang − tangent_weight``.

Disabled: γ = 1, the paper's law.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from . import Layer, finite_in, setting

__all__ = ["TangentWeight"]


@dataclass(frozen=True)
class TangentWeight(Layer):
    """γ, the along-contour weight."""

    name: ClassVar[str] = "tangent_weight"
    weight: float = setting(0.1, "float", "γ: the weight of the along-contour error components while following "
                            "(1: the paper's law)", check=finite_in(0.0, 1.0), allowed="in (0, 1]")

    def overrides(self) -> dict[str, Any]:
        return {"tangent_weight": self.weight if self.enabled else 1.0}
