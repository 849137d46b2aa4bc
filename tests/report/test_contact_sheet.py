"""Rectangle drawing and contact sheets."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mmdelm.geometry import edge_segments, plate_thickness
from mmdelm.report.contact_sheet import NEGATIVE_RGB, POSITIVE_RGB, draw_rectangles, write_contact_sheet

# Axis-aligned rectangles: p0->p1 horizontal (closing edge), p1->p2 vertical (plate edge).
POSITIVE = np.array([[[20, 20], [60, 20], [60, 50], [20, 50]]], dtype=np.float64)
NEGATIVE = np.array([[[70, 60], [90, 60], [90, 90], [70, 90]]], dtype=np.float64)


def grey(h: int = 100, w: int = 120) -> np.ndarray:
    return np.full((h, w, 3), 128, np.uint8)


def test_edges_are_coloured_and_input_untouched():
    image = grey()
    before = image.copy()
    out = draw_rectangles(image, POSITIVE, NEGATIVE, thickness=1)
    np.testing.assert_array_equal(image, before)
    assert out.shape == image.shape and out.dtype == np.uint8 and out is not image
    assert tuple(out[20, 40]) == POSITIVE_RGB  # closing edge p0->p1
    assert tuple(out[35, 60]) == POSITIVE_RGB  # plate edge p1->p2
    assert tuple(out[60, 80]) == NEGATIVE_RGB
    assert tuple(out[75, 70]) == NEGATIVE_RGB
    assert tuple(out[35, 40]) == (128, 128, 128)  # inside: untouched
    assert tuple(out[5, 5]) == (128, 128, 128)


def test_plate_edges_are_thicker_than_closing_edges():
    out = draw_rectangles(grey(), POSITIVE, None, thickness=1)
    green = np.all(out == POSITIVE_RGB, axis=2)
    closing_width = green[:, 40].sum()  # column 40 crosses the two horizontal closing edges
    plate_width = green[35, :].sum()  # row 35 crosses the two vertical plate edges
    assert plate_width > closing_width


def test_vector_drawing_has_the_raster_convention():
    # The edges the raster drawing makes thick (vertical p1->p2, p3->p0: see the test above),
    # plates first and twice as wide, as plate_thickness makes them in pixels.
    assert plate_thickness(2) == 2 * 2 + 1
    segments = edge_segments(POSITIVE[0], 1.5)
    assert [(s.tolist(), w) for s, w in segments] == [
        ([[60, 20], [60, 50]], 3.0), ([[20, 50], [20, 20]], 3.0),
        ([[20, 20], [60, 20]], 1.5), ([[60, 50], [20, 50]], 1.5),
    ]


def test_positives_drawn_over_negatives_and_nan_skipped():
    nan_rect = np.full((1, 4, 2), np.nan)
    out = draw_rectangles(grey(), POSITIVE, np.concatenate([POSITIVE, nan_rect]), thickness=1)
    assert tuple(out[20, 40]) == POSITIVE_RGB
    assert not np.all(out == NEGATIVE_RGB, axis=2).any()


def test_subpixel_and_empty_inputs():
    out = draw_rectangles(grey(), np.zeros((0, 4, 2)), None)
    np.testing.assert_array_equal(out, grey())
    with pytest.raises(ValueError, match="uint8"):
        draw_rectangles(np.zeros((10, 10, 3), np.float32), POSITIVE, None)
    with pytest.raises(ValueError, match=r"\(R, 4, 2\)"):
        draw_rectangles(grey(), np.zeros((2, 3, 2)), None)


def test_write_contact_sheet_png(tmp_path):
    drawn = draw_rectangles(grey(), POSITIVE, NEGATIVE)
    depth = np.linspace(0.7, 2.0, 100 * 120, dtype=np.float32).reshape(100, 120)
    path = tmp_path / "sheets" / "sheet.png"
    panels = [("a", drawn), ("b", grey()), ("depth", depth), ("d", drawn), ("e", drawn)]
    write_contact_sheet(panels, path, ncols=2, title="test sheet")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[0] > 300 and image.shape[1] > 300
    assert sorted(p.name for p in path.parent.iterdir()) == ["sheet.png"]  # no temporary left
    with pytest.raises(ValueError, match="at least one panel"):
        write_contact_sheet([], tmp_path / "empty.png")
