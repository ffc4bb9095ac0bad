"""The correspondence baselines' verdict: did the tip's own images lie on both contour images?

``pbvs`` and ``ibvs_stereo`` follow G_q's matched pairs. Where G_q's epipolar geometry is not the
true one, a matched pair is not the image of one point of C, and the controller can sweep its
whole reconstruction (or pair sequence) with the tip off C: without a check it says
``completed`` there (the comparison's false completions before this module). The tip's own pixel
pair (y1, y2) *is* a true correspondence, of the tip. If the tip is on C, y1 lies on contour
image 1 and y2 on contour image 2, whatever G_q; a tip driven onto the triangulation of wrong
pairs lies off at least one of them by about the epipolar error. That is the evidence
Chang's encoded error uses (eq. 3-4), read here as a verdict: ``completed`` becomes
``ambiguous`` when, over the following, more than :data:`MAX_OFF_FRACTION` of the samples had
the tip farther than ε from either contour image, or when the samples that were on both did not
sweep :data:`MIN_IMAGE_COVERAGE` of each contour image's length. The second test is the one a
line needs: any point of a line's 3-D extension has its images on both image lines, and with
G_q's epipolar error the pairs slide along it (a tip that swept every pair had covered 60% of
the line at 10° of verge). The third is the ghost's: the two viewing cones of a conic meet in a
second conic whose images also lie on both contour images, traversed with the opposite
orientation; so the tip's images must also move along the two contour images in the sense of
the whole-curve orientation s_1 → s_2 (``orientation``, the matching's), on all but
:data:`MAX_OFF_FRACTION` of the arc they sweep.

A fourth test reads the tip's pixel pair against G_q's epipolar geometry, the only thing the
baselines' matching trusts: the pair is a true correspondence, so its distance δ from G_q's
epipolar line is G_q's epipolar error where the tip is, and a matched pair there is off by
δ / sin φ along the contour (φ: the contour's angle to the epipolar line). Noise averages out of
δ, a calibration error does not: ``completed`` needs the median of the signed δ over each
:data:`EPIPOLAR_CHUNKS`-th of the following within :data:`MAX_EPIPOLAR_BIAS_PX` (plus three
standard errors of that median). Measured on the plant's circle: a 3° verge of both cameras
gives δ ≈ 0.33 px and a pbvs path 1.3 mm off C whose images stay within ε of both contour
images; 7°, 0.76 px and 3 mm.

It is evidence from both images, not proof: a point off C whose two images still lie on the two
contour images (a ghost of the self-crossing knot) passes it, as it passes Chang's law.
"""

from __future__ import annotations

import math

import numpy as np

from ..fundamental import epipolar_distances
from ..polyline import Polyline

__all__ = ["MAX_OFF_FRACTION", "MIN_IMAGE_COVERAGE", "OnContourEvidence"]

#: The orientation is judged over displacements of at least this along image 1's contour [px]:
#: well above the noise of a sample's foot (a 0.3 px sensor jitters it by about as much; judged
#: step by step, its signs were random on 9% of a noisy helix).
ORIENTATION_STEP_PX = 2.0
#: The largest bias of the tip pair's distance from G_q's epipolar line [px] under which the
#: matched pairs are trusted: 0.1 px is about 0.4 mm along the shipped circle where a 3° verge
#: error (0.33 px) put pbvs 1.3 mm off C.
MAX_EPIPOLAR_BIAS_PX = 0.1
#: The following is cut into this many consecutive chunks; each chunk's median δ is tested
#: (G_q's epipolar error varies along the curve, and may change sign).
EPIPOLAR_CHUNKS = 8

#: The share of the following's samples that may have the tip off a contour image by more
#: than ε before ``completed`` becomes ``ambiguous``: the 5% the false-completion test allows
#: (p95, :func:`stereo_servo.metrics.false_completion`), and the noise's tail (a 0.3 px sensor
#: is within 1 px of both images on 99.9% of its samples).
MAX_OFF_FRACTION = 0.05
#: The share of each contour image's arc length the on-contour samples must sweep: the 95% of
#: the false-completion test's coverage, in the image.
MIN_IMAGE_COVERAGE = 0.95
#: The bins in which an image's swept arc length is counted.
COVERAGE_BINS = 200


class OnContourEvidence:
    """Counts the following's samples whose tip lies within ``tol_px`` of both contour images.

    ``contours``: the two t = 0 contour images (:class:`~stereo_servo.polyline.Polyline` in px);
    ``tol_px``: the scene's ε [px], the distance at which Chang's falsifier counts a set-point
    reached in an image; ``orientation``: ±1, the sense in which image 2's arc length advances
    as image 1's does along the contour (:attr:`.stereo_match.StereoMatch.orientation`);
    ``fundamental``: G_q's fundamental matrix (:func:`stereo_servo.fundamental.rig_fundamental`),
    or None to skip the epipolar test.
    """

    def __init__(self, contours: tuple[Polyline, Polyline], tol_px: float, orientation: int = 1,
                 fundamental: np.ndarray | None = None) -> None:
        if not (math.isfinite(tol_px) and tol_px > 0):
            raise ValueError(f"tol_px must be a finite number > 0 [px], got {tol_px!r}")
        self.contours = tuple(contours)
        self.tol_px = float(tol_px)
        self.n = 0  # following samples seen
        self.off = 0  # of them, off a contour image by more than tol_px
        self.worst_px = [0.0, 0.0]  # the largest distance to each contour image [px]
        self._swept = np.zeros((2, COVERAGE_BINS), bool)  # arc-length bins the on-contour samples visited
        self.orientation = 1 if orientation >= 0 else -1
        self._s_last: tuple[float, float] | None = None  # the anchor of the orientation's next judgement [px]
        self.along_px = [0.0, 0.0]  # image 1's arc swept in the orientation's sense, and against it
        self.F = None if fundamental is None else np.asarray(fundamental, float)
        self._delta: list[float] = []  # the tip pair's signed distance from G_q's epipolar line, per sample [px]

    def observe(self, y: np.ndarray) -> None:
        """One following sample, the tip's pixels y (4,)."""
        near = (self.contours[0].nearest(y[:2]), self.contours[1].nearest(y[2:4]))
        d = [float(q.distance) for q in near]
        self.n += 1
        self.worst_px = [max(w, v) for w, v in zip(self.worst_px, d)]
        if self.F is not None:
            self._delta.append(float(epipolar_distances(self.F, y[None, :2], y[None, 2:4])[0]))
        if max(d) > self.tol_px:
            self.off += 1
            self._s_last = None
            return
        for i, (q, c) in enumerate(zip(near, self.contours)):
            self._swept[i, min(int(q.s / c.length * COVERAGE_BINS), COVERAGE_BINS - 1)] = True
        s = (float(near[0].s), float(near[1].s))
        if self._s_last is None:
            self._s_last = s
            return
        ds = [self._wrap(i, s[i] - self._s_last[i]) for i in (0, 1)]
        if abs(ds[0]) >= ORIENTATION_STEP_PX:
            if abs(ds[1]) >= 0.25 * ORIENTATION_STEP_PX:  # image 2 moved too (not at a tangency)
                self.along_px[0 if ds[0] * ds[1] * self.orientation > 0 else 1] += abs(ds[0])
            self._s_last = s

    def _wrap(self, i: int, ds: float) -> float:
        c = self.contours[i]
        return (ds + c.length / 2) % c.length - c.length / 2 if c.closed else ds

    @property
    def epipolar_bias_px(self) -> tuple[float, float]:
        """The largest |median δ| over the chunks of the following, and the bound it was held to [px]."""
        d = np.asarray(self._delta)
        if self.F is None or len(d) < 2 * EPIPOLAR_CHUNKS:
            return 0.0, math.inf
        worst = (-math.inf, 0.0, math.inf)  # (excess over the bound, |median|, bound)
        for c in np.array_split(d, EPIPOLAR_CHUNKS):
            med = float(np.median(c))
            bound = MAX_EPIPOLAR_BIAS_PX + 3.0 * 1.2533 * 1.4826 * float(np.median(np.abs(c - med))) / math.sqrt(len(c))
            worst = max(worst, (abs(med) - bound, abs(med), bound))
        return worst[1], worst[2]

    @property
    def against_fraction(self) -> float:
        """The share of image 1's swept arc along which the two images moved against the orientation."""
        tot = sum(self.along_px)
        return self.along_px[1] / tot if tot > 0 else 0.0

    @property
    def image_coverage(self) -> tuple[float, float]:
        """The share of each contour image's arc length the on-contour samples swept."""
        return tuple(float(v) for v in self._swept.mean(axis=1))

    @property
    def off_fraction(self) -> float:
        return self.off / self.n if self.n else 1.0

    def reason(self) -> str | None:
        """Why the evidence cannot support ``completed`` (None: it can)."""
        if self.n == 0:
            return "no following sample was observed"
        if self.off_fraction <= MAX_OFF_FRACTION:
            cov = self.image_coverage
            if min(cov) >= MIN_IMAGE_COVERAGE:
                if self.against_fraction <= MAX_OFF_FRACTION:
                    bias, bound = self.epipolar_bias_px
                    if bias <= bound:
                        return None
                    return (f"the tip's own pixel pair lay {bias:.2f} px off G_q's epipolar lines (median over a "
                            f"stretch of the following; at most {bound:.2f} px allowed): G_q's epipolar geometry is "
                            "not the rig's, so its matched pairs are not images of one point of C")
                return (f"the tip's images moved along the two contour images against the curve's orientation over "
                        f"{100 * self.against_fraction:.0f}% of the arc they swept (at most {100 * MAX_OFF_FRACTION:.0f}% "
                        "allowed): a ghost of the stereo match, off the contour")
            return (f"the tip's images, on both contour images, swept {100 * cov[0]:.0f}% and {100 * cov[1]:.0f}% "
                    f"of their lengths (at least {100 * MIN_IMAGE_COVERAGE:.0f}% needed): the matched pairs the "
                    "controller swept are not the images of the whole contour")
        return (f"the tip's images lay more than ε = {self.tol_px:.2f} px off the contour's images on "
                f"{100 * self.off_fraction:.0f}% of the following (at most {100 * MAX_OFF_FRACTION:.0f}% allowed; "
                f"worst {self.worst_px[0]:.2f} px in image 1, {self.worst_px[1]:.2f} px in image 2): "
                "G_q's matched pairs are not images of one point of C")
