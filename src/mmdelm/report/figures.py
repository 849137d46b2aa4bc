"""The paper's result figures: Table 1 as bars, timings, Figs. 9-12 (sections 5.2-5.3).

Every ``plot_*`` function writes ``<stem>.png`` (150 dpi) and ``<stem>.svg`` atomically and
returns the written paths. Figures are drawn on a bare :class:`~matplotlib.figure.Figure` with
an Agg canvas (no pyplot, no global figure state, no display needed); the style (font sizes,
SVG text kept as text, reproducible SVG ids) is applied per figure with ``rc_context``.

Conventions shared by all figures:

- one fixed colour per model key (:data:`MODEL_COLOURS`), labels from
  :data:`~mmdelm.evaluation.table1.MODEL_LABELS`;
- accuracies are shown in percent; the sweep frames carry fractions (0..1);
- the standard deviation over folds is the population one (``ddof=0``), as in
  :func:`~mmdelm.evaluation.table1.summarise_folds`;
- lambda is always on a log scale with ticks ``10^k``.

Sweep frames are the tidy rows of :mod:`mmdelm.evaluation.results` (model, n_hidden, lambda,
lambda_ae, split, fold, accuracy, fit_seconds, predict_seconds). The sweep figures take one
split (``split=None``: ``"image"`` if present, else the first); Fig. 10 takes one model
(``model=None``: ``"mm_delm"`` if present, else the first); Figs. 11-12 draw one line per model.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.colors as mcolors
import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.cm import ScalarMappable
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

import mpl_toolkits.mplot3d  # noqa: F401  (registers the "3d" projection)

from mmdelm.evaluation.table1 import MODEL_LABELS, PAPER_TABLE1
from mmdelm.io import atomic_path

#: One colour per model key, the same in every figure (Okabe-Ito, colour-blind safe).
MODEL_COLOURS: dict[str, str] = {
    "rgb": "#D55E00",  # vermillion
    "depth": "#009E73",  # bluish green
    "shallow_fusion": "#CC79A7",  # reddish purple
    "mm_delm": "#0072B2",  # blue
}
_EXTRA_COLOURS = ("#E69F00", "#56B4E9", "#7F7F7F", "#8C564B", "#F0E442")

#: Verdict colours of Fig. 9 (as in :mod:`mmdelm.report.contact_sheet`: green graspable, red not).
GRASPABLE_COLOUR = "#00E000"
NOT_GRASPABLE_COLOUR = "#FF2020"
WRONG_MARKER_COLOUR = "#FFE000"

SPLIT_LABELS = {"image": "image-wise", "object": "object-wise"}
PNG_DPI = 150

_STYLE = {
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "legend.fontsize": 9,
    "figure.titlesize": 12,
    "svg.fonttype": "none",  # keep text as <text> (searchable, smaller files)
    "svg.hashsalt": "mmdelm-figures",  # reproducible element ids
    "axes.spines.top": False,
    "axes.spines.right": False,
}

_SUMMARY_KEYS = ["model", "split", "n_hidden", "lambda"]
_SWEEP_COLUMNS = ["model", "n_hidden", "lambda", "split", "fold", "accuracy"]


# --------------------------------------------------------------------------------------------
# Helpers: colours, labels, saving
# --------------------------------------------------------------------------------------------


def model_colour(model: str) -> str:
    """The fixed colour of ``model`` (a stable extra colour for unknown keys)."""
    if model in MODEL_COLOURS:
        return MODEL_COLOURS[model]
    return _EXTRA_COLOURS[sum(map(ord, model)) % len(_EXTRA_COLOURS)]


def model_label(model: str) -> str:
    return MODEL_LABELS.get(model, model)


def _model_order(models: Iterable[str]) -> list[str]:
    """Table 1's order (rgb, depth, shallow fusion, MM-DELM), then other names as given."""
    models = list(dict.fromkeys(models))
    known = [m for m in MODEL_LABELS if m in models]
    return known + [m for m in models if m not in MODEL_LABELS]


def _split_label(split: str) -> str:
    return SPLIT_LABELS.get(split, f"{split}-wise")


def _lighter(colour: str, amount: float = 0.5) -> tuple[float, float, float]:
    rgb = np.asarray(mcolors.to_rgb(colour))
    return tuple(rgb + (1.0 - rgb) * amount)


def pow10_label(value: float) -> str:
    """Mathtext label of a positive number as a power of ten: ``10^3``, ``2.5x10^3``."""
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        return f"{value:g}"
    exponent = math.log10(value)
    k = round(exponent)
    if abs(exponent - k) < 1e-9:
        return f"$10^{{{k}}}$"
    k = math.floor(exponent)
    mantissa = value / 10.0**k
    return f"${mantissa:.3g}\\times10^{{{k}}}$"


def _new_figure(**kwargs: Any) -> Figure:
    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def _stem_path(stem: Path, suffix: str) -> Path:
    # with_name, not with_suffix: a stem such as "fig10.surface" keeps its dot.
    stem = Path(stem)
    return stem.with_name(stem.name + suffix)


def save_figure(fig: Figure, stem: Path) -> list[Path]:
    """Write ``fig`` as ``<stem>.png`` (150 dpi) and ``<stem>.svg`` atomically; the paths."""
    written = []
    with matplotlib.rc_context(_STYLE):
        for suffix, fmt in ((".png", "png"), (".svg", "svg")):
            target = _stem_path(stem, suffix)
            with atomic_path(target) as tmp:
                fig.savefig(
                    tmp, format=fmt, dpi=PNG_DPI, bbox_inches="tight", pad_inches=0.08,
                    metadata={"Date": None} if fmt == "svg" else None,
                )
            written.append(target)
    return written


# --------------------------------------------------------------------------------------------
# Sweep tables
# --------------------------------------------------------------------------------------------


def _check_sweep(sweep: pd.DataFrame) -> pd.DataFrame:
    if not isinstance(sweep, pd.DataFrame):
        raise TypeError(f"sweep must be a pandas DataFrame, got {type(sweep).__name__}")
    missing = [c for c in _SWEEP_COLUMNS if c not in sweep.columns]
    if missing:
        raise ValueError(f"sweep lacks columns {missing}")
    acc = pd.to_numeric(sweep["accuracy"], errors="coerce")
    if (acc > 1.0 + 1e-9).any() or (acc < -1e-9).any():
        raise ValueError("sweep accuracy must be a fraction in [0, 1] (got values outside it; percent?)")
    return sweep


def sweep_summary(sweep: pd.DataFrame) -> pd.DataFrame:
    """One row per (model, split, n_hidden, lambda), sorted: ``accuracy_mean`` and
    ``accuracy_std`` (percent; population std over folds), ``n_folds``, ``fit_seconds_mean``
    and ``predict_seconds_mean`` (seconds per fold). Folds with a missing accuracy are left out."""
    sweep = _check_sweep(sweep)
    frame = sweep.assign(
        n_hidden=sweep["n_hidden"].astype(np.int64),
        **{"lambda": sweep["lambda"].astype(np.float64)},
        accuracy=100.0 * pd.to_numeric(sweep["accuracy"], errors="coerce"),
    )
    for col in ("fit_seconds", "predict_seconds"):
        frame[col] = pd.to_numeric(frame[col], errors="coerce") if col in frame else np.nan
    frame = frame[frame["accuracy"].notna()]
    grouped = frame.groupby(_SUMMARY_KEYS, sort=False)
    out = pd.DataFrame({
        "accuracy_mean": grouped["accuracy"].mean(),
        "accuracy_std": grouped["accuracy"].std(ddof=0),
        "n_folds": grouped["accuracy"].size().astype(np.int64),
        "fit_seconds_mean": grouped["fit_seconds"].mean(),
        "predict_seconds_mean": grouped["predict_seconds"].mean(),
    }).reset_index()
    columns = _SUMMARY_KEYS + ["accuracy_mean", "accuracy_std", "n_folds", "fit_seconds_mean",
                               "predict_seconds_mean"]
    if out.empty:
        return pd.DataFrame({c: pd.Series(dtype=object if c in ("model", "split") else float)
                             for c in columns})
    order = {m: i for i, m in enumerate(_model_order(out["model"]))}
    out = out.assign(_order=out["model"].map(order))
    out = out.sort_values(["_order", "split", "n_hidden", "lambda"], kind="stable")
    return out.drop(columns="_order")[columns].reset_index(drop=True)


def _best_row(summary: pd.DataFrame) -> pd.Series:
    """Highest mean accuracy; ties: smaller std, then fewer hidden nodes, then smaller lambda."""
    ranked = summary.sort_values(
        ["accuracy_mean", "accuracy_std", "n_hidden", "lambda"],
        ascending=[False, True, True, True], kind="stable",
    )
    return ranked.iloc[0]


def best_point(sweep: pd.DataFrame, model: str | None = None, split: str | None = None) -> dict:
    """``{"n_hidden", "lambda", "accuracy_mean", "accuracy_std"}`` (percent) of the grid point
    with the highest mean accuracy over folds (ties: smaller std, then smaller n_hidden, then
    smaller lambda). ``model``/``split`` restrict the search (None: all rows)."""
    summary = sweep_summary(sweep)
    if model is not None:
        summary = summary[summary["model"] == model]
    if split is not None:
        summary = summary[summary["split"] == split]
    if summary.empty:
        raise ValueError("best_point: no grid point with an accuracy")
    row = _best_row(summary)
    return {
        "n_hidden": int(row["n_hidden"]),
        "lambda": float(row["lambda"]),
        "accuracy_mean": float(row["accuracy_mean"]),
        "accuracy_std": float(row["accuracy_std"]),
    }


def _select(summary: pd.DataFrame, model: str | None, split: str | None, one_model: bool):
    """Rows of one split (and, if ``one_model``, one model); the chosen split and model."""
    if summary.empty:
        raise ValueError("the sweep has no rows with an accuracy")
    splits = list(dict.fromkeys(summary["split"]))
    if split is None:
        split = "image" if "image" in splits else splits[0]
    elif split not in splits:
        raise ValueError(f"split {split!r} not in the sweep (has {splits})")
    rows = summary[summary["split"] == split]
    models = _model_order(rows["model"])
    if model is not None:
        if model not in models:
            raise ValueError(f"model {model!r} not in the sweep's {split} rows (has {models})")
        rows = rows[rows["model"] == model]
    elif one_model:
        model = "mm_delm" if "mm_delm" in models else models[0]
        rows = rows[rows["model"] == model]
    return rows, split, model


def _nearest(values: Sequence[float], target: float, log: bool) -> float:
    values = np.asarray(sorted(set(float(v) for v in values)))
    if log and target > 0 and (values > 0).all():
        distance = np.abs(np.log10(values) - math.log10(target))
    else:
        distance = np.abs(values - float(target))
    return float(values[int(np.argmin(distance))])  # ties: the smaller value (sorted, argmin first)


def _n_folds_text(rows: pd.DataFrame) -> str:
    counts = sorted(set(int(n) for n in rows["n_folds"]))
    if len(counts) == 1:
        return f"{counts[0]} fold" + ("s" if counts[0] != 1 else "")
    return f"{counts[0]}-{counts[-1]} folds"


# --------------------------------------------------------------------------------------------
# Table 1 and timings
# --------------------------------------------------------------------------------------------


def _results_models(results: Mapping[str, Mapping[str, Any]]) -> list[str]:
    return _model_order(m for models in results.values() for m in models)


def _wrap(label: str, width: int = 16) -> str:
    return "\n".join(textwrap.wrap(label, width, break_on_hyphens=False)) or label


def _split_style(index: int, colour: str) -> dict[str, Any]:
    """Bar style of the ``index``-th split: solid for the first, lighter and hatched after."""
    if index == 0:
        return {"color": colour, "edgecolor": "0.15", "hatch": None}
    hatches = ("//", "..", "\\\\", "++")
    return {"color": _lighter(colour, 0.45), "edgecolor": "0.15", "hatch": hatches[(index - 1) % len(hatches)]}


_PAPER_STYLE = {"color": "0.86", "edgecolor": "0.35", "hatch": "xx"}


def _legend_proxies(splits: Sequence[str], what: str, with_paper: bool) -> list[Patch]:
    grey = "#6E6E6E"
    handles = []
    for i, split in enumerate(splits):
        style = _split_style(i, grey)
        handles.append(Patch(facecolor=style["color"], edgecolor=style["edgecolor"], hatch=style["hatch"],
                             label=f"ours, {_split_label(split)} CV {what}"))
    if with_paper:
        handles.append(Patch(facecolor=_PAPER_STYLE["color"], edgecolor=_PAPER_STYLE["edgecolor"],
                             hatch=_PAPER_STYLE["hatch"], label="paper, Table 1 (image-wise)"))
    return handles


def _colour_tick_labels(ax, models: Sequence[str]) -> None:
    for tick, model in zip(ax.get_xticklabels(), models):
        tick.set_color(model_colour(model))
        tick.set_fontweight("bold")


def figure_table1(results: Mapping[str, Mapping[str, Any]]) -> Figure:
    """Figure of :func:`plot_table1` (not saved)."""
    splits = [s for s in results if results[s]]
    models = _results_models(results)
    if not models:
        raise ValueError("plot_table1: results hold no model")
    paper_models = [m for m in models if m in PAPER_TABLE1]
    n_bars = len(splits) + (1 if paper_models else 0)
    width = 0.8 / n_bars
    x = np.arange(len(models), dtype=float)

    with matplotlib.rc_context(_STYLE):
        fig = _new_figure(figsize=(max(6.5, 1.6 * len(models) + 2.5), 5.0), layout="constrained")
        ax = fig.add_subplot()
        tops, bottoms, labels = [], [], []
        for j, split in enumerate(splits):
            for i, model in enumerate(models):
                row = results[split].get(model)
                if row is None:
                    continue
                acc = row["accuracy"]
                mean, std = float(acc["mean"]), float(acc.get("std", 0.0) or 0.0)
                xpos = x[i] - 0.4 + width * (j + 0.5)
                style = _split_style(j, model_colour(model))
                ax.bar(xpos, mean, width, color=style["color"], edgecolor=style["edgecolor"],
                       hatch=style["hatch"], linewidth=0.8, zorder=2)
                ax.errorbar(xpos, mean, yerr=std, fmt="none", ecolor="0.1", elinewidth=1.2, capsize=4, zorder=3)
                tops.append(mean + std)
                bottoms.append(mean - std)
                labels.append((xpos, mean + std, f"{mean:.2f} \u00b1 {std:.2f}"))
        if paper_models:
            for i, model in enumerate(models):
                if model not in PAPER_TABLE1:
                    continue
                value = PAPER_TABLE1[model]
                xpos = x[i] - 0.4 + width * (n_bars - 0.5)
                ax.bar(xpos, value, width, linewidth=0.8, zorder=2, **_PAPER_STYLE)
                tops.append(value)
                bottoms.append(value)
                labels.append((xpos, value, f"{value:.2f}"))

        lo_data, hi_data = min(bottoms), max(tops)
        zoomed = lo_data > 50.0
        if zoomed:
            span = max(hi_data - lo_data, 2.0)
            bottom = max(0.0, 5.0 * math.floor((lo_data - 0.35 * span) / 5.0))
        else:
            bottom = 0.0
        # Head-room for the vertical value labels above the bars.
        top = hi_data + 0.32 * (hi_data - bottom)
        ax.set_ylim(bottom, top)
        for xpos, y, text in labels:
            ax.annotate(text, (xpos, y), xytext=(0, 3), textcoords="offset points", rotation=90,
                        ha="center", va="bottom", fontsize=9)
        ticks = [t for t in ax.get_yticks() if bottom <= t <= min(top, 100.0) + 1e-9]
        ax.yaxis.set_major_locator(FixedLocator(ticks))
        ax.set_xticks(x, [_wrap(model_label(m)) for m in models])
        _colour_tick_labels(ax, models)
        ax.set_xlim(-0.6, len(models) - 0.4)
        ylabel = "accuracy (%)"
        if zoomed and bottom > 0:
            ylabel += f"\n(axis starts at {bottom:g} %, not 0)"
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", color="0.9", zorder=0)
        ax.set_axisbelow(True)
        n_folds = sorted({len(r["accuracy"].get("folds", {})) for s in splits for r in results[s].values()})
        folds_text = f"{n_folds[0]}-fold" if len(n_folds) == 1 and n_folds[0] else "k-fold"
        ax.set_title(f"Table 1: grasp recognition accuracy per modality\n"
                     f"ours: mean \u00b1 std over {folds_text} cross-validation; paper: its Table 1")
        fig.legend(handles=_legend_proxies(splits, "(mean \u00b1 std)", bool(paper_models)),
                   loc="outside lower center", ncols=min(3, n_bars), frameon=False)
    return fig


def plot_table1(results: dict, stem: Path) -> list[Path]:
    """Table 1 as grouped bars: per model, ours (mean with a std error bar, one bar per split in
    ``results``) beside the paper's number (grey, hatched); value labels on the bars.

    ``results[split][model]`` = ``{"accuracy": {"mean": %, "std": %, "folds": {...}}, ...}``.
    """
    return save_figure(figure_table1(results), stem)


def _per_fold(row: Mapping[str, Any], key: str) -> float:
    n = max(1, len(row["accuracy"].get("folds", {})) or 1)
    return float(row[key]) / n


def _format_seconds(value: float) -> str:
    if value >= 100:
        return f"{value:.0f} s"
    if value >= 1:
        return f"{value:.1f} s"
    if value >= 0.01:
        return f"{value:.2f} s"
    if value > 0:
        return f"{value * 1000:.2g} ms"
    return "0 s"


def figure_timings(results: Mapping[str, Mapping[str, Any]]) -> Figure:
    """Figure of :func:`plot_timings` (not saved)."""
    splits = [s for s in results if results[s]]
    models = _results_models(results)
    if not models:
        raise ValueError("plot_timings: results hold no model")
    width = 0.8 / max(1, len(splits))
    x = np.arange(len(models), dtype=float)
    panels = (("fit_seconds", "training"), ("predict_seconds", "prediction"))
    with matplotlib.rc_context(_STYLE):
        fig = _new_figure(figsize=(max(9.0, 2.4 * len(models) + 3.0), 4.8), layout="constrained")
        axes = fig.subplots(1, 2)
        for ax, (key, what) in zip(axes, panels):
            values = []
            for j, split in enumerate(splits):
                for i, model in enumerate(models):
                    row = results[split].get(model)
                    if row is None or key not in row:
                        continue
                    value = _per_fold(row, key)
                    xpos = x[i] - 0.4 + width * (j + 0.5)
                    style = _split_style(j, model_colour(model))
                    ax.bar(xpos, value, width, color=style["color"], edgecolor=style["edgecolor"],
                           hatch=style["hatch"], linewidth=0.8, zorder=2)
                    values.append((xpos, value))
            positive = [v for _, v in values if v > 0]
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
            ax.set_xticks(x, [_wrap(model_label(m), 14) for m in models])
            _colour_tick_labels(ax, models)
            ax.set_xlim(-0.6, len(models) - 0.4)
            ax.set_ylabel(f"{what} time per fold (s)" + (", log scale" if log else ""))
            ax.set_title(f"{what.capitalize()} (fit)" if key == "fit_seconds" else
                         f"{what.capitalize()} on the test fold")
            ax.grid(axis="y", color="0.9", which="major", zorder=0)
            ax.set_axisbelow(True)
        if len(splits) > 1:
            fig.legend(handles=_legend_proxies(splits, "", False), loc="outside lower center",
                       ncols=len(splits), frameon=False)
        fig.suptitle("Wall-clock time per model (total over folds / number of folds)")
    return fig


def plot_timings(results: dict, stem: Path) -> list[Path]:
    """Training and prediction time per model in seconds per fold (total / number of folds),
    two panels of grouped bars (one bar per split), log scale when the range is wide."""
    return save_figure(figure_timings(results), stem)


# --------------------------------------------------------------------------------------------
# Fig. 10: accuracy over the n_hidden x lambda grid
# --------------------------------------------------------------------------------------------


def _grid(rows: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lambdas, n_hiddens, mean accuracy % [lambda, n_hidden], NaN where missing)."""
    lams = np.array(sorted(set(rows["lambda"].astype(float))))
    nhs = np.array(sorted(set(rows["n_hidden"].astype(int))))
    table = rows.pivot_table(index="lambda", columns="n_hidden", values="accuracy_mean", aggfunc="mean")
    table = table.reindex(index=lams, columns=nhs)
    return lams, nhs, table.to_numpy(dtype=float)


def _thin_ticks(values: Sequence[float], max_ticks: int) -> list[float]:
    """Every k-th value so that at most ``max_ticks`` remain (always the first)."""
    values = list(values)
    step = max(1, math.ceil(len(values) / max_ticks))
    return values[::step]


def _norm(acc: np.ndarray) -> mcolors.Normalize:
    finite = acc[np.isfinite(acc)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 100.0)
    if hi - lo < 1e-9:
        lo, hi = lo - 0.5, hi + 0.5
    return mcolors.Normalize(lo, hi)


_CMAP = "viridis"


def _fig10_title(model: str, split: str, rows: pd.DataFrame) -> str:
    return (f"Fig. 10: {model_label(model)} test accuracy vs. $n_h$ and $\\lambda$\n"
            f"({_split_label(split)} CV, mean over {_n_folds_text(rows)})")


def figure_fig10_surface(sweep: pd.DataFrame, model: str | None = None, split: str | None = None) -> Figure:
    """Panel (a) of :func:`plot_fig10`: the 3-D surface (lines for a 1-row/1-column grid)."""
    rows, split, model = _select(sweep_summary(sweep), model, split, one_model=True)
    lams, nhs, acc = _grid(rows)
    loglam = np.log10(lams)
    norm = _norm(acc)
    cmap = matplotlib.colormaps[_CMAP]
    best = _best_row(rows)
    with matplotlib.rc_context(_STYLE):
        fig = _new_figure(figsize=(7.4, 6.0))
        ax = fig.add_subplot(projection="3d")
        X, Y = np.meshgrid(nhs, loglam)
        finite = np.isfinite(acc)
        if len(lams) >= 2 and len(nhs) >= 2:
            # Missing cells: their quads are left out (masked), the measured points still shown.
            Z = np.ma.masked_invalid(acc)
            ax.plot_surface(X, Y, Z, cmap=cmap, norm=norm, rstride=1, cstride=1, linewidth=0.3,
                            edgecolor="0.25", antialiased=True, alpha=0.92)
        else:
            # A single row or column: lines through the points instead of a surface.
            if len(lams) == 1:
                ax.plot(nhs, np.full(len(nhs), loglam[0]), acc[0], color=model_colour(model), linewidth=1.5)
            else:
                ax.plot(np.full(len(lams), nhs[0]), loglam, acc[:, 0], color=model_colour(model), linewidth=1.5)
        if not finite.all() or min(len(lams), len(nhs)) < 2:
            # Measured points, so that cells without a complete quad still show.
            ax.scatter(X[finite], Y[finite], acc[finite], c=acc[finite], cmap=cmap, norm=norm, s=16,
                       edgecolors="0.2", linewidths=0.4, depthshade=False)
        ax.scatter([best["n_hidden"]], [math.log10(best["lambda"])], [best["accuracy_mean"]], marker="*",
                   s=240, color="#FFD700", edgecolors="black", linewidths=0.8, depthshade=False, zorder=10)
        ax.xaxis.set_major_locator(FixedLocator(_thin_ticks(nhs, 6)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_major_locator(FixedLocator(_thin_ticks(loglam, 6)))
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
        mappable = ScalarMappable(norm=norm, cmap=cmap)
        cbar = fig.colorbar(mappable, ax=ax, shrink=0.62, pad=0.10)
        cbar.set_label("mean test accuracy (%)")
        note = (f"star: best, {best['accuracy_mean']:.2f} \u00b1 {best['accuracy_std']:.2f} % at "
                f"$n_h$ = {int(best['n_hidden'])}, $\\lambda$ = {pow10_label(best['lambda'])}")
        if not finite.all():
            note += "; dots: computed points"
        fig.suptitle(_fig10_title(model, split, rows) + "\n" + note, y=0.93)
    return fig


def figure_fig10_heatmap(sweep: pd.DataFrame, model: str | None = None, split: str | None = None) -> Figure:
    """Panel (b) of :func:`plot_fig10`: the heatmap with the value in each cell."""
    rows, split, model = _select(sweep_summary(sweep), model, split, one_model=True)
    lams, nhs, acc = _grid(rows)
    norm = _norm(acc)
    cmap = matplotlib.colormaps[_CMAP].with_extremes(bad="white")
    best = _best_row(rows)
    with matplotlib.rc_context(_STYLE):
        fig = _new_figure(figsize=(max(5.0, 0.72 * len(nhs) + 2.6), max(3.4, 0.42 * len(lams) + 2.0)),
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
                dark = 0.299 * r + 0.587 * g + 0.114 * b < 0.5
                ax.text(j, i, f"{value:.1f}", ha="center", va="center", fontsize=9,
                        color="white" if dark else "black")
        bi = int(np.searchsorted(lams, best["lambda"]))
        bj = int(np.searchsorted(nhs, best["n_hidden"]))
        ax.add_patch(Rectangle((bj - 0.5, bi - 0.5), 1, 1, fill=False, edgecolor="red",
                                                  linewidth=2.2, zorder=5))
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
        note = (f"red box: best, {best['accuracy_mean']:.2f} \u00b1 {best['accuracy_std']:.2f} % at "
                f"$n_h$ = {int(best['n_hidden'])}, $\\lambda$ = {pow10_label(best['lambda'])}")
        if not np.isfinite(acc).all():
            note += "; blank cells: not computed"
        ax.set_title(_fig10_title(model, split, rows) + "\n" + note)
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


# --------------------------------------------------------------------------------------------
# Figs. 11 and 12: one-parameter slices
# --------------------------------------------------------------------------------------------


def _slice_figure(rows: pd.DataFrame, split: str, vary: str, fixed_text: str, title: str) -> Figure:
    """Accuracy against ``vary`` ("n_hidden" or "lambda"), one line per model."""
    log = vary == "lambda"
    models = _model_order(rows["model"])
    with matplotlib.rc_context(_STYLE):
        fig = _new_figure(figsize=(7.4, 4.8), layout="constrained")
        ax = fig.add_subplot()
        handles = []
        for model in models:
            r = rows[rows["model"] == model].sort_values(vary)
            x = r[vary].to_numpy(dtype=float)
            mean = r["accuracy_mean"].to_numpy(dtype=float)
            std = np.nan_to_num(r["accuracy_std"].to_numpy(dtype=float))
            colour = model_colour(model)
            ax.fill_between(x, mean - std, mean + std, color=colour, alpha=0.18, linewidth=0, zorder=1)
            ax.errorbar(x, mean, yerr=std, color=colour, marker="o", markersize=5, linewidth=1.6,
                        capsize=3, elinewidth=1.0, zorder=3)
            handles.append(Line2D([], [], color=colour, marker="o", linewidth=1.6,
                                  label=f"{model_label(model)}: mean \u00b1 std over {_n_folds_text(r)}"))
            best = _best_row(r)
            bx = float(best[vary])
            ax.plot([bx], [best["accuracy_mean"]], marker="*", markersize=17, color="#FFD700",
                    markeredgecolor="black", markeredgewidth=0.9, linestyle="none", zorder=5)
            where = (f"$\\lambda$ = {pow10_label(bx)}" if log else f"$n_h$ = {int(bx)}")
            handles.append(Line2D([], [], marker="*", markersize=13, color="#FFD700", markeredgecolor="black",
                                  linestyle="none",
                                  label=f"best: {best['accuracy_mean']:.2f} \u00b1 {best['accuracy_std']:.2f} % "
                                        f"at {where}"))
        xs = np.array(sorted(set(rows[vary].astype(float))))
        if log:
            ax.set_xscale("log")
            exps = np.log10(xs[xs > 0])
            if exps.size:
                lo, hi = math.floor(exps.min()), math.ceil(exps.max())
                step = max(1, math.ceil((hi - lo + 1) / 12))
                ticks = [10.0**k for k in range(lo, hi + 1, step)]
                ax.xaxis.set_major_locator(FixedLocator(ticks))
                ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: pow10_label(v)))
                ax.xaxis.set_minor_locator(NullLocator())
                if hi == lo:
                    ax.set_xlim(10.0 ** (lo - 1), 10.0 ** (hi + 1))
            ax.set_xlabel("regularisation $\\lambda$ (log scale)")
        else:
            ticks = list(xs) if len(xs) <= 12 else _thin_ticks(xs, 12)
            ax.xaxis.set_major_locator(FixedLocator(ticks))
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            if len(xs) == 1:
                ax.set_xlim(xs[0] * 0.5, xs[0] * 1.5)
            ax.set_xlabel("number of hidden nodes $n_h$")
        ax.set_ylabel("test accuracy (%)")
        ax.margins(y=0.08)
        ax.grid(color="0.9")
        ax.set_axisbelow(True)
        # Below the axes, so it can never hide a point.
        fig.legend(handles=handles, loc="outside lower center", ncols=2,
                   frameon=False)
        ax.set_title(f"{title}\n{_split_label(split)} CV; {fixed_text}")
    return fig


def _slice_title(models: Sequence[str], fig_name: str, what: str) -> str:
    who = f" {model_label(models[0])}" if len(models) == 1 else ""
    return f"{fig_name}:{who} test accuracy vs. {what}"


def figure_fig11(sweep: pd.DataFrame, fixed_lam: float, split: str | None = None) -> Figure:
    """Figure of :func:`plot_fig11` (not saved)."""
    rows, split, _ = _select(sweep_summary(sweep), None, split, one_model=False)
    lam = _nearest(rows["lambda"], float(fixed_lam), log=True)
    fixed = f"$\\lambda$ = {pow10_label(lam)}"
    if not math.isclose(lam, float(fixed_lam), rel_tol=1e-9):
        fixed += f" (nearest in the sweep to the requested {pow10_label(float(fixed_lam))})"
    rows = rows[np.isclose(rows["lambda"].astype(float), lam, rtol=1e-9)]
    return _slice_figure(rows, split, "n_hidden", fixed,
                         _slice_title(_model_order(rows["model"]), "Fig. 11", "$n_h$"))


def plot_fig11(sweep: pd.DataFrame, fixed_lam: float, stem: Path, split: str | None = None) -> list[Path]:
    """Fig. 11: accuracy (%) against n_hidden at lambda == ``fixed_lam`` (the nearest lambda in
    the sweep, in log distance, if absent; the title says which), mean +- std over folds as error
    bars and a band, one line per model, the best point starred."""
    return save_figure(figure_fig11(sweep, fixed_lam, split), stem)


def figure_fig12(sweep: pd.DataFrame, fixed_n_hidden: int, split: str | None = None) -> Figure:
    """Figure of :func:`plot_fig12` (not saved)."""
    rows, split, _ = _select(sweep_summary(sweep), None, split, one_model=False)
    nh = int(_nearest(rows["n_hidden"], float(fixed_n_hidden), log=False))
    fixed = f"$n_h$ = {nh}"
    if nh != int(fixed_n_hidden):
        fixed += f" (nearest in the sweep to the requested {int(fixed_n_hidden)})"
    rows = rows[rows["n_hidden"].astype(int) == nh]
    return _slice_figure(rows, split, "lambda", fixed,
                         _slice_title(_model_order(rows["model"]), "Fig. 12", "$\\lambda$"))


def plot_fig12(sweep: pd.DataFrame, fixed_n_hidden: int, stem: Path, split: str | None = None) -> list[Path]:
    """Fig. 12: accuracy (%) against lambda (log axis, ticks 10^k) at n_hidden ==
    ``fixed_n_hidden`` (nearest if absent; the title says which), mean +- std over folds, one
    line per model, the best point starred."""
    return save_figure(figure_fig12(sweep, fixed_n_hidden, split), stem)


# --------------------------------------------------------------------------------------------
# Fig. 9: verdicts on candidate rectangles
# --------------------------------------------------------------------------------------------

_PLATE_EDGES = ((1, 2), (3, 0))
_CLOSING_EDGES = ((0, 1), (2, 3))


def _crop_box(corners: np.ndarray, shape: tuple[int, ...], margin: float = 0.35,
              min_side: int = 60) -> tuple[int, int, int, int]:
    """Square (x0, y0, x1, y1) around the rectangles with a margin, inside the image if possible."""
    height, width = shape[:2]
    finite = corners[np.isfinite(corners).all(axis=(1, 2))]
    if finite.size == 0:
        return 0, 0, width, height
    pts = finite.reshape(-1, 2)
    (xmin, ymin), (xmax, ymax) = pts.min(axis=0), pts.max(axis=0)
    side = max(xmax - xmin, ymax - ymin)
    side = max(min_side, side * (1 + 2 * margin))
    side = min(side, max(width, height))
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2

    def span(centre: float, size: float, limit: int) -> tuple[int, int]:
        size = min(size, limit)
        lo = min(max(centre - size / 2, 0.0), limit - size)
        return int(math.floor(lo)), int(math.ceil(lo + size))

    x0, x1 = span(cx, side, width)
    y0, y1 = span(cy, side, height)
    return x0, y0, x1, y1


def _draw_verdicts(ax, corners: np.ndarray, verdicts: np.ndarray, wrong: np.ndarray | None,
                   offset: tuple[int, int], scale: float) -> None:
    lw = max(1.2, 1.6 * scale)
    for r, rect in enumerate(corners):
        if not np.isfinite(rect).all():
            continue
        pts = rect - np.asarray(offset, dtype=float)
        colour = GRASPABLE_COLOUR if verdicts[r] else NOT_GRASPABLE_COLOUR
        is_wrong = wrong is not None and bool(wrong[r])
        style = (0, (3.0, 2.0)) if is_wrong else "solid"
        # A dark under-stroke keeps the colours visible on any background.
        for edges, width in ((_PLATE_EDGES, 2.0 * lw), (_CLOSING_EDGES, lw)):
            for a, b in edges:
                seg = pts[[a, b]]
                ax.plot(seg[:, 0], seg[:, 1], color="black", linewidth=width + 1.4, solid_capstyle="butt",
                        alpha=0.55, zorder=3)
                ax.plot(seg[:, 0], seg[:, 1], color=colour, linewidth=width, linestyle=style,
                        solid_capstyle="butt", dash_capstyle="butt", zorder=4)
        if is_wrong:
            cx, cy = pts.mean(axis=0)
            ax.plot([cx], [cy], marker="X", markersize=11, color=WRONG_MARKER_COLOUR, markeredgecolor="black",
                    markeredgewidth=1.0, linestyle="none", zorder=6)


def _as_verdicts(values: Any, n: int, what: str) -> np.ndarray:
    arr = np.asarray(values).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{what}: expected {n} verdicts, got shape {np.asarray(values).shape}")
    if not np.isin(arr, (0, 1)).all():
        raise ValueError(f"{what}: verdicts must be 0/1")
    return arr.astype(bool)


def figure_verdicts(panels: Sequence[Mapping[str, Any]]) -> Figure:
    """Figure of :func:`plot_verdicts` (not saved)."""
    if not panels:
        raise ValueError("plot_verdicts needs at least one panel")
    models = _model_order(m for p in panels for m in p.get("predicted", {}))
    ncols, nrows = 1 + len(models), len(panels)
    cell = 2.35
    with matplotlib.rc_context(_STYLE):
        fig = _new_figure(figsize=(cell * ncols + 0.4, cell * nrows + 1.5), layout="constrained")
        axes = fig.subplots(nrows, ncols, squeeze=False)
        for i, panel in enumerate(panels):
            rgb = np.asarray(panel["rgb"])
            if rgb.ndim != 3 or rgb.shape[2] != 3:
                raise ValueError(f"panel {i}: expected an (H, W, 3) image, got shape {rgb.shape}")
            corners = np.asarray(panel["corners"], dtype=float).reshape(-1, 4, 2)
            n = len(corners)
            truth = _as_verdicts(panel["truth"], n, f"panel {i} truth")
            x0, y0, x1, y1 = _crop_box(corners, rgb.shape)
            crop = rgb[y0:y1, x0:x1]
            # Line widths in points grow a little with the zoom so small crops stay readable.
            scale = min(1.5, max(0.8, 120.0 / max(1, max(x1 - x0, y1 - y0))))
            for j, key in enumerate(["ground truth"] + models):
                ax = axes[i, j]
                ax.imshow(crop, interpolation="bilinear", extent=(-0.5, x1 - x0 - 0.5, y1 - y0 - 0.5, -0.5))
                ax.set_xticks([])
                ax.set_yticks([])
                ax.set_xlim(-0.5, x1 - x0 - 0.5)
                ax.set_ylim(y1 - y0 - 0.5, -0.5)
                for spine in ax.spines.values():
                    spine.set_visible(True)
                    spine.set_color("0.6")
                if j == 0:
                    _draw_verdicts(ax, corners, truth, None, (x0, y0), scale)
                    subtitle = f"{int(truth.sum())} of {n} graspable"
                    header = "Ground truth"
                    ax.set_ylabel(f"image {int(panel['image_id'])}", fontsize=10)
                else:
                    header = _wrap(model_label(key), 22)
                    predicted = panel.get("predicted", {}).get(key)
                    if predicted is None:
                        subtitle = "no prediction"
                    else:
                        verdict = _as_verdicts(predicted, n, f"panel {i} {key}")
                        wrong = verdict != truth
                        _draw_verdicts(ax, corners, verdict, wrong, (x0, y0), scale)
                        subtitle = f"{n - int(wrong.sum())}/{n} correct"
                if i == 0:
                    # Column header (model label, in the model's colour) above the cell's count.
                    ax.set_title(header, fontsize=10, fontweight="bold", pad=17,
                                 color=model_colour(key) if j else "black")
                    ax.text(0.5, 1.015, subtitle, transform=ax.transAxes, ha="center", va="bottom", fontsize=10)
                else:
                    ax.set_title(subtitle, fontsize=10)
        handles = [
            Line2D([], [], color=GRASPABLE_COLOUR, linewidth=2.5, label="graspable verdict"),
            Line2D([], [], color=NOT_GRASPABLE_COLOUR, linewidth=2.5, label="not graspable"),
            Line2D([], [], color="0.3", linewidth=2.0, linestyle=(0, (3, 2)), marker="X", markersize=9,
                   markerfacecolor=WRONG_MARKER_COLOUR, markeredgecolor="black", label="wrong verdict"),
            Line2D([], [], color="0.3", linewidth=4.0, label="gripper plate edges (thick)"),
        ]
        fig.legend(handles=handles, loc="outside lower center", ncols=4 if ncols >= 4 else 2, frameon=False)
        fig.suptitle("Fig. 9: verdicts of each model on the same candidate grasp rectangles")
    return fig


def plot_verdicts(panels: list[dict], stem: Path) -> list[Path]:
    """Fig. 9: rows = test images, columns = ground truth + each model's verdicts on the same
    candidate rectangles (green graspable, red not; thick plate edges as in the contact sheets).
    Each cell shows the image cropped (square, with margin) around the rectangles; in the model
    columns a wrong verdict is dashed with a yellow X at its centre and the cell says
    ``k/R correct``.

    ``panels[i]`` = ``{"image_id", "rgb": (H, W, 3) uint8, "corners": (R, 4, 2) x, y px,
    "truth": (R,) 0/1, "predicted": {model: (R,) 0/1}}``.
    """
    return save_figure(figure_verdicts(panels), stem)
