"""Stage: fit the detection's scoring models on every rectangle and save them for ``mmdelm predict``.

    python -m stages.ship                      # scorer.model, the cascade's scorer.prefilter and scorer.prune, the ranker
    python -m stages.ship scorer.prefilter=null  # the pruning model scores every candidate
    python -m stages.ship scorer.prune=null scorer.prefilter=null  # no cascade (exhaustive scoring)
    python -m stages.ship scorer.ranker=null   # no ranker: the recognition model alone ranks

Writes the folder ``paths.model`` (:func:`mmdelm.shipping.ship`): ``<scorer.model>.npz``, when
``scorer.prune`` is set ``<scorer.model>.prune.npz``, when ``scorer.prefilter`` is set
``<scorer.model>.prefilter.npz`` and, unless ``scorer.ranker`` is null,
``<scorer.model>.rank.npz`` (mined from the images of ``paths.raw``), with the metadata
``mmdelm predict`` needs; and ``metrics/ship.json`` (seconds and flops of the fits).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from omegaconf import DictConfig

from mmdelm.detection import DetectionSettings
from mmdelm.io import write_json
from mmdelm.detection.ranker import ranker_settings
from mmdelm.shipping import ship
from stages._app import hydra_app, to_dict
from stages._compute import compute_record
from stages._checked import checked
from stages._models import scorer_models

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> Path:
    """Fit and save the shipped model(s); the chosen model's file."""
    # A bad setting fails before fitting, in one line.
    settings = checked(lambda: DetectionSettings.from_config(to_dict(cfg.detect)))
    final, prune, prefilter = scorer_models(cfg.models, cfg.scorer)
    ranker = checked(lambda: ranker_settings(to_dict(cfg.scorer)))
    download_path = Path(cfg.paths.metrics) / "download.json"
    if not download_path.is_file():
        raise FileNotFoundError(f"{download_path}: no such file (run the download stage first)")
    with compute_record("ship") as record:
        path = ship(Path(cfg.paths.model), final, prune, Path(cfg.paths.patches), to_dict(cfg.patches), settings,
                    json.loads(download_path.read_text(encoding="utf-8")), ranker, Path(cfg.paths.raw), prefilter,
                    float(cfg.scorer.prune_weight))
    write_json(Path(cfg.paths.metrics) / "ship.json", record)
    log.info("shipped %s%s%s%s -> %s", final.name, f" with pruning model {prune.name}" if prune else "",
             f", prefilter {prefilter.name}" if prefilter else "",
             " and its ranker" if ranker else "", path)
    return path


main = hydra_app(run)

if __name__ == "__main__":
    main()
