"""Figures of a sweep table (``stereo-servo sweep-plot DIR``): robustness against the swept keys.

For each swept numeric key: the median and the 90th percentile of ``following_error_mm.p95``
and the completion rate against the key, one line per scene × categorical swept key (e.g.
``controller.pairing``, later ``controller.kind``); the other keys are pooled. For each pair of
numeric keys: heatmaps of the completion rate and of the median error (the robustness map).
Keys with more than ``max_levels`` distinct values (random draws) are binned.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .sweeps import ID_COLUMNS, INFO_COLUMNS, METRIC_COLUMNS, read_results

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["plot_sweep", "swept_columns"]

ERROR = "following_error_mm.p95"


def swept_columns(df: "pd.DataFrame") -> tuple[list[str], list[str]]:
    """(numeric, categorical) swept keys of a table: every column that is not an id, metric or
    info column; numeric when all its values are real numbers (not booleans)."""
    fixed = set(ID_COLUMNS) | set(METRIC_COLUMNS) | set(INFO_COLUMNS)
    numeric, categorical = [], []
    for c in df.columns:
        if c in fixed:
            continue
        vals = [v for v in df[c].tolist() if v is not None and not (isinstance(v, float) and np.isnan(v))]
        if vals and all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
                        for v in vals):
            numeric.append(c)
        elif vals and all(isinstance(v, (str, bool, np.bool_)) for v in vals):
            categorical.append(c)
        # vector values (lists) are in the table, not on the plots
    return numeric, categorical


def _levels(x: "pd.Series", max_levels: int) -> tuple["pd.Series", np.ndarray]:
    """Each row's level (its value, or its bin's centre) and the sorted levels."""
    vals = np.unique(x.dropna().to_numpy(float))
    if len(vals) <= max_levels:
        return x.astype(float), vals
    edges = np.linspace(vals[0], vals[-1], max_levels + 1)
    centres = (edges[:-1] + edges[1:]) / 2
    idx = np.clip(np.digitize(x.to_numpy(float), edges[1:-1]), 0, max_levels - 1)
    import pandas as pd

    return pd.Series(centres[idx], index=x.index), centres


def _groups(df: "pd.DataFrame", categorical: list[str]) -> "pd.Series":
    import pandas as pd

    label = df["scene"].astype(str)
    for c in categorical:
        label = label + ", " + c.split(".")[-1] + "=" + df[c].astype(str)
    return pd.Series(label, index=df.index)


def _stats(sub: "pd.DataFrame") -> dict[str, float]:
    err = sub[ERROR].dropna()
    done = sub["status"] == "completed"
    correct = done & ~sub["false_completion"].fillna(False).astype(bool)
    return {"median": float(err.median()) if len(err) else np.nan,
            "p90": float(err.quantile(0.9)) if len(err) else np.nan,
            "completion": float(done.mean()) if len(sub) else np.nan,
            "correct": float(correct.mean()) if len(sub) else np.nan}


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def plot_sweep(source: "str | Path | pd.DataFrame", out_dir: str | Path | None = None, *,
               max_levels: int = 10) -> list[Path]:
    """Draw the sweep's figures into ``out_dir`` (default ``DIR/figures``); their paths.

    ``source`` is a sweep directory or its table. Needs the ``sweep`` extra (pandas, pyarrow)."""
    from .sweeps import require_sweep_extra

    require_sweep_extra("stereo-servo sweep-plot")
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if isinstance(source, (str, Path)):
        df = read_results(source)
        out = Path(out_dir) if out_dir is not None else Path(source) / "figures"
    else:
        df = source
        if out_dir is None:
            raise ValueError("plot_sweep(table) needs out_dir")
        out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    numeric, categorical = swept_columns(df)
    groups = _groups(df, categorical)
    names = sorted(groups.unique())
    colours = {g: plt.cm.tab10(i % 10) for i, g in enumerate(names)}
    paths: list[Path] = []

    for key in numeric:
        level, levels = _levels(df[key], max_levels)
        fig, (ax_e, ax_c) = plt.subplots(1, 2, figsize=(11, 4.2))
        for g in names:
            rows = [(lv, _stats(df[(groups == g) & (level == lv)])) for lv in levels]
            rows = [(lv, s) for lv, s in rows if not np.isnan(s["completion"])]
            xs = [lv for lv, _ in rows]
            c = colours[g]
            ax_e.plot(xs, [s["median"] for _, s in rows], "o-", color=c, label=f"{g}: median")
            ax_e.plot(xs, [s["p90"] for _, s in rows], "s--", color=c, alpha=0.7, label=f"{g}: 90th pct")
            ax_c.plot(xs, [s["completion"] for _, s in rows], "o-", color=c, label=f"{g}: completed")
            ax_c.plot(xs, [s["correct"] for _, s in rows], "x:", color=c, label=f"{g}: completed, not false")
        ax_e.set_xlabel(key)
        ax_e.set_ylabel("following error p95 [mm]")
        ax_e.set_title("following error p95 over episodes")
        ax_e.grid(alpha=0.3)
        ax_c.set_xlabel(key)
        ax_c.set_ylabel("fraction of episodes")
        ax_c.set_ylim(-0.03, 1.03)
        ax_c.set_title("completion rate")
        ax_c.grid(alpha=0.3)
        ax_e.legend(fontsize=7)
        ax_c.legend(fontsize=7)
        fig.suptitle(f"{len(df)} episodes" + (" (binned)" if len(levels) < df[key].nunique() else ""))
        fig.tight_layout()
        p = out / f"{_safe(key)}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    for i, kx in enumerate(numeric):
        for ky in numeric[i + 1:]:
            paths.append(_heatmap(df, groups, names, kx, ky, out, max_levels))
    return paths


def _heatmap(df, groups, names, kx: str, ky: str, out: Path, max_levels: int) -> Path:
    import matplotlib.pyplot as plt

    lx, xs = _levels(df[kx], max_levels)
    ly, ys = _levels(df[ky], max_levels)
    fig, axes = plt.subplots(len(names), 2, figsize=(10, 3.8 * len(names)), squeeze=False)
    for row, g in enumerate(names):
        comp = np.full((len(ys), len(xs)), np.nan)
        err = np.full((len(ys), len(xs)), np.nan)
        for a, yv in enumerate(ys):
            for b, xv in enumerate(xs):
                sub = df[(groups == g) & (lx == xv) & (ly == yv)]
                if len(sub):
                    s = _stats(sub)
                    comp[a, b], err[a, b] = s["completion"], s["median"]
        for ax, data, title, cmap, lim in ((axes[row, 0], comp, "completion rate", "RdYlGn", (0, 1)),
                                            (axes[row, 1], err, "median following p95 [mm]", "viridis", (None, None))):
            im = ax.imshow(data, origin="lower", aspect="auto", cmap=cmap, vmin=lim[0], vmax=lim[1])
            ax.set_xticks(range(len(xs)), [f"{v:.3g}" for v in xs], rotation=45, fontsize=7)
            ax.set_yticks(range(len(ys)), [f"{v:.3g}" for v in ys], fontsize=7)
            ax.set_xlabel(kx)
            ax.set_ylabel(ky)
            ax.set_title(f"{g}: {title}", fontsize=9)
            fig.colorbar(im, ax=ax)
            for (a, b), v in np.ndenumerate(data):
                if np.isfinite(v):
                    r, gr, bl, _ = im.cmap(im.norm(v))
                    ax.text(b, a, f"{v:.2f}", ha="center", va="center", fontsize=7,
                            color="k" if 0.299 * r + 0.587 * gr + 0.114 * bl > 0.5 else "w")
    fig.tight_layout()
    p = out / f"map_{_safe(kx)}__{_safe(ky)}.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
