"""The rectangle metric of grasp detection (Jiang et al. 2011; Lenz et al. 2015; GG-CNN).

A predicted grasp rectangle is correct when, for at least one positive ground-truth rectangle,
both hold:

1. their Jaccard index (intersection over union of the two rotated rectangles) is above
   ``min_iou`` (0.25);
2. the angles of their closing edges p0->p1 differ by at most ``max_angle_deg`` (30 degrees),
   modulo 180: a grasp and the same grasp with its jaws swapped are the same grasp.

Rectangles are (4, 2) corner arrays ``p0..p3`` in the Cornell order (x, y pixels, y down; see
:mod:`mmdelm.data.cornell`). The intersection is the exact polygon intersection of OpenCV
(``cv2.intersectConvexConvex``), computed in float32 as OpenCV requires: relative error about
1e-6 for images of Cornell's size.
"""

from __future__ import annotations

import cv2
import numpy as np

from mmdelm.features.patches import rectangle_geometry

#: Jaccard index a detection must exceed (the standard rectangle metric).
MIN_IOU = 0.25
#: Largest difference (degrees, modulo 180) of the closing-edge angles of a match.
MAX_ANGLE_DEG = 30.0


def _polygon(corners: np.ndarray, name: str) -> np.ndarray:
    """(4, 2) float32 corners of a rectangle, checked: finite, and in polygon order.

    Polygon order: consecutive edges all turn the same way (or not at all, for a degenerate
    rectangle). A self-intersecting order such as p0, p2, p1, p3 (a bow tie) has no meaningful
    area: ValueError naming it.
    """
    polygon = np.asarray(corners, dtype=np.float64)
    if polygon.shape != (4, 2):
        raise ValueError(f"{name}: expected (4, 2) corners, got shape {polygon.shape}")
    if not np.isfinite(polygon).all():
        raise ValueError(f"{name}: non-finite corner coordinates {polygon.tolist()}")
    edges = np.roll(polygon, -1, axis=0) - polygon
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    # Turns of a nearly degenerate rectangle are float noise around 0: only clear signs count.
    tolerance = 1e-9 * float(np.abs(turns).max(initial=0.0))
    if (turns > tolerance).any() and (turns < -tolerance).any():
        raise ValueError(f"{name}: corners {polygon.tolist()} are not in polygon order (edges cross)")
    return polygon.astype(np.float32)


def rectangle_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union (in [0, 1]) of two rectangles, each (4, 2) corners in Cornell order.

    Exact for the rotated quadrilaterals (up to float32 rounding). A degenerate rectangle (zero
    area) has IoU 0 with everything, itself included. ValueError for non-finite corners or a
    corner order that is not a convex polygon.
    """
    pa, pb = _polygon(a, "a"), _polygon(b, "b")
    area_a, area_b = float(cv2.contourArea(pa)), float(cv2.contourArea(pb))
    if area_a <= 0.0 or area_b <= 0.0:
        return 0.0
    intersection, _ = cv2.intersectConvexConvex(pa, pb)
    # float32 rounding can make the intersection a hair larger than the smaller rectangle.
    intersection = min(float(intersection), area_a, area_b)
    return intersection / (area_a + area_b - intersection)


def closing_angle_deg(corners: np.ndarray) -> float:
    """Angle (degrees, in (-180, 180]) of the closing edge p0->p1, in image axes (y down)."""
    return float(np.degrees(rectangle_geometry(corners).angle))


def angle_difference_deg(a: float, b: float) -> float:
    """Difference (degrees, in [0, 90]) of two grasp angles modulo 180: 175 and -3 are 8 apart."""
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def grasp_match(
    pred: np.ndarray, truths: np.ndarray, min_iou: float = MIN_IOU, max_angle_deg: float = MAX_ANGLE_DEG
) -> bool:
    """Whether the predicted rectangle ``pred`` (4, 2) is a correct detection against the positive
    ground-truth rectangles ``truths`` (R, 4, 2): for one and the same truth, IoU > ``min_iou``
    and closing-edge angles within ``max_angle_deg`` (modulo 180). False when R = 0."""
    truths = np.asarray(truths, dtype=np.float64)
    if truths.size == 0:
        return False
    if truths.ndim != 3 or truths.shape[1:] != (4, 2):
        raise ValueError(f"truths: expected (R, 4, 2) corners, got shape {truths.shape}")
    pred_angle = None
    for truth in truths:
        if rectangle_iou(pred, truth) <= min_iou:
            continue
        # IoU > 0 means both rectangles have an area, so both have an angle.
        if pred_angle is None:
            pred_angle = closing_angle_deg(pred)
        if angle_difference_deg(pred_angle, closing_angle_deg(truth)) <= max_angle_deg:
            return True
    return False
