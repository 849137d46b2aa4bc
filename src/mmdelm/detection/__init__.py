"""Grasp detection: from scoring given rectangles to finding the grasp in a new RGB-D image.

:func:`detect` finds the object region (:mod:`~mmdelm.detection.region`), searches candidate
rectangles over positions, orientations, openings and plate lengths and cuts their patches,
one rotation per orientation (:mod:`~mmdelm.detection.candidates`), scores them with a
configured model (:class:`~mmdelm.models.spec.ModelSpec`), optionally after a pruning model, and keeps the best after non-maximum
suppression (:mod:`~mmdelm.detection.scoring`). Every parameter is in
:class:`DetectionSettings` (config group ``conf/detect``). The metric that judges a detection
is :mod:`mmdelm.evaluation.detection`.
"""

from mmdelm.detection.candidates import (
    CandidatePatches,
    Candidates,
    RotatedView,
    cut_patches,
    find_candidates,
    rotate_views,
)
from mmdelm.detection.detector import Detection, detect, detect_images
from mmdelm.detection.region import background_mask, height_above_table, object_region
from mmdelm.detection.scoring import (
    Grasp,
    Scorer,
    ScoringModel,
    non_maximum_suppression,
    score_candidates,
)
from mmdelm.detection.settings import DetectionSettings

__all__ = [
    "CandidatePatches",
    "Candidates",
    "Detection",
    "DetectionSettings",
    "Grasp",
    "RotatedView",
    "Scorer",
    "ScoringModel",
    "background_mask",
    "cut_patches",
    "detect",
    "detect_images",
    "find_candidates",
    "height_above_table",
    "non_maximum_suppression",
    "object_region",
    "rotate_views",
    "score_candidates",
]
