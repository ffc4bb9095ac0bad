"""Joining a contour image split by an occluder (stereo_servo.bridging): the gap bridged along
the pieces' tangents, the bridge marked unobserved, refusals that say why, and a later look
that confirms a bridge only where it runs along what is seen."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.bridging import check_bridge, join_pieces


def circle(n=400, r=80.0, c=(300.0, 240.0)):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return th, np.c_[c[0] + r * np.cos(th), c[1] + r * np.sin(th)]


@pytest.mark.parametrize("gap_rad", [0.1, 0.375, 0.6])
def test_a_circle_with_a_hidden_arc_is_closed_again(gap_rad):
    th, pts = circle()
    hidden = (th > 1.0) & (th < 1.0 + gap_rad)
    i0, i1 = np.flatnonzero(hidden)[[0, -1]]
    open_piece = np.vstack([pts[i1 + 1:], pts[:i0]])  # one open curve around the gap
    r = join_pieces([open_piece], closed=True)
    assert r.polyline is not None, r.why
    P = r.polyline
    assert P.closed and abs(P.length - 2 * np.pi * 80) < 0.5
    radial = np.abs(np.linalg.norm(P.vertices - [300, 240], axis=1) - 80)
    assert radial.max() < 0.02 * 80 * gap_rad ** 2 * 10 + 0.05  # a cubic bridge hugs the arc
    gap_len = 80 * (th[i1 + 1] - th[i0 - 1])
    assert P.unobserved_px == pytest.approx(gap_len, rel=0.05)
    (a, b), = P.unobserved
    s_mid = 0.5 * (a + b)  # the bridge's middle is where the hidden arc was
    mid = P.point_at(s_mid)
    assert np.degrees(abs(np.arctan2(mid[1] - 240, mid[0] - 300) - (1.0 + gap_rad / 2))) < 3


def test_pieces_in_any_order_and_direction_are_chained():
    th, pts = circle()
    a, b, c = pts[5:120], pts[130:260], pts[270:395]
    r = join_pieces([c[::-1], a, b[::-1]], closed=True)
    assert r.polyline is not None, r.why
    assert len(r.gaps_px) == 3 and max(r.gaps_px) == pytest.approx(11 * 2 * np.pi * 80 / 400, rel=0.01)  # 10 hidden vertices
    assert r.polyline.length == pytest.approx(2 * np.pi * 80, abs=0.5)


def test_an_open_line_split_in_two_is_one_open_curve():
    x = np.linspace(0, 200, 201)
    line = np.c_[x, 0.5 * x]
    r = join_pieces([line[120:], line[:100]], closed=False)
    assert r.polyline is not None and not r.polyline.closed
    assert r.polyline.unobserved_px == pytest.approx(np.hypot(20, 10), rel=0.05)


def test_too_long_a_gap_or_ends_that_do_not_face_are_refused():
    th, pts = circle()
    r = join_pieces([pts[:200]], closed=True, max_gap_px=60)  # half the circle hidden: 160 px apart
    assert r.polyline is None and "cannot be closed" in r.why
    x = np.linspace(0, 100, 101)
    side_by_side = [np.c_[x, np.zeros_like(x)], np.c_[x, np.full_like(x, 20.0)]]  # parallel, not end to end
    r = join_pieces(side_by_side, closed=False)
    assert r.polyline is None and "no end facing" in r.why


def _bridged_circle(gap_rad=0.5):
    th, pts = circle()
    hidden = (th > 1.0) & (th < 1.0 + gap_rad)
    i0, i1 = np.flatnonzero(hidden)[[0, -1]]
    P = join_pieces([np.vstack([pts[i1 + 1:], pts[:i0]])], closed=True).polyline
    (iv,) = P.unobserved
    return th, pts, P, iv


def test_a_bridge_is_confirmed_by_the_curve_seen_later_and_leaves_the_unobserved_list():
    th, pts, P, iv = _bridged_circle()
    arc = (th > 0.8) & (th < 1.7)  # the stretch as a later image shows it, a little beyond the gap
    chk = check_bridge(P, iv, [pts[arc]], tol_px=0.5)
    assert chk.status == "confirmed" and chk.seen_fraction == 1.0
    assert 0.0 <= chk.max_offset_px < 0.5
    P.confirm(iv)
    assert P.unobserved == () and P.unobserved_px == 0.0 and P.bridged == (iv,)
    with pytest.raises(ValueError, match="not one of the bridged"):
        P.confirm((iv[0], iv[1] + 1.0))


def test_a_bridge_off_the_seen_curve_or_partly_hidden_is_not_confirmed():
    th, pts, P, iv = _bridged_circle()
    arc = (th > 0.8) & (th < 1.7)
    c = np.array([300.0, 240.0])
    wider = c + (pts[arc] - c) * (81.5 / 80.0)  # the seen curve 1.5 px outside the bridge
    chk = check_bridge(P, iv, [wider], tol_px=0.5)
    assert chk.status == "deviates" and chk.max_offset_px == pytest.approx(1.5, abs=0.2)
    half = (th > 0.8) & (th < 1.25)  # the far half of the stretch still hidden (the arm)
    chk = check_bridge(P, iv, [pts[half]], tol_px=0.5)
    assert chk.status == "hidden" and 0.3 < chk.seen_fraction < 0.7
    assert check_bridge(P, iv, [], tol_px=0.5).status == "hidden"
    assert P.unobserved == (iv,)  # a check alone changes nothing
    with pytest.raises(ValueError):
        check_bridge(P, iv, [pts[arc]], tol_px=0.0)
