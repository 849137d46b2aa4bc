"""Table 1 as grouped bars: ours per split (mean +- std over folds) beside the paper's numbers."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator

from mmdelm.report.figures.bars import (
    GROUP_WIDTH,
    PAPER_STYLE,
    bar_x,
    colour_tick_labels,
    legend_proxies,
    results_models,
    split_style,
)
from mmdelm.report.figures.style import STYLE, model_colour, model_label, new_figure, paper_accuracy, save_figure, wrap

#: (x, y, text) of a value label above a bar.
_Label = tuple[float, float, str]


def _draw_ours(ax: Axes, results: Mapping[str, Mapping[str, Any]], splits: list[str], models: list[str],
               width: float) -> list[tuple[float, float, _Label]]:
    """Our bars with std error bars; per bar (bottom of its error bar, top, value label)."""
    drawn = []
    for j, split in enumerate(splits):
        for i, model in enumerate(models):
            row = results[split].get(model)
            if row is None:
                continue
            acc = row["accuracy"]
            mean, std = float(acc["mean"]), float(acc.get("std", 0.0) or 0.0)
            xpos = bar_x(i, j, width)
            style = split_style(j, model_colour(model))
            ax.bar(xpos, mean, width, color=style["color"], edgecolor=style["edgecolor"],
                   hatch=style["hatch"], linewidth=0.8, zorder=2)
            ax.errorbar(xpos, mean, yerr=std, fmt="none", ecolor="0.1", elinewidth=1.2, capsize=4, zorder=3)
            drawn.append((mean - std, mean + std, (xpos, mean + std, f"{mean:.2f} \u00b1 {std:.2f}")))
    return drawn


def _draw_paper(ax: Axes, models: list[str], bar_index: int, width: float) -> list[tuple[float, float, _Label]]:
    """The paper's bars (last in each group) for the models it reports; as :func:`_draw_ours`."""
    drawn = []
    for i, model in enumerate(models):
        value = paper_accuracy(model)
        if value is None:
            continue
        xpos = bar_x(i, bar_index, width)
        ax.bar(xpos, value, width, linewidth=0.8, zorder=2, **PAPER_STYLE)
        drawn.append((value, value, (xpos, value, f"{value:.2f}")))
    return drawn


def _y_range(bottoms: list[float], tops: list[float]) -> tuple[float, float, bool]:
    """(bottom, top, zoomed) of the accuracy axis."""
    lo_data, hi_data = min(bottoms), max(tops)
    # Accuracies all above 50 % differ by a few points: start the axis near them, or the bars
    # look equal; the axis label then says that it does not start at 0.
    zoomed = lo_data > 50.0
    bottom = 0.0
    if zoomed:
        span = max(hi_data - lo_data, 2.0)
        bottom = max(0.0, 5.0 * math.floor((lo_data - 0.35 * span) / 5.0))
    # Head-room for the vertical value labels above the bars.
    top = hi_data + 0.32 * (hi_data - bottom)
    return bottom, top, zoomed


def _folds_text(results: Mapping[str, Mapping[str, Any]], splits: list[str]) -> str:
    n_folds = sorted({len(r["accuracy"].get("folds", {})) for s in splits for r in results[s].values()})
    return f"{n_folds[0]}-fold" if len(n_folds) == 1 and n_folds[0] else "k-fold"


def figure_table1(results: Mapping[str, Mapping[str, Any]]) -> Figure:
    """Figure of :func:`plot_table1` (not saved)."""
    splits = [s for s in results if results[s]]
    models = results_models(results)
    if not models:
        raise ValueError("plot_table1: results hold no model")
    with_paper = any(paper_accuracy(m) is not None for m in models)
    n_bars = len(splits) + (1 if with_paper else 0)
    width = GROUP_WIDTH / n_bars

    with matplotlib.rc_context(STYLE):
        fig = new_figure(figsize=(max(6.5, 1.6 * len(models) + 2.5), 5.0), layout="constrained")
        ax = fig.add_subplot()
        drawn = _draw_ours(ax, results, splits, models, width)
        if with_paper:
            drawn += _draw_paper(ax, models, n_bars - 1, width)
        bottom, top, zoomed = _y_range([d[0] for d in drawn], [d[1] for d in drawn])
        ax.set_ylim(bottom, top)
        for xpos, y, text in (d[2] for d in drawn):
            ax.annotate(text, (xpos, y), xytext=(0, 3), textcoords="offset points", rotation=90,
                        ha="center", va="bottom", fontsize=9)
        ticks = [t for t in ax.get_yticks() if bottom <= t <= min(top, 100.0) + 1e-9]
        ax.yaxis.set_major_locator(FixedLocator(ticks))
        ax.set_xticks(range(len(models)), [wrap(model_label(m)) for m in models])
        colour_tick_labels(ax, models)
        ax.set_xlim(-0.6, len(models) - 0.4)
        ylabel = "accuracy (%)"
        if zoomed and bottom > 0:
            ylabel += f"\n(axis starts at {bottom:g} %, not 0)"
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", color="0.9", zorder=0)
        ax.set_axisbelow(True)
        ax.set_title(f"Table 1: grasp recognition accuracy per modality\n"
                     f"ours: mean \u00b1 std over {_folds_text(results, splits)} cross-validation; "
                     f"paper: its Table 1")
        fig.legend(handles=legend_proxies(splits, "(mean \u00b1 std)", with_paper),
                   loc="outside lower center", ncols=min(3, n_bars), frameon=False)
    return fig


def plot_table1(results: Mapping[str, Mapping[str, Any]], stem: Path) -> list[Path]:
    """Table 1 as grouped bars: per model, ours (mean with a std error bar, one bar per split in
    ``results``) beside the paper's number (grey, hatched); value labels on the bars.

    ``results[split][model]`` = ``{"accuracy": {"mean": %, "std": %, "folds": {...}}, ...}``.
    """
    return save_figure(figure_table1(results), stem)
