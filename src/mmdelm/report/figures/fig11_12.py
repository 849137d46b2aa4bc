"""Figs. 11 and 12: one-parameter slices of the sweep, accuracy against n_hidden at a fixed
lambda (Fig. 11) and against lambda at a fixed n_hidden (Fig. 12).

One line per model of one split (``split=None``: ``"image"`` if present, else the first), mean
+- std over folds as error bars and a band, each model's best point starred. A fixed value that
the sweep lacks falls back to the nearest one (log distance for lambda); the title says so.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

from mmdelm.evaluation.sweep_analysis import best_row, fixed_slice, model_order, select, sweep_summary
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

_STAR = {"marker": "*", "color": "#FFD700", "markeredgecolor": "black", "linestyle": "none"}
_MAX_TICKS = 12


def _draw_model(ax: Axes, rows: pd.DataFrame, model: str, vary: str) -> list[Line2D]:
    """One model's line, band and best star; its two legend entries."""
    r = rows[rows["model"] == model].sort_values(vary)
    x = r[vary].to_numpy(dtype=float)
    mean = r["accuracy_mean"].to_numpy(dtype=float)
    std = np.nan_to_num(r["accuracy_std"].to_numpy(dtype=float))
    colour = model_colour(model)
    ax.fill_between(x, mean - std, mean + std, color=colour, alpha=0.18, linewidth=0, zorder=1)
    ax.errorbar(x, mean, yerr=std, color=colour, marker="o", markersize=5, linewidth=1.6,
                capsize=3, elinewidth=1.0, zorder=3)
    best = best_row(r)
    bx = float(best[vary])
    ax.plot([bx], [best["accuracy_mean"]], markersize=17, markeredgewidth=0.9, zorder=5, **_STAR)
    where = f"$\\lambda$ = {pow10_label(bx)}" if vary == "lambda" else f"$n_h$ = {int(bx)}"
    return [
        Line2D([], [], color=colour, marker="o", linewidth=1.6,
               label=f"{model_label(model)}: mean \u00b1 std over {n_folds_text(r)}"),
        Line2D([], [], markersize=13, **_STAR,
               label=f"best: {best['accuracy_mean']:.2f} \u00b1 {best['accuracy_std']:.2f} % at {where}"),
    ]


def _lambda_axis(ax: Axes, xs: np.ndarray) -> None:
    """Log x axis with ticks 10^k only (at most about 12 of them)."""
    ax.set_xscale("log")
    exps = np.log10(xs[xs > 0])
    if exps.size:
        lo, hi = math.floor(exps.min()), math.ceil(exps.max())
        step = max(1, math.ceil((hi - lo + 1) / _MAX_TICKS))
        ax.xaxis.set_major_locator(FixedLocator([10.0**k for k in range(lo, hi + 1, step)]))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: pow10_label(v)))
        ax.xaxis.set_minor_locator(NullLocator())
        if hi == lo:
            ax.set_xlim(10.0 ** (lo - 1), 10.0 ** (hi + 1))
    ax.set_xlabel("regularisation $\\lambda$ (log scale)")


def _n_hidden_axis(ax: Axes, xs: np.ndarray) -> None:
    """Linear x axis with a tick at each grid value (thinned beyond 12)."""
    ticks = list(xs) if len(xs) <= _MAX_TICKS else thin_ticks(xs, _MAX_TICKS)
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    if len(xs) == 1:
        ax.set_xlim(xs[0] * 0.5, xs[0] * 1.5)
    ax.set_xlabel("number of hidden nodes $n_h$")


def _slice_figure(rows: pd.DataFrame, split: str, vary: str, fixed_text: str, title: str) -> Figure:
    """Accuracy against ``vary`` ("n_hidden" or "lambda"), one line per model."""
    with matplotlib.rc_context(STYLE):
        fig = new_figure(figsize=(7.4, 4.8), layout="constrained")
        ax = fig.add_subplot()
        handles = []
        for model in model_order(rows["model"]):
            handles += _draw_model(ax, rows, model, vary)
        xs = np.array(sorted(set(rows[vary].astype(float))))
        (_lambda_axis if vary == "lambda" else _n_hidden_axis)(ax, xs)
        ax.set_ylabel("test accuracy (%)")
        ax.margins(y=0.08)
        ax.grid(color="0.9")
        ax.set_axisbelow(True)
        # Below the axes, so it can never hide a point.
        fig.legend(handles=handles, loc="outside lower center", ncols=2, frameon=False)
        ax.set_title(f"{title}\n{split_label(split)} CV; {fixed_text}")
    return fig


def _slice_title(models: Sequence[str], fig_name: str, what: str) -> str:
    who = f" {model_label(models[0])}" if len(models) == 1 else ""
    return f"{fig_name}:{who} test accuracy vs. {what}"


def figure_fig11(sweep: pd.DataFrame, fixed_lam: float, split: str | None = None) -> Figure:
    """Figure of :func:`plot_fig11` (not saved)."""
    rows, split, _ = select(sweep_summary(sweep), None, split, one_model=False)
    rows, lam = fixed_slice(rows, "lambda", fixed_lam)
    fixed = f"$\\lambda$ = {pow10_label(lam)}"
    if not math.isclose(lam, float(fixed_lam), rel_tol=1e-9):
        fixed += f" (nearest in the sweep to the requested {pow10_label(float(fixed_lam))})"
    return _slice_figure(rows, split, "n_hidden", fixed, _slice_title(model_order(rows["model"]), "Fig. 11", "$n_h$"))


def plot_fig11(sweep: pd.DataFrame, fixed_lam: float, stem: Path, split: str | None = None) -> list[Path]:
    """Fig. 11: accuracy (%) against n_hidden at lambda == ``fixed_lam`` (the nearest lambda in
    the sweep, in log distance, if absent; the title says which), mean +- std over folds as error
    bars and a band, one line per model, the best point starred."""
    return save_figure(figure_fig11(sweep, fixed_lam, split), stem)


def figure_fig12(sweep: pd.DataFrame, fixed_n_hidden: int, split: str | None = None) -> Figure:
    """Figure of :func:`plot_fig12` (not saved)."""
    rows, split, _ = select(sweep_summary(sweep), None, split, one_model=False)
    rows, nh = fixed_slice(rows, "n_hidden", fixed_n_hidden)
    fixed = f"$n_h$ = {int(nh)}"
    if int(nh) != int(fixed_n_hidden):
        fixed += f" (nearest in the sweep to the requested {int(fixed_n_hidden)})"
    return _slice_figure(rows, split, "lambda", fixed,
                         _slice_title(model_order(rows["model"]), "Fig. 12", "$\\lambda$"))


def plot_fig12(sweep: pd.DataFrame, fixed_n_hidden: int, stem: Path, split: str | None = None) -> list[Path]:
    """Fig. 12: accuracy (%) against lambda (log axis, ticks 10^k) at n_hidden ==
    ``fixed_n_hidden`` (nearest if absent; the title says which), mean +- std over folds, one
    line per model, the best point starred."""
    return save_figure(figure_fig12(sweep, fixed_n_hidden, split), stem)


def slice_tables(sweep: pd.DataFrame, fixed_lam: float, fixed_n_hidden: int) -> dict[str, pd.DataFrame]:
    """The data of Figs. 11 and 12 for ``dvc plots`` (``reports/plots/<name>.csv``): the sweep
    summary rows of every model and split at the fixed lambda and at the fixed n_hidden (the
    nearest values in the sweep, as in the figures), with a ``log10_lambda`` column."""
    summary = sweep_summary(sweep)
    tables = {
        "fig11_accuracy_vs_n_hidden": fixed_slice(summary, "lambda", fixed_lam)[0],
        "fig12_accuracy_vs_lambda": fixed_slice(summary, "n_hidden", fixed_n_hidden)[0],
    }
    return {name: rows.assign(log10_lambda=np.log10(rows["lambda"])) for name, rows in tables.items()}
