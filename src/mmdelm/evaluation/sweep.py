"""Sensitivity sweeps over n_hidden x lambda (paper section 5.3, Figs. 10-12).

``lam_scope`` says which lambda a grid point sets:

- ``"all"`` (the paper's reading: Algorithm 1 sets a lambda_h for every hidden layer): every
  ELM-AE layer and the classifier; along the lambdas of one (n_hidden, fold) only what does not
  read lambda is shared: each first layer's random weights, hidden output and Gram;
- ``"classifier"``: the classifier's only, the ELM-AE layers keep the model's ``lam_ae``; the
  encodings then depend on n_hidden alone, so they are computed once per (fold, n_hidden), and
  the readouts of all lambdas are solved from one Gram.

Random weights are drawn once per n_hidden for all folds and lambdas
(:func:`mmdelm.models.reuse_random_weights`). Every row is the same bit for bit as the model
fitted alone. Results are tidy rows (see :mod:`mmdelm.evaluation.results`), cached one JSON
file per grid point and fold, so adding a grid point computes only that point.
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
from mmdelm.evaluation.crossval import cross_validate_fold, members, model_inputs, patch_data
from mmdelm.evaluation.table1 import accuracy
from mmdelm.features.dataset import PatchSet
from mmdelm.io import sha256_file, write_json
from mmdelm.models import BaseModel, reuse_random_weights
from mmdelm.config import LAM_SCOPES
from mmdelm.models.joint import FoldCode, model_codes
from mmdelm.models.spec import ModelSpec

def point_spec(spec: ModelSpec, n_hidden: int, lam: float, lam_scope: str) -> ModelSpec:
    """The model of one grid point: ``spec`` with ``n_hidden`` and ``lam`` set, and ``lam_ae``
    too for ``lam_scope="all"`` (a swept model has these three parameters)."""
    if lam_scope not in LAM_SCOPES:
        raise ValueError(f"lam_scope must be one of {LAM_SCOPES}, got {lam_scope!r}")
    lam_ae = float(lam) if lam_scope == "all" else float(spec.params["lam_ae"])
    return spec.replace(n_hidden=int(n_hidden), lam=float(lam), lam_ae=lam_ae)


def _row(spec: ModelSpec, lam: float, split: str, fold: int, accuracy_: float,
         fit_seconds: float, predict_seconds: float) -> dict[str, Any]:
    params = spec.params
    return {
        "model": spec.name, "n_hidden": int(params["n_hidden"]), "lambda": float(lam),
        "lambda_ae": float(params["lam_ae"]), "split": split, "fold": fold, "accuracy": accuracy_,
        "fit_seconds": fit_seconds, "predict_seconds": predict_seconds,
    }


def fit_predict_fold(
    spec: ModelSpec, patches: PatchSet, folds: np.ndarray, fold: int, split: str,
    starts: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Fit the model of ``spec`` on a fold's training rows; the result row of its test rows.
    ``starts``: shared by the calls of one fold's lambda grid (see
    :func:`mmdelm.models.joint.model_codes`)."""
    train, test = fold_indices(folds, fold)
    pred = cross_validate_fold([spec], patches, train, test, starts=starts)[spec.name]
    return _row(spec, spec.params["lam"], split, fold, accuracy(patches.label[test], pred.predicted),
                pred.fit_seconds, pred.predict_seconds)


def same_encoder(model: BaseModel, spec: ModelSpec) -> bool:
    """Whether the fitted ``model`` is the model of ``spec`` but perhaps for another ``lam``
    (the readout's): then its code is that point's encoding."""
    built = spec.build()

    def lam_free(p: Mapping[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in p.items() if k != "lam"}

    return type(model) is type(built) and lam_free(model.get_params()) == lam_free(built.get_params())


def readout_sweep_fold(
    spec: ModelSpec, lams: Sequence[float], patches: PatchSet,
    folds: np.ndarray, fold: int, split: str, encoder: BaseModel | None = None,
) -> list[dict[str, Any]]:
    """``lam_scope="classifier"``: encode once, then the readout for each lambda from one Gram
    (:meth:`RidgeReadout.fit_path`).

    Each row equals :func:`fit_predict_fold` with ``lam`` set to that lambda (the encoder does
    not read ``lam`` when ``lam_ae`` is set); its fit time is the encoding time plus an equal
    share of the readout path's. ``encoder``: this point's model already fitted on this fold
    (:func:`same_encoder`; Table 1's fold model), whose codes are then computed by
    ``transform`` instead of a fit (its fit time is then that transform's).
    """
    train, test = fold_indices(folds, fold)
    if encoder is not None and same_encoder(encoder, spec):
        t0 = time.perf_counter()
        code_train = encoder.transform(model_inputs(spec, patches, train))
        t1 = time.perf_counter()
        code = FoldCode(code_train, encoder.transform(model_inputs(spec, patches, test)),
                        t1 - t0, time.perf_counter() - t1)
    else:
        (_, code, _), = model_codes(members([spec]), patch_data(patches), train, test)
    t0 = time.perf_counter()
    readouts = spec.build().make_readout().fit_path(code.train, patches.label[train], lams)
    path_seconds = (time.perf_counter() - t0) / len(lams)
    rows = []
    for lam, readout in zip(lams, readouts):
        t1 = time.perf_counter()
        predicted = readout.predict(code.test)
        rows.append(_row(spec, lam, split, fold, accuracy(patches.label[test], predicted),
                         code.fit_seconds + path_seconds, code.predict_seconds + time.perf_counter() - t1))
    return rows


def cache_key(spec: ModelSpec, split: str, fold: int, fingerprint: str) -> str:
    """Name of a grid point's cached row: a hash of everything that determines it."""
    blob = json.dumps({"model": spec.config(), "split": split, "fold": fold, "data": fingerprint}, sort_keys=True)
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


def _point(row: Mapping[str, Any]) -> tuple[int, float, float, int]:
    return int(row["n_hidden"]), float(row["lambda"]), float(row["lambda_ae"]), int(row["fold"])


def run_sweep(
    spec: ModelSpec,
    n_hiddens: Sequence[int],
    lams: Sequence[float],
    lam_scope: str,
    patches: PatchSet,
    folds: np.ndarray,
    split: str,
    cache_dir: Path,
    fingerprint: str,
    known: Sequence[Mapping[str, Any]] = (),
    progress: Callable[[Iterable], Iterable] = lambda it: it,
    encoders: Callable[[int, int], BaseModel | None] = lambda n_hidden, fold: None,
) -> tuple[list[dict[str, Any]], int]:
    """Every (n_hidden, lambda, fold) row of the grid, computing only the rows neither cached nor
    ``known``; then the ``known`` rows off the grid.

    ``known``: rows of the model of ``spec`` on ``split`` computed elsewhere with the same data
    and folds (Table 1's cross-validation: the same model at its configured n_hidden and lam); a
    grid point with the same n_hidden, lambda, lambda_ae and fold is taken from there, and the
    others extend the table (Fig. 11 then reaches Table 1's n_h). ``encoders(n_hidden, fold)``:
    a model fitted elsewhere on that fold, or None (Table 1's fold models); with
    ``lam_scope="classifier"`` one that is the point's encoder replaces its fit (see
    :func:`readout_sweep_fold`). Returns (rows, number of rows computed now).
    """
    with reuse_random_weights():  # the same weights for every fold and lambda at one n_h
        return _run_sweep(spec, n_hiddens, lams, lam_scope, patches, folds, split, cache_dir,
                          fingerprint, known, progress, encoders)


def _run_sweep(
    spec: ModelSpec, n_hiddens: Sequence[int], lams: Sequence[float], lam_scope: str,
    patches: PatchSet, folds: np.ndarray, split: str, cache_dir: Path, fingerprint: str,
    known: Sequence[Mapping[str, Any]], progress: Callable[[Iterable], Iterable],
    encoders: Callable[[int, int], BaseModel | None],
) -> tuple[list[dict[str, Any]], int]:
    given = {_point(r): dict(r) for r in known if r["model"] == spec.name and r["split"] == split}
    n_folds = int(folds.max()) + 1
    rows: list[dict[str, Any]] = []
    computed = 0
    jobs = [(n_h, f) for n_h in n_hiddens for f in range(n_folds)]
    for n_h, f in progress(jobs):
        points = {lam: point_spec(spec, n_h, lam, lam_scope) for lam in lams}
        keyed = {lam: cache_dir / f"{cache_key(p, split, f, fingerprint)}.json" for lam, p in points.items()}
        for lam, p in points.items():
            row = given.get((int(n_h), float(lam), float(p.params["lam_ae"]), f))
            if row is not None and not keyed[lam].exists():
                write_json(keyed[lam], row)
        missing = [lam for lam, path in keyed.items() if not path.exists()]
        if missing and lam_scope == "classifier":
            fresh = readout_sweep_fold(points[missing[0]], missing, patches, folds, f, split, encoders(n_h, f))
        else:
            starts: dict[str, Any] = {}  # the first layers' lambda-free work, once per (n_h, fold)
            fresh = [fit_predict_fold(points[lam], patches, folds, f, split, starts) for lam in missing]
        for row in fresh:
            write_json(keyed[row["lambda"]], row)
        computed += len(fresh)
        rows.extend(json.loads(path.read_text()) for path in keyed.values())
    on_grid = {_point(r) for r in rows}
    rows.extend(r for point, r in given.items() if point not in on_grid)
    return rows, computed
