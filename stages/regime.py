"""Stage: the lambda sweep at one n_h on a quarter-size subset of the data -> metrics/regime.csv
(and metrics/regime.json: seconds and flops).

Beside the main sweep's curve at the same n_h (the full data) it shows what a data set with
fewer training rectangles than hidden nodes does (:mod:`mmdelm.evaluation.regime`).
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

from omegaconf import DictConfig
from tqdm import tqdm

from mmdelm.evaluation.regime import object_subset, train_rows_per_fold
from mmdelm.evaluation.results import rows_frame
from mmdelm.evaluation.splits import make_splits
from mmdelm.evaluation.sweep import code_fingerprint, file_fingerprint, run_sweep
from mmdelm.features.dataset import PatchSet
from mmdelm.io import atomic_path, write_json
from stages._app import hydra_app, to_dict
from stages._compute import compute_record
from stages._models import one_model

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> None:
    r = cfg.regime
    spec = one_model(cfg.models, r.model, "regime.model")  # refused before the cache folder is made
    patches = PatchSet.load(cfg.paths.patches)
    small = object_subset(patches, r.fraction, r.seed)
    folds = make_splits(small.image_id, small.object_id, small.label, cfg.splits.n_folds, cfg.splits.seed)["image"]
    selection = json.dumps({"fraction": r.fraction, "seed": r.seed, "splits": to_dict(cfg.splits)}, sort_keys=True)
    fingerprint = (file_fingerprint([cfg.paths.patches]) + hashlib.sha256(selection.encode()).hexdigest()
                   + code_fingerprint())
    cache = Path(cfg.paths.regime_cache)
    cache.mkdir(parents=True, exist_ok=True)
    with compute_record("regime") as record:
        rows, computed = run_sweep(
            spec, [r.n_hidden], list(r.lam), "all", small, folds,
            "image", cache, fingerprint, progress=lambda jobs: tqdm(jobs, desc="regime (fold)", unit="fold"),
        )
    frame = rows_frame(rows).assign(rectangles=len(small),
                                    train_rectangles=train_rows_per_fold(len(small), cfg.splits.n_folds))
    out = Path(cfg.paths.metrics) / "regime.csv"
    with atomic_path(out) as tmp:
        frame.to_csv(tmp, index=False)
    write_json(Path(cfg.paths.metrics) / "regime.json", {**record, "rows_computed": computed})
    log.info("%d of %d rectangles (%d objects): %d rows (%d computed now) -> %s", len(small), len(patches),
             len(set(small.object_id.tolist())), len(rows), computed, out)


main = hydra_app(run)

if __name__ == "__main__":
    main()
