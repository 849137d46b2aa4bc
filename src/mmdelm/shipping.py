"""Shipping the detection's scoring models (the pipeline's ``ship`` stage, at training time).

:func:`ship` fits the scoring models on every labelled rectangle and writes them;
:func:`mmdelm.predict.load_shipped` reads them back for ``mmdelm predict``.

A shipped model is a model file of :mod:`mmdelm.models` (one npz) whose metadata
(:func:`mmdelm.models.load_model_with_metadata`) follows :data:`SHIP_SCHEMA`:

- ``schema``: :data:`SHIP_SCHEMA`;
- ``model``: its name (the key of its ``models.<name>`` config node);
- ``model_config``: that node as it was built from (``_target_``, ``inputs`` and its parameters,
  :meth:`mmdelm.models.spec.ModelSpec.config`);
- ``patches``: the ``patches`` config group, so candidates are cut as the training patches
  were (:class:`~mmdelm.features.patches.PatchSettings` reads ``size``,
  ``depth_outlier_sigma``, ``depth_std_floor``);
- ``detect``: the :class:`~mmdelm.detection.DetectionSettings` to detect with (with
  ``openings_from_training``, ``openings_px`` covers the widths of every labelled positive
  rectangle it was fitted on, :func:`mmdelm.evaluation.detection_cv.fold_settings`);
- ``data``: what it was fitted on: ``source`` and ``counts`` of metrics/download.json,
  ``rectangles``, ``positives``, ``images``, ``patches_file`` and ``patches_sha256``;
- ``mmdelm_version``;
- ``prune``: the cascade's pruning model, ``{"file": name beside this file, "model": its
  name, "sha256": of that file, "weight": its share of a final candidate's score
  (``scorer.prune_weight``)}``, or null (the companion models' own files have null here);
- ``prefilter``: the cascade's prefilter, ``{"file", "model", "sha256"}``, or null
  (null in the companion models' own files);
- ``ranker``: the ranker (:mod:`mmdelm.detection.ranker`), ``{"file", "model", "sha256",
  "weight"}`` as ``prune`` (``"weight"``: ``scorer.ranker.weight``), or null (null in the
  companion models' own files).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mmdelm import __version__
from mmdelm.detection import DetectionSettings, ScoringModel
from mmdelm.detection.scoring import cascade_levels
from mmdelm.detection.ranker import RankerSettings
from mmdelm.evaluation.crossval import model_inputs
from mmdelm.evaluation.detection_cv import LabelledImages, fold_settings, ranking_model
from mmdelm.features.dataset import PatchSet
from mmdelm.features.patches import PatchSettings
from mmdelm.io import atomic_dir, sha256_file
from mmdelm.models import BaseModel
from mmdelm.models.spec import ModelSpec

log = logging.getLogger(__name__)

#: Identifier of the metadata layout of a shipped model (the module docstring).
SHIP_SCHEMA = "mmdelm.ship/6"  # /5 detected without smoothing (no detect.smooth_weight); /4 had no prune weight; /3 no prefilter; /2 no ranker; /1: model_config was the old shared `model` group
#: Key -> JSON type of a shipped model's metadata (the module docstring), but ``schema``.
SHIP_KEYS: dict[str, type | tuple[type, ...]] = {
    "model": str, "model_config": dict, "patches": dict, "detect": dict, "data": dict, "mmdelm_version": str,
    "prune": (dict, type(None)), "prefilter": (dict, type(None)), "ranker": (dict, type(None)),
}
#: Key -> JSON type of its ``prefilter`` entry ...
PREFILTER_KEYS: dict[str, type] = {"file": str, "model": str, "sha256": str}
#: ... and of its ``prune`` and ``ranker`` entries (a model whose score weighs in).
WEIGHED_KEYS: dict[str, type] = {**PREFILTER_KEYS, "weight": float}
#: File names of the pruning model, the prefilter and the ranker beside the chosen one:
#: ``<model>.prune.npz``, ``<model>.prefilter.npz``, ``<model>.rank.npz``.
PRUNE_SUFFIX = ".prune.npz"
PREFILTER_SUFFIX = ".prefilter.npz"
RANKER_SUFFIX = ".rank.npz"


def fit_on_all(spec: ModelSpec, patches: PatchSet) -> BaseModel:
    """The model of ``spec`` fitted on every rectangle of ``patches``."""
    rows = np.arange(len(patches))
    start = time.perf_counter()
    model = spec.build().fit(model_inputs(spec, patches, rows), patches.label)
    log.info("%s fitted on %d rectangles in %.1f s", spec.name, len(patches), time.perf_counter() - start)
    return model


def fitted_on(patches_path: Path, patches: PatchSet, download: Mapping[str, Any]) -> dict[str, Any]:
    """The ``data`` metadata: source and counts of the download record, the patch artifact."""
    return {
        "source": download["source"],
        "counts": download["counts"],
        "rectangles": len(patches),
        "positives": int(np.count_nonzero(patches.label == 1)),
        "images": int(np.unique(patches.image_id).size),
        "patches_file": str(patches_path),
        "patches_sha256": sha256_file(patches_path),
    }


def check_patch_size(patches_path: Path, patches: PatchSet, size: int) -> None:
    """ValueError unless the artifact was cut at ``size``: predict cuts at the recorded size, so
    a stale artifact would ship a model that cannot score its candidates."""
    if patches.x_depth.shape[1] != size * size:
        raise ValueError(
            f"{patches_path}: {patches.x_depth.shape[1]} depth features per rectangle, "
            f"patches.size = {size} means {size * size}; rerun the patches stage"
        )


def ship(
    out: Path, final: ModelSpec, prune: ModelSpec | None, patches_path: Path,
    patches_config: Mapping[str, Any], settings: DetectionSettings, download: Mapping[str, Any],
    ranker: RankerSettings | None = None, raw: Path | None = None, prefilter: ModelSpec | None = None,
    prune_weight: float = 0.0,
) -> Path:
    """Fit the scoring models on every rectangle of the artifact ``patches_path`` and write the
    folder ``out`` (replaced whole): ``<name>.npz``, with ``prune`` ``<name>.prune.npz``, with
    ``prefilter`` ``<name>.prefilter.npz`` and with ``ranker`` ``<name>.rank.npz`` (fitted on the
    candidates of the images of the data set at
    ``raw``, :func:`mmdelm.evaluation.detection_cv.ranking_model`), with :data:`SHIP_SCHEMA`
    metadata (``prune_weight``: the pruning model's share of a final candidate's score).
    Returns the chosen model's file."""
    if ranker is not None and raw is None:
        raise ValueError("a ranker is mined from the images: ship(..., raw=the data set's folder)")
    patches = PatchSet.load(patches_path)
    check_patch_size(patches_path, patches, int(patches_config["size"]))
    data = fitted_on(patches_path, patches, download)
    rows = np.arange(len(patches))
    # The openings of every labelled positive rectangle, as the detection stage derives each
    # fold's from its training rows: predict has no training rectangles to derive them from.
    settings = fold_settings(settings, patches, rows)

    def metadata(spec: ModelSpec, companions: Mapping[str, dict[str, Any] | None] | None = None) -> dict[str, Any]:
        return {"schema": SHIP_SCHEMA, "model": spec.name, "model_config": spec.config(),
                "patches": dict(patches_config), "detect": dataclasses.asdict(settings), "data": data,
                "mmdelm_version": __version__, "prune": None, "prefilter": None, "ranker": None,
                **(companions or {})}

    def reference(spec: ModelSpec, file: str, saved: Path) -> dict[str, Any]:
        return {"file": file, "model": spec.name, "sha256": sha256_file(saved)}

    name = f"{final.name}.npz"
    # One folder, replaced whole: no file of an earlier scoring, pruning or ranking model lingers.
    with atomic_dir(out) as tmp:
        companions: dict[str, dict[str, Any] | None] = {}
        fitted: dict[str, ScoringModel | None] = {}
        for key, spec, suffix in (("prune", prune, PRUNE_SUFFIX), ("prefilter", prefilter, PREFILTER_SUFFIX)):
            fitted[key] = companions[key] = None
            if spec is not None:
                level = fitted[key] = ScoringModel(fit_on_all(spec, patches), spec)
                companions[key] = reference(spec, final.name + suffix,
                                            level.model.save(tmp / (final.name + suffix), metadata(spec)))
        if companions["prune"] is not None:
            companions["prune"]["weight"] = float(prune_weight)
        if ranker is not None:
            assert raw is not None
            start = time.perf_counter()
            images = LabelledImages.from_folder(patches, raw, PatchSettings.from_config(patches_config))
            cascade = cascade_levels(fitted["prefilter"], fitted["prune"], settings)
            rank = ranking_model(final, cascade, images, rows, settings, ranker)
            log.info("ranker fitted in %.1f s", time.perf_counter() - start)
            companions["ranker"] = {**reference(rank.spec, final.name + RANKER_SUFFIX,
                                                rank.model.save(tmp / (final.name + RANKER_SUFFIX), metadata(rank.spec))),
                                    "weight": float(ranker.weight)}
        fit_on_all(final, patches).save(tmp / name, metadata(final, companions))
    return out / name
