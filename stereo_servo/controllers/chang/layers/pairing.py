"""Layer ``pairing``: image 2's set-point paired with image 1's through epipolar tangencies.

Answers: eq. (7)'s two nearest admissible points correspond in 3-D only for contours
symmetric about the plane bisecting the baseline. Where the contour crosses the epipolar
planes steeply that does not matter; near an epipolar tangency a depth offset moves both tip
images along their contours and non-corresponding leads put the tip millimetres off C while
both images show it on the curves (``chang_paper`` on ``ellipse_tilted``: 17.6 mm). The layer
takes image 2's set-point as the partner of image 1's under the correspondence map of
:mod:`stereo_servo.pairing` (G_q's epipolar coordinate corrected by the tip's own epipolar
error, matched where the contour crosses the epipolar lines at a sine of at least
``min_conditioning``, interpolated across tangency zones, whose evidence the verdict weighs).
Ablation row: ``chang − pairing``.

Disabled: the paper's pairing, each image's nearest point past its own frontier (equal pixel
leads).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from . import Layer, finite_in, setting

__all__ = ["Pairing", "MIN_CONDITIONING_FLOOR", "WINDOW_PX"]

#: Where the sensor states its noise σ, matches are trusted down to the sine σ / 0.25 px but
#: not below this: the true and the ghost root of θ_2 = θ_1 + δ merge at the tangency itself,
#: and the slope sign that tells them apart fails there (``pairing.matching_conditioning``).
MIN_CONDITIONING_FLOOR = 0.1
#: The set-point search window along each image contour beyond the falsified chain [px]: a
#: control period at v_max moves the tip's image ~2 px, and a window much longer than the
#: curve's features could reach another loop of a self-crossing image.
WINDOW_PX = 30.0


@dataclass(frozen=True)
class Pairing(Layer):
    """The epipolar pairing of the two set-points."""

    name: ClassVar[str] = "pairing"
    min_conditioning: float = setting(
        0.2, "float", "sine of the smallest contour-to-epipolar-line angle at which an epipolar match is trusted "
        "(where the sensor states its noise: down to σ / 0.25 px, not below 0.1); also the approach's threshold",
        check=finite_in(0.0, 1.0, hi_open=True), allowed="in (0, 1)")

    def overrides(self) -> dict[str, Any]:
        return {"pairing": "epipolar" if self.enabled else "frontier", "min_conditioning": self.min_conditioning,
                "min_conditioning_floor": min(MIN_CONDITIONING_FLOOR, 0.5 * self.min_conditioning)}
