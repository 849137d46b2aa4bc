"""Stage: cross-validate every configured model (Table 1), fold by fold -> data/predictions.npz.

The predictions artifact holds only what the fits determine (verdicts, scores, the models' configs),
so a rerun of the same code on the same data writes it byte for byte and the stages after it (the
sweep) stay cached; each fold's fit and predict seconds go to metrics/cv_seconds.json.

All models are fitted together on each fold's training rectangles, so a piece two models share
(MM-DELM's branches are the first k1 layers of the RGB-only and depth-only networks) is computed
once; each model predicts exactly what it predicts when fitted alone. The fitted scorer.model of
each fold is saved for the detection evaluation (paths.fold_models).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
from omegaconf import DictConfig
from tqdm import tqdm

from mmdelm.evaluation.splits import fold_indices, load_splits
from mmdelm.evaluation.crossval import cross_validate_fold, fold_model_path
from mmdelm.features.dataset import PatchSet
from mmdelm.io import write_json, write_npz
from mmdelm.models import reuse_random_weights
from stages._app import hydra_app
from stages._compute import compute_record
from stages._models import all_models, one_model

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> None:
    specs = all_models(cfg.models)
    one_model(cfg.models, cfg.scorer.model, "scorer.model")  # the model whose fold models are kept
    patches = PatchSet.load(cfg.paths.patches)
    splits = load_splits(cfg.paths.splits)
    arrays: dict[str, np.ndarray] = {}
    timings: dict[str, dict[str, list[dict[str, float]]]] = {name: {} for name in specs}
    n_folds: dict[str, int] = {}
    with compute_record("cv") as record, reuse_random_weights():  # every fold draws the same random weights
        for split in cfg.evaluate.splits:
            folds = splits[split]
            n_folds[split] = int(folds.max()) + 1
            for f in tqdm(range(n_folds[split]), desc=f"Table 1 models ({split}-wise)", unit="fold"):
                train, test = fold_indices(folds, f)
                fitted = cross_validate_fold(list(specs.values()), patches, train, test, keep=(cfg.scorer.model,))
                fitted[cfg.scorer.model].model.save(fold_model_path(cfg.paths.fold_models, split, f))
                for name, pred in fitted.items():
                    arrays[f"{name}/{split}/{f}/predicted"] = pred.predicted
                    arrays[f"{name}/{split}/{f}/scores"] = pred.scores
                    timings[name].setdefault(split, []).append(
                        {"fit_seconds": pred.fit_seconds, "predict_seconds": pred.predict_seconds})
    # The models the predictions were made with (Table 1 is labelled from here), in Table 1's order.
    arrays["model_params"] = np.array(json.dumps({name: spec.config() for name, spec in specs.items()}))
    arrays["folds"] = np.array(json.dumps(n_folds))  # split -> its number of folds, each predicted
    write_npz(cfg.paths.predictions, **arrays)
    write_json(Path(cfg.paths.metrics) / "cv_seconds.json", timings)
    write_json(Path(cfg.paths.metrics) / "cv.json", record)
    log.info("%d models x %s -> %s", len(specs), list(cfg.evaluate.splits), cfg.paths.predictions)


main = hydra_app(run)

if __name__ == "__main__":
    main()
