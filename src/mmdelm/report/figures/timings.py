"""Training and prediction time per model and split, in seconds per fold."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from mmdelm.report.figures.bars import (
    GROUP_WIDTH,
    bar_x,
    colour_tick_labels,
    legend_proxies,
    results_models,
    split_style,
)
from mmdelm.report.figures.style import STYLE, model_colour, model_label, new_figure, save_figure, wrap

#: (results key, what it times) of the two panels.
_PANELS = (("fit_seconds", "training"), ("predict_seconds", "prediction"))


def _per_fold(row: Mapping[str, Any], key: str) -> float:
    """``row[key]`` (a total over folds) divided by the number of folds."""
    n = max(1, len(row["accuracy"].get("folds", {})))
    return float(row[key]) / n


def _format_seconds(value: float) -> str:
    """A duration with about two significant digits: ``"95.0 s"``, ``"0.25 s"``, ``"4 ms"``."""
    if value >= 100:
        return f"{value:.0f} s"
    if value >= 1:
        return f"{value:.1f} s"
    if value >= 0.01:
        return f"{value:.2f} s"
    if value > 0:
        return f"{value * 1000:.2g} ms"
    return "0 s"


def _draw_panel(ax: Axes, results: Mapping[str, Mapping[str, Any]], splits: list[str], models: list[str],
                key: str, what: str) -> None:
    """One panel: bars of ``key`` per fold, labelled, on a log axis when the range is wide."""
    width = GROUP_WIDTH / max(1, len(splits))
    values = []
    for j, split in enumerate(splits):
        for i, model in enumerate(models):
            row = results[split].get(model)
            if row is None or key not in row:
                continue
            value = _per_fold(row, key)
            xpos = bar_x(i, j, width)
            style = split_style(j, model_colour(model))
            ax.bar(xpos, value, width, color=style["color"], edgecolor=style["edgecolor"],
                   hatch=style["hatch"], linewidth=0.8, zorder=2)
            values.append((xpos, value))
    positive = [v for _, v in values if v > 0]
    # Prediction times span milliseconds to seconds: linear bars would hide the fast models.
    log = bool(positive) and max(positive) / min(positive) > 30.0
    if log:
        ax.set_yscale("log")
        ax.set_ylim(min(positive) / 3.0, max(positive) * 8.0)
    elif positive:
        ax.set_ylim(0, max(positive) * 1.3)
    for xpos, value in values:
        if value > 0:
            ax.annotate(_format_seconds(value), (xpos, value), xytext=(0, 3), textcoords="offset points",
                        rotation=90, ha="center", va="bottom", fontsize=9)
    ax.set_xticks(range(len(models)), [wrap(model_label(m), 14) for m in models])
    colour_tick_labels(ax, models)
    ax.set_xlim(-0.6, len(models) - 0.4)
    ax.set_ylabel(f"{what} time per fold (s)" + (", log scale" if log else ""))
    ax.set_title(f"{what.capitalize()} (fit)" if key == "fit_seconds" else f"{what.capitalize()} on the test fold")
    ax.grid(axis="y", color="0.9", which="major", zorder=0)
    ax.set_axisbelow(True)


def figure_timings(results: Mapping[str, Mapping[str, Any]]) -> Figure:
    """Figure of :func:`plot_timings` (not saved)."""
    splits = [s for s in results if results[s]]
    models = results_models(results)
    if not models:
        raise ValueError("plot_timings: results hold no model")
    with matplotlib.rc_context(STYLE):
        fig = new_figure(figsize=(max(9.0, 2.4 * len(models) + 3.0), 4.8), layout="constrained")
        for ax, (key, what) in zip(fig.subplots(1, 2), _PANELS):
            _draw_panel(ax, results, splits, models, key, what)
        if len(splits) > 1:
            fig.legend(handles=legend_proxies(splits, "", False), loc="outside lower center",
                       ncols=len(splits), frameon=False)
        fig.suptitle("Wall-clock time per model (total over folds / number of folds)")
    return fig


def plot_timings(results: Mapping[str, Mapping[str, Any]], stem: Path) -> list[Path]:
    """Training and prediction time per model in seconds per fold (total / number of folds),
    two panels of grouped bars (one bar per split), log scale when the range is wide.

    ``results`` as for :func:`mmdelm.report.figures.table1.plot_table1`, with ``fit_seconds``
    and ``predict_seconds`` (totals over folds) per model.
    """
    return save_figure(figure_timings(results), stem)
