"""Stage: image-wise and object-wise k-fold assignments of the patch set."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from mmdelm.evaluation.splits import make_splits, save_splits
from mmdelm.features.dataset import PatchSet
from mmdelm.io import write_json
from stages._app import hydra_app

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> None:
    patches = PatchSet.load(cfg.paths.patches)
    splits = make_splits(
        patches.image_id, patches.object_id, patches.label, cfg.splits.n_folds, cfg.splits.seed
    )
    save_splits(cfg.paths.splits, splits)
    summary: dict = {}
    for kind, folds in splits.items():
        summary[kind] = [
            {"fold": f, "rectangles": int((folds == f).sum()),
             "positives": int(patches.label[folds == f].sum())}
            for f in range(cfg.splits.n_folds)
        ]
        log.info("%s-wise folds: sizes %s", kind, np.bincount(folds).tolist())
    write_json(Path(cfg.paths.metrics) / "splits.json", summary)


main = hydra_app(run)

if __name__ == "__main__":
    main()
