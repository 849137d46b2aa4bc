"""Regime figure (beyond the paper): accuracy against lambda at one n_h, for the full data set and
for a quarter of its objects side by side, each curve labelled with its training rectangles per
fold N, so the effect of n_h > N (nearly unregularised layers interpolating the training rows)
is visible next to the paper's regime n_h < N."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from mmdelm.evaluation.sweep_analysis import sweep_summary
from mmdelm.report.figures.style import model_label, new_figure, pow10_label, save_figure

_COLOURS = ("#0072B2", "#D55E00")  # full data, subset


def regime_curves(sweep: pd.DataFrame, regime: pd.DataFrame, n_train_full: int) -> list[tuple[str, pd.DataFrame]]:
    """(legend label, summary rows sorted by lambda) of the full data and of the subset, at the
    subset's n_h and model, image-wise. ``regime``: rows of the regime stage (with
    ``train_rectangles``); ``n_train_full``: training rectangles per fold of the full data."""
    model, n_hidden = str(regime["model"].iloc[0]), int(regime["n_hidden"].iloc[0])
    curves = []
    for rows, n_train in ((sweep, n_train_full), (regime, int(regime["train_rectangles"].iloc[0]))):
        summary = sweep_summary(rows)
        summary = summary[(summary["model"] == model) & (summary["n_hidden"] == n_hidden)
                          & (summary["split"] == "image")].sort_values("lambda")
        curves.append((f"N = {n_train} training rectangles per fold (n_h / N = {n_hidden / n_train:.2f})", summary))
    return curves


def figure_regime(sweep: pd.DataFrame, regime: pd.DataFrame, n_train_full: int) -> Figure:
    curves = regime_curves(sweep, regime, n_train_full)
    model, n_hidden = str(regime["model"].iloc[0]), int(regime["n_hidden"].iloc[0])
    fig = new_figure(figsize=(7.0, 4.2))
    ax = fig.add_subplot(1, 1, 1)
    for (label, rows), colour in zip(curves, _COLOURS):
        if rows.empty:
            continue
        x = np.log10(rows["lambda"].to_numpy(dtype=float))
        y, err = rows["accuracy_mean"].to_numpy(), rows["accuracy_std"].to_numpy()
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3, color=colour, label=label)
        ax.fill_between(x, y - err, y + err, color=colour, alpha=0.12, linewidth=0)
    ticks = sorted({float(v) for _, rows in curves for v in rows["lambda"]})
    ax.set_xticks(np.log10(ticks))
    ax.set_xticklabels([pow10_label(v) for v in ticks])
    ax.set_xlabel("lambda (every layer)")
    ax.set_ylabel("accuracy (%), mean +- std over folds")
    ax.set_title(f"{model_label(model)}, n_h = {n_hidden}: hidden nodes against training samples")
    ax.legend(loc="lower left", fontsize=9)
    ax.grid(True, alpha=0.3)
    return fig


def plot_regime(sweep: pd.DataFrame, regime: pd.DataFrame, n_train_full: int, stem: Path) -> list[Path]:
    return save_figure(figure_regime(sweep, regime, n_train_full), stem)


def regime_paragraph(sweep: pd.DataFrame, regime: pd.DataFrame, n_train_full: int) -> str:
    """What the figure shows, in numbers (markdown)."""
    n_hidden = int(regime["n_hidden"].iloc[0])
    parts = []
    for label, rows in regime_curves(sweep, regime, n_train_full):
        if rows.empty:
            continue
        first, last = rows.iloc[0], rows.iloc[-1]
        parts.append(f"with {label.split(' (')[0]} it goes from {first['accuracy_mean']:.2f} % at lambda = "
                     f"{first['lambda']:g} to {last['accuracy_mean']:.2f} % at lambda = {last['lambda']:g}")
    return (f"Every ELM-AE layer solves for its output weights from the N training rows of a fold. With "
            f"n_h hidden nodes and n_h > N the system is underdetermined: for a large lambda (little "
            f"regularisation) the layer interpolates the training rows and the test rows' codes degrade, "
            f"so accuracy falls with lambda; with n_h < N (the paper's regime: about 6,400 training "
            f"rectangles per fold on Cornell, n_h <= 5000) it stays flat. At n_h = {n_hidden}, "
            + "; ".join(parts) + ".")
