"""The rectangle metric of grasp detection (Jiang et al. 2011; Lenz et al. 2015; GG-CNN).

A predicted grasp rectangle is correct when, for at least one positive ground-truth rectangle,
both hold:

1. their Jaccard index (intersection over union of the two rotated rectangles) is above
   ``min_iou`` (0.25);
2. the angles of their closing edges p0->p1 differ by at most ``max_angle_deg`` (30 degrees),
   modulo 180: a grasp and the same grasp with its jaws swapped are the same grasp.

Rectangles are (4, 2) corner arrays ``p0..p3`` in the Cornell order (x, y pixels, y down); the
IoU and the closing-edge angle are those of :mod:`mmdelm.geometry`. The metric (its thresholds,
angles modulo 180) is evaluation's; the geometry it is built on is shared with detection.
"""

from __future__ import annotations

import numpy as np

from mmdelm.geometry import closing_angle_deg, rectangle_iou

#: Jaccard index a detection must exceed (the standard rectangle metric).
MIN_IOU = 0.25
#: Largest difference (degrees, modulo 180) of the closing-edge angles of a match.
MAX_ANGLE_DEG = 30.0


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
