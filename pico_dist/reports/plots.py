"""Report figures (PNG, no display): the paper's error decomposition and training curves.

Figures are drawn with matplotlib's object API on an Agg canvas created inside each function: no pyplot, no
global backend switch, nothing left open (a caller's interactive session is not affected). matplotlib is
imported lazily, so ``pico_dist.reports`` imports without it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from pico_dist.metrics import PoseMetrics

__all__ = ["DPI", "HIGHER_IS_BETTER", "PANEL_INCHES", "error_decomposition_plot", "training_curves_plot"]

#: Size of one subplot in inches, and the resolution: a panel is PANEL_INCHES * DPI pixels wide.
PANEL_INCHES = 4.0
DPI = 120

#: Series whose name contains one of these are accuracies: their best epoch is the highest value, not the lowest.
HIGHER_IS_BETTER = ("add_10", "adds_10", "proj2d_5px", "cmd5", "acc", "dice", "iou")

_XY_COLOUR = "tab:red"
_Z_COLOUR = "tab:blue"


def _new_figure(width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=DPI)  # no bbox_inches="tight": the pixel size stays predictable
    fig.clear()
    return path


def _rho(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.3f}"


def error_decomposition_plot(per_split: Mapping[str, PoseMetrics], path: str | Path) -> Path:
    """The paper's error-decomposition figure: per split key one panel with each frame's xy translation error
    (red) and z error (blue) against its ADD distance, the dashed x = y line, axes in mm, and a title with the
    split key and both Spearman correlations (z vs ADD, xy vs ADD).

    Panels side by side, each PANEL_INCHES square at DPI (480 x 480 px). Writes a PNG to ``path`` (parent
    created) and returns it. Raises ValueError for an empty mapping, TypeError for a value that is not a
    `PoseMetrics`.
    """
    if not isinstance(per_split, Mapping) or not per_split:
        raise ValueError("error_decomposition_plot needs a non-empty mapping split key -> PoseMetrics")
    for key, m in per_split.items():
        if not isinstance(m, PoseMetrics):
            raise TypeError(f"per_split[{key!r}] must be a PoseMetrics, got {type(m).__name__}")

    n = len(per_split)
    fig = _new_figure(PANEL_INCHES * n, PANEL_INCHES)
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, (key, m) in zip(axes, per_split.items(), strict=True):
        add = np.asarray(m.per_frame["add_mm"], dtype=np.float64)
        xy = np.asarray(m.per_frame["xy_error_mm"], dtype=np.float64)
        z = np.asarray(m.per_frame["z_error_mm"], dtype=np.float64)
        ax.scatter(add, xy, s=8, c=_XY_COLOUR, alpha=0.6, linewidths=0, label="xy error")
        ax.scatter(add, z, s=8, c=_Z_COLOUR, alpha=0.6, linewidths=0, label="z error")
        finite = np.concatenate([v[np.isfinite(v)] for v in (add, xy, z)])
        hi = float(finite.max()) * 1.05 if finite.size and finite.max() > 0 else 1.0
        ax.plot([0.0, hi], [0.0, hi], linestyle="--", color="0.4", linewidth=1.0, label="x = y")
        ax.set_xlim(0.0, hi)
        ax.set_ylim(0.0, hi)
        ax.set_xlabel("ADD distance (mm)")
        ax.set_ylabel("translation error (mm)")
        ax.set_title(
            f"{key} (n={m.n_frames})\nρ(z, ADD)={_rho(m.spearman_z_add)}  ρ(xy, ADD)={_rho(m.spearman_xy_add)}",
            fontsize=9,
        )
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def training_curves_plot(history: Mapping[str, Sequence[float]], path: str | Path) -> Path:
    """Epoch curves of named series (e.g. "train/loss", "val/loss", "val/trans_error_mm"), one panel per series
    in a grid of up to 3 columns (each panel PANEL_INCHES x 0.75·PANEL_INCHES at DPI). Series i's values are
    epochs 1..len; NaN values leave gaps; each series' best epoch is marked (the lowest value, the highest for
    accuracies, see `HIGHER_IS_BETTER`). Writes a PNG and returns its path. Raises ValueError for an empty
    history or an empty / non-numeric series.
    """
    if not isinstance(history, Mapping) or not history:
        raise ValueError("training_curves_plot needs a non-empty mapping series name -> values per epoch")
    series: dict[str, np.ndarray] = {}
    for name, values in history.items():
        try:
            v = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"history[{name!r}] is not a sequence of numbers") from err
        if v.ndim != 1 or v.size == 0:
            raise ValueError(f"history[{name!r}] must be a non-empty 1-D sequence of numbers, got shape {v.shape}")
        series[str(name)] = v

    n = len(series)
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    fig = _new_figure(PANEL_INCHES * ncols, 0.75 * PANEL_INCHES * nrows)
    axes = fig.subplots(nrows, ncols, squeeze=False).reshape(-1)
    for ax, (name, v) in zip(axes, series.items(), strict=False):
        epochs = np.arange(1, v.size + 1)
        ax.plot(epochs, v, marker="o" if v.size <= 50 else None, markersize=3, linewidth=1.2)
        finite = np.isfinite(v)
        if finite.any():
            higher = any(h in name.lower() for h in HIGHER_IS_BETTER)
            pick = np.argmax if higher else np.argmin
            best = int(np.flatnonzero(finite)[pick(v[finite])])
            ax.plot([epochs[best]], [v[best]], marker="*", markersize=9, color="tab:orange", linestyle="none")
            ax.set_title(f"{name} ({'max' if higher else 'min'} {v[best]:.4g} @ {epochs[best]})", fontsize=9)
        else:
            ax.set_title(f"{name} (no finite values)", fontsize=9)
        ax.set_xlabel("epoch")
        ax.grid(True, alpha=0.3)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.tight_layout()
    return _save(fig, path)
