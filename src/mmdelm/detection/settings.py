"""Every knob of grasp detection in one dataclass, :class:`DetectionSettings`.

The Hydra config group ``conf/detect`` holds the same defaults (``conf/detect/default.yaml``;
tests/detection/test_detection.py checks that the two agree); :meth:`DetectionSettings.from_config`
builds the settings from it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from mmdelm.checks import check_keys
from mmdelm.geometry import MIN_SIDE_PX


@dataclass(frozen=True)
class DetectionSettings:
    """Parameters of :func:`mmdelm.detection.detect`, grouped by step.

    Object region (:mod:`mmdelm.detection.region`):

    surface_degree : degree of the polynomial in pixel coordinates that models the table's depth.
        3: the real pcd0100 table is fitted to 1.1 mm (robust std), a quadratic leaves 2 cm bows.
    surface_sample_px : pixels drawn (with ``seed``) to fit the table surface.
    ransac_iterations : random minimal samples tried to find the table (the largest consensus).
    ransac_threshold_m : distance (m) from a trial surface within which a pixel supports it; loose,
        because the trial surface is only a quadratic.
    min_height_m : how far (m) in front of the table surface a pixel must be to be on an object.
    low_height_m : with a background image, pixels this high (m) whose colour changed join the
        object region they touch, or form it where nothing is ``min_height_m`` high (the
        generator makes objects from 1 mm high; by depth alone such a threshold would bring in
        the table's bumps); at or above ``min_height_m``: not used.
    despeckle_px : side (px) of the elliptic kernel of the morphological opening that removes
        speckles and thin slivers of the height mask (0 or 1: none).
    min_component_px : smallest connected component (px) that can be an object.
    max_components : how many of the largest components form the object region.
    drop_border_components : components touching the image border are not objects (the board
        behind the table, the robot, the table's own edge in real Cornell images).
    background_threshold : colour difference (grey levels, 0-255, largest over R, G, B after a
        light blur) from the background image above which a pixel has changed, where a
        background image is given; it only orders the components found by depth (confirmed
        ones first), never removes pixels of one (issue 18: removing them lost most of the
        object in 19 of 100 images).
    seed : seed of the pixel sample and of RANSAC (same input, same region).

    Candidates (:mod:`mmdelm.detection.candidates`, after Lenz et al. 2015):

    angles_deg : orientations of the closing edge p0->p1 (degrees, image axes, y down); modulo
        180 a grasp and its jaw-swapped copy are the same, so 0..165 in 15-degree steps.
    stride_px : spacing (px) of the grid of rectangle centres, laid in each orientation's frame.
    openings_px : opening widths |p0p1| searched (px) where no training rectangles are given
        (:func:`mmdelm.detection.detect` called directly).
    openings_from_training : the detection stage replaces ``openings_px`` per fold by
        :meth:`DetectionSettings.with_openings_for` of the widths of the fold's labelled
        positive training rectangles, and the ship stage by that of all of them (what a shipped
        model detects with): a constant range missed the widest grasps (issue 18: 35 %
        of the labelled positives are wider than 80 px, and the top-1 is usually the widest).
    opening_step_px : spacing (px) of those openings.
    plate_lengths_px : plate lengths |p1p2| searched (px; Cornell's are mostly 15-35).
    min_on_object : smallest fraction of a candidate's pixels that must lie on the object region.
        0.25: a graspable rectangle's plates lie off the object (issue 18: the 10th percentile
        of their on-object fraction is 0.52, so 0.5 cut them).

    Scoring (:mod:`mmdelm.detection.scoring`):

    prefilter_keep : candidates the prefilter (``scorer.prefilter``, the cascade's first level,
        when there is one) passes to the pruning model. 1000 of the ~6000 of an image: after the
        depth prefilter keeping 1000, the final model's own best candidate was among the pruning
        model's best 150 about as often as without it (76.7 against 78.3 % of 60 held-out
        training images, benchmarks/results_detection.md), and colour patches are then cut for
        1000 candidates, not all of them.
    cascade_keep : candidates the pruning model passes to the final model (when there is one).
        170: the most, in steps of 10, that the measured ``mmdelm predict`` times say leave it
        within issue 18's 0.3 s per image on a 2-core machine with the Haswell BLAS kernel and
        the prefilter (0.26 s at 150, ~1.1 ms more per candidate: ~0.28 s at 170, a margin for
        the machines' noise); not chosen on test images (benchmarks/results_predict.md).
    smooth_weight : each final candidate's score becomes ``(1 - smooth_weight)`` times its own
        plus ``smooth_weight`` times the mean over its neighbours one step away on the search
        lattice (:func:`~mmdelm.detection.scoring.lattice_neighbours`, itself included) before
        the ranking: a robot wants a grasp that still works a grid step or an orientation off,
        not an isolated peak of the score. 0.5, the plain mean of the two: chosen among 0, 0.25,
        0.5 and 0.75 on held-out training objects of the five image-wise folds, no test image
        seen (84.68 -> 85.78 % graspable top-1 by the rule, 61.03 -> 61.40 % by the metric;
        benchmarks/select_smoothing.py, benchmarks/results_detection.md). 0: the scores as they are.
    nms_iou : a candidate overlapping a better-scored kept one by more than this IoU is dropped;
        0.25, the metric's own threshold, so no two outputs are the same grasp by that measure.
    """

    surface_degree: int = 3
    surface_sample_px: int = 2000
    ransac_iterations: int = 500
    ransac_threshold_m: float = 0.02
    min_height_m: float = 0.006
    low_height_m: float = 0.001
    despeckle_px: int = 5
    min_component_px: int = 100
    max_components: int = 1
    drop_border_components: bool = True
    background_threshold: float = 30.0
    seed: int = 0
    angles_deg: tuple[float, ...] = tuple(float(a) for a in range(0, 180, 15))
    stride_px: int = 12
    openings_px: tuple[int, ...] = (20, 40, 60, 80)
    openings_from_training: bool = True
    opening_step_px: int = 20
    plate_lengths_px: tuple[int, ...] = (15, 30)
    min_on_object: float = 0.25
    prefilter_keep: int = 1000
    cascade_keep: int = 170
    smooth_weight: float = 0.5
    nms_iou: float = 0.25

    def __post_init__(self) -> None:
        problems = []
        for name in ("surface_sample_px", "ransac_iterations", "stride_px", "max_components", "prefilter_keep",
                     "cascade_keep", "opening_step_px"):
            if int(getattr(self, name)) < 1:
                problems.append(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 1 <= self.surface_degree <= 5:
            problems.append(f"surface_degree must be 1..5, got {self.surface_degree}")
        for name in ("ransac_threshold_m", "min_height_m", "low_height_m"):
            if not getattr(self, name) > 0:
                problems.append(f"{name} must be > 0 metres, got {getattr(self, name)}")
        if not self.angles_deg or any(not 0 <= a < 180 for a in self.angles_deg):
            problems.append(f"angles_deg must be non-empty, each in [0, 180), got {list(self.angles_deg)}")
        for name in ("openings_px", "plate_lengths_px"):
            sizes = getattr(self, name)
            # Integer sizes: a candidate's crop is then exactly its rectangle (see candidates.py).
            if not sizes or any(int(s) != s or s < MIN_SIDE_PX for s in sizes):
                problems.append(f"{name} must be non-empty whole pixels >= {MIN_SIDE_PX:g}, got {list(sizes)}")
        if not 0 < self.min_on_object <= 1:
            problems.append(f"min_on_object must be in (0, 1], got {self.min_on_object}")
        if self.prefilter_keep < self.cascade_keep:
            problems.append(f"prefilter_keep ({self.prefilter_keep}) must be >= cascade_keep ({self.cascade_keep}): "
                            "the pruning model chooses cascade_keep of the prefilter's best")
        if not 0 <= self.smooth_weight <= 1:
            problems.append(f"smooth_weight must be in [0, 1], got {self.smooth_weight}")
        if not 0 <= self.nms_iou <= 1:
            problems.append(f"nms_iou must be in [0, 1], got {self.nms_iou}")
        if problems:
            raise ValueError("invalid detection settings: " + "; ".join(problems))

    def with_openings_for(self, widths: np.ndarray) -> "DetectionSettings":
        """These settings with ``openings_px`` covering the opening widths ``widths`` (px, (n,)) of
        labelled positive rectangles: multiples of ``opening_step_px`` from the one at or below
        the narrowest (at least one step) to the first at or above the widest. Unchanged when
        ``openings_from_training`` is false; ValueError when ``widths`` is empty."""
        if not self.openings_from_training:
            return self
        widths = np.asarray(widths, dtype=np.float64)
        if widths.size == 0:
            raise ValueError("no labelled positive rectangles to derive the openings from")
        step = self.opening_step_px
        low = max(step, int(np.floor(widths.min() / step)) * step)
        high = max(low, int(np.ceil(widths.max() / step)) * step)
        return replace(self, openings_px=tuple(range(low, high + 1, step)))

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> "DetectionSettings":
        """Settings from the ``detect`` config group (a mapping; lists become tuples).

        ValueError naming any key that is not a field, so a typo in a config is not ignored.
        """
        check_keys(config, [f.name for f in fields(cls)], "detect")
        values = {k: tuple(v) if isinstance(v, (list, tuple)) else v for k, v in config.items()}
        return cls(**values)
