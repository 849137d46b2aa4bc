"""Detection accuracy on the cross-validation folds (Table 2), with the rectangle metric.

For every fold of a split, the fold's fitted scoring model (saved by the ``cv`` stage: trained
on the training folds' rectangles only) and a small pruning model fitted on the same rows
detect the best grasp in each test image; the image counts as a hit when that top-1 grasp
matches one of the image's positive rectangles (:func:`mmdelm.evaluation.detection.grasp_match`:
IoU > 0.25, closing edge within 30 degrees). Accuracy per fold is the fraction of hits over the
fold's test images, as in Lenz et al. 2015 (image-wise and object-wise).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mmdelm.data.cornell import SampleFiles, load_sample, read_background_mapping, read_rgb
from mmdelm.detection import DetectionSettings, Scorer, ScoringModel, detect
from mmdelm.evaluation.detection import grasp_match
from mmdelm.evaluation.crossval import model_inputs
from mmdelm.features.dataset import PatchSet
from mmdelm.features.patches import PatchSettings
from mmdelm.models import BaseModel
from mmdelm.models.spec import ModelSpec

#: Lenz et al. 2015, Table 3 (real Cornell data): detection accuracy (%) of their two-stage
#: deep network, image-wise and object-wise 5-fold.
LENZ_2015 = {"image": 73.9, "object": 75.6}


@dataclass(frozen=True)
class ImageResult:
    """The top-1 detection of one test image: its fold, whether it matches a positive, its
    rectangle (4, 2) (NaN when nothing was detected), score and candidate count, seconds."""

    split: str
    fold: int
    image_id: int
    object_id: int
    hit: bool
    corners: np.ndarray
    score: float
    n_candidates: int
    seconds: float
    oracle: bool | None = None  # the generator's own rule on the top-1 rectangle (synthetic data)

    def row(self) -> dict[str, Any]:
        """A flat table row (corners as x0, y0, ..., x3, y3)."""
        out = {k: getattr(self, k) for k in ("split", "fold", "image_id", "object_id", "hit", "score",
                                             "n_candidates", "seconds", "oracle")}
        out.update({f"{a}{i}": float(self.corners[i, j]) for i in range(4) for j, a in enumerate("xy")})
        return out


def backgrounds(raw: Path) -> Callable[[int], np.ndarray | None]:
    """image id -> its empty-scene image (H, W, 3) uint8 from ``backgroundMapping.txt`` and
    ``backgrounds/``, or None where the data set has none."""
    mapping_file = raw / "backgroundMapping.txt"
    mapping = read_background_mapping(mapping_file) if mapping_file.exists() else {}

    def lookup(image_id: int) -> np.ndarray | None:
        name = mapping.get(image_id)
        path = raw / "backgrounds" / f"{name}r.png" if name else None
        return read_rgb(path) if path is not None and path.exists() else None

    return lookup


def pruning_model(spec: ModelSpec | None, patches: PatchSet, train: np.ndarray) -> ScoringModel | None:
    """The cascade's first stage (``spec``: ``scorer.prune`` at ``scorer.prune_n_hidden``, None
    for none) fitted on the rows ``train``."""
    if spec is None:
        return None
    return ScoringModel(spec.build().fit(model_inputs(spec, patches, train), patches.label[train]), spec)


def detect_fold(
    split: str,
    fold: int,
    final: BaseModel,
    final_spec: ModelSpec,
    prune: ScoringModel | None,
    patches: PatchSet,
    test: np.ndarray,
    samples: Mapping[int, SampleFiles],
    patch_settings: PatchSettings,
    settings: DetectionSettings,
    background: Callable[[int], np.ndarray | None],
    judge: Callable[[int, np.ndarray], bool] | None = None,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
) -> list[ImageResult]:
    """Top-1 detection of every test image of one fold that has a positive rectangle. ``test``:
    the fold's test rows of ``patches`` (their images are the test images, their positive
    rectangles the truths); ``judge(image_id, corners)``: the synthetic generator's rule, if any."""
    scorer = Scorer(ScoringModel(final, final_spec), prune, patch_settings)
    results = []
    for image_id in progress(np.unique(patches.image_id[test]).tolist()):
        rows = test[patches.image_id[test] == image_id]
        truths = patches.corners[rows[patches.label[rows] == 1]]
        if len(truths) == 0:
            continue  # nothing to match: such an image is not counted (Cornell images all have positives)
        sample = load_sample(samples[image_id], require_depth=True)
        found = detect(sample.rgb, sample.depth, scorer, settings, top_k=1, background=background(image_id))
        corners = found.grasps[0].corners if found.grasps else np.full((4, 2), np.nan)
        hit = bool(found.grasps) and grasp_match(corners, truths)
        oracle = None
        if judge is not None:
            oracle = bool(found.grasps) and judge(image_id, corners)
        results.append(ImageResult(
            split, fold, int(image_id), int(patches.object_id[rows[0]]), hit, np.asarray(corners, float),
            float(found.grasps[0].score) if found.grasps else float("nan"), int(found.n_candidates),
            float(found.timings["total"]), oracle,
        ))
    return results


def summarise_detection(results: Sequence[ImageResult]) -> dict[str, dict[str, Any]]:
    """Per split: accuracy (%) mean and population std over folds, each fold's, the oracle's
    graspable rate (%) where judged, images, and the median seconds per image."""
    out: dict[str, dict[str, Any]] = {}
    for split in dict.fromkeys(r.split for r in results):
        rows = [r for r in results if r.split == split]
        folds = sorted({r.fold for r in rows})
        acc = np.array([100 * np.mean([r.hit for r in rows if r.fold == f]) for f in folds])
        judged = [r.oracle for r in rows if r.oracle is not None]
        out[split] = {
            "accuracy": {"mean": float(acc.mean()), "std": float(acc.std()),
                         "folds": {str(f): float(a) for f, a in zip(folds, acc)}},
            "oracle_graspable": float(100 * np.mean(judged)) if judged else None,
            "images": len(rows),
            "median_seconds": float(np.median([r.seconds for r in rows])),
        }
    return out


def table2_markdown(summary: Mapping[str, Mapping[str, Any]], title: str) -> str:
    """Table 2: detection accuracy beside Lenz et al. 2015's (which are on the real data)."""
    lines = [f"# {title}", "",
             "| split | ours: top-1 rectangle metric (%), mean +- std | per fold | truly graspable top-1 "
             "(generator's rule, %) | Lenz et al. 2015 (%, real Cornell) | images | median s/image |",
             "|---|---:|---|---:|---:|---:|---:|"]
    for split, s in summary.items():
        acc = s["accuracy"]
        oracle = "" if s["oracle_graspable"] is None else f"{s['oracle_graspable']:.2f}"
        lenz = LENZ_2015.get(split)
        lines.append(f"| {split}-wise | {acc['mean']:.2f} +- {acc['std']:.2f} | "
                     f"{', '.join(f'{a:.1f}' for a in acc['folds'].values())} | {oracle} | "
                     f"{'' if lenz is None else f'{lenz:.1f}'} | {s['images']} | {s['median_seconds']:.3f} |")
    lines += ["", "A test image is a hit when its best-scored grasp has IoU > 0.25 with one of its positive "
              "rectangles and a closing edge within 30 degrees of that rectangle's (Lenz et al. 2015). "
              "Lenz et al.'s numbers are on the real Cornell data; ours are on the data of this run.", ""]
    return "\n".join(lines)
