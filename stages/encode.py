"""Stage: per-input ELM-AE encodings (rgb, depth, concat), fitted per fold on its training rows.

    python -m stages.encode                       # all inputs of encode.inputs
    python -m stages.encode 'encode.inputs=[depth]' encode.depth.lam=10
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig
from tqdm import tqdm

from mmdelm.evaluation.splits import fold_indices, load_splits
from mmdelm.evaluation.staged import encode_fold, input_features, make_stack, save_codes
from mmdelm.features.dataset import PatchSet
from mmdelm.models import Standardizer
from stages._app import hydra_app, to_dict

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> None:
    patches = PatchSet.load(cfg.paths.patches)
    splits = load_splits(cfg.paths.splits)
    for name in cfg.encode.inputs:
        params = to_dict(cfg.encode[name])
        X = input_features(patches, name)
        codes = {}
        for split in cfg.evaluate.splits:
            folds = splits[split]
            codes[split] = []
            for f in tqdm(range(int(folds.max()) + 1), desc=f"encode {name} ({split}-wise)", unit="fold"):
                train, test = fold_indices(folds, f)
                codes[split].append(encode_fold(
                    X[train], X[test], make_stack(params, name) if params["n_layers"] else None,
                    Standardizer(dtype=params["dtype"]),
                ))
        out = Path(cfg.paths.encodings) / f"{name}.npz"
        save_codes(out, codes, {"input": name, **params})
        log.info("%s codes (%s) -> %s", name, ", ".join(f"{s}: {len(c)} folds" for s, c in codes.items()), out)


main = hydra_app(run)

if __name__ == "__main__":
    main()
