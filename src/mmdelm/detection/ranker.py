"""A final scoring model fitted on what detection sees (issue 18: "a ranker trained for ranking").

The recognition classifier is fitted on labelled rectangles, but detection asks its final model
to rank the pruning model's best ``cascade_keep`` candidates of a whole image: shifted, rotated,
wider and narrower copies of good grasps, half-on patches, background. The ranker is the same
kind of model (``scorer.model``, at ``RankerSettings.n_hidden``) fitted on exactly those
candidates of training images, proposed by the detector's own steps
(:func:`~mmdelm.detection.detector.propose`, :func:`~mmdelm.detection.detector.final_rows`), and
labelled by the labelled rectangles alone, never by the generator's rule:

- **positive**: a candidate that overlaps a labelled positive rectangle by IoU above
  ``positive_iou`` with closing edges within ``max_angle_deg`` (a jittered copy of a labelled
  grasp, tighter than the rectangle metric's IoU 0.25, whose matches are graspable less often);
- **negative**: a candidate that overlaps no labelled positive by more than ``negative_iou``
  within that angle (far from every labelled grasp, by the metric's own test);
- candidates in between are left out.

On the real Cornell data the same code runs from its ``cpos`` files: nothing here reads a
synthetic scene. ``labelled`` adds the labelled rectangles themselves (positives and negatives).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mmdelm.checks import check_int, check_keys, check_real
from mmdelm.detection.candidates import MODALITIES, cut_patches
from mmdelm.detection.detector import final_rows, propose
from mmdelm.detection.scoring import LABELS, CascadeLevel, ScoringModel
from mmdelm.detection.settings import DetectionSettings
from mmdelm.features.patches import PatchSettings
from mmdelm.geometry import closing_angle_deg, rectangle_iou
from mmdelm.models import BaseModel
from mmdelm.models.spec import ModelSpec, model_input


@dataclass(frozen=True)
class RankerSettings:
    """How the ranker is fitted (config ``scorer.ranker``).

    n_hidden : the ranker's hidden units (``scorer.model`` at this n_h)
    images : training images whose candidates are mined (a seeded sample; None: all. All of them
        moved Table 2's graspable top-1 by -1.7 points image-wise and +2.3 object-wise, inside
        the kernel churn, at twice the stage's time: benchmarks/results_detection.md)
    positive_iou, negative_iou : the labelling rule of the module docstring
    max_angle_deg : closing edges this close (degrees, modulo 180) can overlap a labelled grasp
    labelled : also fit on the labelled rectangles themselves
    seed : the sample of images
    weight : the ranker's share of a candidate's score, beside the recognition model's
        (:class:`~mmdelm.detection.scoring.Scorer`)
    """

    n_hidden: int = 2000
    images: int | None = 300
    positive_iou: float = 0.35
    negative_iou: float = 0.25
    max_angle_deg: float = 30.0
    labelled: bool = False
    seed: int = 0
    weight: float = 0.5

    def __post_init__(self) -> None:
        check_int(self.n_hidden, "scorer.ranker.n_hidden", 1)
        check_int(self.seed, "scorer.ranker.seed", 0)
        if self.images is not None:  # None: every training image
            check_int(self.images, "scorer.ranker.images", 1)
        for name, high in (("positive_iou", 1.0), ("negative_iou", 1.0), ("max_angle_deg", 90.0), ("weight", 1.0)):
            check_real(getattr(self, name), f"scorer.ranker.{name}", 0.0, high)
        if self.negative_iou >= self.positive_iou:
            raise ValueError(f"scorer.ranker: negative_iou ({self.negative_iou}) must be below positive_iou "
                             f"({self.positive_iou}), or no candidate is left out between them")
        if not isinstance(self.labelled, bool):
            raise ValueError(f"scorer.ranker.labelled = {self.labelled!r}: expected true or false")

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> "RankerSettings":
        """From the ``scorer.ranker`` node; ValueError naming an unknown key or a bad value."""
        check_keys(config, [f.name for f in fields(cls)], "scorer.ranker")
        return cls(**dict(config))


def ranker_settings(scorer: Mapping[str, Any]) -> RankerSettings | None:
    """The ``scorer`` config node's ranker: None when ``scorer.ranker`` is null (the final model
    is the recognition model alone), else :meth:`RankerSettings.from_config`."""
    node = scorer.get("ranker")
    if node is None:
        return None
    if not isinstance(node, Mapping):
        raise ValueError(f"scorer.ranker = {node!r}: expected a mapping of ranker settings or null")
    return RankerSettings.from_config(node)


@dataclass(frozen=True, eq=False)
class MinedCandidates:
    """Labelled candidates of some images: ``features[name]`` (M, d) float32 per modality of
    :data:`~mmdelm.detection.candidates.MODALITIES` (no entries when M is 0), ``labels`` (M,)
    int 0/1."""

    features: dict[str, np.ndarray]
    labels: np.ndarray

    def __len__(self) -> int:
        return int(self.labels.shape[0])


def near_truth(corners: np.ndarray, angles_deg: np.ndarray, truth: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """(M,) bool: which rectangles of ``corners`` (M, 4, 2), with closing-edge angles
    ``angles_deg`` (M,), can overlap the rectangle ``truth`` (4, 2) within ``max_angle_deg``
    (modulo 180): closing edges that close, and centres nearer than the two half-diagonals
    (farther apart, two rectangles do not overlap)."""
    d = np.abs(np.asarray(angles_deg, dtype=np.float64) - closing_angle_deg(truth)) % 180.0
    near = np.minimum(d, 180.0 - d) <= max_angle_deg
    reach = 0.5 * (np.linalg.norm(corners[:, 2] - corners[:, 0], axis=1) + np.linalg.norm(truth[2] - truth[0]))
    return near & (np.linalg.norm(corners.mean(axis=1) - truth.mean(axis=0), axis=1) < reach)


def best_overlap(corners: np.ndarray, angles_deg: np.ndarray, truths: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """(M,) float64: for each rectangle of ``corners`` (M, 4, 2), whose closing edges have the
    angles ``angles_deg`` (M,), the largest IoU with one of ``truths`` (R, 4, 2) whose closing
    edge is within ``max_angle_deg`` of its own (modulo 180); 0 where there is none: the
    rectangle metric's test, graded (only the pairs :func:`near_truth` are intersected)."""
    corners = np.asarray(corners, dtype=np.float64)
    out = np.zeros(len(corners))
    for truth in np.asarray(truths, dtype=np.float64).reshape(-1, 4, 2):
        for k in np.flatnonzero(near_truth(corners, angles_deg, truth, max_angle_deg)):
            out[k] = max(out[k], rectangle_iou(corners[k], truth))
    return out


def candidate_labels(overlap: np.ndarray, settings: RankerSettings) -> np.ndarray:
    """(M,) int8 from the candidates' :func:`best_overlap` with the labelled
    positives: 1 above ``positive_iou``, 0 at most ``negative_iou``, -1 (left out) between."""
    labels = np.full(overlap.shape, -1, dtype=np.int8)
    labels[overlap > settings.positive_iou] = 1
    labels[overlap <= settings.negative_iou] = 0
    return labels


def mine_image(
    rgb: np.ndarray,
    depth: np.ndarray,
    positives: np.ndarray,
    cascade: Sequence[CascadeLevel],
    settings: DetectionSettings,
    patch_settings: PatchSettings,
    ranker: RankerSettings,
    background: np.ndarray | None = None,
) -> MinedCandidates:
    """The labelled candidates of one training image: those the final model would score after
    the levels ``cascade`` (:func:`~mmdelm.detection.detector.final_rows`), positives and negatives by
    :func:`candidate_labels` against its labelled positive rectangles ``positives`` (R, 4, 2).
    Images as :func:`~mmdelm.detection.detect` takes them; none when nothing is proposed."""
    proposal = propose(rgb, depth, settings, background)
    if proposal.reason:
        return MinedCandidates({}, np.zeros(0, dtype=np.int64))
    candidates = proposal.candidates
    assert candidates is not None
    rows = final_rows(proposal, cascade, patch_settings)
    overlap = best_overlap(candidates.corners[rows], candidates.angle_deg[rows], positives, ranker.max_angle_deg)
    labels = candidate_labels(overlap, ranker)
    chosen = rows[labels >= 0]
    patches = cut_patches(proposal.views, candidates, patch_settings, MODALITIES, chosen)
    return MinedCandidates({name: patches.modality(name) for name in MODALITIES},
                           labels[labels >= 0].astype(np.int64))


def mined_images(image_ids: Sequence[int], ranker: RankerSettings) -> list[int]:
    """The training images whose candidates are mined: ``ranker.images`` of ``image_ids``
    drawn with ``ranker.seed`` (all when None or more than there are), in id order."""
    ids = sorted(int(i) for i in image_ids)
    if ranker.images is None or ranker.images >= len(ids):
        return ids
    return sorted(np.random.default_rng(ranker.seed).choice(ids, size=ranker.images, replace=False).tolist())


def fit_ranker(
    spec: ModelSpec,
    mined: Iterable[MinedCandidates],
    ranker: RankerSettings,
    labelled: tuple[Mapping[str, np.ndarray], np.ndarray] | None = None,
) -> ScoringModel:
    """``spec`` at ``ranker.n_hidden`` fitted on the candidates ``mined`` (and, when
    ``ranker.labelled``, on ``labelled``: features per modality and 0/1 labels of the labelled
    rectangles). ValueError unless both classes occur. Given :func:`mine`'s iterator, the
    per-image arrays are let go once joined: the fit holds one copy of the candidates."""
    parts = [part for part in mined if len(part)]  # (an image with nothing proposed has no features)
    if ranker.labelled:
        if labelled is None:
            raise ValueError("scorer.ranker.labelled is true but no labelled rectangles were given")
        parts.append(MinedCandidates(dict(labelled[0]), np.asarray(labelled[1], dtype=np.int64)))
    labels = np.concatenate([p.labels for p in parts]) if parts else np.zeros(0, dtype=np.int64)
    missing = sorted(set(LABELS) - set(labels.tolist()))
    if missing:
        raise ValueError(f"the ranker's training candidates lack the classes {missing} ({len(labels)} candidates): "
                         "mine more images (scorer.ranker.images) or loosen positive_iou / negative_iou")
    features = {name: np.concatenate([p.features[name] for p in parts]) for name in spec.inputs}
    del parts  # every training image's candidates: about a GB per fold when all are mined
    ranking = spec.replace(n_hidden=ranker.n_hidden)
    model: BaseModel = ranking.build().fit(model_input(spec.inputs, features), labels)
    return ScoringModel(model, ranking)


def mine(
    image_ids: Sequence[int],
    load: Callable[[int], tuple[np.ndarray, np.ndarray, np.ndarray | None]],
    positives: Callable[[int], np.ndarray],
    cascade: Sequence[CascadeLevel],
    settings: DetectionSettings,
    patch_settings: PatchSettings,
    ranker: RankerSettings,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
) -> Iterator[MinedCandidates]:
    """:func:`mine_image` of each of :func:`mined_images` of ``image_ids``, one at a time
    (an iterator, for :func:`fit_ranker`): ``load(id)`` gives (rgb, depth, background or None),
    ``positives(id)`` its labelled positives (R, 4, 2)."""
    for image_id in progress(mined_images(image_ids, ranker)):
        rgb, depth, background = load(image_id)
        yield mine_image(rgb, depth, positives(image_id), cascade, settings, patch_settings, ranker, background)
