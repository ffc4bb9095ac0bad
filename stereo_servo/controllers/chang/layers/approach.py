"""Layer ``approach``: a ghost-free approach pair and an open contour's end pair.

Answers: eq. (4)'s two independent nearest points can be a *ghost* pair (non-corresponding
points on one epipolar plane): both images show the tip on the contour while it is centimetres
off C. The layer keeps the better-conditioned image's nearest point and pairs it with its
epipolar partner (G_q's epipolar coordinate corrected by the tip's own epipolar error), on the
strand the whole-curve correspondence names; an open contour is approached at its nearer end
pair (the ends correspond as a whole), so it is followed in one pass. Implemented in
:mod:`stereo_servo.controllers.chang.approach`. Ablation row: ``chang − approach``.

Disabled: the paper's eq. (4), each image's nearest point, and an open contour approached at
that point and followed to its nearer end, then back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from . import Layer

__all__ = ["Approach"]


@dataclass(frozen=True)
class Approach(Layer):
    """Ghost avoidance and the end pair (no settings beyond ``enabled``)."""

    name: ClassVar[str] = "approach"

    def overrides(self) -> dict[str, Any]:
        return {"avoid_ghosts": self.enabled, "open_approach": "end" if self.enabled else "nearest"}
