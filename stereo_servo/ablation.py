"""The ablation: the paper's law, ``chang``, and ``chang`` with each layer switched off in turn.

A variant is a ``controller.kind`` and its layer sub-tables (:data:`VARIANTS`): ``chang_paper``
(eq. 3–10 alone), ``chang`` (every default layer), ``chang − <layer>`` for each layer ``chang``
runs, and ``chang + integral`` for the one it does not. Each runs the same cases:

- the plant family (:mod:`stereo_servo.family`: closed curves, knots, lines half of them
  5–15° from an epipolar plane, splines), exact and 20° rotated, ideal measurements;
- a held-out draw of the same family (another seed: contours no layer was tuned on);
- a rendered subset (OpenCV segmentation, the dynamic UR5): the first reachable closed curves,
  lines and splines of the family on the shipped rigs.

Per variant and group (:func:`summarize`): completed, false completions (``completed`` with
p95 > 1 mm or coverage < 95%), **false alarms** (``ambiguous``, ``stuck`` or ``timeout`` although
the tip was on C: p95 ≤ 0.5 mm and coverage ≥ 99%), the share with p95 ≤ 0.5 mm, the median p95
and the median speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .controllers.chang.layers import LAYERS
from .metrics import false_completion

__all__ = ["Variant", "VARIANTS", "variant_row", "summarize", "FALSE_ALARM_P95_MM", "FALSE_ALARM_COVERAGE",
           "SCENES", "is_false_alarm"]

#: A verdict other than ``completed`` is a false alarm when the tip was on C all the same: its
#: following p95 at most this [mm] ...
FALSE_ALARM_P95_MM = 0.5
#: ... and its coverage at least this.
FALSE_ALARM_COVERAGE = 0.99
#: The rigs: the shipped scenes whose true and model cameras the family uses.
SCENES = {"exact": "circle", "rotated": "circle_rotated"}


@dataclass(frozen=True)
class Variant:
    """One row of the ablation: a name, a ``controller.kind`` and its layer sub-tables."""

    name: str
    kind: str
    layers: dict[str, dict[str, Any]] = field(default_factory=dict)

    def controller_table(self) -> dict[str, Any]:
        """The scene's ``[controller]`` keys this variant sets."""
        return {"kind": self.kind, **{k: dict(v) for k, v in self.layers.items()}}


def _variants() -> list[Variant]:
    out = [Variant("chang_paper", "chang_paper"), Variant("chang", "chang")]
    for name, cls in LAYERS.items():
        if cls.default_enabled:
            out.append(Variant(f"chang − {name}", "chang", {name: {"enabled": False}}))
        else:
            out.append(Variant(f"chang + {name}", "chang", {name: {"enabled": True}}))
    return out


#: The variants, in the table's order.
VARIANTS: list[Variant] = _variants()


def is_false_alarm(status: str, p95_mm: float | None, coverage: float | None) -> bool:
    """A refusal (``ambiguous``, ``stuck``, ``timeout``) of an episode whose tip was on C."""
    return (status in ("ambiguous", "stuck", "timeout") and p95_mm is not None and coverage is not None
            and p95_mm <= FALSE_ALARM_P95_MM and coverage >= FALSE_ALARM_COVERAGE)


def variant_row(case, status: str, stats: dict[str, Any], **extra: Any) -> dict[str, Any]:
    """One episode's row: the case, the status (``timeout`` for one that did not end) and its
    ground-truth figures."""
    if status in ("approaching", "following"):
        status = "timeout"
    row = {"family": case.family, "index": case.index, "model": case.model, "status": status,
           "p95_mm": stats.get("p95_mm"), "max_mm": stats.get("max_mm"), "speed_mm_s": stats.get("speed_mm_s"),
           "coverage": stats.get("coverage"),
           "false_completion": false_completion(status, stats.get("p95_mm"), stats.get("coverage")),
           "false_alarm": is_false_alarm(status, stats.get("p95_mm"), stats.get("coverage")), **extra}
    return row


def plant_row(variant: Variant, case, rigs, config, duration_s: float = 60.0) -> dict[str, Any]:
    """Run one family case on the plant with ``variant``."""
    from .family import run_case

    settings = {k: dict(v) for k, v in variant.layers.items()}
    r = run_case(case, rigs, config, duration_s=duration_s, controller=variant.kind, settings=settings)
    return variant_row(case, r["status"], r, unverified=r.get("unverified"), ambiguous_reason=r.get("ambiguous_reason"))


def rendered_row(variant: Variant, case) -> dict[str, Any]:
    """Run one family case rendered (its scene from :func:`stereo_servo.family.case_scene`)."""
    from .episode import run_episode
    from .family import case_scene

    scene = case_scene(case, SCENES[case.model], controller=variant.controller_table())
    r = run_episode(scene, video=False, figure=False)
    m = r.metrics
    fe = m.get("following_error_mm") or {}
    stats = {"p95_mm": fe.get("p95"), "max_mm": fe.get("max"), "speed_mm_s": m.get("mean_speed_mm_s"),
             "coverage": m.get("coverage")}
    return variant_row(case, r.status, stats, wall_s=m.get("wall_s"),
                       unverified={k: v for k, v in (m.get("unverified") or {}).items() if v},
                       ambiguous_reason=m.get("ambiguous_reason"))


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The table's columns for one variant and group of rows."""
    def med(v):
        v = [x for x in v if x is not None and math.isfinite(x)]
        return float(np.median(v)) if v else None

    n = len(rows)
    p95 = [r["p95_mm"] for r in rows]
    return {
        "n": n,
        "completed": sum(r["status"] == "completed" for r in rows),
        "false_completions": sum(bool(r["false_completion"]) for r in rows),
        "false_alarms": sum(bool(r["false_alarm"]) for r in rows),
        "share_p95_le_0.5": float(np.mean([x is not None and x <= 0.5 for x in p95])) if n else None,
        "p95_mm_median": med(p95),
        "speed_mm_s_median": med([r["speed_mm_s"] for r in rows]),
        "statuses": {s: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})},
    }
