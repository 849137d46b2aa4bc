"""Stage: MM-DELM's shared ELM-AE layers on the joined RGB and depth codes (eqs. 10-11)."""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig
from tqdm import tqdm

from mmdelm.evaluation.staged import chain, concat_codes, encode_fold, load_codes, make_stack, save_codes
from stages._app import hydra_app, to_dict

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> None:
    params = to_dict(cfg.fuse)
    rgb = load_codes(Path(cfg.paths.encodings) / "rgb.npz")
    depth = load_codes(Path(cfg.paths.encodings) / "depth.npz")
    fused = {}
    for split in cfg.evaluate.splits:
        fused[split] = []
        for r, d in tqdm(list(zip(rgb[split], depth[split])), desc=f"fuse ({split}-wise)", unit="fold"):
            joined = concat_codes([r, d])
            stack = make_stack(params, "shared") if params["n_layers"] else None
            fused[split].append(chain(joined, encode_fold(joined.train, joined.test, stack)))
    save_codes(cfg.paths.fused, fused, {"input": "shared", **params})
    log.info("fused codes -> %s", cfg.paths.fused)


main = hydra_app(run)

if __name__ == "__main__":
    main()
