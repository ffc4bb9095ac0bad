"""Colour segmentation of the tool tip and the contour, to sub-pixel accuracy (OpenCV).

The controller sees nothing but what the vision extracts from the two rendered images. This
module is its public face; the work is done in three modules:

- :mod:`stereo_servo.vision_base`: the settings (:class:`VisionConfig`, :class:`HSVRange`),
  input checks (:func:`check_image`, :func:`check_frame`) and the soft colour masks both others use.
- :mod:`stereo_servo.tip`: :func:`segment_tip` (and the per-camera :class:`TipTracker`): the
  sub-pixel centre of the red tip sphere, from the moments of a soft colour mask when the whole
  disk is seen, or from a robust circle fit to the visible part of its outline when something
  hides part of it; :class:`TipObservation`.
- :mod:`stereo_servo.centreline`: :func:`extract_contour` (the contour's image, the paper's
  G_i(C), as ordered sub-pixel centreline polylines), :func:`capture_contours` (t = 0, M(0))
  and :func:`merge_contours`; :class:`ContourPiece`, :class:`ContourObservation`.

``from stereo_servo.vision import X`` works for every public name of the three.

Conventions: images are ``uint8`` RGB, shape (H, W, 3), row 0 at the top. Pixel coordinates
are (u, v) = (column, row) and the centre of pixel (0, 0) is (0, 0), as in
:mod:`stereo_servo.camera`. Colour ranges are OpenCV HSV (hue in [0, 180), S and V in
[0, 255]).

The vision imports numpy, scipy and OpenCV; never MuJoCo.
"""

from __future__ import annotations

from .centreline import ContourObservation, ContourPiece, capture_contours, extract_contour, merge_contours
from .tip import TipObservation, TipTracker, segment_tip
from .vision_base import (
    DEFAULT_VISION_CONFIG, STATED_NOISE_ALIASED_PX, STATED_NOISE_PX, HSVRange, VisionConfig, check_frame, check_image,
    colour_mask, colour_weights, stated_noise_px,
)

__all__ = [
    "HSVRange",
    "VisionConfig",
    "DEFAULT_VISION_CONFIG",
    "STATED_NOISE_PX",
    "STATED_NOISE_ALIASED_PX",
    "stated_noise_px",
    "TipObservation",
    "TipTracker",
    "ContourPiece",
    "ContourObservation",
    "check_image",
    "check_frame",
    "colour_mask",
    "colour_weights",
    "segment_tip",
    "extract_contour",
    "capture_contours",
    "merge_contours",
]
