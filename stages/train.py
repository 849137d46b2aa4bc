"""Hydra app: cross-validate ONE model in memory (the scikit-learn-style estimator).

    python -m stages.train train.model=depth
    python -m stages.train -m train.model=rgb,depth,shallow_fusion,mm_delm     # Table 1 as a multirun
    python -m stages.train -m 'common.n_hidden=range(500,5001,500)' common.lam=1,10,100,1e3  # a sweep

Each run writes result.json (tidy per-fold rows: model, n_hidden, lambda, split, fold, accuracy,
fit and predict seconds, plus the config) into its Hydra output folder;
`python -m stages.collect <multirun folder>` gathers them into one table. Reads the patches and
splits artifacts of the DVC pipeline (`dvc repro splits` first).
"""

from __future__ import annotations

import logging
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from tqdm import tqdm

from mmdelm.evaluation.splits import load_splits
from mmdelm.evaluation.sweep import fit_predict_fold
from mmdelm.features.dataset import PatchSet
from mmdelm.io import write_json
from stages._app import hydra_app, to_dict
from stages._models import one_model

log = logging.getLogger(__name__)


def cross_validate(cfg: DictConfig) -> list[dict]:
    """Per-fold result rows of the model ``train.model`` on every split of ``cfg.evaluate.splits``."""
    spec = one_model(cfg.models, cfg.train.model, "train.model")
    patches = PatchSet.load(cfg.paths.patches)
    splits = load_splits(cfg.paths.splits)
    rows = []
    for split in cfg.evaluate.splits:
        folds = splits[split]
        for f in tqdm(range(int(folds.max()) + 1), desc=f"{spec.name} ({split}-wise)", unit="fold"):
            rows.append(fit_predict_fold(spec, patches, folds, f, split))
    return rows


def run(cfg: DictConfig) -> list[dict]:
    rows = cross_validate(cfg)
    out = Path(HydraConfig.get().runtime.output_dir) / "result.json"
    config = {"model": to_dict(cfg.models[cfg.train.model]), **{k: to_dict(cfg[k]) for k in ("splits", "evaluate")}}
    write_json(out, {"rows": rows, "config": config})
    for split in cfg.evaluate.splits:
        accs = [r["accuracy"] for r in rows if r["split"] == split]
        log.info("%s %s-wise: %.2f%% mean over %d folds", cfg.train.model, split, 100 * sum(accs) / len(accs), len(accs))
    return rows


main = hydra_app(run)

if __name__ == "__main__":
    main()
