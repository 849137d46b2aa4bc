"""Grouped bars per model and split, shared by the Table 1 and timing figures.

Both take ``results[split][model]`` (:func:`mmdelm.evaluation.results.table1_results`): one
group of bars per model in Table 1's order, one bar per split, coloured by model; the first
split solid, the others lighter and hatched, so the legend can name splits in grey.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib.colors as mcolors
import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Patch

from mmdelm.evaluation.sweep_analysis import model_order
from mmdelm.report.figures.style import model_colour, split_label

#: Bar style of the paper's numbers (grey, cross-hatched: not ours).
PAPER_STYLE = {"color": "0.86", "edgecolor": "0.35", "hatch": "xx"}
_HATCHES = ("//", "..", "\\\\", "++")
#: Width of one model's group of bars (x units; models sit at 0, 1, 2, ...).
GROUP_WIDTH = 0.8


def results_models(results: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Every model of any split, in Table 1's order."""
    return model_order(m for models in results.values() for m in models)


def bar_x(model_index: int, bar_index: int, width: float) -> float:
    """Centre of the ``bar_index``-th bar (of ``width``) in the group of model ``model_index``."""
    return model_index - GROUP_WIDTH / 2 + width * (bar_index + 0.5)


def _lighter(colour: str, amount: float) -> tuple[float, float, float]:
    rgb = np.asarray(mcolors.to_rgb(colour))
    return tuple(rgb + (1.0 - rgb) * amount)


def split_style(index: int, colour: str) -> dict[str, Any]:
    """Bar style (``color``, ``edgecolor``, ``hatch``) of the ``index``-th split."""
    if index == 0:
        return {"color": colour, "edgecolor": "0.15", "hatch": None}
    return {"color": _lighter(colour, 0.45), "edgecolor": "0.15", "hatch": _HATCHES[(index - 1) % len(_HATCHES)]}


def legend_proxies(splits: Sequence[str], what: str, with_paper: bool) -> list[Patch]:
    """Legend entries of the splits' bar styles (in grey: every model shares them) and, with
    ``with_paper``, of the paper's bars."""
    grey = "#6E6E6E"
    handles = []
    for i, split in enumerate(splits):
        style = split_style(i, grey)
        handles.append(Patch(facecolor=style["color"], edgecolor=style["edgecolor"], hatch=style["hatch"],
                             label=f"ours, {split_label(split)} CV {what}"))
    if with_paper:
        handles.append(Patch(facecolor=PAPER_STYLE["color"], edgecolor=PAPER_STYLE["edgecolor"],
                             hatch=PAPER_STYLE["hatch"], label="paper, Table 1 (image-wise)"))
    return handles


def colour_tick_labels(ax: Axes, models: Sequence[str]) -> None:
    """Draw each model's x tick label bold in the model's colour (the bars' key)."""
    for tick, model in zip(ax.get_xticklabels(), models):
        tick.set_color(model_colour(model))
        tick.set_fontweight("bold")
