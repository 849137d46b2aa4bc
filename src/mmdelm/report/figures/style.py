"""What every result figure shares: the style, model colours and labels, axis labels, saving.

Figures are drawn on a bare :class:`~matplotlib.figure.Figure` with an Agg canvas (no pyplot,
no global figure state, no display needed); :data:`STYLE` (font sizes, SVG text kept as text,
reproducible SVG ids) is applied per figure with ``rc_context``. A model's colour, label and
paper accuracy come from the legend in force (:func:`using_legend`, the config's ``legend``
node, :mod:`mmdelm.legend`), in the manner of ``rc_context``: the report stage draws inside it.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import textwrap
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mmdelm.io import atomic_path
from mmdelm.legend import Legend

#: Colours of models the legend does not know (Okabe-Ito's others, then neutral ones).
EXTRA_COLOURS = ("#E69F00", "#56B4E9", "#7F7F7F", "#8C564B", "#F0E442")
SPLIT_LABELS = {"image": "image-wise", "object": "object-wise"}
PNG_DPI = 150

STYLE = {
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


#: The legend figures and tables use now (model name -> :class:`Legend`).
_LEGEND: contextvars.ContextVar[Mapping[str, Legend]] = contextvars.ContextVar("legend", default={})


@contextlib.contextmanager
def using_legend(legend: Mapping[str, Legend]) -> Iterator[None]:
    """Draw and write with ``legend`` (model name -> :class:`Legend`) inside the block."""
    token = _LEGEND.set(dict(legend))
    try:
        yield
    finally:
        _LEGEND.reset(token)


def model_colour(model: str) -> str:
    """The legend's colour of ``model``; an unknown name gets an extra colour derived from its
    characters, so it is the same in every figure and every run."""
    legend = _LEGEND.get()
    if model in legend:
        return legend[model].colour
    return EXTRA_COLOURS[sum(map(ord, model)) % len(EXTRA_COLOURS)]


def model_label(model: str) -> str:
    """The legend's label of ``model`` (its name when the legend does not know it)."""
    legend = _LEGEND.get()
    return legend[model].label if model in legend else model


def paper_accuracy(model: str) -> float | None:
    """The paper's Table 1 accuracy (%) of ``model``, None when it reports none."""
    legend = _LEGEND.get()
    return legend[model].paper_accuracy if model in legend else None


def split_label(split: str) -> str:
    """``"image"`` -> ``"image-wise"`` (any other split likewise)."""
    return SPLIT_LABELS.get(split, f"{split}-wise")


def wrap(label: str, width: int = 16) -> str:
    """``label`` on lines of at most ``width`` characters (words kept whole)."""
    return "\n".join(textwrap.wrap(label, width, break_on_hyphens=False)) or label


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


def thin_ticks(values: Sequence[float], max_ticks: int) -> list[float]:
    """Every k-th value so that at most ``max_ticks`` remain (always the first)."""
    values = list(values)
    step = max(1, math.ceil(len(values) / max_ticks))
    return values[::step]


def n_folds_text(rows: pd.DataFrame) -> str:
    """``"3 folds"`` (or ``"2-3 folds"``) from the ``n_folds`` column of sweep summary rows."""
    counts = sorted(set(int(n) for n in rows["n_folds"]))
    if len(counts) == 1:
        return f"{counts[0]} fold" + ("s" if counts[0] != 1 else "")
    return f"{counts[0]}-{counts[-1]} folds"


def new_figure(**kwargs: Any) -> Figure:
    """A figure with its own Agg canvas (``kwargs`` go to :class:`Figure`)."""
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
    with matplotlib.rc_context(STYLE):
        for suffix, fmt in ((".png", "png"), (".svg", "svg")):
            target = _stem_path(stem, suffix)
            with atomic_path(target) as tmp:
                fig.savefig(
                    tmp, format=fmt, dpi=PNG_DPI, bbox_inches="tight", pad_inches=0.08,
                    # No date in the SVG, so that equal figures are equal files.
                    metadata={"Date": None} if fmt == "svg" else None,
                )
            written.append(target)
    return written
