"""Detection accuracy on the cross-validation folds (Table 2), with the rectangle metric.

For every fold of a split, the fold's fitted scoring model (saved by the ``cv`` stage: trained
on the training folds' rectangles only), a small pruning model fitted on the same rows and the
ranker fitted on the candidates of the training images (:mod:`mmdelm.detection.ranker`,
labelled by the training rectangles) detect the best grasps in each test image; the image counts
as a hit when that top-1 grasp matches one of the image's positive rectangles (:func:`mmdelm.evaluation.detection.grasp_match`:
IoU > 0.25, closing edge within 30 degrees). Accuracy per fold is the fraction of hits over the
fold's test images, as in Lenz et al. 2015 (image-wise and object-wise). Beside it, per fold:
hit@5 (one of the 5 best grasps after non-maximum suppression matches), the candidate recall
(some candidate searched matches: the ceiling of top-1) and the images without a grasp, by reason.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mmdelm.data.cornell import SampleFiles, find_samples, load_sample, read_background_mapping, read_rgb
from mmdelm.detection import Candidates, DetectionSettings, Scorer, ScoringModel, detect_images
from mmdelm.detection.scoring import CascadeLevel
from mmdelm.detection.ranker import RankerSettings, fit_ranker, mine, near_truth
from mmdelm.evaluation.detection import MAX_ANGLE_DEG, grasp_match
from mmdelm.evaluation.crossval import model_inputs, patch_data
from mmdelm.features.dataset import PatchSet
from mmdelm.features.patches import PatchSettings
from mmdelm.models.spec import ModelSpec

#: hit@k is reported for this k.
HIT_AT = 5
#: Test images whose final scoring :func:`detect_fold` runs as one matrix product (their
#: ``cascade_keep`` candidates each): enough rows for the products to run closer to the peak.
BATCH_IMAGES = 32
#: Lenz et al. 2015, Table 3 (real Cornell data): detection accuracy (%) of their two-stage
#: deep network, image-wise and object-wise 5-fold.
LENZ_2015 = {"image": 73.9, "object": 75.6}

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ImageResult:
    """The top-1 detection of one test image: its fold, whether it matches a positive, its
    rectangle (4, 2) (NaN when nothing was detected), score and candidate count, seconds;
    whether one of the top :data:`HIT_AT` matches (``hit_at_5``), whether any candidate does
    (``covered``), and why there is no grasp (``reason``, ``""`` when there is one)."""

    split: str
    fold: int
    image_id: int
    object_id: int
    hit: bool
    corners: np.ndarray
    score: float
    n_candidates: int
    seconds: float
    hit_at_5: bool
    covered: bool
    reason: str
    oracle: bool | None = None  # the generator's own rule on the top-1 rectangle (synthetic data)

    def row(self) -> dict[str, Any]:
        """A flat table row (corners as x0, y0, ..., x3, y3)."""
        out = {k: getattr(self, k) for k in ("split", "fold", "image_id", "object_id", "hit", "hit_at_5", "covered",
                                             "reason", "score", "n_candidates", "seconds", "oracle")}
        out.update({f"{a}{i}": float(self.corners[i, j]) for i in range(4) for j, a in enumerate("xy")})
        return out


def backgrounds(raw: Path) -> Callable[[int], np.ndarray | None]:
    """image id -> its empty-scene image (H, W, 3) uint8 from ``backgroundMapping.txt`` and
    ``backgrounds/``, or None where the data set has none. Each background is decoded once
    and returned read-only: many images share one (Cornell: 12 for ~1000 images), and the
    detection stage loads each image in several folds."""
    mapping_file = raw / "backgroundMapping.txt"
    mapping = read_background_mapping(mapping_file) if mapping_file.exists() else {}
    decoded: dict[str, np.ndarray | None] = {}

    def lookup(image_id: int) -> np.ndarray | None:
        name = mapping.get(image_id)
        if not name:
            return None
        if name not in decoded:
            path = raw / "backgrounds" / f"{name}r.png"
            image = read_rgb(path) if path.exists() else None
            if image is not None:
                image.setflags(write=False)
            decoded[name] = image
        return decoded[name]

    return lookup


@dataclass(frozen=True, eq=False)
class LabelledImages:
    """The images detection runs on and what is known of them: the patch artifact ``patches``
    (each labelled rectangle's image, label and corners), each image's files ``samples`` (by
    image id), the ``patch_settings`` its rows were cut with and each image's empty-scene
    image, ``background(image_id)`` (None where there is none)."""

    patches: PatchSet
    samples: Mapping[int, SampleFiles]
    patch_settings: PatchSettings
    background: Callable[[int], np.ndarray | None]

    @classmethod
    def from_folder(cls, patches: PatchSet, raw: Path, patch_settings: PatchSettings) -> "LabelledImages":
        """The images of the data set folder ``raw`` (as the download stage lays it out)."""
        return cls(patches, {s.image_id: s for s in find_samples(raw)}, patch_settings, backgrounds(raw))

    def load(self, image_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(rgb (H, W, 3) uint8, depth (H, W) float metres, background or None) of one image."""
        sample = load_sample(self.samples[image_id], require_depth=True)
        return sample.rgb, sample.depth, self.background(image_id)

    def positives(self, rows: np.ndarray, image_id: int) -> np.ndarray:
        """(R, 4, 2) corners of the positive rectangles of image ``image_id`` among ``rows``."""
        patches = self.patches
        own = rows[patches.image_id[rows] == image_id]
        return patches.corners[own[patches.label[own] == 1]]


def fold_settings(settings: DetectionSettings, patches: PatchSet, train: np.ndarray) -> DetectionSettings:
    """``settings`` with the openings of the labelled positive rectangles among the rows ``train``
    (:meth:`~mmdelm.detection.DetectionSettings.with_openings_for`)."""
    corners = patches.corners[train[patches.label[train] == 1]]
    return settings.with_openings_for(np.linalg.norm(corners[:, 1] - corners[:, 0], axis=1))


def any_match(candidates: Candidates | None, truths: np.ndarray) -> bool:
    """Whether some candidate matches one of the positive rectangles ``truths`` (R, 4, 2) by
    :func:`~mmdelm.evaluation.detection.grasp_match`. Only candidates that can match are
    tested (:func:`~mmdelm.detection.ranker.near_truth`), and the first match ends the search."""
    if candidates is None or len(candidates) == 0:
        return False
    for truth in np.asarray(truths, dtype=np.float64):
        near = near_truth(candidates.corners, candidates.angle_deg, truth, MAX_ANGLE_DEG)
        if any(grasp_match(candidates.corners[k], truth[None]) for k in np.flatnonzero(near)):
            return True
    return False


def pruning_model(spec: ModelSpec | None, patches: PatchSet, train: np.ndarray) -> ScoringModel | None:
    """A level of the cascade before the final model (``spec``: ``scorer.prune`` at
    ``scorer.prune_n_hidden`` or ``scorer.prefilter`` at ``scorer.prefilter_n_hidden``, None for
    none) fitted on the rows ``train``."""
    if spec is None:
        return None
    return ScoringModel(spec.build().fit(model_inputs(spec, patches, train), patches.label[train]), spec)


def ranking_model(
    spec: ModelSpec,
    cascade: Sequence[CascadeLevel],
    images: LabelledImages,
    train: np.ndarray,
    settings: DetectionSettings,
    ranker: RankerSettings,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
) -> ScoringModel:
    """The ranker (:mod:`mmdelm.detection.ranker`) of ``spec`` fitted on the candidates that the
    levels ``cascade`` pass to the final model in the images of the rows ``train`` that have a
    labelled positive, labelled by those rows alone."""
    patches = images.patches
    with_positive = np.unique(patches.image_id[train[patches.label[train] == 1]]).tolist()
    labelled = None
    if ranker.labelled:
        labelled = ({name: data[train] for name, data in patch_data(patches).items()}, patches.label[train])
    return fit_ranker(spec, mine(with_positive, images.load, lambda image_id: images.positives(train, image_id),
                                 cascade, settings, images.patch_settings, ranker, progress), ranker, labelled)


def fold_scorer(
    final: ScoringModel,
    prune_spec: ModelSpec | None,
    ranker: RankerSettings | None,
    images: LabelledImages,
    train: np.ndarray,
    settings: DetectionSettings,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
    prefilter_spec: ModelSpec | None = None,
    prune_weight: float = 0.0,
) -> Scorer:
    """A fold's :class:`~mmdelm.detection.Scorer`: its recognition model ``final`` (fitted on the
    rows ``train``), the pruning model of ``prune_spec`` (with ``prune_weight``, its share of
    the final score; ignored without one), the prefilter of ``prefilter_spec`` and, unless
    ``ranker`` is None, the ranker (:func:`ranking_model`; ``progress`` wraps its images), all
    fitted on ``train``."""
    prune = pruning_model(prune_spec, images.patches, train)
    scorer = Scorer(final, prune, images.patch_settings,
                    prefilter=pruning_model(prefilter_spec, images.patches, train),
                    prune_weight=prune_weight if prune is not None else 0.0)
    if ranker is None:
        return scorer
    rank = ranking_model(final.spec, scorer.cascade(settings), images, train, settings, ranker, progress)
    return dataclasses.replace(scorer, ranker=rank, ranker_weight=ranker.weight)


def detect_fold(
    split: str,
    fold: int,
    scorer: Scorer,
    images: LabelledImages,
    test: np.ndarray,
    settings: DetectionSettings,
    judge: Callable[[int, np.ndarray], bool] | None = None,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
    batch_images: int = BATCH_IMAGES,
) -> list[ImageResult]:
    """Top-1 detection of every test image of one fold that has a positive rectangle. ``test``:
    the fold's test rows of ``images.patches`` (their images are the test images, their positive
    rectangles the truths); ``judge(image_id, corners)``: the synthetic generator's rule, if any.
    The final scoring runs on ``batch_images`` images at once (:func:`detect_images`)."""
    if batch_images < 1:
        raise ValueError(f"batch_images must be >= 1, got {batch_images}")
    patches = images.patches
    results: list[ImageResult] = []
    pending: list[tuple[int, np.ndarray, np.ndarray]] = []  # (image id, its test rows, truths)
    loaded: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []

    def flush() -> None:
        for (image_id, own, truths), found in zip(pending, detect_images(loaded, scorer, settings, top_k=HIT_AT)):
            if found.reason:
                log.warning("image %d (%s-wise fold %d): %s", image_id, split, fold, found.reason)
            corners = found.grasps[0].corners if found.grasps else np.full((4, 2), np.nan)
            hit = bool(found.grasps) and grasp_match(corners, truths)
            oracle = None
            if judge is not None:
                oracle = bool(found.grasps) and judge(image_id, corners)
            results.append(ImageResult(
                split, fold, image_id, int(patches.object_id[own[0]]), hit, np.asarray(corners, float),
                float(found.grasps[0].score) if found.grasps else float("nan"), int(found.n_candidates),
                float(found.timings["total"]), any(grasp_match(g.corners, truths) for g in found.grasps),
                any_match(found.candidates, truths), found.reason, oracle,
            ))
        pending.clear()
        loaded.clear()

    for image_id in progress(np.unique(patches.image_id[test]).tolist()):
        own = test[patches.image_id[test] == image_id]  # the image's test rows
        truths = images.positives(own, image_id)
        if len(truths) == 0:
            continue  # nothing to match: such an image is not counted (Cornell images all have positives)
        pending.append((int(image_id), own, truths))
        loaded.append(images.load(image_id))
        if len(pending) == batch_images:
            flush()
    if pending:
        flush()
    return results


def _per_fold(rows: Sequence[ImageResult], folds: Sequence[int], value: Callable[[ImageResult], bool]) -> np.ndarray:
    """Percentage of each fold's rows for which ``value`` holds, (n_folds,)."""
    return np.array([100 * np.mean([value(r) for r in rows if r.fold == f]) for f in folds])


def summarise_detection(results: Sequence[ImageResult]) -> dict[str, dict[str, Any]]:
    """Per split: accuracy (%) mean and population std over folds and each fold's; per fold hit@5,
    candidate recall (%) and images without a grasp, with their count by reason; the oracle's
    graspable rate (%) where judged, images, and the median seconds per image."""
    out: dict[str, dict[str, Any]] = {}
    for split in dict.fromkeys(r.split for r in results):
        rows = [r for r in results if r.split == split]
        folds = sorted({r.fold for r in rows})
        acc = _per_fold(rows, folds, lambda r: r.hit)
        judged = [r.oracle for r in rows if r.oracle is not None]
        reasons = [r.reason for r in rows if r.reason]
        out[split] = {
            "accuracy": {"mean": float(acc.mean()), "std": float(acc.std()),
                         "folds": {str(f): float(a) for f, a in zip(folds, acc)}},
            "hit_at_5": {str(f): float(a) for f, a in zip(folds, _per_fold(rows, folds, lambda r: r.hit_at_5))},
            "candidate_recall": {str(f): float(a) for f, a in zip(folds, _per_fold(rows, folds, lambda r: r.covered))},
            "no_grasp": {str(f): sum(1 for r in rows if r.fold == f and r.reason) for f in folds},
            "no_grasp_reasons": {reason: reasons.count(reason) for reason in sorted(set(reasons))},
            "oracle_graspable": float(100 * np.mean(judged)) if judged else None,
            "images": len(rows),
            "median_seconds": float(np.median([r.seconds for r in rows])),
        }
    return out


def table2_markdown(summary: Mapping[str, Mapping[str, Any]], title: str) -> str:
    """Table 2: detection accuracy beside Lenz et al. 2015's (which are on the real data)."""
    lines = [f"# {title}", "",
             "| split | ours: top-1 rectangle metric (%), mean +- std | per fold | truly graspable top-1 "
             f"(generator's rule, %) | hit@{HIT_AT} per fold (%) | candidate recall per fold (%) | "
             "no grasp per fold (images) | Lenz et al. 2015 (%, real Cornell) | images | median s/image |",
             "|---|---:|---|---:|---|---|---|---:|---:|---:|"]
    for split, s in summary.items():
        acc = s["accuracy"]
        oracle = "" if s["oracle_graspable"] is None else f"{s['oracle_graspable']:.2f}"
        lenz = LENZ_2015.get(split)
        per_fold = [", ".join(f"{a:.1f}" for a in s[key].values()) for key in ("hit_at_5", "candidate_recall")]
        lines.append(f"| {split}-wise | {acc['mean']:.2f} +- {acc['std']:.2f} | "
                     f"{', '.join(f'{a:.1f}' for a in acc['folds'].values())} | {oracle} | {per_fold[0]} | "
                     f"{per_fold[1]} | {', '.join(str(n) for n in s['no_grasp'].values())} | "
                     f"{'' if lenz is None else f'{lenz:.1f}'} | {s['images']} | {s['median_seconds']:.3f} |")
    lines += ["", "A test image is a hit when its best-scored grasp has IoU > 0.25 with one of its positive "
              "rectangles and a closing edge within 30 degrees of that rectangle's (Lenz et al. 2015). "
              f"hit@{HIT_AT}: one of the {HIT_AT} best grasps (after non-maximum suppression) is. Candidate "
              "recall: some searched candidate is (the ceiling of top-1). "
              "Lenz et al.'s numbers are on the real Cornell data; ours are on the data of this run.", ""]
    reasons = {split: s["no_grasp_reasons"] for split, s in summary.items() if s["no_grasp_reasons"]}
    if reasons:
        lines += ["Images without a grasp, by reason: " + "; ".join(
            f"{split}-wise " + ", ".join(f"{reason} {n}" for reason, n in counts.items())
            for split, counts in reasons.items()) + ".", ""]
    return "\n".join(lines)
