"""Scoring candidates with configured models, non-maximum suppression and the :class:`Grasp` output.

Any fitted model of the config (:class:`~mmdelm.models.spec.ModelSpec`) scores candidates: its
``ModelSpec.inputs`` says which modalities it takes (one: ``X``; several: ``[X, ...]``), and
column 1 of its ``decision_function`` is the graspable class's score. A :class:`Scorer` is the
chosen model, optionally preceded by a small pruning model (the cascade of Lenz et al. 2015: the
small model ranks every candidate, the chosen one re-ranks the best
``DetectionSettings.cascade_keep``) and, before that, by a prefilter that passes the pruning
model its best ``DetectionSettings.prefilter_keep`` (:meth:`Scorer.cascade`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mmdelm.detection.candidates import MODALITIES, CandidatePatches, Candidates
from mmdelm.detection.settings import DetectionSettings
from mmdelm.features.patches import PatchSettings
from mmdelm.geometry import rectangle_iou
from mmdelm.models import BaseModel
from mmdelm.models.spec import ModelSpec, model_input

#: The labels a scoring model must have been fitted on, in ``classes_`` order: 0 not graspable,
#: 1 graspable, so that ``decision_function(...)[:, 1]`` is the graspable score.
LABELS = (0, 1)


@dataclass(frozen=True, eq=False)
class ScoringModel:
    """A fitted model and the spec it was built from."""

    model: BaseModel
    spec: ModelSpec


@dataclass(frozen=True, eq=False)
class CascadeLevel:
    """One level of the cascade before the final model: ``name`` (its steps' timings are
    ``patches_<name>`` and ``score_<name>``), its ``model`` and how many of the candidates it
    scores it passes on (``keep``, its best)."""

    name: str
    model: ScoringModel
    keep: int


def cascade_levels(prefilter: ScoringModel | None, prune: ScoringModel | None,
                   settings: DetectionSettings) -> list[CascadeLevel]:
    """The levels before the final model, in order: the prefilter (keeping
    ``settings.prefilter_keep``) and the pruning model (``settings.cascade_keep``), where there
    are; without a pruning model the prefilter passes its best ``settings.cascade_keep`` to the
    final model itself."""
    levels = []
    if prefilter is not None:
        levels.append(CascadeLevel("prefilter", prefilter,
                                   settings.prefilter_keep if prune is not None else settings.cascade_keep))
    if prune is not None:
        levels.append(CascadeLevel("prune", prune, settings.cascade_keep))
    return levels


@dataclass(frozen=True, eq=False)
class Scorer:
    """How :func:`mmdelm.detection.detect` scores candidates.

    final : the model whose scores rank the output
    prune : optional small model that ranks the candidates first; only its best
        ``DetectionSettings.cascade_keep`` reach ``final``
    patches : the patch settings the models were trained with (size, depth normalisation)
    ranker : optional model fitted on detection's candidates (:mod:`mmdelm.detection.ranker`);
        with it, a candidate's score is ``(1 - ranker_weight)`` times the final model's plus
        ``ranker_weight`` times the ranker's
    prefilter : optional model that ranks every candidate before ``prune``, which then scores
        only its best ``DetectionSettings.prefilter_keep`` (:meth:`cascade`)
    prune_weight : the pruning model's share of a final candidate's score, beside the others
        (whose weights scale by ``1 - prune_weight``): a third, independently drawn model of
        the labelled rectangles in the mix. 0: the pruning model only chooses the candidates.
    """

    final: ScoringModel
    prune: ScoringModel | None = None
    patches: PatchSettings = PatchSettings()
    ranker: ScoringModel | None = None
    ranker_weight: float = 0.5
    prefilter: ScoringModel | None = None
    prune_weight: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.ranker_weight <= 1.0:
            raise ValueError(f"ranker_weight must be in [0, 1], got {self.ranker_weight}")
        if not 0.0 <= self.prune_weight < 1.0:
            raise ValueError(f"prune_weight must be in [0, 1), got {self.prune_weight}")
        if self.prune_weight > 0.0 and self.prune is None:
            raise ValueError(f"prune_weight is {self.prune_weight} but there is no pruning model to weigh in")

    def cascade(self, settings: DetectionSettings) -> list[CascadeLevel]:
        """The levels that choose the candidates ``final`` scores (:func:`cascade_levels`)."""
        return cascade_levels(self.prefilter, self.prune, settings)

    def ranking_models(self) -> list[tuple[ScoringModel, float]]:
        """(model, weight) of the models whose weighted scores rank the final candidates: the
        final model and the ranker (``1 - ranker_weight``, ``ranker_weight``), both scaled by
        ``1 - prune_weight`` where the pruning model has that share. A model of weight 0 is
        left out (not evaluated)."""
        if self.ranker is None:
            weighed = [(self.final, 1.0)]
        else:
            weighed = [(self.final, 1.0 - self.ranker_weight), (self.ranker, self.ranker_weight)]
        if self.prune is not None and self.prune_weight > 0.0:
            weighed = [(model, weight * (1.0 - self.prune_weight)) for model, weight in weighed]
            weighed.append((self.prune, self.prune_weight))
        return [(model, weight) for model, weight in weighed if weight > 0.0]

    def final_inputs(self) -> tuple[str, ...]:
        """The modalities the ranking models take, in :data:`MODALITIES` order."""
        needed = {name for model, _ in self.ranking_models() for name in model.spec.inputs}
        return tuple(name for name in MODALITIES if name in needed)

    def rank(self, features: CandidatePatches) -> np.ndarray:
        """(M,) float64 scores of the candidates ``features`` by :meth:`ranking_models`."""
        return sum(weight * score_candidates(model.model, model.spec, features)
                   for model, weight in self.ranking_models())


def score_candidates(model: BaseModel, spec: ModelSpec, features: CandidatePatches) -> np.ndarray:
    """(M,) float64 graspable scores of the M candidates in ``features`` (higher: better).

    ``spec.inputs`` picks the modalities (ValueError if ``features`` lacks one); ValueError
    unless the model was fitted on the labels :data:`LABELS`.
    """
    classes = getattr(model, "classes_", None)
    if classes is None or [int(c) for c in classes] != list(LABELS):
        raise ValueError(f"model {spec.name!r} must be fitted on labels {list(LABELS)}, has classes {classes}")
    inputs = model_input(spec.inputs, {name: features.modality(name) for name in spec.inputs})
    if len(features) == 0:
        return np.zeros(0)
    scores = np.asarray(model.decision_function(inputs))
    if scores.shape != (len(features), len(LABELS)):
        raise ValueError(
            f"model {spec.name!r}: decision_function gave shape {scores.shape}, expected ({len(features)}, 2)"
        )
    return scores[:, 1].astype(np.float64)


def _largest_gap(values: Sequence[float], period: float | None = None) -> float:
    """The largest spacing between consecutive distinct ``values`` (sorted; with ``period``,
    around the circle of that period too); 0 for a single value."""
    ordered = np.unique(np.asarray(values, dtype=np.float64))
    gaps = np.diff(ordered)
    if period is not None and ordered.size > 1:
        gaps = np.append(gaps, ordered[0] + period - ordered[-1])
    return float(gaps.max()) if gaps.size else 0.0


def lattice_neighbours(candidates: Candidates, rows: np.ndarray, settings: DetectionSettings) -> np.ndarray:
    """(M, M) bool: which of the candidates ``rows`` (M,) lie within one step of each other on
    the search lattice in every dimension at once (each its own neighbour): closing edges
    within the largest spacing of ``settings.angles_deg`` (modulo 180), centres within 1.5
    ``stride_px`` (a diagonal grid step), openings and plate lengths within the largest spacing
    of the searched ones (``openings_px``, ``plate_lengths_px``)."""
    angle = candidates.angle_deg[rows]
    turn = np.abs(angle[:, None] - angle[None, :]) % 180.0
    size = candidates.size[rows].astype(np.float64)
    centre = candidates.centre[rows]
    return (
        (np.minimum(turn, 180.0 - turn) <= _largest_gap(settings.angles_deg, 180.0))
        & (np.linalg.norm(centre[:, None] - centre[None, :], axis=2) <= 1.5 * settings.stride_px)
        & (np.abs(size[:, None, 0] - size[None, :, 0]) <= _largest_gap(settings.openings_px))
        & (np.abs(size[:, None, 1] - size[None, :, 1]) <= _largest_gap(settings.plate_lengths_px))
    )


def smoothed_scores(scores: np.ndarray, neighbours: np.ndarray, weight: float) -> np.ndarray:
    """(M,) float64 ``(1 - weight) s_k + weight mean_{j ~ k} s_j``: each score mixed with the
    mean over its ``neighbours`` (M, M) bool (:func:`lattice_neighbours`, each candidate its
    own), so a grasp whose one-step perturbations also score well ranks above an isolated
    peak. ``weight`` 0: the scores unchanged."""
    scores = np.asarray(scores, dtype=np.float64)
    if weight == 0.0 or scores.size == 0:
        return scores
    return (1.0 - weight) * scores + weight * (neighbours @ scores) / neighbours.sum(axis=1)


def non_maximum_suppression(corners: np.ndarray, scores: np.ndarray, max_iou: float, limit: int) -> np.ndarray:
    """Indices of at most ``limit`` rectangles, best score first, none overlapping a better
    kept one by an IoU above ``max_iou``. ``corners``: (N, 4, 2); ``scores``: (N,)."""
    order = np.argsort(-scores, kind="stable")  # ties: the earlier candidate first
    kept: list[int] = []
    for k in order:
        if len(kept) == limit:
            break
        if all(rectangle_iou(corners[k], corners[j]) <= max_iou for j in kept):
            kept.append(int(k))
    return np.asarray(kept, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class Grasp:
    """One detected grasp rectangle.

    centre : (x, y) pixels; angle_deg : orientation of the closing edge p0->p1, degrees in
    [0, 180), image axes (y down, so positive angles turn clockwise on screen);
    opening_px : |p0p1|; plate_length_px : |p1p2|; score : the ranking's graspable score (the final
    models' weighted scores, smoothed over lattice neighbours: ``DetectionSettings.smooth_weight``);
    corners : (4, 2) float64 pixels p0..p3 in the Cornell order.
    """

    centre: tuple[float, float]
    angle_deg: float
    opening_px: float
    plate_length_px: float
    score: float
    corners: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (floats and lists) with the field names as keys."""
        return {
            "centre": [float(self.centre[0]), float(self.centre[1])],
            "angle_deg": float(self.angle_deg),
            "opening_px": float(self.opening_px),
            "plate_length_px": float(self.plate_length_px),
            "score": float(self.score),
            "corners": np.asarray(self.corners, dtype=np.float64).tolist(),
        }


def grasps_of(candidates: Candidates, rows: np.ndarray, scores: np.ndarray) -> list[Grasp]:
    """:class:`Grasp` of each candidate ``rows[i]`` with score ``scores[i]``, in that order."""
    return [
        Grasp(
            centre=(float(candidates.centre[k, 0]), float(candidates.centre[k, 1])),
            angle_deg=float(candidates.angle_deg[k]),
            opening_px=float(candidates.size[k, 0]),
            plate_length_px=float(candidates.size[k, 1]),
            score=float(score),
            corners=candidates.corners[k].copy(),
        )
        for k, score in zip(rows.tolist(), scores.tolist())
    ]
