"""Stage: grasp detection on the test images of every fold -> Table 2 (rectangle metric).

Reuses each fold's scorer.model saved by the cv stage (fitted on the training folds only), fits
the cascade's small models (scorer.prefilter and scorer.prune at their n_hidden) on the same rows and,
unless scorer.ranker is null, the ranker on the candidates of the training images
(:mod:`mmdelm.detection.ranker`); on synthetic data the generator's own rule also judges every
top-1 grasp.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import pandas as pd
from omegaconf import DictConfig
from tqdm import tqdm

from mmdelm.detection import DetectionSettings, ScoringModel
from mmdelm.detection.ranker import ranker_settings
from mmdelm.evaluation.detection_cv import (
    LabelledImages,
    detect_fold,
    fold_settings,
    fold_scorer,
    summarise_detection,
    table2_markdown,
)
from mmdelm.evaluation.splits import fold_indices, load_splits
from mmdelm.evaluation.crossval import fold_model_path
from mmdelm.features.dataset import PatchSet
from mmdelm.features.patches import PatchSettings
from mmdelm.io import atomic_path, write_json, write_text
from mmdelm.models import load_model
from mmdelm.synthetic.oracle import SCENE_FOLDER, load_scene
from mmdelm.synthetic.oracle import judge as judge_grasp
from stages._app import hydra_app, to_dict
from stages._compute import compute_record
from stages._checked import checked
from stages._models import scorer_models

log = logging.getLogger(__name__)


def oracle(raw: Path) -> Callable[[int, np.ndarray], bool]:
    """(image id, corners (4, 2)) -> whether the generator's rule calls that rectangle graspable."""
    def judge(image_id: int, corners: np.ndarray) -> bool:
        return judge_grasp(load_scene(raw, image_id), corners).positive

    return judge


def run(cfg: DictConfig) -> None:
    final_spec, prune_spec, prefilter_spec = scorer_models(cfg.models, cfg.scorer)
    ranker = checked(lambda: ranker_settings(to_dict(cfg.scorer)))
    settings = checked(lambda: DetectionSettings.from_config(to_dict(cfg.detect)))
    patches = PatchSet.load(cfg.paths.patches)
    splits = load_splits(cfg.paths.splits)
    raw = Path(cfg.paths.raw)
    images = LabelledImages.from_folder(patches, raw, PatchSettings.from_config(cfg.patches))
    # Synthetic data keeps each scene's geometry: the generator's own rule judges the top-1 grasps.
    judge = oracle(raw) if (raw / SCENE_FOLDER).is_dir() else None
    results = []
    with compute_record("detection") as record:
        for split in cfg.evaluate.splits:
            folds = splits[split]
            for f in range(int(folds.max()) + 1):
                train, test = fold_indices(folds, f)
                final = ScoringModel(load_model(fold_model_path(cfg.paths.fold_models, split, f)), final_spec)
                searched = fold_settings(settings, patches, train)
                start = time.perf_counter()
                scorer = fold_scorer(
                    final, prune_spec, ranker, images, train, searched,
                    progress=lambda ids: tqdm(ids, desc=f"mine ({split}-wise fold {f})", unit="image"),
                    prefilter_spec=prefilter_spec, prune_weight=float(cfg.scorer.prune_weight))
                fitted = time.perf_counter()
                found = detect_fold(
                    split, f, scorer, images, test, searched, judge,
                    progress=lambda ids: tqdm(ids, desc=f"detect ({split}-wise fold {f})", unit="image"),
                )
                results += found
                # Where a fold's time goes: the cascade's fits, mining and the ranker's fit,
                # against the test images' detection (the stage's share of the peak is read from both).
                log.info("%s-wise fold %d: scorer fitted in %.1f s (mining included), %d test images detected in %.1f s",
                         split, f, fitted - start, len(found), time.perf_counter() - fitted)
    summary = summarise_detection(results)
    metrics = Path(cfg.paths.metrics)
    write_json(metrics / "detection.json", {
        **{split: {"acc": round(s["accuracy"]["mean"], 2), "std": round(s["accuracy"]["std"], 2),
                   "hit_at_5": round(float(np.mean(list(s["hit_at_5"].values()))), 2),
                   "candidate_recall": round(float(np.mean(list(s["candidate_recall"].values()))), 2),
                   "no_grasp": sum(s["no_grasp"].values()),
                   **({"oracle": round(s["oracle_graspable"], 2)} if s["oracle_graspable"] is not None else {})}
           for split, s in summary.items()},
        **record,
    })
    with atomic_path(metrics / "detection_images.csv") as tmp:
        pd.DataFrame([r.row() for r in results]).to_csv(tmp, index=False)
    prefilter = f" after a {cfg.scorer.prefilter} prefilter" if cfg.scorer.prefilter else ""
    write_text(Path(cfg.paths.reports) / "table2.md", table2_markdown(
        summary, f"Table 2: grasp detection ({cfg.data.source} data, {len(images.samples)} images, "
                 f"{cfg.scorer.model} scoring{'' if ranker is None else ' with its ranker'}, "
                 f"{cfg.scorer.prune or 'no'} pruning{prefilter})"))
    for split, s in summary.items():
        log.info("%s-wise detection: %.2f +- %.2f %% over %d images (median %.3f s/image)", split,
                 s["accuracy"]["mean"], s["accuracy"]["std"], s["images"], s["median_seconds"])


main = hydra_app(run)

if __name__ == "__main__":
    main()
