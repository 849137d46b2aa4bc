"""Fig. 10: mean accuracy over the n_hidden x lambda grid, as the paper's 3-D surface and as a
heatmap.

Both panels show one model on one split of the sweep (``model=None``: ``"mm_delm"`` if present,
else the first; ``split=None``: ``"image"`` if present, else the first), lambda on a log scale
with ticks ``10^k``, and mark the best grid point.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import matplotlib.colors as mcolors
import mpl_toolkits.mplot3d  # noqa: F401  (registers the "3d" projection)
import numpy as np
import pandas as pd
from matplotlib.cm import ScalarMappable
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import FixedLocator, FuncFormatter

from mmdelm.evaluation.sweep_analysis import accuracy_grid, best_row, select, sweep_summary
from mmdelm.report.figures.style import (
    STYLE,
    model_colour,
    model_label,
    n_folds_text,
    new_figure,
    pow10_label,
    save_figure,
    split_label,
    thin_ticks,
)

_CMAP = "viridis"


def _norm(acc: np.ndarray) -> mcolors.Normalize:
    """Colour scale over the computed cells (a constant grid gets a 1-point range)."""
    finite = acc[np.isfinite(acc)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 100.0)
    if hi - lo < 1e-9:
        lo, hi = lo - 0.5, hi + 0.5
    return mcolors.Normalize(lo, hi)


def _title(model: str, split: str, rows: pd.DataFrame) -> str:
    return (f"Fig. 10: {model_label(model)} test accuracy vs. $n_h$ and $\\lambda$\n"
            f"({split_label(split)} CV, mean over {n_folds_text(rows)})")


def _best_text(best: pd.Series) -> str:
    return (f"{best['accuracy_mean']:.2f} \u00b1 {best['accuracy_std']:.2f} % at "
            f"$n_h$ = {int(best['n_hidden'])}, $\\lambda$ = {pow10_label(best['lambda'])}")


def figure_fig10_surface(sweep: pd.DataFrame, model: str | None = None, split: str | None = None) -> Figure:
    """Panel (a) of :func:`plot_fig10`: the 3-D surface (lines for a 1-row/1-column grid)."""
    rows, split, model = select(sweep_summary(sweep), model, split, one_model=True)
    lams, nhs, acc = accuracy_grid(rows)
    loglam = np.log10(lams)
    norm = _norm(acc)
    cmap = matplotlib.colormaps[_CMAP]
    best = best_row(rows)
    with matplotlib.rc_context(STYLE):
        fig = new_figure(figsize=(7.4, 6.0))
        ax = fig.add_subplot(projection="3d")
        X, Y = np.meshgrid(nhs, loglam)
        finite = np.isfinite(acc)
        if len(lams) >= 2 and len(nhs) >= 2:
            # Missing cells: their quads are left out (masked), the measured points still shown.
            ax.plot_surface(X, Y, np.ma.masked_invalid(acc), cmap=cmap, norm=norm, rstride=1, cstride=1,
                            linewidth=0.3, edgecolor="0.25", antialiased=True, alpha=0.92)
        elif len(lams) == 1:
            # A single row or column: lines through the points instead of a surface.
            ax.plot(nhs, np.full(len(nhs), loglam[0]), acc[0], color=model_colour(model), linewidth=1.5)
        else:
            ax.plot(np.full(len(lams), nhs[0]), loglam, acc[:, 0], color=model_colour(model), linewidth=1.5)
        if not finite.all() or min(len(lams), len(nhs)) < 2:
            # Measured points, so that cells without a complete quad still show.
            ax.scatter(X[finite], Y[finite], acc[finite], c=acc[finite], cmap=cmap, norm=norm, s=16,
                       edgecolors="0.2", linewidths=0.4, depthshade=False)
        ax.scatter([best["n_hidden"]], [math.log10(best["lambda"])], [best["accuracy_mean"]], marker="*",
                   s=240, color="#FFD700", edgecolors="black", linewidths=0.8, depthshade=False, zorder=10)
        ax.xaxis.set_major_locator(FixedLocator(thin_ticks(nhs, 6)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_major_locator(FixedLocator(thin_ticks(loglam, 6)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: pow10_label(10.0**v)))
        if len(nhs) == 1:
            ax.set_xlim(nhs[0] - 0.5 * max(nhs[0], 1), nhs[0] + 0.5 * max(nhs[0], 1))
        if len(lams) == 1:
            ax.set_ylim(loglam[0] - 1, loglam[0] + 1)
        ax.set_xlabel("number of hidden nodes $n_h$", labelpad=14)
        ax.set_ylabel("regularisation $\\lambda$ (log scale)", labelpad=14)
        ax.set_zlabel("accuracy (%)", labelpad=8)
        ax.tick_params(axis="both", which="major", pad=2)
        ax.view_init(elev=26, azim=-132)
        ax.set_box_aspect(None, zoom=0.86)
        cbar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.62, pad=0.10)
        cbar.set_label("mean test accuracy (%)")
        note = f"star: best, {_best_text(best)}"
        if not finite.all():
            note += "; dots: computed points"
        fig.suptitle(_title(model, split, rows) + "\n" + note, y=0.93)
    return fig


def figure_fig10_heatmap(sweep: pd.DataFrame, model: str | None = None, split: str | None = None) -> Figure:
    """Panel (b) of :func:`plot_fig10`: the heatmap with the value in each cell."""
    rows, split, model = select(sweep_summary(sweep), model, split, one_model=True)
    lams, nhs, acc = accuracy_grid(rows)
    norm = _norm(acc)
    cmap = matplotlib.colormaps[_CMAP].with_extremes(bad="white")
    best = best_row(rows)
    with matplotlib.rc_context(STYLE):
        fig = new_figure(figsize=(max(5.0, 0.72 * len(nhs) + 2.6), max(3.4, 0.42 * len(lams) + 2.0)),
                         layout="constrained")
        ax = fig.add_subplot()
        image = ax.imshow(np.ma.masked_invalid(acc), cmap=cmap, norm=norm, origin="lower", aspect="auto",
                          interpolation="nearest")
        for i in range(len(lams)):
            for j in range(len(nhs)):
                value = acc[i, j]
                if not np.isfinite(value):
                    continue
                r, g, b, _ = cmap(norm(value))
                # White text on dark cells, black on light ones (perceived luminance).
                dark = 0.299 * r + 0.587 * g + 0.114 * b < 0.5
                ax.text(j, i, f"{value:.1f}", ha="center", va="center", fontsize=9,
                        color="white" if dark else "black")
        bi = int(np.searchsorted(lams, best["lambda"]))
        bj = int(np.searchsorted(nhs, best["n_hidden"]))
        ax.add_patch(Rectangle((bj - 0.5, bi - 0.5), 1, 1, fill=False, edgecolor="red", linewidth=2.2, zorder=5))
        ax.set_xticks(np.arange(len(nhs)), [f"{n:d}" for n in nhs])
        ax.set_yticks(np.arange(len(lams)), [pow10_label(v) for v in lams])
        if len(nhs) > 14:
            ax.tick_params(axis="x", labelrotation=45)
            for tick in ax.get_xticklabels():
                tick.set_horizontalalignment("right")
                tick.set_rotation_mode("anchor")
        ax.set_xticks(np.arange(len(nhs) + 1) - 0.5, minor=True)
        ax.set_yticks(np.arange(len(lams) + 1) - 0.5, minor=True)
        ax.grid(which="minor", color="white", linewidth=1.0)
        ax.tick_params(which="minor", length=0)
        for spine in ax.spines.values():
            spine.set_visible(False)
        ax.set_xlabel("number of hidden nodes $n_h$")
        ax.set_ylabel("regularisation $\\lambda$")
        cbar = fig.colorbar(image, ax=ax, shrink=0.9)
        cbar.set_label("mean test accuracy (%)")
        note = f"red box: best, {_best_text(best)}"
        if not np.isfinite(acc).all():
            note += "; blank cells: not computed"
        ax.set_title(_title(model, split, rows) + "\n" + note)
    return fig


def plot_fig10(sweep: pd.DataFrame, stem_surface: Path, stem_heatmap: Path,
               model: str | None = None, split: str | None = None) -> list[Path]:
    """Fig. 10: mean accuracy (%) over folds on the n_hidden x lambda grid, (a) as the paper's
    3-D surface (x = n_hidden, y = log10 lambda, z = accuracy; a 1-row or 1-column grid is drawn
    as a line), (b) as a heatmap with the value in each cell (missing cells blank). The best point
    is marked in both. ``model``/``split``: see the module docstring."""
    written = save_figure(figure_fig10_surface(sweep, model, split), stem_surface)
    written += save_figure(figure_fig10_heatmap(sweep, model, split), stem_heatmap)
    return written
