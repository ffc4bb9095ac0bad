"""Layer ``gain_guard``: k halved while the error along the depth alternates.

Answers: where G_q puts the contour near its rays' crossing at infinity (true cameras verged
7–17° while G_q assumes parallel axes) its depth gain is tens of times too high, the sampled
loop overshoots every step and the tip oscillates about C at v_max. The guard multiplies k by
:data:`BACKOFF` each time the error along J_q's weakest direction swings sign by more than
0.3 px on two consecutive steps, and lets it grow back by e per 0.7 s
(:class:`~stereo_servo.controllers.chang.law.DepthGainGuard`). Ablation row:
``chang − gain_guard``.

Disabled: the paper's fixed k.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from . import Layer

__all__ = ["GainGuard", "BACKOFF"]

#: k's factor at each detected overshoot: halving settles a loop whose gain is up to ~40× too
#: high in a handful of steps, where a gentler factor lets it chatter for a second.
BACKOFF = 0.5


@dataclass(frozen=True)
class GainGuard(Layer):
    """The depth-gain guard (no settings beyond ``enabled``)."""

    name: ClassVar[str] = "gain_guard"

    def overrides(self) -> dict[str, Any]:
        return {"gain_backoff": BACKOFF if self.enabled else 1.0}
