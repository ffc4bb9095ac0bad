"""Fuzzed vision input (hypothesis): corrupt frames (wrong dtype or shape, NaN floats,
all-black, all-white) raise VisionError naming the camera; any valid frame, however odd (noise,
random blobs and strokes in the tip's and the contour's colours, occluders), gives a well-formed
observation or VisionError naming the camera, never another exception."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, strategies as st
from hypothesis.extra import numpy as hnp

from stereo_servo.errors import VisionError
from stereo_servo.vision import TipTracker, capture_contours, extract_contour, segment_tip

CAM = "cam-ß"
TIP, TUBE, BG, GREY = (255, 25, 25), (25, 230, 25), (51, 51, 51), (178, 178, 178)


def _all_entry_points(image, closed_hint=None):
    """Every public way an image enters the vision; returns what they returned."""
    tip = segment_tip(image, camera=CAM)
    tracked = TipTracker(camera=CAM).update(image)
    contour = extract_contour(image, closed_hint=closed_hint, camera=CAM)
    try:
        captured = capture_contours({CAM: image}, closed_hint=closed_hint)[CAM]
    except VisionError as exc:
        assert f"camera '{CAM}'" in str(exc)
        captured = None
    return tip, tracked, contour, captured


def _check_wellformed(image, tip, contour):
    H, W = image.shape[:2]
    for obs in tip:
        if obs.center_px is not None:
            c = np.asarray(obs.center_px, float)
            assert c.shape == (2,) and np.isfinite(c).all()
            assert -W <= c[0] <= 2 * W and -H <= c[1] <= 2 * H
            assert obs.visible
        assert np.isfinite(obs.area_px) and obs.area_px >= 0
    for obs in contour:
        if obs is None:
            continue
        assert obs.camera == CAM
        for piece in obs.pieces:
            v = piece.vertices
            assert v.ndim == 2 and v.shape[1] == 2 and len(v) >= 2 and np.isfinite(v).all()
            assert np.isfinite(piece.length) and piece.length > 0
            piece.polyline()  # the controller's view of it builds


# ---------------------------------------------------------------------------------------
# Corrupt input
# ---------------------------------------------------------------------------------------
bad_dtype = hnp.arrays(
    dtype=st.sampled_from([np.float32, np.float64, np.int16, np.int64, np.uint16, np.bool_, np.int8]),
    shape=st.tuples(st.integers(8, 24), st.integers(8, 24), st.just(3)),
)
floats_with_nan = hnp.arrays(np.float64, st.tuples(st.integers(8, 24), st.integers(8, 24), st.just(3)),
                             elements=st.floats(allow_nan=True, allow_infinity=True))
bad_shape = hnp.arrays(np.uint8, hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=12)).filter(
    lambda a: not (a.ndim == 3 and a.shape[2] == 3 and min(a.shape[:2]) >= 8)
)


@given(st.one_of(bad_dtype, floats_with_nan, bad_shape, st.sampled_from([None, [[1, 2, 3]], "image", 3.0])))
def test_corrupt_input_raises_vision_error_naming_the_camera(image):
    for call in (
        lambda: segment_tip(image, camera=CAM),
        lambda: TipTracker(camera=CAM).update(image),
        lambda: extract_contour(image, camera=CAM),
        lambda: capture_contours({CAM: image}),
    ):
        with pytest.raises(VisionError, match=f"camera '{CAM}'"):
            call()


@pytest.mark.parametrize("value", [0, 255, 51])
def test_uniform_frame_is_a_camera_fault(value):
    image = np.full((48, 64, 3), value, np.uint8)
    with pytest.raises(VisionError, match=f"camera '{CAM}'.*uniform"):
        TipTracker(camera=CAM).update(image)
    with pytest.raises(VisionError, match=f"camera '{CAM}'.*uniform"):
        capture_contours({CAM: image})
    # a window of a frame may be plain background: not an error there
    assert segment_tip(image, camera=CAM).center_px is None
    assert not extract_contour(image, camera=CAM).found


# ---------------------------------------------------------------------------------------
# Odd but valid frames
# ---------------------------------------------------------------------------------------
@st.composite
def odd_frames(draw):
    H, W = draw(st.integers(8, 96)), draw(st.integers(8, 128))
    base = draw(st.sampled_from(["bg", "noise", "black", "white"]))
    if base == "noise":
        seed = draw(st.integers(0, 2**32 - 1))
        img = np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)
    else:
        img = np.full((H, W, 3), {"bg": BG, "black": (0, 0, 0), "white": (255, 255, 255)}[base], np.uint8)
    coord = st.tuples(st.integers(-20, W + 20), st.integers(-20, H + 20))
    for _ in range(draw(st.integers(0, 6))):
        kind = draw(st.sampled_from(["disk", "stroke", "polyline", "rect"]))
        colour = draw(st.sampled_from([TIP, TUBE, GREY, (0, 0, 0), (255, 255, 255)]))
        if kind == "disk":
            cv2.circle(img, draw(coord), draw(st.integers(0, 30)), colour, -1, lineType=cv2.LINE_AA)
        elif kind == "stroke":
            cv2.line(img, draw(coord), draw(coord), colour, draw(st.integers(1, 6)), lineType=cv2.LINE_AA)
        elif kind == "polyline":
            pts = np.array(draw(st.lists(coord, min_size=2, max_size=12)), np.int32)
            cv2.polylines(img, [pts], draw(st.booleans()), colour, draw(st.integers(1, 5)), lineType=cv2.LINE_AA)
        else:
            cv2.rectangle(img, draw(coord), draw(coord), colour, -1)
    if draw(st.booleans()):
        img = np.clip(img + np.random.default_rng(draw(st.integers(0, 99))).normal(0, draw(st.sampled_from([2, 20])),
                                                                                 img.shape), 0, 255).astype(np.uint8)
    layout = draw(st.sampled_from(["c", "fortran", "flipped", "readonly"]))
    if layout == "fortran":
        img = np.asfortranarray(img)
    elif layout == "flipped":
        img = img[::-1, ::-1]
    elif layout == "readonly":
        img.setflags(write=False)
    return img


@pytest.mark.slow
@given(odd_frames(), st.sampled_from([None, True, False]))
def test_odd_valid_frames_give_wellformed_observations_or_vision_error(image, closed_hint):
    try:
        tip, tracked, contour, captured = _all_entry_points(image, closed_hint)
    except VisionError as exc:
        assert f"camera '{CAM}'" in str(exc)
        return
    _check_wellformed(image, (tip, tracked), (contour, captured))
