"""Stage: `mmdelm predict` on the real Cornell samples that have depth (vendored in
tests/data/cornell-real) with the shipped model -> reports/predict/ (JSON + annotated PNG each).

A qualitative look at real images for a model fitted on this run's data; no accuracy is claimed.
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig

from mmdelm.data.cornell import find_samples
from mmdelm.io import atomic_dir
from mmdelm.predict import load_shipped, predict_image
from stages._app import hydra_app

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> None:
    shipped = load_shipped(Path(cfg.paths.model) / f"{cfg.scorer.model}.npz")
    real = {s.image_id: s for s in find_samples(cfg.paths.cornell_real)}
    missing = [i for i in cfg.report.predict_real_ids if i not in real or real[i].depth_tiff is None]
    if missing:
        raise FileNotFoundError(f"{cfg.paths.cornell_real}: no RGB + depth TIFF for image(s) {missing}")
    with atomic_dir(Path(cfg.paths.reports) / "predict") as out:
        for image_id in cfg.report.predict_real_ids:
            files = real[image_id]
            predict_image(files.rgb, files.depth_tiff, shipped, out, int(cfg.report.predict_top_k))
            log.info("pcd%04d: predicted", image_id)


main = hydra_app(run)

if __name__ == "__main__":
    main()
