"""What the tip segmentation and the contour centreline share: the settings, input checks and
soft colour masks.

:mod:`stereo_servo.tip` and :mod:`stereo_servo.centreline` both import this module (and not
each other); :mod:`stereo_servo.vision` re-exports the public names of all three.

Conventions: images are ``uint8`` RGB, shape (H, W, 3), row 0 at the top. Pixel coordinates
are (u, v) = (column, row) and the centre of pixel (0, 0) is (0, 0), as in
:mod:`stereo_servo.camera`. Colour ranges are OpenCV HSV (hue in [0, 180), S and V in
[0, 255]).

Soft mask: a pixel's weight is its chroma (max − min of R, G, B) mapped linearly from
``chroma_weight[0]`` → 0 to ``chroma_weight[1]`` → 1, kept only where the hue is in range. On a
grey background chroma is linear in the fraction of the pixel the object covers, so the weights
are exact coverage for anti-aliased images and 0/1 for crisp ones.

This module imports numpy and OpenCV; never MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import VisionError

__all__ = [
    "HSVRange",
    "VisionConfig",
    "DEFAULT_VISION_CONFIG",
    "STATED_NOISE_PX",
    "STATED_NOISE_ALIASED_PX",
    "stated_noise_px",
    "check_image",
    "check_frame",
    "colour_mask",
    "colour_weights",
]


# ----------------------------------------------------------------------------------------
# Configuration
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HSVRange:
    """An OpenCV HSV colour range (inclusive).

    Attributes:
        hue: (lo, hi) in [0, 180); ``lo > hi`` wraps through 0 (red: ``(170, 10)``).
        saturation: (lo, hi) in [0, 255].
        value: (lo, hi) in [0, 255].
    """

    hue: tuple[int, int]
    saturation: tuple[int, int] = (110, 255)
    value: tuple[int, int] = (90, 255)

    def __post_init__(self) -> None:
        for name, (lo, hi), top in (
            ("hue", self.hue, 179),
            ("saturation", self.saturation, 255),
            ("value", self.value, 255),
        ):
            if not (0 <= lo <= top and 0 <= hi <= top):
                raise VisionError(f"HSVRange.{name} = {(lo, hi)} must lie in [0, {top}]")
            if name != "hue" and lo > hi:
                raise VisionError(f"HSVRange.{name} = {(lo, hi)}: lo must be <= hi")

    def mask(self, hsv: np.ndarray) -> np.ndarray:
        """uint8 mask (0/255) of the pixels of an HSV image inside this range."""
        h0, h1 = self.hue
        s0, s1 = self.saturation
        v0, v1 = self.value
        if h0 <= h1:
            return cv2.inRange(hsv, (h0, s0, v0), (h1, s1, v1))
        a = cv2.inRange(hsv, (h0, s0, v0), (179, s1, v1))
        b = cv2.inRange(hsv, (0, s0, v0), (h1, s1, v1))
        return cv2.bitwise_or(a, b)

    def hue_gate(self, hue: np.ndarray) -> np.ndarray:
        """Boolean array: hue (OpenCV units) inside the hue range."""
        h0, h1 = self.hue
        if h0 <= h1:
            return (hue >= h0) & (hue <= h1)
        return (hue >= h0) | (hue <= h1)


@dataclass(frozen=True)
class VisionConfig:
    """Segmentation settings (immutable; change with ``dataclasses.replace``).

    "Mass" below is the integral of the soft weight across the tube along its normal [px]
    (≈ the tube's apparent width); "ref" is the mass measured at the seed of a trace.

    Attributes:
        tip: colour range of the tip sphere (rendered RGB ≈ (1.0, 0.1, 0.1)).
        contour: colour range of the contour tube (rendered RGB ≈ (0.1, 0.9, 0.1)).
        chroma_weight: chroma (max − min of RGB, grey levels) mapped to soft weight 0 and 1.
        edge_level: soft weight at which an object's outline is placed [0–1].

        tip_min_area_px: smallest tip blob kept [px].
        tip_roi_half_px: half-size of the search window around the last tip centre [px].
        tip_roi_margin_px: margin added around a found blob when the window is placed on it
            or grown to hold it [px].
        tip_roi_max_tries: windows tried (each grown to hold the blob) before giving up [count].
        coarse_stride: pixel stride of the whole-frame search when the tip is not tracked.
        tip_window_margin_px: a tip measured in a window (a camera's region of interest) stands in
            for the full frame's only when its disk lies this far inside every window side that
            is not the image's border [px].
        tip_group_radius_factor: blobs within this many blob radii (plus the margin below) of
            the biggest one are parts of the same, partly hidden, tip [radii].
        tip_group_margin_px: … plus this distance [px].
        tip_hull_tol_px: outline points within this distance of their convex hull start the
            circle fit [px].
        tip_fit_min_points: fewest outline points a circle is fitted to [count].
        tip_fit_min_points_fixed_radius: fewest inliers of a fit with a known radius [count].
        tip_fit_max_rounds: rounds of inlier re-selection of the circle fit [count].
        tip_fit_fixed_radius_rounds: rounds of the same with a known radius [count].
        tip_fit_tol_px: outline points farther than this inside the fitted circle are
            treated as occluded [px].
        tip_fit_outer_factor: outline points farther than this many ``tip_fit_tol_px`` outside
            the fitted circle are outliers [×tol].
        tip_whole_max_inside_frac: a whole disk has at most this fraction of its outline
            points off the fitted circle [0–1].
        tip_whole_min_area_frac: … a soft area of at least this fraction of the fitted
            circle's [0–1].
        tip_whole_max_centre_diff_px: … and moments within this distance of the fit [px].
        tip_min_arc_deg: a partly hidden tip is measured only if the visible outline spans at
            least this angle [deg].
        tip_free_radius_arc_deg: a partly hidden tip whose outline, fitted with a free radius,
            spans at least this angle is measured with that radius, not the tracker's radius
            hint (the radius of its last whole view, stale once the tip's depth has changed
            while it stayed partly hidden), and that radius becomes the hint [deg].
        tip_min_outline_points: … and has at least this many outline points.
        tip_min_radius_px: … and its fitted radius is at least this [px].

        contour_min_area_px: smaller contour-coloured blobs are ignored as noise [px].
        contour_min_piece_length_px: shorter centreline pieces are dropped [px].
        contour_max_seeds: most traces started from seeds in one image [count].
        contour_min_half_width_px: floor of the tube half-width estimate (the median of the
            distance transform on the mask's ridge) [px].
        contour_half_width_pad_px: the tracker takes the tube's half-width as that estimate
            plus this [px].
        contour_seed_tol_px: seeds lie where the distance transform is within this of the
            typical half-width (not at crossings, where it is wider) [px].
        contour_min_seed_mass_px: a seed whose profile mass is not above this is skipped [px].
        contour_stamp_margin_px: a traced stretch marks pixels within the half-width plus
            this as consumed [px].
        contour_max_trace_steps_factor: a trace takes at most this × (H + W) steps [steps/px].
        contour_min_trace_vertices: shorter traces are dropped [count].
        contour_track_spacing_px: vertex spacing of the traces before refinement [px].
        contour_seed_window_half_px: half-size of the window whose weighted second moments
            give a seed's direction [px].
        contour_profile_step_px: sample spacing of the profile across the tube [px].
        contour_profile_along_px: profile samples at these offsets along the tube are
            averaged [px].
        contour_profile_span_widths: the profile reaches this many half-widths (plus the
            margin below) to each side, enough to see a neighbouring branch [×half-width].
        contour_profile_span_margin_px: … plus this [px].
        contour_profile_on_level: profile samples above this weight belong to a bump [0–1].
        contour_profile_pad: samples kept beyond each end of the bump (before, after) [count].
        contour_profile_max_offset_px: a bump centred farther than the half-width plus this
            from the track is not the tube [px].
        contour_crossing_mass_ratio: a profile mass of at least this × ref means two tubes
            (a crossing, or a bend seen obliquely) [×ref].
        contour_bend_angles_rad: turns tried, in order, to find the direction of a sharp
            bend [rad].
        contour_bend_mass_range: a turn is taken if its mass is in [lo, hi) × ref [×ref].
        contour_lost_mass_ratio: a mass below this × ref means the tube ended [×ref].
        contour_max_weak_coast_steps: steps coasted on inside a crossing while the bump looks
            too weak [steps].
        contour_max_coast_steps: longest coast through a crossing [steps].
        contour_resume_offset_widths: where the tube widens, coasting on along the predicted
            arc finds it one tube wide again within this many half-widths of the arc (and
            before it ends) if the widening is a crossing; only otherwise is it a bend [×half-width].
        contour_resume_steps: … for this many steps in a row [steps].
        contour_turn_gain: weight of the newest turn in the running turning rate that a
            coast through a crossing follows [0–1].
        contour_closure_min_steps: a trace may close on its start only after this many
            steps [steps].
        contour_closure_dist_px: … when it comes this close to its start [px].
        contour_closure_min_cos: … heading within this cosine of the start direction.
        contour_consumed_cos: a step on consumed pixels counts as retracing if its direction
            is within this |cosine| of theirs.
        contour_consumed_steps: this many retracing steps in a row end a trace [steps].
        contour_refine_neighbours: nearest trace vertices looked up per pixel in the
            refinement [count].
        contour_band_margin_px: pixels within the half-width plus this of the trace support
            the refinement [px].
        contour_shared_margin_px: pixels within the half-width plus this of another stretch
            of the curve are shared and left out [px].
        contour_shared_gap_margin: vertices more than the tube width plus this apart along a
            piece are different stretches [vertices].
        contour_beyond_end_px: pixels farther than this along the tangent past their nearest
            vertex lie beyond an open end [px].
        contour_fit_half_window_px: half-length along the tube of the refinement fit [px].
        contour_fit_window_pad_px: pixels up to this beyond the half-window still enter the
            fit [px].
        contour_fit_kernel_pad_px: the fit's tricube weight falls to 0 this far beyond the
            half-window [px].
        contour_fit_min_pixels: a refinement fit needs at least this many pixels [count].
        contour_fit_min_mass_frac: … and a soft mass of at least this × width × half-window [–].
        contour_fit_two_sided_frac: the fit is quadratic when its pixels reach this fraction
            of the half-window on both sides, linear otherwise [0–1].
        contour_gap_max_vertices: longer runs of unrefined vertices are not bridged [count].
        contour_gap_context_vertices: vertices each side of a run used for the bridging
            cubic [count].
        contour_gap_min_support: fewest refined vertices a bridge is fitted to [count].
        contour_gap_cubic_support: a bridge is a cubic from this many refined vertices, a
            line below [count].
        contour_close_min_vertices: only a piece with more vertices is closed on the hint
            [count].
        contour_close_gap_widths: with ``closed_hint``, a piece whose ends are closer than
            this many widths (or the floor below) is closed [×width].
        contour_close_gap_min_px: … floor of that gap [px].
        contour_end_level: an open end is found where the tube's mass across, sampled out
            along its last tangent, falls below this share of the tube's own [0–1] ...
        contour_end_cap_widths: ... less this many widths. A flat cap seen at an angle
            extends the mask past the curve's end by a half-ellipse of 0 to a half-width
            along the tube; its mass falls to half at 0.87 of that, 0 to 0.43 widths. The
            midpoint leaves at most ±0.22 widths (±1 px at 4.7 px) [×width].
        contour_end_search_widths: the end is looked for this many widths either side of
            the tracked end; where the mass does not fall there the tracked end stays [×width].
        contour_tip_clearance_widths: the centreline is dropped within this many widths of
            the tip sphere's pixels (there the tube mixes with the sphere) [×width].
        vertex_spacing_px: spacing of the output polyline vertices [px].
    """

    tip: HSVRange = HSVRange(hue=(170, 10))
    contour: HSVRange = HSVRange(hue=(45, 75))
    chroma_weight: tuple[float, float] = (30.0, 150.0)
    edge_level: float = 0.5
    # tip: search
    tip_min_area_px: int = 4
    tip_roi_half_px: int = 16
    tip_roi_margin_px: int = 8
    tip_roi_max_tries: int = 4
    coarse_stride: int = 4
    tip_window_margin_px: float = 3.0
    tip_group_radius_factor: float = 2.5
    tip_group_margin_px: float = 3.0
    # tip: circle fit
    tip_hull_tol_px: float = 0.6
    tip_fit_min_points: int = 5
    tip_fit_min_points_fixed_radius: int = 3
    tip_fit_max_rounds: int = 10
    tip_fit_fixed_radius_rounds: int = 3
    tip_fit_tol_px: float = 0.7
    tip_fit_outer_factor: float = 2.0
    # tip: whole disk or partly hidden
    tip_whole_max_inside_frac: float = 0.04
    tip_whole_min_area_frac: float = 0.9
    tip_whole_max_centre_diff_px: float = 0.3
    tip_min_arc_deg: float = 150.0
    tip_free_radius_arc_deg: float = 270.0
    tip_min_outline_points: int = 10
    tip_min_radius_px: float = 1.0
    # contour: blobs and seeds
    contour_min_area_px: int = 20
    contour_min_piece_length_px: float = 6.0
    contour_max_seeds: int = 200
    contour_min_half_width_px: float = 1.0
    contour_half_width_pad_px: float = 0.5
    contour_seed_tol_px: float = 0.5
    contour_min_seed_mass_px: float = 0.5
    contour_stamp_margin_px: float = 1.5
    contour_max_trace_steps_factor: int = 16
    contour_min_trace_vertices: int = 3
    contour_track_spacing_px: float = 1.0
    contour_seed_window_half_px: int = 4
    # contour: profile across the tube
    contour_profile_step_px: float = 0.25
    contour_profile_along_px: tuple[float, ...] = (-0.5, 0.0, 0.5)
    contour_profile_span_widths: float = 2.0
    contour_profile_span_margin_px: float = 3.0
    contour_profile_on_level: float = 0.25
    contour_profile_pad: tuple[int, int] = (2, 3)
    contour_profile_max_offset_px: float = 1.5
    # contour: tracking
    contour_crossing_mass_ratio: float = 1.45
    contour_bend_angles_rad: tuple[float, ...] = tuple(
        a * sgn for a in (0.15, 0.3, 0.45, 0.6, 0.8) for sgn in (1.0, -1.0)
    )
    contour_bend_mass_range: tuple[float, float] = (0.6, 1.3)
    contour_lost_mass_ratio: float = 0.5
    contour_max_weak_coast_steps: int = 40
    contour_max_coast_steps: int = 60
    contour_resume_offset_widths: float = 0.5
    contour_resume_steps: int = 2
    contour_turn_gain: float = 0.2
    contour_closure_min_steps: int = 10
    contour_closure_dist_px: float = 1.0
    contour_closure_min_cos: float = 0.5
    contour_consumed_cos: float = 0.95
    contour_consumed_steps: int = 6
    # contour: refinement
    contour_refine_neighbours: int = 16
    contour_band_margin_px: float = 1.5
    contour_shared_margin_px: float = 0.5
    contour_shared_gap_margin: float = 4.0
    contour_beyond_end_px: float = 0.75
    contour_fit_half_window_px: float = 12.0  # [px] long fits average out the crisp tube's pixel steps
    contour_fit_window_pad_px: float = 0.5
    contour_fit_kernel_pad_px: float = 1.0
    contour_fit_min_pixels: int = 4
    contour_fit_min_mass_frac: float = 0.5
    contour_fit_two_sided_frac: float = 0.4
    contour_gap_max_vertices: int = 24
    contour_gap_context_vertices: int = 10
    contour_gap_min_support: int = 4
    contour_gap_cubic_support: int = 6
    # contour: pieces
    contour_close_min_vertices: int = 10
    contour_close_gap_widths: float = 2.0
    contour_close_gap_min_px: float = 4.0
    contour_end_level: float = 0.5
    contour_end_cap_widths: float = 0.2165  # √3/8: half of the cap's 0–0.43 widths
    contour_end_search_widths: float = 2.0
    contour_tip_clearance_widths: float = 3.0
    vertex_spacing_px: float = 1.0

    def __post_init__(self) -> None:
        c0, c1 = self.chroma_weight
        if not 0 <= c0 < c1 <= 255:
            raise VisionError(f"VisionConfig.chroma_weight = {self.chroma_weight}: need 0 <= lo < hi <= 255")
        if self.coarse_stride < 1 or self.tip_roi_half_px < 4:
            raise VisionError("VisionConfig: coarse_stride must be >= 1 and tip_roi_half_px >= 4")
        if self.vertex_spacing_px <= 0 or self.contour_fit_half_window_px < 1:
            raise VisionError("VisionConfig: vertex_spacing_px must be > 0, contour_fit_half_window_px >= 1")


DEFAULT_VISION_CONFIG = VisionConfig()

#: The pipeline's 1σ error [px], with 4× anti-aliased renders (``render.samples`` and
#: ``render.capture_samples`` ≥ 4, the default): of the t = 0 contour images across the curve,
#: and of the tip centre. Measured against the true projections by ``scripts/bench_vision.py``
#: (docs/results/vision.json's ``contour_rms_px`` and ``tip_rms_px``) on every shipped scene: the
#: contours' rms is 0.015–0.044 px (0.035 pooled; the lines lowest, the knot and the lens
#: highest; about the same at 640×480), the tip's 0.035–0.045 px (0.040 pooled). One image
#: cannot measure it (that needs the truth), so the vision states the benchmark's figure: what
#: the controller's matching threshold and target band follow
#: (:func:`stereo_servo.pairing.matching_conditioning`).
STATED_NOISE_PX = 0.04
#: ... and without anti-aliasing (``samples`` < 4): the crisp edges' error is about 1.7× larger
#: (the circle's contour rms 0.064 against 0.037 px).
STATED_NOISE_ALIASED_PX = 0.07


def stated_noise_px(samples: int, capture_samples: int) -> float:
    """The 1σ error [px] the rendered vision states for its tip pixels and contour images, at
    the renders' anti-aliasing (``render.samples``, ``render.capture_samples``):
    :data:`STATED_NOISE_PX`, or :data:`STATED_NOISE_ALIASED_PX` where either renders with fewer
    than 4 samples."""
    return STATED_NOISE_PX if min(int(samples), int(capture_samples)) >= 4 else STATED_NOISE_ALIASED_PX


# ----------------------------------------------------------------------------------------
# Input validation and soft masks
# ----------------------------------------------------------------------------------------
def _where(camera: str | None) -> str:
    return f"camera '{camera}': " if camera else ""


def check_image(image: object, camera: str | None = None) -> np.ndarray:
    """Validate an RGB frame: ``uint8`` array of shape (H, W, 3), H, W ≥ 8.

    Returns it as a C-contiguous array; raises :class:`VisionError` otherwise.
    """
    if not isinstance(image, np.ndarray):
        raise VisionError(f"{_where(camera)}image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise VisionError(
            f"{_where(camera)}image dtype must be uint8 (RGB 0–255), got {image.dtype}"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        raise VisionError(
            f"{_where(camera)}image must have shape (H, W, 3) (RGB), got {tuple(image.shape)}"
        )
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise VisionError(f"{_where(camera)}image is too small: {tuple(image.shape)} (need H, W >= 8)")
    return np.ascontiguousarray(image)


def check_frame(image: object, camera: str | None = None) -> np.ndarray:
    """:func:`check_image` for a camera's whole frame, which also must not be uniform: an
    all-black or all-white frame is a camera fault (dead, covered, saturated), not a view of
    the scene. (A window of a frame may well be uniform; use :func:`check_image` for those.)"""
    img = check_image(image, camera)
    first = img[0, 0]
    if (img[::16, ::16] == first).all() and (img == first).all():  # the sparse look passes real frames at once
        raise VisionError(
            f"{_where(camera)}image is uniform (every pixel RGB {tuple(int(c) for c in first)}): no picture from "
            "this camera (dead, covered or saturated)"
        )
    return img


def colour_mask(image: np.ndarray, colour: HSVRange) -> np.ndarray:
    """Boolean mask of the pixels of an RGB image inside an HSV range."""
    img = check_image(image)
    return colour.mask(cv2.cvtColor(img, cv2.COLOR_RGB2HSV)) > 0


def _weights_from_hsv(hsv: np.ndarray, colour: HSVRange, chroma_weight: tuple[float, float]) -> np.ndarray:
    s = hsv[..., 1].astype(np.float32)
    v = hsv[..., 2].astype(np.float32)
    c0, c1 = chroma_weight
    w = (s * v * (1.0 / 255.0) - c0) * (1.0 / (c1 - c0))
    np.clip(w, 0.0, 1.0, out=w)
    w[~colour.hue_gate(hsv[..., 0])] = 0.0
    return w


def colour_weights(image: np.ndarray, colour: HSVRange, config: VisionConfig = DEFAULT_VISION_CONFIG) -> np.ndarray:
    """Soft mask in [0, 1] (float32, shape (H, W)): chroma-based coverage of ``colour``."""
    img = check_image(image)
    return _weights_from_hsv(cv2.cvtColor(img, cv2.COLOR_RGB2HSV), colour, config.chroma_weight)
