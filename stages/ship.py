"""Stage: fit the detection's scoring models on every rectangle and save them for ``mmdelm predict``.

    python -m stages.ship                      # scorer.model, plus the cascade's scorer.prune model
    python -m stages.ship scorer.prune=null    # the chosen model alone (exhaustive scoring)

Writes the folder ``paths.model`` (:func:`mmdelm.shipping.ship`): ``<scorer.model>.npz`` and, when
``scorer.prune`` is set, ``<scorer.model>.prune.npz``, with the metadata ``mmdelm predict`` needs;
and ``metrics/ship.json`` (seconds and flops of the fits).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from omegaconf import DictConfig

from mmdelm.detection import DetectionSettings, scorer_specs
from mmdelm.io import write_json
from mmdelm.shipping import ship
from stages._app import hydra_app, to_dict
from stages._compute import compute_record
from stages._models import scoring_models

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> Path:
    """Fit and save the shipped model(s); the chosen model's file."""
    settings = DetectionSettings.from_config(to_dict(cfg.detect))  # a bad setting fails before fitting
    scorer = cfg.scorer
    final, prune = scorer_specs(scoring_models(cfg.models, scorer.model, scorer.prune), scorer.model, scorer.prune,
                                scorer.prune_n_hidden)
    download_path = Path(cfg.paths.metrics) / "download.json"
    if not download_path.is_file():
        raise FileNotFoundError(f"{download_path}: no such file (run the download stage first)")
    with compute_record("ship") as record:
        path = ship(Path(cfg.paths.model), final, prune, Path(cfg.paths.patches), to_dict(cfg.patches), settings,
                    json.loads(download_path.read_text(encoding="utf-8")))
    write_json(Path(cfg.paths.metrics) / "ship.json", record)
    log.info("shipped %s%s -> %s", final.name, f" with pruning model {prune.name}" if prune else "", path)
    return path


main = hydra_app(run)

if __name__ == "__main__":
    main()
