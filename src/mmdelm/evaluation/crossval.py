"""Cross-validation of the configured models on the patch set, fold by fold.

The models of one fold are fitted together by :func:`mmdelm.models.joint.fit_predict`, which
computes every piece they share once (MM-DELM's branches are the first k1 layers of the
RGB-only and depth-only networks); each model predicts exactly what it predicts when fitted alone.
"""

from __future__ import annotations

import os
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mmdelm.features.dataset import PatchSet
from mmdelm.models.joint import FoldPrediction, Member, fit_predict
from mmdelm.models.spec import MODALITIES, ModelSpec, model_input


def fold_model_path(folder: str | os.PathLike[str], split: str, fold: int) -> Path:
    """Where the cv stage saves the model fitted on fold ``fold`` of ``split``."""
    return Path(folder) / f"{split}-{fold}.npz"


def patch_data(patches: PatchSet) -> dict[str, np.ndarray]:
    """Each modality's feature matrix (N, d): ``rgb`` 1728 YUV, ``depth`` 576 features."""
    return {name: getattr(patches, f"x_{name}") for name in MODALITIES}


def model_inputs(spec: ModelSpec, patches: PatchSet, rows: np.ndarray) -> np.ndarray | list[np.ndarray]:
    """What the model of ``spec`` takes in ``fit`` / ``predict`` for the rectangles ``rows``."""
    return model_input(spec.inputs, patch_data(patches), rows)


def members(specs: Sequence[ModelSpec]) -> list[Member]:
    """The unfitted models of ``specs``, each reading its inputs from :func:`patch_data`."""
    return [Member(spec.name, spec.build(), spec.inputs) for spec in specs]


def cross_validate_fold(
    specs: Sequence[ModelSpec], patches: PatchSet, train: np.ndarray, test: np.ndarray,
    keep: Collection[str] = (), starts: dict[str, Any] | None = None,
) -> dict[str, FoldPrediction]:
    """Fit the models ``specs`` on the rows ``train`` and predict the rows ``test`` (see
    :func:`mmdelm.models.joint.fit_predict`); the models named in ``keep`` come back fitted."""
    return fit_predict(members(specs), patch_data(patches), patches.label, train, test, keep, starts)
