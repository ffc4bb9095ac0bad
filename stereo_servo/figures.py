"""The paper's figure layout (Chang, figs. 2–5).

Top: both image planes, the contour's image dotted, the tip's image path solid, a star at
the start. Bottom left: the 3-D paths (contour dotted, tip solid). Bottom right: the 3-D
distance to the contour against time [mm].
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

import matplotlib

if "ipykernel" not in sys.modules:
    matplotlib.use("Agg")  # headless scripts and the CLI; a notebook keeps its inline backend
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["paper_figure", "episode_figure"]


def paper_figure(
    *,
    contour_images: Sequence[np.ndarray],
    tip_images: Sequence[np.ndarray],
    contour_3d: np.ndarray,
    tip_3d: np.ndarray,
    t: np.ndarray,
    distance_m: np.ndarray,
    camera_names: Sequence[str] = ("camera 1", "camera 2"),
    resolution: tuple[int, int] | None = None,
    title: str = "",
    path: str | Path | None = None,
):
    """Draw the four panels; save to ``path`` if given; return the Figure.

    Image quantities in pixels, 3-D quantities in metres (plotted in mm)."""
    fig = plt.figure(figsize=(11, 8.5))
    gs = fig.add_gridspec(2, 2, height_ratios=[1, 1.1])
    for i in range(2):
        ax = fig.add_subplot(gs[0, i])
        c = np.asarray(contour_images[i])
        y = np.asarray(tip_images[i])
        ax.plot(c[:, 0], c[:, 1], ":", color="tab:green", lw=1.5, label="contour")
        ok = np.all(np.isfinite(y), axis=1)
        ax.plot(y[ok, 0], y[ok, 1], "-", color="tab:red", lw=1.2, label="tip")
        if ok.any():
            j = int(np.argmax(ok))
            ax.plot(y[j, 0], y[j, 1], "*", color="k", ms=12, label="start")
        if resolution is not None:
            ax.set_xlim(-0.5, resolution[0] - 0.5)
            ax.set_ylim(resolution[1] - 0.5, -0.5)
        else:
            ax.invert_yaxis()
        ax.set_aspect("equal")
        ax.set_title(f"image plane: {camera_names[i]}")
        ax.set_xlabel("u [px]")
        ax.set_ylabel("v [px]")
        if i == 0:
            ax.legend(loc="best", fontsize=8)
    ax3 = fig.add_subplot(gs[1, 0], projection="3d")
    C = np.asarray(contour_3d) * 1e3
    P = np.asarray(tip_3d) * 1e3
    ax3.plot(C[:, 0], C[:, 1], C[:, 2], ":", color="tab:green", lw=1.5)
    if len(P):
        ax3.plot(P[:, 0], P[:, 1], P[:, 2], "-", color="tab:red", lw=1.2)
        ax3.plot([P[0, 0]], [P[0, 1]], [P[0, 2]], "*", color="k", ms=12)
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]")
    ax3.set_title("3-D paths")
    axd = fig.add_subplot(gs[1, 1])
    d = np.asarray(distance_m) * 1e3
    axd.semilogy(t, np.maximum(d, 1e-3), color="tab:blue")
    axd.axhline(1.0, color="gray", ls="--", lw=0.8, label="1 mm")
    axd.set_xlabel("t [s]")
    axd.set_ylabel("distance to contour [mm]")
    axd.set_title("distance to the target contour")
    axd.grid(True, which="both", alpha=0.3)
    axd.legend(loc="upper right", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    plt.close(fig)  # not left open in pyplot's registry; the returned Figure still displays
    return fig


def episode_figure(result, path: str | Path | None = None):
    """:func:`paper_figure` for an :class:`~stereo_servo.episode.EpisodeResult`."""
    scene = result.scene
    log = result.log
    dense = scene.contour.dense(1e-3)
    m = result.metrics
    fe = m.get("following_error_mm") or {}
    title = f"{scene.name}: {m['status']}"
    if fe:
        title += (f" — p95 {fe['p95']:.2f} mm, max {fe['max']:.2f} mm, "
                  f"{m.get('mean_speed_mm_s') or 0:.1f} mm/s, coverage {100 * m['coverage']:.1f}%")
    return paper_figure(
        contour_images=[cam.project(dense) for cam in scene.rig.cameras],
        tip_images=[log["y"][:, :2], log["y"][:, 2:]],
        contour_3d=dense,
        tip_3d=log["tip"],
        t=log["t"],
        distance_m=log["distance"],
        camera_names=[c.name for c in scene.rig.cameras],
        resolution=scene.resolution,
        title=title,
        path=path,
    )
