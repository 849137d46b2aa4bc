"""Stage: fit the detection's scoring models on every rectangle and save them for ``mmdelm predict``.

    python -m stages.ship                      # scorer.model, plus the cascade's scorer.prune model
    python -m stages.ship scorer.prune=null    # the chosen model alone (exhaustive scoring)

Writes the folder ``paths.model``: ``<scorer.model>.npz`` and, when ``scorer.prune`` is set,
``<scorer.model>.prune.npz``, both in the npz format of :mod:`mmdelm.models`, with the metadata
:data:`mmdelm.cli.SHIP_SCHEMA` describes (registry name, model config, patch and detection
settings, the data it was fitted on). Hyper-parameters as the detection stage builds them: the
``model`` config group's, and for the pruning model ``n_hidden = scorer.prune_n_hidden``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

import mmdelm
from mmdelm.cli import SHIP_SCHEMA
from mmdelm.detection import DetectionSettings
from mmdelm.evaluation.staged import model_inputs
from mmdelm.features.dataset import PatchSet
from mmdelm.io import atomic_dir, sha256_file
from mmdelm.models._base import BaseModel
from mmdelm.models.registry import build_model, get_spec
from stages._app import hydra_app, to_dict

log = logging.getLogger(__name__)

#: File name of the pruning model beside the chosen one: ``<scorer.model>.prune.npz``.
PRUNE_SUFFIX = ".prune.npz"


def model_configs(cfg: DictConfig) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """The ``model`` config of ``scorer.model`` and of ``scorer.prune`` (None without one), each
    with ``name`` set to its registry name."""
    model = to_dict(cfg.model)
    final = {**model, "name": cfg.scorer.model}
    if cfg.scorer.prune is None:
        return final, None
    return final, {**model, "name": cfg.scorer.prune, "n_hidden": int(cfg.scorer.prune_n_hidden)}


def fit_on_all(params: dict[str, Any], patches: PatchSet) -> BaseModel:
    """The registry model ``params["name"]`` fitted on every rectangle of ``patches``."""
    spec = get_spec(params["name"])
    rows = np.arange(len(patches))
    start = time.perf_counter()
    model = build_model(spec.name, params).fit(model_inputs(spec, patches, rows), patches.label)
    log.info("%s fitted on %d rectangles in %.1f s", spec.name, len(patches), time.perf_counter() - start)
    return model


def fitted_on(cfg: DictConfig, patches: PatchSet) -> dict[str, Any]:
    """The ``data`` metadata: source and counts of metrics/download.json, the patch artifact."""
    download_path = Path(cfg.paths.metrics) / "download.json"
    if not download_path.is_file():
        raise FileNotFoundError(f"{download_path}: no such file (run the download stage first)")
    download = json.loads(download_path.read_text(encoding="utf-8"))
    return {
        "source": download["source"],
        "counts": download["counts"],
        "rectangles": len(patches),
        "positives": int(np.count_nonzero(patches.label == 1)),
        "images": int(np.unique(patches.image_id).size),
        "patches_file": str(cfg.paths.patches),
        "patches_sha256": sha256_file(cfg.paths.patches),
    }


def check_patch_size(cfg: DictConfig, patches: PatchSet) -> None:
    """ValueError unless the artifact was cut at ``patches.size``: predict cuts at the recorded
    size, so a stale artifact would ship a model that cannot score its candidates."""
    size = int(cfg.patches.size)
    if patches.x_depth.shape[1] != size * size:
        raise ValueError(
            f"{cfg.paths.patches}: {patches.x_depth.shape[1]} depth features per rectangle, "
            f"patches.size = {size} means {size * size}; rerun the patches stage"
        )


def metadata(
    cfg: DictConfig, params: dict[str, Any], data: dict[str, Any], settings: DetectionSettings,
    prune: dict[str, Any] | None,
) -> dict[str, Any]:
    """The :data:`~mmdelm.cli.SHIP_SCHEMA` metadata of the model built from ``params``."""
    return {
        "schema": SHIP_SCHEMA,
        "model": params["name"],
        "model_config": params,
        "patches": to_dict(cfg.patches),
        "detect": dataclasses.asdict(settings),
        "data": data,
        "mmdelm_version": mmdelm.__version__,
        "prune": prune,
    }


def run(cfg: DictConfig) -> Path:
    """Fit and save the shipped model(s); the chosen model's file."""
    settings = DetectionSettings.from_config(to_dict(cfg.detect))  # a bad setting fails before fitting
    final_params, prune_params = model_configs(cfg)
    patches = PatchSet.load(cfg.paths.patches)
    check_patch_size(cfg, patches)
    data = fitted_on(cfg, patches)
    out, name = Path(cfg.paths.model), f"{final_params['name']}.npz"
    # One folder, replaced whole: no file of an earlier scorer.model or pruning model lingers.
    with atomic_dir(out) as tmp:
        prune = None
        if prune_params is not None:
            prune_file = final_params["name"] + PRUNE_SUFFIX
            saved = fit_on_all(prune_params, patches).save(
                tmp / prune_file, metadata(cfg, prune_params, data, settings, None)
            )
            prune = {"file": prune_file, "model": prune_params["name"], "sha256": sha256_file(saved)}
        fit_on_all(final_params, patches).save(tmp / name, metadata(cfg, final_params, data, settings, prune))
    log.info("shipped %s%s -> %s", final_params["name"],
             f" with pruning model {prune_params['name']}" if prune_params else "", out / name)
    return out / name


main = hydra_app(run)

if __name__ == "__main__":
    main()
