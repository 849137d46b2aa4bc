"""Detection figure (Table 2's companion): test images with their top-1 grasp against the ground
truth. Positive ground-truth rectangles are thin green, the top-1 detection thick, blue when it
matches one of them (the rectangle metric) and red when it misses; each cell is cropped around
the rectangles (:func:`mmdelm.report.figures.fig9_verdicts.crop_box`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from mmdelm.geometry import edge_segments
from mmdelm.report.figures.fig9_verdicts import GRASPABLE_COLOUR, crop_box
from mmdelm.report.figures.style import new_figure, save_figure

HIT_COLOUR = "#0072B2"
MISS_COLOUR = "#FF2020"
_CELL_INCHES = 2.4


def _outline(ax, corners: np.ndarray, colour: str, closing_width: float) -> None:
    for segment, width in edge_segments(corners, closing_width):
        ax.plot(segment[:, 0], segment[:, 1], color=colour, linewidth=width, solid_capstyle="round")


def draw_detection(ax: Axes, panel: Mapping[str, Any]) -> None:
    """Draw one panel of :func:`figure_detections` on ``ax`` (no title): the image cropped around
    the positive rectangles and the top-1 (NaN top-1: the positives alone)."""
    top1 = np.asarray(panel["top1"], dtype=float)
    shown = np.concatenate([panel["truths"], top1[None]]) if np.isfinite(top1).all() else panel["truths"]
    x0, y0, x1, y1 = crop_box(np.asarray(shown, dtype=float), panel["rgb"].shape)
    ax.imshow(panel["rgb"][y0:y1, x0:x1], extent=(x0 - 0.5, x1 - 0.5, y1 - 0.5, y0 - 0.5))
    for truth in panel["truths"]:
        _outline(ax, truth, GRASPABLE_COLOUR, 0.8)
    if np.isfinite(top1).all():
        _outline(ax, top1, HIT_COLOUR if panel["hit"] else MISS_COLOUR, 1.6)
    ax.set_xlim(x0 - 0.5, x1 - 0.5)
    ax.set_ylim(y1 - 0.5, y0 - 0.5)
    ax.set_xticks([])
    ax.set_yticks([])


def figure_detections(panels: Sequence[Mapping[str, Any]], columns: int = 4) -> Figure:
    """``panels``: dicts with ``image_id``, ``rgb`` (H, W, 3) uint8, ``truths`` (T, 4, 2) positive
    rectangles, ``top1`` (4, 2) (NaN: nothing detected), ``hit`` (bool), ``score``."""
    if not panels:
        raise ValueError("no detection panels to draw")
    rows = math.ceil(len(panels) / columns)
    cols = min(columns, len(panels))
    fig = new_figure(figsize=(_CELL_INCHES * cols, _CELL_INCHES * rows + 0.5))
    for i, panel in enumerate(panels):
        ax = fig.add_subplot(rows, cols, i + 1)
        draw_detection(ax, panel)
        verdict = "no grasp found"
        if np.isfinite(np.asarray(panel["top1"], dtype=float)).all():
            verdict = f"{'hit' if panel['hit'] else 'miss'} (score {panel['score']:.2f})"
        ax.set_title(f"pcd{panel['image_id']:04d}: {verdict}", fontsize=9)
    fig.suptitle("Top-1 detection (blue: hit, red: miss) against the positive rectangles (green)")
    return fig


def plot_detections(panels: Sequence[Mapping[str, Any]], stem: Path) -> list[Path]:
    return save_figure(figure_detections(panels), stem)
