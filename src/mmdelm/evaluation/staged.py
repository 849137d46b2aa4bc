"""The four Table 1 models, split into cacheable pieces and cross-validated fold by fold.

The DVC pipeline runs each model as a chain of pieces fitted on a fold's training rectangles:

- ``encode`` (per input ``rgb``, ``depth``, ``concat``): Standardizer -> ELM-AE stack;
- ``fuse``: the RGB and depth codes side by side -> MM-DELM's shared ELM-AE stack;
- ``classify``: the RGB-only / depth-only networks continue their branch stack to ``n_layers``;
  every model ends in the ridge readout.

The pieces are seeded as the in-memory models seed them (:class:`mmdelm.models.ELMAEStack` by
stack name and layer index), so a chain predicts exactly what ``DeepELM`` / ``ShallowFusionELM``
/ ``MMDELM`` fitted on the same fold predict (tests/test_staged.py checks it).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mmdelm.features.dataset import PatchSet
from mmdelm.io import write_npz
from mmdelm.models import MMDELM, DeepELM, ELMAEStack, RidgeReadout, ShallowFusionELM, Standardizer

MODELS = ("rgb", "depth", "shallow_fusion", "mm_delm")
INPUTS = ("rgb", "depth", "concat")


@dataclass(frozen=True)
class FoldCodes:
    """Codes of one fold: train (n_train, L) and test (n_test, L) float, and the seconds spent
    fitting (train codes included) and transforming the test rows."""

    train: np.ndarray
    test: np.ndarray
    fit_seconds: float
    predict_seconds: float


#: codes[split][fold]
Codes = dict[str, list[FoldCodes]]


def input_features(patches: PatchSet, name: str) -> np.ndarray:
    """Feature matrix (N, d) of input ``rgb`` (1728), ``depth`` (576) or ``concat`` (2304)."""
    if name == "rgb":
        return patches.x_rgb
    if name == "depth":
        return patches.x_depth
    if name == "concat":
        return ShallowFusionELM.concatenate([patches.x_rgb, patches.x_depth])
    raise ValueError(f"unknown input {name!r}; expected one of {INPUTS}")


def make_stack(params: Mapping[str, Any], name: str, first_layer: int = 0) -> ELMAEStack:
    """ELM-AE stack of ``params['n_layers']`` layers of ``params['n_hidden']`` nodes, named ``name``."""
    return ELMAEStack(
        layer_sizes=(int(params["n_hidden"]),) * int(params["n_layers"]),
        lam=params["lam"],
        random_state=int(params["random_state"]),
        name=name,
        first_layer=first_layer,
        dtype=params["dtype"],
    )


def encode_fold(
    X_train: np.ndarray,
    X_test: np.ndarray,
    stack: ELMAEStack | None,
    standardizer: Standardizer | None = None,
) -> FoldCodes:
    """Fit ``standardizer`` and ``stack`` on ``X_train``; codes of train and test rows.

    Train codes come from ``fit_transform`` and test codes from ``transform``, exactly as the
    in-memory models compute them in ``fit`` and ``predict``.
    """
    start = time.perf_counter()
    Z = standardizer.fit(X_train).transform(X_train) if standardizer is not None else X_train
    train = stack.fit_transform(Z) if stack is not None else Z
    fitted = time.perf_counter()
    Z = standardizer.transform(X_test) if standardizer is not None else X_test
    test = stack.transform(Z) if stack is not None else Z
    return FoldCodes(train, test, fitted - start, time.perf_counter() - fitted)


@dataclass(frozen=True)
class FoldPrediction:
    """Readout of one fold: test scores (n_test, n_classes), predicted labels (n_test,), seconds."""

    scores: np.ndarray
    predicted: np.ndarray
    fit_seconds: float
    predict_seconds: float


def readout_fold(codes: FoldCodes, y_train: np.ndarray, lam: float | None, dtype: str) -> FoldPrediction:
    """Fit the ridge readout on the train codes and classify the test codes."""
    start = time.perf_counter()
    readout = RidgeReadout(lam=lam, dtype=dtype).fit(codes.train, y_train)
    fitted = time.perf_counter()
    predicted = readout.predict(codes.test)
    predict_seconds = time.perf_counter() - fitted
    scores = readout.decision_function(codes.test)
    return FoldPrediction(scores, predicted, fitted - start, predict_seconds)


def concat_codes(parts: list[FoldCodes]) -> FoldCodes:
    """Branch codes side by side (eq. 10), their times added."""
    return FoldCodes(
        np.concatenate([p.train for p in parts], axis=1),
        np.concatenate([p.test for p in parts], axis=1),
        sum(p.fit_seconds for p in parts),
        sum(p.predict_seconds for p in parts),
    )


def chain(first: FoldCodes, second: FoldCodes) -> FoldCodes:
    """``second`` computed on ``first``: its codes, both pieces' times."""
    return FoldCodes(
        second.train, second.test,
        first.fit_seconds + second.fit_seconds, first.predict_seconds + second.predict_seconds,
    )


# --------------------------------------------------------------------------------------------
# artifacts
# --------------------------------------------------------------------------------------------


def save_codes(path: str | os.PathLike[str], codes: Codes, meta: Mapping[str, Any]) -> None:
    """One ``.npz`` with every fold's codes and times, plus ``meta`` (stack parameters)."""
    arrays: dict[str, np.ndarray] = {"meta": np.array(repr(dict(meta)))}
    for split, folds in codes.items():
        for f, c in enumerate(folds):
            key = f"{split}/{f}"
            arrays[f"{key}/train"] = c.train
            arrays[f"{key}/test"] = c.test
            arrays[f"{key}/seconds"] = np.array([c.fit_seconds, c.predict_seconds])
    write_npz(path, **arrays)


def load_codes(path: str | os.PathLike[str]) -> Codes:
    """Codes written by :func:`save_codes`."""
    with np.load(path, allow_pickle=False) as data:
        keys = [k for k in data.files if k.endswith("/train")]
        if not keys:
            raise ValueError(f"{path}: not a codes artifact (no '<split>/<fold>/train' arrays)")
        codes: Codes = {}
        for split in sorted({k.split("/")[0] for k in keys}):
            n_folds = len([k for k in keys if k.startswith(f"{split}/")])
            folds = []
            for f in range(n_folds):
                fit_s, predict_s = data[f"{split}/{f}/seconds"]
                folds.append(FoldCodes(data[f"{split}/{f}/train"], data[f"{split}/{f}/test"],
                                       float(fit_s), float(predict_s)))
            codes[split] = folds
        return codes


# --------------------------------------------------------------------------------------------
# the in-memory models with the same hyper-parameters (Hydra single-model runs, tests)
# --------------------------------------------------------------------------------------------


def build_model(name: str, params: Mapping[str, Any]) -> DeepELM | ShallowFusionELM | MMDELM:
    """The Table 1 model ``name`` from the ``model`` config group (n_hidden, lam, lam_ae, k1,
    k2, n_layers, dtype, random_state)."""
    common = dict(lam=params["lam"], lam_ae=params["lam_ae"], random_state=int(params["random_state"]),
                  dtype=params["dtype"])
    n_hidden = int(params["n_hidden"])
    if name in ("rgb", "depth"):
        return DeepELM(layer_sizes=(n_hidden,) * int(params["n_layers"]), name=name, **common)
    if name == "shallow_fusion":
        return ShallowFusionELM(n_hidden=n_hidden, n_layers=int(params["n_layers"]), **common)
    if name == "mm_delm":
        return MMDELM(n_hidden=n_hidden, k1=int(params["k1"]), k2=int(params["k2"]), **common)
    raise ValueError(f"unknown model {name!r}; expected one of {MODELS}")


def model_inputs(name: str, patches: PatchSet, rows: np.ndarray) -> np.ndarray | list[np.ndarray]:
    """What ``build_model(name).fit`` takes for the rectangles ``rows``."""
    if name == "rgb":
        return patches.x_rgb[rows]
    if name == "depth":
        return patches.x_depth[rows]
    return [patches.x_rgb[rows], patches.x_depth[rows]]
