"""Polylines as continuous curves: nearest point, arc length, resampling.

A :class:`Polyline` is an ordered chain of vertices in any dimension (2-D image contours for the
controller and the vision code, 3-D contours for ground truth). Every query treats it as the
continuous piecewise-linear curve through its vertices, never as a set of points: the nearest
point lies on a segment, and positions are arc lengths ``s`` [same unit as the vertices].

Nearest-point queries are exact and fast for long polylines: the segments are grouped in chunks
of about sqrt(N) consecutive segments, each in a bounding ball; a query opens the chunk whose
ball is nearest, then only the chunks whose balls come closer than the best distance so far.

Imports numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np
from .errors import ModelError

__all__ = ["corners", "Polyline", "NearestPoint"]


@dataclass(frozen=True)
class NearestPoint:
    """The nearest point of a polyline to a query point.

    Attributes:
        point: the nearest point on the curve, shape (D,).
        distance: its distance to the query point.
        segment: index of the segment holding it (segment j joins vertex j and j + 1,
            the closing segment of a closed polyline is N - 1).
        s: its arc length, in [0, length] (open) or [0, length) (closed).
    """

    point: np.ndarray
    distance: float
    segment: int
    s: float


class Polyline:
    """An ordered polyline (N, D), N ≥ 2, open or closed, treated as a continuous curve.

    Consecutive duplicate vertices (and, when ``closed``, a last vertex repeating the first) are
    dropped, so every segment has a positive length.

    Attributes:
        vertices: (N, D) vertices.
        closed: whether a segment joins the last vertex to the first.
        s: cumulative arc length at each vertex, (N,), ``s[0] = 0``.
        length: total length (including the closing segment when closed).
    """

    def __init__(self, vertices: np.ndarray, closed: bool = False) -> None:
        V = np.asarray(vertices, dtype=float)
        if V.ndim != 2 or V.shape[1] < 1:
            raise ModelError(f"polyline vertices must have shape (N, D), got {V.shape}")
        if not np.all(np.isfinite(V)):
            raise ModelError("polyline vertices must be finite")
        if len(V) >= 2:
            keep = np.concatenate([[True], np.any(np.diff(V, axis=0) != 0.0, axis=1)])
            V = V[keep]
        if closed and len(V) >= 2 and np.array_equal(V[0], V[-1]):
            V = V[:-1]
        n_min = 3 if closed else 2
        if len(V) < n_min:
            raise ModelError(
                f"a{' closed' if closed else 'n open'} polyline needs at least {n_min} distinct "
                f"vertices, got {len(V)}"
            )
        self.vertices: np.ndarray = V
        self.vertices.setflags(write=False)
        self.closed: bool = bool(closed)
        ends = np.vstack([V[1:], V[:1]]) if self.closed else V[1:]
        self._a = V[: len(ends)]  # segment starts (M, D)
        self._d = ends - self._a  # segment vectors (M, D)
        self._len = np.linalg.norm(self._d, axis=1)  # (M,)
        self._len2 = self._len**2
        cum = np.concatenate([[0.0], np.cumsum(self._len)])
        self._seg_s = cum[:-1]  # arc length at each segment start (M,)
        self.s: np.ndarray = cum[: len(V)]
        self.s.setflags(write=False)
        self.length: float = float(cum[-1])
        self._chunk_centers: np.ndarray | None = None
        self._arange = np.arange(2 * self.n_segments + 1)

    # --- basic properties -----------------------------------------------------------
    @property
    def dim(self) -> int:
        """Dimension D of the vertices."""
        return int(self.vertices.shape[1])

    @property
    def n_segments(self) -> int:
        return int(len(self._len))

    def __len__(self) -> int:
        return int(len(self.vertices))

    def __repr__(self) -> str:
        kind = "closed" if self.closed else "open"
        return f"Polyline({len(self)} vertices, {kind}, D={self.dim}, length={self.length:.4g})"

    # --- arc length ---------------------------------------------------------------
    def _wrap(self, s: np.ndarray) -> np.ndarray:
        if self.closed:
            return np.mod(s, self.length)
        return np.clip(s, 0.0, self.length)

    def _locate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Segment index and the fraction along it for (already wrapped) arc lengths."""
        j = np.clip(np.searchsorted(self._seg_s, s, side="right") - 1, 0, self.n_segments - 1)
        t = np.clip((s - self._seg_s[j]) / self._len[j], 0.0, 1.0)
        return j, t

    def _locate_scalar(self, s: float) -> tuple[int, float]:
        """:meth:`_wrap` and :meth:`_locate` for one arc length (the same arithmetic, without
        the arrays: a controller step asks for a handful of single points)."""
        L = self.length
        s = float(np.mod(s, L)) if self.closed else min(max(float(s), 0.0), L)
        M = self.n_segments
        j = min(max(int(self._seg_s.searchsorted(s, side="right")) - 1, 0), M - 1)
        t = min(max((s - self._seg_s[j]) / self._len[j], 0.0), 1.0)
        return j, t

    def point_at(self, s: float | np.ndarray) -> np.ndarray:
        """Point(s) at arc length ``s``: (D,) for a scalar, (n, D) for an array. Closed
        polylines wrap ``s`` modulo the length; open ones clip it to [0, length]."""
        if type(s) is float or type(s) is np.float64:
            j, t = self._locate_scalar(s)
            return self._a[j] + t * self._d[j]
        s_arr = self._wrap(np.atleast_1d(np.asarray(s, dtype=float)))
        j, t = self._locate(s_arr)
        p = self._a[j] + t[:, None] * self._d[j]
        return p[0] if np.ndim(s) == 0 else p

    def tangent_at(self, s: float | np.ndarray) -> np.ndarray:
        """Unit tangent(s) in the direction of increasing ``s`` (that of the segment holding
        ``s``; at a vertex, the segment that starts there)."""
        if type(s) is float or type(s) is np.float64:
            j, _ = self._locate_scalar(s)
            return self._d[j] / self._len[j]
        s_arr = self._wrap(np.atleast_1d(np.asarray(s, dtype=float)))
        j, _ = self._locate(s_arr)
        tg = self._d[j] / self._len[j, None]
        return tg[0] if np.ndim(s) == 0 else tg

    def resampled(self, spacing: float | None = None, n: int | None = None) -> "Polyline":
        """A polyline with vertices evenly spaced in arc length on this one: either about
        ``spacing`` apart or exactly ``n`` vertices (open: both ends kept; closed: the start
        is not repeated)."""
        if (spacing is None) == (n is None):
            raise ModelError("resampled() takes exactly one of 'spacing' or 'n'")
        if n is None:
            if not spacing > 0:
                raise ModelError(f"resampling spacing must be > 0, got {spacing}")
            n = max(int(round(self.length / spacing)) + (0 if self.closed else 1), 3 if self.closed else 2)
        n = int(n)
        if n < (3 if self.closed else 2):
            raise ModelError(f"resampling needs n ≥ {3 if self.closed else 2}, got {n}")
        if self.closed:
            s = np.linspace(0.0, self.length, n, endpoint=False)
        else:
            s = np.linspace(0.0, self.length, n)
        return Polyline(self.point_at(s), closed=self.closed)

    # --- nearest point ----------------------------------------------------------------
    def _build_index(self) -> None:
        # Chunks of about sqrt(M) consecutive segments, each inside a bounding ball: a query
        # ranks chunks by the lower bound |p - c| - radius and only opens the chunks that could
        # beat the best distance found so far (exact; O(sqrt N) for a curve that does not
        # crowd many chunks around one point).
        M = self.n_segments
        size = max(16, int(np.sqrt(M)))
        starts = np.arange(0, M, size)
        centers = np.empty((len(starts), self.dim))
        radii = np.empty(len(starts))
        ends = self._a + self._d
        for c, j in enumerate(starts):
            pts = np.vstack([self._a[j : j + size], ends[min(j + size, M) - 1]])
            centers[c] = pts.mean(axis=0)
            radii[c] = np.sqrt(np.max(np.sum((pts - centers[c]) ** 2, axis=1)))
        self._chunk_starts = starts
        self._chunk_size = size
        self._chunk_centers = centers
        self._chunk_radii = radii * (1.0 + 1e-12) + 1e-12

    def _project(self, p: np.ndarray, segs: np.ndarray) -> tuple[int, float, float]:
        """Best segment among ``segs``: (segment, fraction, squared distance)."""
        w = p - self._a[segs]
        d = self._d[segs]
        t = np.einsum("ij,ij->i", w, d) / self._len2[segs]
        np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)
        w -= t[:, None] * d
        d2 = np.einsum("ij,ij->i", w, w)
        k = int(d2.argmin())
        return int(segs[k]), float(t[k]), float(d2[k])

    def _result(self, j: int, t: float, d2: float) -> NearestPoint:
        s = float(self._seg_s[j] + t * self._len[j])
        if self.closed and s >= self.length:
            s -= self.length
        return NearestPoint(self._a[j] + t * self._d[j], math.sqrt(d2), j, s)

    def _check_point(self, point: np.ndarray) -> np.ndarray:
        p = np.asarray(point, dtype=float)
        if p.shape != (self.dim,):
            p = p.reshape(-1)
        if p.shape != (self.dim,) or not math.isfinite(float(p @ p)):
            raise ModelError(f"query point must be a finite {self.dim}-vector, got {point!r}")
        return p

    def nearest(self, point: np.ndarray) -> NearestPoint:
        """The nearest point on the continuous curve to ``point`` (D,)."""
        p = self._check_point(point)
        if self._chunk_centers is None:
            self._build_index()
        q = self._chunk_centers - p
        lower = np.sqrt(np.einsum("ij,ij->i", q, q)) - self._chunk_radii
        c0 = int(lower.argmin())
        size, M = self._chunk_size, self.n_segments
        j0 = int(self._chunk_starts[c0])
        j, t, d2 = self._project(p, self._arange[j0 : min(j0 + size, M)])
        lower[c0] = np.inf
        rest = np.flatnonzero(lower < math.sqrt(d2))
        if len(rest):
            segs = (self._chunk_starts[rest][:, None] + self._arange[:size]).ravel()
            if segs[-1] >= M:
                segs = segs[segs < M]
            j2, t2, d22 = self._project(p, segs)
            if d22 < d2:
                j, t, d2 = j2, t2, d22
        return self._result(j, t, d2)

    def nearest_in_range(self, point: np.ndarray, s_lo: float, s_hi: float) -> NearestPoint:
        """The nearest point to ``point`` among curve points with arc length in [s_lo, s_hi].

        Closed polylines wrap the window (``s_lo`` may be negative or ``s_hi`` beyond the
        length; a window of a full length or more is the whole curve). Open polylines clip it
        to [0, length]. Cost grows with the number of segments in the window only.
        """
        p = self._check_point(point)
        lo, hi = float(s_lo), float(s_hi)
        if not (math.isfinite(lo) and math.isfinite(hi)) or hi < lo:
            raise ModelError(f"arc-length window must satisfy s_lo ≤ s_hi, got [{s_lo}, {s_hi}]")
        L = self.length
        M = self.n_segments
        if self.closed:
            if hi - lo >= L:
                return self.nearest(p)
            k = np.floor(lo / L)
            lo, hi = lo - k * L, hi - k * L  # lo in [0, L), hi < lo + L
        else:
            lo, hi = min(max(lo, 0.0), L), min(max(hi, 0.0), L)
        # Segments covering [lo, hi] in unwrapped order; index arithmetic modulo M when closed.
        wrap = self.closed and hi > L
        seg_s = self._seg_s
        ja = min(int(seg_s.searchsorted(lo, side="right")) - 1, M - 1)
        jb = max(min(int(seg_s.searchsorted(hi - L if wrap else hi, side="right")) - 1, M - 1), 0)
        if wrap:
            jb += M
        jb = max(jb, ja)
        # A window that does not wrap is a contiguous slice: views, no copies of its segments.
        segs = self._arange[ja : jb + 1] % M if wrap else slice(ja, jb + 1)
        w = p - self._a[segs]
        d = self._d[segs]
        t = np.einsum("ij,ij->i", w, d) / self._len2[segs]
        # Clip to the segment, and the first and last segments to the window.
        t_first = (lo - self._seg_s[ja]) / self._len[ja]
        t_last = (hi - (self._seg_s[jb % M] + (L if jb >= M else 0.0))) / self._len[jb % M]
        np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)
        t[0] = max(t[0], t_first)
        t[-1] = min(t[-1], t_last)
        if len(t) == 1 and t[0] < t_first:
            t[0] = t_first
        w -= t[:, None] * d
        d2 = np.einsum("ij,ij->i", w, w)
        i = int(d2.argmin())
        return self._result(int(segs[i]) if wrap else ja + i, float(t[i]), float(d2[i]))

    def interval_within(self, point: np.ndarray, radius: float, s0: float) -> tuple[float, float] | None:
        """The arc-length interval (lo, hi) around ``s0`` on which the curve stays within
        ``radius`` of ``point``: the connected piece of {s : |C(s) - point| < radius} that
        contains ``s0``. ``None`` if C(s0) itself is not within ``radius``.

        For a closed polyline the interval is unwrapped around ``s0`` (``lo`` may be below 0,
        ``hi`` beyond the length); a curve entirely inside the ball gives one full length.
        Cost grows with the number of vertices inside the ball only.
        """
        p = self._check_point(point)
        r2 = float(radius) ** 2
        L, M = self.length, self.n_segments
        s0 = float(s0)
        s_w = s0 % L if self.closed else min(max(s0, 0.0), L)
        j0 = min(int(np.searchsorted(self._seg_s, s_w, side="right")) - 1, M - 1)
        t0 = min(max((s_w - self._seg_s[j0]) / self._len[j0], 0.0), 1.0)
        q0 = self._a[j0] + t0 * self._d[j0] - p
        if q0 @ q0 >= r2:
            return None
        base = s0 - (s_w - self._seg_s[j0])  # unwrapped arc length of segment j0's start
        V = self.vertices
        N = len(V)

        def walk(direction: int) -> float:
            # Vertices in walking order: forward j0+1, j0+2, ...; backward j0, j0-1, ...
            done = 0
            total = N if self.closed else (N - 1 - j0 if direction > 0 else j0 + 1)
            chunk = 16
            prev_q, prev_s = q0, s0
            while done < total:
                n = min(chunk, total - done)
                first = j0 + 1 + done if direction > 0 else j0 - done  # vertex index of q[0]
                # Vertex index of q[m]: first + direction * m (possibly outside [0, N)).
                if direction > 0 and first + n <= N:
                    q = V[first : first + n] - p  # the same rows as V[idx % N], as a view
                elif direction < 0 and first - n + 1 >= 0:
                    q = V[first - n + 1 : first + 1][::-1] - p
                else:
                    idx = np.arange(first, first + direction * n, direction)
                    q = V[idx % N] - p
                k = np.flatnonzero(np.einsum("ij,ij->i", q, q) >= r2)
                if len(k):
                    i = int(k[0])
                    u0 = q[i - 1] if i > 0 else prev_q
                    u1 = q[i]
                    d = u1 - u0
                    A, B, C = d @ d, 2.0 * (u0 @ d), u0 @ u0 - r2
                    tt = (-B + np.sqrt(max(B * B - 4.0 * A * C, 0.0))) / (2.0 * A) if A > 0 else 1.0
                    tt = min(max(tt, 0.0), 1.0)
                    s_a = self._vertex_s_unwrapped(first + direction * (i - 1) if i > 0 else None, prev_s, base, j0,
                                                   direction)
                    s_b = self._vertex_s_unwrapped(first + direction * i, None, base, j0, direction)
                    return float(s_a + tt * (s_b - s_a))
                prev_q = q[-1]
                prev_s = self._vertex_s_unwrapped(first + direction * (n - 1), None, base, j0, direction)
                done += n
                chunk *= 4
            if self.closed:
                return s0 + direction * L / 2.0
            return L if direction > 0 else 0.0

        return walk(-1), walk(+1)

    def _vertex_s_unwrapped(self, idx: int | None, fallback: float, base: float, j0: int, direction: int) -> float:
        """Unwrapped arc length of vertex ``idx`` (an index possibly outside [0, N)) relative
        to segment ``j0`` whose start has unwrapped arc length ``base``."""
        if idx is None:
            return fallback
        if not self.closed:
            return float(self.s[idx])
        N = len(self.vertices)
        turns, k = divmod(idx, N)
        return float(self.s[k] + turns * self.length - self.s[j0] + base)


def corners(curve: "Polyline", scale_px: float = 8.0, min_turn_deg: float = 25.0,
            concentration: float = 0.6, step_px: float = 0.5) -> np.ndarray:
    """Arc lengths [px] of the corners of an image curve: where its direction turns by at least
    ``min_turn_deg`` across ±``scale_px`` and at least ``concentration`` of that turn happens
    within ±``scale_px``/4 (a tangent discontinuity; a smooth bend of radius R turns 2w/R over
    ±w, so only a quarter of it within the inner quarter). One arc length per corner (the
    sharpest point); empty for a smooth curve."""
    L = curve.length
    if L < 4 * scale_px:
        return np.zeros(0)
    s = np.arange(0.0, L, step_px)
    if not curve.closed:
        s = s[(s >= scale_px) & (s <= L - scale_px)]
        if len(s) == 0:
            return np.zeros(0)

    def turn(w: float) -> np.ndarray:
        a = curve.point_at(s) - curve.point_at(s - w)
        b = curve.point_at(s + w) - curve.point_at(s)
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        return np.degrees(np.abs(np.arctan2(cross, np.einsum("ij,ij->i", a, b))))

    outer, inner = turn(scale_px), turn(scale_px / 4)
    sharp = (outer >= min_turn_deg) & (inner >= concentration * outer)
    out = []
    i = 0
    n = len(s)
    while i < n:  # one corner per run of sharp samples: its largest inner turn
        if not sharp[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and sharp[j + 1]:
            j += 1
        k = i + int(np.argmax(inner[i:j + 1]))
        out.append(float(s[k]))
        i = j + 1
    if curve.closed and len(out) > 1 and sharp[0] and sharp[-1]:  # a run across the seam is one corner
        out.pop()
    return np.array(out)
