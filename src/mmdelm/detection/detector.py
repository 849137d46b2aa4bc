"""Grasp detection in one RGB-D image: region, candidates, patches, scoring cascade, NMS, top-k."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np

from mmdelm.detection.candidates import (
    CandidatePatches,
    Candidates,
    RotatedView,
    cut_patches,
    find_candidates,
    least_on_object,
    rotate_views,
    stack_patches,
)
from mmdelm.detection.region import object_region
from mmdelm.detection.scoring import (
    CascadeLevel,
    Grasp,
    Scorer,
    grasps_of,
    lattice_neighbours,
    non_maximum_suppression,
    score_candidates,
    smoothed_scores,
)
from mmdelm.detection.settings import DetectionSettings
from mmdelm.features.patches import PatchSettings, rgb_to_yuv

log = logging.getLogger(__name__)

#: :attr:`Detection.reason` when no object region was found ...
NO_REGION = "no region"
#: ... and when the region holds no candidate (``""`` when grasps are returned).
NO_CANDIDATE = "no candidate"


@dataclass(frozen=True, eq=False)
class Detection:
    """What :func:`detect` found.

    grasps : at most ``top_k`` grasps, best first (empty when no object region was found)
    region : (H, W) bool object mask
    n_candidates : candidates searched (scored by the first stage)
    candidates : those candidates (None when there is no region)
    reason : why there are no grasps (:data:`NO_REGION`, :data:`NO_CANDIDATE`), ``""`` when there are
    timings : seconds per step, in order: ``region``, ``rotate`` (one warp set per orientation),
        ``candidates`` (grid and on-object filter), then per scoring stage ``patches_<stage>``
        and ``score_<stage>`` (stages ``prefilter``, ``prune``, ``final``), ``nms`` (the smoothing
        over lattice neighbours and the suppression) and ``total``
    """

    grasps: list[Grasp]
    region: np.ndarray
    n_candidates: int
    timings: dict[str, float]
    candidates: Candidates | None
    reason: str


@contextmanager
def _timed(timings: dict[str, float], name: str) -> Iterator[None]:
    """Add the wall time of the ``with`` block to ``timings[name]`` (seconds)."""
    start = time.perf_counter()
    yield
    timings[name] = timings.get(name, 0.0) + time.perf_counter() - start


def _check_images(rgb: np.ndarray, depth: np.ndarray, background: np.ndarray | None) -> None:
    """ValueError naming what is wrong with the inputs of :func:`detect`."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be an (H, W, 3) uint8 image, got {rgb.shape} {rgb.dtype}")
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"depth is {depth.shape} (H, W) but the rgb image is {rgb.shape[:2]}: not the same view")
    missing = int(np.count_nonzero(~(np.isfinite(depth) & (depth > 0))))
    if missing:
        raise ValueError(
            f"depth has {missing} missing pixels (NaN, inf or <= 0); fill them first "
            "(mmdelm.data.cornell.fill_missing_depth)"
        )
    if background is not None and background.shape != rgb.shape:
        raise ValueError(f"background image is {background.shape}, the rgb image {rgb.shape}")


@dataclass(frozen=True, eq=False)
class Proposal:
    """The candidates of one image before any scoring (:func:`propose`).

    region : (H, W) bool object mask; views : one :class:`RotatedView` per orientation (empty
    when there is no region); candidates : None when there is no region; reason : as
    :attr:`Detection.reason` when there is nothing to score, else ``""``
    """

    region: np.ndarray
    views: list[RotatedView]
    candidates: Candidates | None
    reason: str


def propose(
    rgb: np.ndarray,
    depth: np.ndarray,
    settings: DetectionSettings,
    background: np.ndarray | None = None,
    timings: dict[str, float] | None = None,
) -> Proposal:
    """The object region of one image and the candidates on it: the steps of :func:`detect`
    before scoring (its arguments; ``timings`` gains ``region``, ``rotate``, ``candidates``)."""
    timings = {} if timings is None else timings
    depth = np.asarray(depth, dtype=np.float32)
    _check_images(rgb, depth, background)
    with _timed(timings, "region"):
        region = object_region(depth, settings, None if background is None else rgb, background)
    if not region.any():
        log.warning("no object region found (nothing %.3g m in front of the table): no grasps", settings.min_height_m)
        return Proposal(region, [], None, NO_REGION)
    with _timed(timings, "rotate"):
        views = rotate_views(rgb_to_yuv(rgb), depth, region, settings)
    with _timed(timings, "candidates"):
        on_object = least_on_object(settings, int(region.sum()))
        candidates = find_candidates(views, replace(settings, min_on_object=on_object), depth.shape)
    if len(candidates) == 0:
        log.warning("no candidate has %.3g of its pixels on the object region: no grasps", on_object)
        return Proposal(region, views, candidates, NO_CANDIDATE)
    return Proposal(region, views, candidates, "")


def final_rows(
    proposal: Proposal,
    cascade: Sequence[CascadeLevel],
    patch_settings: PatchSettings,
    timings: dict[str, float] | None = None,
) -> np.ndarray:
    """The candidates of ``proposal`` that the final model scores, in candidate order: all of
    them without a cascade (:meth:`~mmdelm.detection.scoring.Scorer.cascade`), else what is
    left after each level in turn has kept its ``keep`` best of those it scored (``timings``
    gains ``patches_<level>`` and ``score_<level>``; each level cuts the patches of its own
    modalities for its own candidates only). Candidate order makes the final model's ties
    break as without the cascade."""
    assert proposal.candidates is not None, "no candidates to choose from"
    rows = np.arange(len(proposal.candidates))
    timings = {} if timings is None else timings
    for level in cascade:
        with _timed(timings, f"patches_{level.name}"):
            features = cut_patches(proposal.views, proposal.candidates, patch_settings, level.model.spec.inputs, rows)
        with _timed(timings, f"score_{level.name}"):
            scores = score_candidates(level.model.model, level.model.spec, features)
        rows = np.sort(rows[np.argsort(-scores, kind="stable")[:level.keep]])
    return rows


@dataclass(frozen=True, eq=False)
class _Scoring:
    """One image between its own steps and the final scoring (:func:`detect_images`): its
    proposal without the rotated views (not kept: they are the bulk of an image's memory), the
    rows the final model scores and their features (None when there is nothing to score), the
    steps' seconds so far and the wall seconds they took (glue included)."""

    region: np.ndarray
    candidates: Candidates | None
    reason: str
    rows: np.ndarray | None
    features: CandidatePatches | None
    timings: dict[str, float]
    own_seconds: float


def _prepare(rgb: np.ndarray, depth: np.ndarray, scorer: Scorer, settings: DetectionSettings,
             background: np.ndarray | None) -> _Scoring:
    """The steps of one image before the final scoring: proposal, pruning, the final patches."""
    timings: dict[str, float] = {}
    start = time.perf_counter()
    proposal = propose(rgb, depth, settings, background, timings)
    if proposal.reason:
        return _Scoring(proposal.region, proposal.candidates, proposal.reason, None, None, timings,
                        time.perf_counter() - start)
    assert proposal.candidates is not None
    rows = final_rows(proposal, scorer.cascade(settings), scorer.patches, timings)
    with _timed(timings, "patches_final"):
        features = cut_patches(proposal.views, proposal.candidates, scorer.patches, scorer.final_inputs(), rows)
    return _Scoring(proposal.region, proposal.candidates, "", rows, features, timings, time.perf_counter() - start)


def _finish(scoring: _Scoring, scores: np.ndarray, score_seconds: float, settings: DetectionSettings,
            top_k: int) -> Detection:
    """The detection of one image from its final ``scores`` (those of ``scoring.rows``), which
    took ``score_seconds`` (its share when scored with other images): the scores smoothed over
    lattice neighbours (``settings.smooth_weight``), NMS, top-k, the total."""
    timings, candidates, rows = scoring.timings, scoring.candidates, scoring.rows
    start = time.perf_counter()
    if scoring.reason:
        timings["total"] = scoring.own_seconds
        return Detection([], scoring.region, 0, timings, candidates, scoring.reason)
    assert candidates is not None and rows is not None
    timings["score_final"] = score_seconds
    with _timed(timings, "nms"):
        if settings.smooth_weight > 0.0:
            scores = smoothed_scores(scores, lattice_neighbours(candidates, rows, settings), settings.smooth_weight)
        kept = non_maximum_suppression(candidates.corners[rows], scores, settings.nms_iou, top_k)
        grasps = grasps_of(candidates, rows[kept], scores[kept])
    timings["total"] = scoring.own_seconds + score_seconds + time.perf_counter() - start
    breakdown = ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in timings.items())
    log.debug("detect: %d candidates; %s", len(candidates), breakdown)
    return Detection(grasps, scoring.region, len(candidates), timings, candidates, "")


def detect_images(
    images: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray | None]],
    scorer: Scorer,
    settings: DetectionSettings = DetectionSettings(),
    top_k: int = 5,
) -> list[Detection]:
    """:func:`detect` of each ``(rgb, depth, background)`` of ``images``, with the final scoring
    of all of them in one call: its matrix products then have the candidates of every image as
    rows, not ``settings.cascade_keep``, and run closer to the machine's peak.

    Each image's ``timings`` are its own steps, its ``score_final`` its share (by rows) of the
    joint scoring. The scores equal those of :func:`detect` up to float32 rounding: BLAS sums a
    product's row in an order that can depend on how many rows the product has.
    """
    if top_k < 1:
        raise ValueError(f"top_k must be >= 1, got {top_k}")
    prepared = [_prepare(rgb, depth, scorer, settings, background) for rgb, depth, background in images]
    scored = [p.features for p in prepared if p.features is not None]
    start = time.perf_counter()
    scores = scorer.rank(stack_patches(scored)) if scored else np.zeros(0)
    seconds = time.perf_counter() - start
    total_rows = max(1, len(scores))
    detections, offset = [], 0
    for p in prepared:
        n = 0 if p.features is None else len(p.features)
        detections.append(_finish(p, scores[offset:offset + n], seconds * n / total_rows, settings, top_k))
        offset += n
    return detections


def detect(
    rgb: np.ndarray,
    depth: np.ndarray,
    scorer: Scorer,
    settings: DetectionSettings = DetectionSettings(),
    top_k: int = 5,
    background: np.ndarray | None = None,
) -> Detection:
    """The ``top_k`` best grasps of one image.

    ``rgb``: (H, W, 3) uint8; ``depth``: (H, W) float32 metres without missing pixels;
    ``background``: optional (H, W, 3) uint8 image of the empty scene (see
    :mod:`mmdelm.detection.region`). Each scoring stage cuts the patches of the candidates it
    scores, of the modalities its model takes: every candidate for the first stage, then those
    the stage before kept (:func:`final_rows`): ``settings.prefilter_keep`` after the prefilter,
    ``settings.cascade_keep`` after the pruning model.
    Many images at once: :func:`detect_images`.
    """
    return detect_images([(rgb, depth, background)], scorer, settings, top_k)[0]
