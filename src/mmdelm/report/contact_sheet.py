"""Grasp rectangles drawn on images, and contact sheets (grids of titled images) as PNG.

Rectangles are drawn in the convention of :mod:`mmdelm.geometry` (thick plate edges, thin
closing edges: :func:`~mmdelm.geometry.draw_rectangle`).
"""

from __future__ import annotations

import math
import os

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from mmdelm.geometry import draw_rectangle
from mmdelm.io import atomic_path

POSITIVE_RGB = (0, 255, 0)
NEGATIVE_RGB = (255, 0, 0)


def _as_rectangles(corners: np.ndarray | None, name: str) -> np.ndarray:
    """(R, 4, 2) float64 view of ``corners``; None or empty gives (0, 4, 2)."""
    if corners is None:
        return np.zeros((0, 4, 2))
    corners = np.asarray(corners, dtype=np.float64)
    if corners.size == 0:
        return corners.reshape(0, 4, 2)
    if corners.ndim != 3 or corners.shape[1:] != (4, 2):
        raise ValueError(f"{name}: expected (R, 4, 2) corners, got shape {corners.shape}")
    return corners


def draw_rectangles(
    rgb: np.ndarray,
    positives: np.ndarray | None,
    negatives: np.ndarray | None,
    thickness: int = 2,
) -> np.ndarray:
    """Copy of ``rgb`` (H, W, 3) uint8 with grasp rectangles drawn on it.

    ``positives``/``negatives``: (R, 4, 2) corners ``x, y`` in pixels (None or empty: none).
    Positives are green, negatives red; positives are drawn last so they stay visible where
    the two overlap. Closing edges (p0->p1, p2->p3) are ``thickness`` px wide, plate edges
    (p1->p2, p3->p0) :func:`~mmdelm.geometry.plate_thickness` px. Rectangles with a non-finite corner are
    skipped. The input is not modified.
    """
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got shape {rgb.shape} {rgb.dtype}")
    if thickness < 1:
        raise ValueError(f"thickness must be >= 1, got {thickness}")
    out = np.ascontiguousarray(rgb).copy()
    layers = (
        (_as_rectangles(negatives, "negatives"), NEGATIVE_RGB),
        (_as_rectangles(positives, "positives"), POSITIVE_RGB),
    )
    for corners, colour in layers:
        for rect in corners:
            if not np.isfinite(rect).all():
                continue
            draw_rectangle(out, rect, colour, thickness)
    return out


def _legend_handles() -> list[Line2D]:
    return [
        Line2D([], [], color="#00ff00", linewidth=2, label="positive (graspable)"),
        Line2D([], [], color="#ff0000", linewidth=2, label="negative"),
        Line2D([], [], color="0.3", linewidth=5, label="plate edges p1\u2192p2, p3\u2192p0 (thick)"),
        Line2D(
            [], [], color="0.3", linewidth=1.5, label="closing edges p0\u2192p1, p2\u2192p3 (thin, across the object)"
        ),
    ]


def write_contact_sheet(
    panels: list[tuple[str, np.ndarray]],
    path: str | os.PathLike[str],
    ncols: int = 4,
    title: str | None = None,
) -> None:
    """Write a grid of titled images as a PNG, atomically, with a legend of the drawing colours.

    ``panels``: (title, image) pairs; an image is (H, W, 3) uint8 RGB or (H, W) values (e.g.
    depth in metres, shown in grey with its own range). ``ncols``: panels per row.
    """
    if not panels:
        raise ValueError("write_contact_sheet needs at least one panel")
    if ncols < 1:
        raise ValueError(f"ncols must be >= 1, got {ncols}")
    ncols = min(ncols, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    # Figure + Agg canvas directly, not pyplot: no global figure state, no GUI backend.
    fig = Figure(figsize=(4.0 * ncols, 3.6 * nrows + 0.9), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, (name, image) in zip(axes.ravel(), panels):
        image = np.asarray(image)
        if image.ndim == 2:
            ax.imshow(image, cmap="gray", interpolation="nearest")
        elif image.ndim == 3 and image.shape[2] == 3:
            ax.imshow(image, interpolation="nearest")
        else:
            raise ValueError(f"panel {name!r}: expected (H, W) or (H, W, 3) image, got shape {image.shape}")
        ax.set_title(name, fontsize=9)
    if title:
        fig.suptitle(title)
    fig.legend(handles=_legend_handles(), loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95 if title else 1))
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
