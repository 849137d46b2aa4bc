"""Fig. 9: each model's verdicts on the same candidate grasp rectangles of a few test images.

Rows are images, columns the ground truth and then each model (Table 1's order), each cell the
image cropped around the rectangles. Rectangles are drawn as in the contact sheets
(:func:`mmdelm.geometry.edge_segments`): thick plate edges, thin closing edges.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from mmdelm.evaluation.sweep_analysis import model_order
from mmdelm.geometry import edge_segments
from mmdelm.report.figures.style import STYLE, model_colour, model_label, new_figure, save_figure, wrap

#: Verdict colours (as in the contact sheets: green graspable, red not).
GRASPABLE_COLOUR = "#00E000"
NOT_GRASPABLE_COLOUR = "#FF2020"
WRONG_MARKER_COLOUR = "#FFE000"
_WRONG_DASHES = (0, (3.0, 2.0))
_CELL_INCHES = 2.35


def crop_box(corners: np.ndarray, shape: tuple[int, ...], margin: float = 0.35,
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


def _draw_verdicts(ax: Axes, corners: np.ndarray, verdicts: np.ndarray, wrong: np.ndarray | None,
                   offset: tuple[int, int], scale: float) -> None:
    """Rectangles coloured by verdict; wrong ones (``wrong[r]``) dashed with an X at the centre."""
    lw = max(1.2, 1.6 * scale)
    for r, rect in enumerate(corners):
        if not np.isfinite(rect).all():
            continue
        pts = rect - np.asarray(offset, dtype=float)
        colour = GRASPABLE_COLOUR if verdicts[r] else NOT_GRASPABLE_COLOUR
        is_wrong = wrong is not None and bool(wrong[r])
        style = _WRONG_DASHES if is_wrong else "solid"
        # A dark under-stroke keeps the colours visible on any background.
        for seg, width in edge_segments(pts, lw):
            ax.plot(seg[:, 0], seg[:, 1], color="black", linewidth=width + 1.4, solid_capstyle="butt",
                    alpha=0.55, zorder=3)
            ax.plot(seg[:, 0], seg[:, 1], color=colour, linewidth=width, linestyle=style,
                    solid_capstyle="butt", dash_capstyle="butt", zorder=4)
        if is_wrong:
            cx, cy = pts.mean(axis=0)
            ax.plot([cx], [cy], marker="X", markersize=11, color=WRONG_MARKER_COLOUR, markeredgecolor="black",
                    markeredgewidth=1.0, linestyle="none", zorder=6)


def _as_verdicts(values: Any, n: int, what: str) -> np.ndarray:
    """``values`` as (n,) bool, checked to be n 0/1 verdicts."""
    arr = np.asarray(values).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{what}: expected {n} verdicts, got shape {np.asarray(values).shape}")
    if not np.isin(arr, (0, 1)).all():
        raise ValueError(f"{what}: verdicts must be 0/1")
    return arr.astype(bool)


def _show_crop(ax: Axes, crop: np.ndarray) -> None:
    """The cropped image filling the cell, without ticks, in a light frame."""
    h, w = crop.shape[:2]
    ax.imshow(crop, interpolation="bilinear", extent=(-0.5, w - 0.5, h - 0.5, -0.5))
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    for spine in ax.spines.values():
        spine.set_visible(True)
        spine.set_color("0.6")


def _draw_panel(axes: Sequence[Axes], i: int, panel: Mapping[str, Any], models: list[str],
                first_row: bool) -> None:
    """Row ``i`` of the figure: the ground truth cell and one cell per model."""
    rgb = np.asarray(panel["rgb"])
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"panel {i}: expected an (H, W, 3) image, got shape {rgb.shape}")
    corners = np.asarray(panel["corners"], dtype=float).reshape(-1, 4, 2)
    n = len(corners)
    truth = _as_verdicts(panel["truth"], n, f"panel {i} truth")
    x0, y0, x1, y1 = crop_box(corners, rgb.shape)
    # Line widths in points grow a little with the zoom so small crops stay readable.
    scale = min(1.5, max(0.8, 120.0 / max(1, max(x1 - x0, y1 - y0))))
    for j, key in enumerate(["ground truth"] + models):
        ax = axes[j]
        _show_crop(ax, rgb[y0:y1, x0:x1])
        if j == 0:
            _draw_verdicts(ax, corners, truth, None, (x0, y0), scale)
            subtitle = f"{int(truth.sum())} of {n} graspable"
            header = "Ground truth"
            ax.set_ylabel(f"image {int(panel['image_id'])}", fontsize=10)
        else:
            header = wrap(model_label(key), 22)
            predicted = panel.get("predicted", {}).get(key)
            if predicted is None:
                subtitle = "no prediction"
            else:
                verdict = _as_verdicts(predicted, n, f"panel {i} {key}")
                wrong = verdict != truth
                _draw_verdicts(ax, corners, verdict, wrong, (x0, y0), scale)
                subtitle = f"{n - int(wrong.sum())}/{n} correct"
        if first_row:
            # Column header (model label, in the model's colour) above the cell's count.
            ax.set_title(header, fontsize=10, fontweight="bold", pad=17, color=model_colour(key) if j else "black")
            ax.text(0.5, 1.015, subtitle, transform=ax.transAxes, ha="center", va="bottom", fontsize=10)
        else:
            ax.set_title(subtitle, fontsize=10)


def _legend_handles() -> list[Line2D]:
    return [
        Line2D([], [], color=GRASPABLE_COLOUR, linewidth=2.5, label="graspable verdict"),
        Line2D([], [], color=NOT_GRASPABLE_COLOUR, linewidth=2.5, label="not graspable"),
        Line2D([], [], color="0.3", linewidth=2.0, linestyle=(0, (3, 2)), marker="X", markersize=9,
               markerfacecolor=WRONG_MARKER_COLOUR, markeredgecolor="black", label="wrong verdict"),
        Line2D([], [], color="0.3", linewidth=4.0, label="gripper plate edges (thick)"),
    ]


def figure_verdicts(panels: Sequence[Mapping[str, Any]]) -> Figure:
    """Figure of :func:`plot_verdicts` (not saved)."""
    if not panels:
        raise ValueError("plot_verdicts needs at least one panel")
    models = model_order(m for p in panels for m in p.get("predicted", {}))
    ncols, nrows = 1 + len(models), len(panels)
    with matplotlib.rc_context(STYLE):
        fig = new_figure(figsize=(_CELL_INCHES * ncols + 0.4, _CELL_INCHES * nrows + 1.5), layout="constrained")
        axes = fig.subplots(nrows, ncols, squeeze=False)
        for i, panel in enumerate(panels):
            _draw_panel(axes[i], i, panel, models, first_row=i == 0)
        fig.legend(handles=_legend_handles(), loc="outside lower center", ncols=4 if ncols >= 4 else 2,
                   frameon=False)
        fig.suptitle("Fig. 9: verdicts of each model on the same candidate grasp rectangles")
    return fig


def plot_verdicts(panels: Sequence[Mapping[str, Any]], stem: Path) -> list[Path]:
    """Fig. 9: rows = test images, columns = ground truth + each model's verdicts on the same
    candidate rectangles (green graspable, red not; thick plate edges as in the contact sheets).
    Each cell shows the image cropped (square, with margin) around the rectangles; in the model
    columns a wrong verdict is dashed with a yellow X at its centre and the cell says
    ``k/R correct``.

    ``panels[i]`` = ``{"image_id", "rgb": (H, W, 3) uint8, "corners": (R, 4, 2) x, y px,
    "truth": (R,) 0/1, "predicted": {model: (R,) 0/1}}``.
    """
    return save_figure(figure_verdicts(panels), stem)
