"""A contour image split by an occluder made one curve again, its bridged stretches marked.

At t = 0 the arm (the wrist, the tool) may hide part of the contour in an image: the vision then
sees pieces, or an open curve where the contour is closed. :func:`join_pieces` joins pieces whose
ends face each other across a gap: it chains them end to end (each piece may be reversed), the
chain closed for a closed contour, each gap bridged by a cubic Hermite curve that leaves and meets
the pieces along their end tangents. A gap longer than ``max_gap_px``, or ends that do not face
each other (the connecting chord more than ``max_turn_deg`` off either end's tangent), is not
bridged: the join fails and says why.

The bridged stretches are not observations: they are returned as arc-length intervals on the
joined curve (:attr:`BridgedPolyline.unobserved`), and Chang's verdict counts them as followed
without the images' confirmation (``controller.max_unverified_fraction``).

Once the arm has moved on, the hidden stretch is usually in view. :func:`check_bridge` compares
a bridge with a later look at that part of the image (the centreline the vision extracts there):
where that centreline runs along the whole bridge within ``tol_px``, the curve the controller
was given is what the camera sees, and :meth:`BridgedPolyline.confirm` takes the stretch off the
unobserved list. A bridge that is still partly hidden, or that strays from what is seen, stays
unobserved (the episode's sensor looks again later; :class:`~stereo_servo.sensors.RenderedSensor`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .polyline import Polyline

__all__ = ["BridgeCheck", "BridgedPolyline", "JoinResult", "check_bridge", "join_pieces"]


class BridgedPolyline(Polyline):
    """A :class:`Polyline` with the arc-length intervals that were bridged across an occluder
    rather than seen: ``bridged`` [(s0, s1), ...] as joined at t = 0, and ``unobserved``, those
    of them no later image has confirmed (:meth:`confirm`)."""

    def __init__(self, vertices: np.ndarray, closed: bool, unobserved: tuple[tuple[float, float], ...]) -> None:
        super().__init__(vertices, closed=closed)
        self.bridged = tuple((float(a), float(b)) for a, b in unobserved)
        self.unobserved = self.bridged

    @property
    def unobserved_px(self) -> float:
        """The bridged arc [px] that no image has confirmed yet."""
        return float(sum(b - a for a, b in self.unobserved))

    def confirm(self, interval: tuple[float, float]) -> None:
        """A later image showed the curve along the bridged ``interval`` (one of ``bridged``)."""
        key = (float(interval[0]), float(interval[1]))
        if key not in self.bridged:
            raise ValueError(f"{key} is not one of the bridged intervals {self.bridged}")
        self.unobserved = tuple(iv for iv in self.unobserved if iv != key)


@dataclass(frozen=True)
class BridgeCheck:
    """One later look at a bridged stretch.

    Attributes:
        status: ``"confirmed"`` (the seen centreline runs along the whole bridge within the
            tolerance), ``"deviates"`` (seen along all of it, but farther than the tolerance
            somewhere) or ``"hidden"`` (part of it is not seen).
        max_offset_px: the largest distance from the bridge's samples to the seen centreline
            [px] (over the samples that were seen; NaN when none was).
        seen_fraction: the fraction of the bridge's samples with a seen centreline within
            ``reach_px``.
    """

    status: str
    max_offset_px: float
    seen_fraction: float


def check_bridge(polyline: Polyline, interval: tuple[float, float], seen, *, tol_px: float,
                 reach_px: float = 4.0, spacing_px: float = 1.0) -> BridgeCheck:
    """Compare the stretch ``interval`` (s0, s1) [px of arc] of ``polyline`` with the centreline
    ``seen`` in a later image (polylines or (N, 2) arrays of the same image's pixels): samples
    every ``spacing_px`` along the stretch, each one's distance to the nearest seen centreline.
    A sample with no seen centreline within ``reach_px`` is not seen (still hidden, or the
    bridge is that far off: either way nothing confirms it)."""
    if not tol_px > 0 or not reach_px >= tol_px:
        raise ValueError(f"need 0 < tol_px ≤ reach_px, got tol_px={tol_px}, reach_px={reach_px}")
    s0, s1 = float(interval[0]), float(interval[1])
    n = max(int(math.ceil((s1 - s0) / spacing_px)), 1) + 1
    pts = polyline.point_at(np.linspace(s0, s1, n))
    curves = [c if isinstance(c, Polyline) else Polyline(np.asarray(c, float), closed=False)
              for c in seen if len(c) >= 2]
    if not curves:
        return BridgeCheck("hidden", math.nan, 0.0)
    d = np.array([min(c.nearest(p).distance for c in curves) for p in pts])
    on = d <= reach_px
    frac = float(on.mean())
    worst = float(d[on].max()) if on.any() else math.nan
    if not on.all():
        return BridgeCheck("hidden", worst, frac)
    return BridgeCheck("confirmed" if worst <= tol_px else "deviates", worst, frac)


@dataclass(frozen=True)
class JoinResult:
    """``polyline`` (None when the pieces could not be joined), ``why`` (the reason then), and
    ``gaps_px``, the bridged gaps' chord lengths."""

    polyline: BridgedPolyline | None
    why: str = ""
    gaps_px: tuple[float, ...] = ()


def _end_tangent(v: np.ndarray, at_end: bool, span_px: float = 6.0) -> np.ndarray:
    """Unit tangent pointing out of the piece at its end (``at_end``) or its start."""
    w = v if at_end else v[::-1]
    p = w[-1]
    d = np.linalg.norm(w - p, axis=1)
    idx = np.flatnonzero(d >= span_px)
    q = w[idx[-1]] if len(idx) else w[0]
    t = p - q
    n = np.linalg.norm(t)
    return t / n if n > 0 else t


def _bridge(p0: np.ndarray, t0: np.ndarray, p1: np.ndarray, t1: np.ndarray, spacing: float = 1.0) -> np.ndarray:
    """Cubic Hermite from p0 (leaving along t0) to p1 (arriving along t1), interior points only."""
    L = float(np.linalg.norm(p1 - p0))
    n = max(int(math.ceil(L / spacing)), 2)
    s = np.linspace(0.0, 1.0, n + 1)[1:-1, None]
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * p0 + h10 * L * t0 + h01 * p1 + h11 * L * t1


def _facing(p: np.ndarray, t_out: np.ndarray, q: np.ndarray, t_in: np.ndarray, max_turn: float) -> bool:
    """The chord p → q leaves along p's outward tangent and arrives against q's outward one."""
    c = q - p
    n = np.linalg.norm(c)
    if n == 0:
        return True
    c = c / n
    return float(c @ t_out) >= math.cos(max_turn) and float(-c @ t_in) >= math.cos(max_turn)


def join_pieces(pieces, closed: bool, *, max_gap_px: float = 80.0, max_turn_deg: float = 60.0) -> JoinResult:
    """One curve from the ordered centreline ``pieces`` (:class:`~stereo_servo.centreline.ContourPiece`
    or (N, 2) arrays) of a contour that is ``closed`` or open; see the module docstring."""
    chains = [np.asarray(getattr(p, "vertices", p), dtype=float) for p in pieces]
    chains = [c for c in chains if len(c) >= 2]
    if not chains:
        return JoinResult(None, "no piece to join")
    max_turn = math.radians(max_turn_deg)
    chains.sort(key=lambda c: -float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum()))
    cur = chains.pop(0)
    parts: list[tuple[np.ndarray, bool]] = [(cur, False)]  # (vertices, is a bridge)
    gaps: list[float] = []
    while chains:
        tail, t_tail = cur[-1], _end_tangent(cur, True)
        best = None
        for i, c in enumerate(chains):
            for rev in (False, True):
                cc = c[::-1] if rev else c
                head, t_head = cc[0], _end_tangent(cc, False)
                g = float(np.linalg.norm(head - tail))
                if g <= max_gap_px and _facing(tail, t_tail, head, t_head, max_turn) and (best is None or g < best[0]):
                    best = (g, i, cc)
        if best is None:
            return JoinResult(None, f"{len(chains)} piece(s) left with no end facing the curve's end within "
                                    f"{max_gap_px:g} px (the contour may leave the view, or more of it is hidden)")
        g, i, cc = best
        chains.pop(i)
        parts.append((_bridge(tail, t_tail, cc[0], -_end_tangent(cc, False)), True))
        parts.append((cc, False))
        gaps.append(g)
        cur = cc
    if closed:
        head, tail = parts[0][0][0], cur[-1]
        g = float(np.linalg.norm(head - tail))
        t_tail, t_head = _end_tangent(cur, True), _end_tangent(parts[0][0], False)
        if g > max_gap_px or not _facing(tail, t_tail, head, t_head, max_turn):
            return JoinResult(None, f"the curve's two ends are {g:.0f} px apart (bridged up to {max_gap_px:g} px) "
                                    "or do not face each other: it cannot be closed")
        if g > 1.5:
            parts.append((_bridge(tail, t_tail, head, -t_head), True))
            gaps.append(g)
    # Concatenate, keeping the bridged stretches' arc-length intervals: a bridge runs from the
    # previous part's last vertex to the next part's first one (or, closing, to the first vertex).
    verts: list[np.ndarray] = []
    unobserved: list[list[float]] = []
    s = 0.0
    last = None
    prev_bridged = False
    for v, bridged in parts:
        seg = v if last is None else np.vstack([last[None, :], v])
        step = np.linalg.norm(np.diff(seg, axis=0), axis=1)
        if bridged:
            unobserved.append([s, s + float(step.sum())])
        elif prev_bridged:
            unobserved[-1][1] += float(step[0])  # the bridge's last chord, onto this piece
        s += float(step.sum())
        verts.append(v)
        last = v[-1]
        prev_bridged = bridged
    if closed and prev_bridged:
        unobserved[-1][1] += float(np.linalg.norm(parts[0][0][0] - last))  # closing onto the first vertex
    return JoinResult(BridgedPolyline(np.vstack(verts), closed, tuple(map(tuple, unobserved))), gaps_px=tuple(gaps))
