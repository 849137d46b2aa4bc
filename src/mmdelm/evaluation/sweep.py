"""Sensitivity sweeps over n_hidden x lambda (paper section 5.3, Figs. 10-12).

``lam_scope`` says which lambda a grid point sets:

- ``"all"`` (the paper's reading: Algorithm 1 sets a lambda_h for every hidden layer): every
  ELM-AE layer and the classifier; nothing but the data is shared between grid points;
- ``"classifier"``: the classifier's only, the ELM-AE layers keep the model's ``lam_ae``; the
  encodings then depend on n_hidden alone, so they are computed once per (fold, n_hidden) and
  only the readout is refitted for each lambda.

Results are tidy rows (see :mod:`mmdelm.evaluation.results`), cached one JSON file per grid
point and fold, so adding a grid point computes only that point.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy

from mmdelm.evaluation.splits import fold_indices
from mmdelm.evaluation.staged import model_inputs
from mmdelm.evaluation.table1 import accuracy
from mmdelm.features.dataset import PatchSet
from mmdelm.io import sha256_file, write_json
from mmdelm.models.registry import build_model, get_spec

LAM_SCOPES = ("all", "classifier")


def point_params(base: Mapping[str, Any], n_hidden: int, lam: float, lam_scope: str) -> dict[str, Any]:
    """Model parameters of one grid point."""
    if lam_scope not in LAM_SCOPES:
        raise ValueError(f"lam_scope must be one of {LAM_SCOPES}, got {lam_scope!r}")
    params = dict(base, n_hidden=int(n_hidden), lam=float(lam))
    params["lam_ae"] = float(lam) if lam_scope == "all" else float(base["lam_ae"])
    return params


def fit_predict_fold(
    name: str, params: Mapping[str, Any], patches: PatchSet, folds: np.ndarray, fold: int, split: str
) -> dict[str, Any]:
    """Fit model ``name`` on a fold's training rows; the result row of its test rows."""
    train, test = fold_indices(folds, fold)
    spec = get_spec(name)
    model = build_model(name, params)
    start = time.perf_counter()
    model.fit(model_inputs(spec, patches, train), patches.label[train])
    fitted = time.perf_counter()
    predicted = model.predict(model_inputs(spec, patches, test))
    return {
        "model": name, "n_hidden": int(params["n_hidden"]), "lambda": float(params["lam"]),
        "lambda_ae": float(params["lam_ae"]), "split": split, "fold": fold,
        "accuracy": accuracy(patches.label[test], predicted),
        "fit_seconds": fitted - start, "predict_seconds": time.perf_counter() - fitted,
    }


def readout_sweep_fold(
    name: str, params: Mapping[str, Any], lams: Sequence[float], patches: PatchSet,
    folds: np.ndarray, fold: int, split: str,
) -> list[dict[str, Any]]:
    """``lam_scope="classifier"``: encode once, refit only the readout for each lambda.

    Each row equals :func:`fit_predict_fold` with ``lam`` set to that lambda (the encoder does
    not read ``lam`` when ``lam_ae`` is set); its fit time is the shared encoding time plus
    that readout's.
    """
    train, test = fold_indices(folds, fold)
    spec = get_spec(name)
    model = build_model(name, params)
    start = time.perf_counter()
    model.fit(model_inputs(spec, patches, train), patches.label[train])
    H_train = model.transform(model_inputs(spec, patches, train))
    encoded = time.perf_counter()
    H_test = model.transform(model_inputs(spec, patches, test))
    encode_predict = time.perf_counter() - encoded
    rows = []
    for lam in lams:
        t0 = time.perf_counter()
        readout = model.set_params(lam=float(lam)).make_readout().fit(H_train, patches.label[train])
        t1 = time.perf_counter()
        predicted = readout.predict(H_test)
        rows.append({
            "model": name, "n_hidden": int(params["n_hidden"]), "lambda": float(lam),
            "lambda_ae": float(params["lam_ae"]), "split": split, "fold": fold,
            "accuracy": accuracy(patches.label[test], predicted),
            "fit_seconds": (encoded - start) + (t1 - t0),
            "predict_seconds": encode_predict + (time.perf_counter() - t1),
        })
    return rows


def cache_key(params: Mapping[str, Any], split: str, fold: int, fingerprint: str) -> str:
    """Name of a grid point's cached row: a hash of everything that determines it."""
    blob = json.dumps({"params": dict(params), "split": split, "fold": fold, "data": fingerprint}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def file_fingerprint(paths: Iterable[str | Path]) -> str:
    """sha256 over the files' sha256 hashes (data artifacts), in order."""
    return hashlib.sha256("".join(sha256_file(p) for p in paths).encode()).hexdigest()


def code_fingerprint() -> str:
    """sha256 over the source of every loaded ``mmdelm`` module and the numerical libraries'
    versions: the code that can change a sweep row (data loading, model building and fitting,
    evaluation), whatever module it lives in."""
    sources = sorted(
        Path(module.__file__) for name, module in list(sys.modules.items())
        if (name == "mmdelm" or name.startswith("mmdelm.")) and getattr(module, "__file__", None)
    )
    root = Path(sys.modules["mmdelm"].__file__).parent
    digest = hashlib.sha256(f"numpy {np.__version__} scipy {scipy.__version__}".encode())
    for path in sources:
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def run_sweep(
    name: str,
    base: Mapping[str, Any],
    n_hiddens: Sequence[int],
    lams: Sequence[float],
    lam_scope: str,
    patches: PatchSet,
    folds: np.ndarray,
    split: str,
    cache_dir: Path,
    fingerprint: str,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
) -> tuple[list[dict[str, Any]], int]:
    """Every (n_hidden, lambda, fold) row of the grid, computing only the uncached ones.

    Returns (rows, number of rows computed now).
    """
    n_folds = int(folds.max()) + 1
    rows: list[dict[str, Any]] = []
    computed = 0
    jobs = [(n_h, f) for n_h in n_hiddens for f in range(n_folds)]
    for n_h, f in progress(jobs):
        keyed = {lam: cache_dir / f"{cache_key(point_params(base, n_h, lam, lam_scope), split, f, fingerprint)}.json"
                 for lam in lams}
        missing = [lam for lam, path in keyed.items() if not path.exists()]
        if missing and lam_scope == "classifier":
            fresh = readout_sweep_fold(name, point_params(base, n_h, missing[0], lam_scope), missing,
                                       patches, folds, f, split)
        else:
            fresh = [fit_predict_fold(name, point_params(base, n_h, lam, lam_scope), patches, folds, f, split)
                     for lam in missing]
        for row in fresh:
            write_json(keyed[row["lambda"]], row)
        computed += len(fresh)
        rows.extend(json.loads(path.read_text()) for path in keyed.values())
    return rows, computed
