"""Stage: the final ELM classifier of each Table 1 model, per fold; test predictions and times.

RGB-only and depth-only continue their branch's ELM-AE stack from layer k1 to n_layers (the same
random layers a DeepELM named "rgb"/"depth" draws), shallow fusion reads the concat stack,
MM-DELM the fused stack; every model ends in the ridge readout (eqs. 12, 15).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
from omegaconf import DictConfig
from tqdm import tqdm

from mmdelm.evaluation.splits import fold_indices, load_splits
from mmdelm.evaluation.staged import MODELS, chain, encode_fold, load_codes, make_stack, readout_fold
from mmdelm.features.dataset import PatchSet
from mmdelm.io import write_npz
from stages._app import hydra_app, to_dict

log = logging.getLogger(__name__)


def model_codes(cfg: DictConfig, name: str) -> dict:
    """codes[split][fold] feeding model ``name``'s readout."""
    enc = Path(cfg.paths.encodings)
    if name == "mm_delm":
        return load_codes(cfg.paths.fused)
    if name == "shallow_fusion":
        return load_codes(enc / "concat.npz")
    branch = load_codes(enc / f"{name}.npz")
    c = cfg.classify
    k1 = int(cfg.encode[name].n_layers)
    more = {"n_hidden": c.n_hidden, "n_layers": int(c.n_layers) - k1, "lam": c.lam_ae,
            "random_state": c.random_state, "dtype": c.dtype}
    if more["n_layers"] < 0:
        raise ValueError(f"classify.n_layers={c.n_layers} is less than encode.{name}.n_layers={k1}")
    if more["n_layers"] == 0:
        return branch
    return {split: [chain(b, encode_fold(b.train, b.test, make_stack(more, name, first_layer=k1)))
                    for b in tqdm(folds, desc=f"{name} layers {k1}..{c.n_layers} ({split}-wise)", unit="fold")]
            for split, folds in branch.items()}


def run(cfg: DictConfig) -> None:
    patches = PatchSet.load(cfg.paths.patches)
    splits = load_splits(cfg.paths.splits)
    arrays, timings = {}, {}
    for name in MODELS:
        codes = model_codes(cfg, name)
        timings[name] = {}
        for split in cfg.evaluate.splits:
            rows = []
            for f, fold_codes in enumerate(codes[split]):
                train, test = fold_indices(splits[split], f)
                pred = readout_fold(fold_codes, patches.label[train], cfg.classify.lam, cfg.classify.dtype)
                arrays[f"{name}/{split}/{f}/predicted"] = pred.predicted
                arrays[f"{name}/{split}/{f}/scores"] = pred.scores
                rows.append({"fit_seconds": fold_codes.fit_seconds + pred.fit_seconds,
                             "predict_seconds": fold_codes.predict_seconds + pred.predict_seconds})
            timings[name][split] = rows
        log.info("%s classified", name)
    arrays["timings"] = np.array(json.dumps(timings))
    arrays["config"] = np.array(json.dumps(to_dict(cfg.classify)))
    write_npz(cfg.paths.predictions, **arrays)


main = hydra_app(run)

if __name__ == "__main__":
    main()
