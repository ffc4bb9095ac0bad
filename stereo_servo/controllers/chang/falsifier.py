"""Eq. (5), (6): the falsifier and the admissible set M(t) of set-point pairs."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ...polyline import Polyline

__all__ = ["Falsifier"]


@dataclass
class _Intervals:
    """A sorted union of disjoint intervals on [0, L] (wrapping handled by the caller)."""

    length: float
    closed: bool
    items: list[list[float]] = field(default_factory=list)

    def add(self, lo: float, hi: float) -> None:
        L = self.length
        if self.closed:
            if hi - lo >= L:
                self.items = [[0.0, L]]
                return
            k = math.floor(lo / L)
            lo, hi = lo - k * L, hi - k * L
            if hi > L:
                self._add(lo, L)
                self._add(0.0, hi - L)
                return
        self._add(max(lo, 0.0), min(hi, L))

    def _add(self, lo: float, hi: float) -> None:
        out: list[list[float]] = []
        placed = False
        for a, b in self.items:
            if b < lo or a > hi:
                if a > hi and not placed:
                    out.append([lo, hi])
                    placed = True
                out.append([a, b])
            else:
                lo, hi = min(lo, a), max(hi, b)
        if not placed:
            out.append([lo, hi])
        out.sort()
        self.items = out

    def total(self) -> float:
        return float(sum(b - a for a, b in self.items))

    def as_tuple(self) -> tuple[tuple[float, float], ...]:
        return tuple((float(a), float(b)) for a, b in self.items)


class Falsifier:
    """The admissible set M(t) of set-point pairs (eq. 5, 6), in arc-length coordinates.

    M(0) = G_1(C) × G_2(C) = [0, L_1] × [0, L_2]. Each falsification at t_j removes the
    rectangle F(t_j) = I_1 × I_2, I_i the interval of image contour i within ε of the tip
    y_i(t_j). Rectangles are stored as they come (an append, O(1)); the per-image projections
    (for overlays and coverage) are kept merged, and ``chain`` is the connected run of
    rectangles the tip has traced while following: per image an unwrapped interval [a_i, b_i]
    (for a closed curve b_i - a_i ≤ L_i). ``skipped`` is, per image, the arc length [px] the
    chain took in by closing a gap to a rectangle ahead of it: arc the tip's image never came
    within ε of (the tip cut across it), so the traversal did not cover it.
    """

    def __init__(self, contours: tuple[Polyline, Polyline]) -> None:
        self.contours = contours
        self.rectangles: list[tuple[float, float, float, float]] = []
        self.projections = tuple(_Intervals(c.length, c.closed) for c in contours)
        self.chain: list[list[float]] | None = None
        self.skipped = [0.0, 0.0]

    def falsify(self, i1: tuple[float, float], i2: tuple[float, float], extend_chain: bool, gap: float = 0.0) -> float:
        """Remove I_1 × I_2 from M (eq. 6). With ``extend_chain`` grow the chain by it if it
        touches the chain within ``gap`` in both images (or start the chain). Returns the chain's growth (sum over both
        images of its length increase, px)."""
        self.rectangles.append((i1[0], i1[1], i2[0], i2[1]))
        for proj, iv in zip(self.projections, (i1, i2)):
            proj.add(*iv)
        if not extend_chain:
            return 0.0
        if self.chain is None:
            self.chain = [list(i1), list(i2)]
            return float((i1[1] - i1[0]) + (i2[1] - i2[0]))
        growth = 0.0
        touching = all(
            iv[0] <= ch[1] + gap + 1e-9 and iv[1] >= ch[0] - gap - 1e-9 for iv, ch in zip((i1, i2), self.chain)
        )
        if not touching:
            return 0.0
        for k, (c, iv, ch) in enumerate(zip(self.contours, (i1, i2), self.chain)):
            self.skipped[k] += max(iv[0] - ch[1], 0.0) + max(ch[0] - iv[1], 0.0)
            lo, hi = min(ch[0], iv[0]), max(ch[1], iv[1])
            if c.closed and hi - lo > c.length:
                # Closing the loop: cap the chain at one full turn.
                if iv[1] > ch[1]:
                    hi = lo + c.length
                else:
                    lo = hi - c.length
            growth += (ch[0] - lo) + (hi - ch[1])
            ch[0], ch[1] = lo, hi
        return float(growth)

    def visited_fraction(self) -> tuple[float, float]:
        return tuple(p.total() / c.length for p, c in zip(self.projections, self.contours))  # type: ignore[return-value]
