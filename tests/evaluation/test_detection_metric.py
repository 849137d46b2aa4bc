"""The rectangle metric of grasp detection against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from mmdelm.data.cornell import read_rectangles
from mmdelm.evaluation.detection import angle_difference_deg, grasp_match
from mmdelm.geometry import closing_angle_deg, rectangle_corners, rectangle_iou


def box(x0: float, y0: float, w: float, h: float) -> np.ndarray:
    """Axis-aligned rectangle, Cornell order: p0 top-left, p1 top-right (closing edge along x)."""
    return np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]], dtype=np.float64)


def rotated(corners: np.ndarray, degrees: float) -> np.ndarray:
    """``corners`` rotated by ``degrees`` about their centre (image axes, y down)."""
    t = np.radians(degrees)
    rotation = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    centre = corners.mean(axis=0)
    return (corners - centre) @ rotation.T + centre


def test_identical_rectangles_have_iou_one_and_match():
    a = box(100, 200, 60, 30)
    assert rectangle_iou(a, a) == pytest.approx(1.0, abs=1e-6)
    assert grasp_match(a, a[None])


def test_shifted_rectangle_hand_computed():
    a = box(100, 200, 60, 30)
    # 15 px along x: intersection 45 x 30 = 1350, union 1800 + 1800 - 1350 = 2250.
    assert rectangle_iou(a, box(115, 200, 60, 30)) == pytest.approx(1350 / 2250, abs=1e-6)
    # 10 px along x and y: intersection 50 x 20 = 1000, union 3600 - 1000 = 2600.
    assert rectangle_iou(a, box(110, 210, 60, 30)) == pytest.approx(1000 / 2600, abs=1e-6)
    # 45 px along x: intersection 15 x 30 = 450, union 3150: IoU 1/7 < 0.25, no match.
    assert rectangle_iou(a, box(145, 200, 60, 30)) == pytest.approx(450 / 3150, abs=1e-6)
    assert not grasp_match(box(145, 200, 60, 30), a[None])
    assert grasp_match(box(115, 200, 60, 30), a[None])


@pytest.mark.parametrize("w, h, expected", [(60, 20, 400 / 2000), (40, 30, 900 / 1500)])
def test_rotated_by_90_degrees_about_the_centre(w, h, expected):
    # A w x h rectangle and its copy turned by 90 degrees share an h x h square (h < w):
    # IoU = h^2 / (2 w h - h^2).
    a = box(300, 200, w, h)
    assert rectangle_iou(a, rotated(a, 90)) == pytest.approx(expected, abs=1e-6)
    # Whatever the overlap, a 90-degree turn is never the same grasp.
    assert not grasp_match(rotated(a, 90), a[None])


def test_square_rotated_by_45_degrees():
    # The overlap is a regular octagon of inradius s/2: area 8 (s/2)^2 tan(22.5 deg) = 2 (sqrt2 - 1) s^2,
    # so IoU = 2 (sqrt2 - 1) / (2 - 2 (sqrt2 - 1)) = 1 / sqrt2.
    a = box(50, 50, 40, 40)
    assert rectangle_iou(a, rotated(a, 45)) == pytest.approx(1 / np.sqrt(2), abs=1e-6)


def test_angle_wraps_around_modulo_180():
    assert angle_difference_deg(175.0, 3.0) == pytest.approx(8.0)
    assert angle_difference_deg(175.0, -3.0) == pytest.approx(2.0)  # 175 is -5 modulo 180
    assert angle_difference_deg(-89.0, 89.0) == pytest.approx(2.0)
    assert angle_difference_deg(10.0, 190.0) == pytest.approx(0.0)
    assert angle_difference_deg(0.0, 90.0) == pytest.approx(90.0)
    truth = rectangle_corners((320.0, 240.0), np.radians(3.0), 60.0, 25.0)
    pred = rectangle_corners((320.0, 240.0), np.radians(175.0), 60.0, 25.0)
    assert closing_angle_deg(pred) == pytest.approx(175.0)
    assert grasp_match(pred, truth[None])
    # 35 degrees apart: the overlap is still large, the angle is not.
    far = rectangle_corners((320.0, 240.0), np.radians(38.0), 60.0, 25.0)
    assert rectangle_iou(far, truth) > 0.25 and not grasp_match(far, truth[None])


def test_swapped_jaws_are_the_same_grasp():
    # p0 <-> p1 and p2 <-> p3: the closing edge turns by 180 degrees, the rectangle is the same.
    truth = box(100, 100, 60, 30)
    swapped = truth[[1, 0, 3, 2]]
    assert rectangle_iou(swapped, truth) == pytest.approx(1.0, abs=1e-6)
    assert angle_difference_deg(closing_angle_deg(swapped), closing_angle_deg(truth)) == pytest.approx(0.0)
    assert grasp_match(swapped, truth[None])


def test_nested_rectangles():
    outer = box(100, 100, 60, 30)
    # 20 x 10 inside 60 x 30: IoU = 200 / 1800 = 1/9, no match either way round.
    inner = box(120, 110, 20, 10)
    assert rectangle_iou(outer, inner) == pytest.approx(1 / 9, abs=1e-6)
    assert rectangle_iou(inner, outer) == pytest.approx(1 / 9, abs=1e-6)
    assert not grasp_match(inner, outer[None])
    # 40 x 20 inside: IoU = 800 / 1800 = 4/9, a match.
    assert rectangle_iou(box(110, 105, 40, 20), outer) == pytest.approx(4 / 9, abs=1e-6)
    assert grasp_match(box(110, 105, 40, 20), outer[None])


def test_degenerate_and_empty_cases():
    a = box(100, 100, 60, 30)
    line = np.array([[100, 100], [160, 100], [160, 100], [100, 100]], dtype=np.float64)
    assert rectangle_iou(a, line) == 0.0 and rectangle_iou(line, line) == 0.0
    assert not grasp_match(line, a[None])
    assert not grasp_match(a, np.zeros((0, 4, 2)))
    assert rectangle_iou(a, a + 1000) == 0.0  # disjoint
    assert rectangle_iou(a, box(160, 100, 60, 30)) == 0.0  # sharing an edge only


def test_both_conditions_must_hold_for_the_same_truth():
    pred = box(100, 100, 60, 30)
    overlapping_but_turned = rotated(pred, 90)  # IoU 900 / 2700 = 1/3, angles 90 apart
    aligned_but_elsewhere = box(400, 300, 60, 30)  # same angle, IoU 0
    assert rectangle_iou(pred, overlapping_but_turned) > 0.25
    assert not grasp_match(pred, np.stack([overlapping_but_turned, aligned_but_elsewhere]))
    assert grasp_match(pred, np.stack([overlapping_but_turned, aligned_but_elsewhere, box(110, 100, 60, 30)]))


def test_thresholds_are_strict_on_iou_and_inclusive_on_angle():
    truth = box(100, 100, 60, 30)
    # IoU 1/3 exactly at a shift of 30 px: 30 x 30 = 900 / (3600 - 900).
    shifted = box(130, 100, 60, 30)
    assert grasp_match(shifted, truth[None], min_iou=0.3)
    assert not grasp_match(shifted, truth[None], min_iou=1 / 3 + 1e-4)
    turned = rectangle_corners(truth.mean(axis=0), np.radians(30.0), 60.0, 30.0)
    assert grasp_match(turned, truth[None], min_iou=0.1, max_angle_deg=30.0 + 1e-9)
    assert not grasp_match(turned, truth[None], min_iou=0.1, max_angle_deg=29.9)


def test_iou_is_symmetric_and_ignores_winding(real_dir):
    truths = read_rectangles(real_dir / "pcd0100cpos.txt")
    for a in truths:
        for b in truths:
            assert rectangle_iou(a, b) == pytest.approx(rectangle_iou(b, a), abs=1e-6)
            assert rectangle_iou(a, b[::-1]) == pytest.approx(rectangle_iou(a, b), abs=1e-6)
        assert grasp_match(a, truths)


def test_bad_corners_are_refused_with_a_clear_error():
    a = box(100, 100, 60, 30)
    with pytest.raises(ValueError, match="non-finite"):
        rectangle_iou(a, np.full((4, 2), np.nan))
    with pytest.raises(ValueError, match="not in polygon order"):
        rectangle_iou(a, a[[0, 2, 1, 3]])  # a bow tie
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        rectangle_iou(a, a[:3])
    with pytest.raises(ValueError, match=r"\(R, 4, 2\)"):
        grasp_match(a, a)


# ---------------------------------------------------------------------------------------------
# issue 18: candidate recall, hit@5 and the images without a grasp, per fold


def _candidates(rectangles: list[tuple[float, float, float, float, float]]):
    """Candidates (centre x, y, angle degrees, opening, plate) built by hand."""
    from mmdelm.detection import Candidates

    corners = np.stack([rectangle_corners((x, y), np.radians(a), w, h) for x, y, a, w, h in rectangles])
    n = len(rectangles)
    return Candidates(view=np.zeros(n, np.int32), offset=np.zeros((n, 2), np.int32),
                      size=np.array([[w, h] for *_, w, h in rectangles], np.int32),
                      angle_deg=np.array([r[2] for r in rectangles]), centre=corners.mean(axis=1),
                      corners=corners, on_object=np.ones(n))


def test_any_match_is_grasp_match_of_some_candidate():
    from mmdelm.evaluation.detection_cv import any_match

    truth = rectangle_corners((200.0, 150.0), np.radians(10.0), 60.0, 20.0)[None]
    far = (400.0, 150.0, 10.0, 60, 20)
    turned = (200.0, 150.0, 60.0, 60, 20)  # on it, but 50 degrees off
    near = (204.0, 148.0, 0.0, 60, 20)
    assert any_match(_candidates([far, turned, near]), truth)
    assert not any_match(_candidates([far, turned]), truth)
    assert not any_match(None, truth)
    # 170 degrees is 20 from 10 modulo 180: a match
    assert any_match(_candidates([(200.0, 150.0, 170.0, 60, 20)]), truth)


def test_summary_counts_recall_hit_at_5_and_no_grasp_by_reason():
    from mmdelm.evaluation.detection_cv import ImageResult, summarise_detection, table2_markdown

    def result(fold, hit, hit5, covered, reason):
        return ImageResult("image", fold, 0, 0, hit, np.zeros((4, 2)), 0.0, 10, 0.1, hit5, covered, reason)

    results = [result(0, True, True, True, ""), result(0, False, True, True, ""),
               result(0, False, False, False, "no region"), result(0, False, False, False, "no candidate"),
               result(1, False, False, True, ""), result(1, False, False, False, "no region")]
    summary = summarise_detection(results)["image"]
    assert summary["accuracy"]["folds"] == {"0": 25.0, "1": 0.0}
    assert summary["hit_at_5"] == {"0": 50.0, "1": 0.0}
    assert summary["candidate_recall"] == {"0": 50.0, "1": 50.0}
    assert summary["no_grasp"] == {"0": 2, "1": 1}
    assert summary["no_grasp_reasons"] == {"no candidate": 1, "no region": 2}
    table = table2_markdown({"image": summary}, "T")
    assert "| 50.0, 0.0 | 50.0, 50.0 | 2, 1 |" in table and "no candidate 1, no region 2" in table
