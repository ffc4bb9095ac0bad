"""Polyline: continuous nearest point, arc-length windows, resampling (synthetic known answers
and brute-force property checks)."""

from __future__ import annotations

import numpy as np
import pytest

from stereo_servo.errors import ModelError
from stereo_servo.polyline import Polyline


def brute_nearest(V: np.ndarray, closed: bool, p: np.ndarray) -> float:
    A = V
    B = np.roll(V, -1, axis=0) if closed else V[1:]
    A = A if closed else V[:-1]
    d = B - A
    t = np.clip(np.einsum("ij,ij->i", p - A, d) / np.einsum("ij,ij->i", d, d), 0, 1)
    r = p - A - t[:, None] * d
    return float(np.sqrt(np.min(np.einsum("ij,ij->i", r, r))))


def wavy(n: int, closed: bool) -> Polyline:
    th = np.linspace(0, 2 * np.pi, n, endpoint=not closed)
    V = np.c_[300 + 100 * np.cos(th) + 5 * np.cos(7 * th), 240 + 80 * np.sin(th)]
    return Polyline(V, closed=closed)


def test_nearest_is_on_the_segment_not_the_vertex():
    P = Polyline(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]))
    n = P.nearest([4.0, 3.0])
    np.testing.assert_allclose(n.point, [4.0, 0.0])
    assert n.distance == pytest.approx(3.0)
    assert n.segment == 0 and n.s == pytest.approx(4.0)
    n = P.nearest([13.0, 6.0])
    np.testing.assert_allclose(n.point, [10.0, 6.0])
    assert n.s == pytest.approx(16.0) and n.segment == 1


def test_closed_square_arc_length_and_closing_segment():
    P = Polyline(np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]]), closed=True)
    assert P.length == pytest.approx(4.0)
    np.testing.assert_allclose(P.s, [0, 1, 2, 3])
    n = P.nearest([-0.5, 0.5])  # nearest on the closing segment
    assert n.segment == 3 and n.s == pytest.approx(3.5)
    np.testing.assert_allclose(P.point_at(4.25), [0.25, 0.0])  # wraps
    np.testing.assert_allclose(P.tangent_at(3.5), [0.0, -1.0])


@pytest.mark.parametrize("closed", [False, True])
def test_nearest_matches_brute_force(closed):
    P = wavy(3000, closed)
    rng = np.random.default_rng(1)
    pts = np.vstack([rng.uniform([0, 0], [640, 480], (300, 2)),
                     P.vertices[rng.integers(0, len(P), 300)] + rng.normal(0, 2, (300, 2))])
    for p in pts:
        n = P.nearest(p)
        assert n.distance == pytest.approx(brute_nearest(P.vertices, closed, p), abs=1e-9)
        assert np.linalg.norm(n.point - p) == pytest.approx(n.distance, abs=1e-9)
        np.testing.assert_allclose(P.point_at(n.s), n.point, atol=1e-9)


@pytest.mark.parametrize("closed", [False, True])
def test_nearest_in_range_matches_dense_sampling(closed):
    P = wavy(800, closed)
    rng = np.random.default_rng(2)
    for _ in range(100):
        p = rng.uniform([150, 100], [450, 380])
        lo = rng.uniform(-100, P.length)
        hi = lo + rng.uniform(0, 200)
        n = P.nearest_in_range(p, lo, hi)
        a, b = (lo, hi) if closed else (max(lo, 0), min(hi, P.length))
        if not closed and b < a:
            continue
        ss = np.linspace(a, b, 4001)
        ref = np.min(np.linalg.norm(P.point_at(ss) - p, axis=1))
        assert n.distance <= ref + 1e-9
        assert n.distance >= ref - 0.2  # dense-sampling resolution
        s = n.s if not closed else a + ((n.s - a) % P.length)
        assert a - 1e-9 <= s <= b + 1e-9


def test_interval_within_is_the_local_piece():
    P = Polyline(np.array([[0.0, 0.0], [10.0, 0.0]]))
    lo, hi = P.interval_within([5.0, 0.6], 1.0, 5.0)
    assert lo == pytest.approx(4.2) and hi == pytest.approx(5.8)
    assert P.interval_within([5.0, 2.0], 1.0, 5.0) is None
    assert P.interval_within([0.2, 0.0], 1.0, 0.2) == pytest.approx((0.0, 1.2))
    # A closed curve wraps: the interval is unwrapped around s0.
    C = Polyline(np.array([[0.0, 0], [4, 0], [4, 4], [0, 4]]), closed=True)
    lo, hi = C.interval_within([0.5, 0.0], 1.0, 0.5)
    assert lo == pytest.approx(-np.sqrt(0.75)) and hi == pytest.approx(1.5)


def test_resampled_keeps_the_curve():
    P = wavy(400, True)
    Q = P.resampled(spacing=2.0)
    assert Q.closed and abs(Q.length - P.length) < 0.01 * P.length
    assert np.allclose(np.diff(Q.s), Q.s[1] - Q.s[0], rtol=0.05)
    assert max(P.nearest(v).distance for v in Q.vertices) < 1e-9
    R = Polyline(np.array([[0.0, 0], [3, 4]])).resampled(n=6)
    np.testing.assert_allclose(R.vertices[-1], [3, 4])
    assert len(R) == 6


def test_dimension_generic_3d():
    P = Polyline(np.array([[0.0, 0, 0], [0, 0, 1], [0, 1, 1]]))
    n = P.nearest([0.5, 0.5, 0.5])
    assert n.distance == pytest.approx(np.sqrt(0.5)) and P.dim == 3


def test_bad_vertices():
    with pytest.raises(ModelError):
        Polyline(np.zeros((1, 2)))
    with pytest.raises(ModelError):
        Polyline(np.array([[0.0, 0], [0, 0]]))
    with pytest.raises(ModelError):
        Polyline(np.array([[0.0, np.nan], [1, 0]]))
    with pytest.raises(ModelError):
        Polyline(np.array([[0.0, 0], [1, 0]]), closed=True)
    P = Polyline(np.array([[0.0, 0], [1, 0], [1, 0], [2, 0]]))  # duplicates dropped
    assert len(P) == 3
    with pytest.raises(ModelError):
        P.nearest([np.inf, 0])


def test_corners_are_found_at_tangent_discontinuities_only():
    from stereo_servo.polyline import corners

    t = np.linspace(0, 2 * np.pi, 600, endpoint=False)
    assert len(corners(Polyline(np.c_[120 * np.cos(t), 120 * np.sin(t)], closed=True))) == 0
    assert len(corners(Polyline(np.c_[10 * np.cos(t), 10 * np.sin(t)], closed=True))) == 0  # a tight bend is no corner
    sq = np.array([[0, 0], [100, 0], [100, 100], [0, 100]], float)
    dense = np.vstack([np.linspace(sq[i], sq[(i + 1) % 4], 200, endpoint=False) for i in range(4)])
    noisy = dense + np.random.default_rng(0).normal(0.0, 0.05, dense.shape)  # a vision centreline's noise
    for curve in (Polyline(sq, closed=True), Polyline(noisy, closed=True)):
        found = curve.point_at(corners(curve))
        assert len(found) == 4
        assert max(np.min(np.linalg.norm(sq - p, axis=1)) for p in found) < 1.0  # each at a vertex
    chain = Polyline(np.array([[0, 0], [50, 0], [80, 30]], float))  # open: its ends are not corners
    np.testing.assert_allclose(corners(chain), [50.0], atol=1.0)
