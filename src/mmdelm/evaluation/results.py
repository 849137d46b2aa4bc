"""Tidy per-fold result rows, shared by Table 1, the sweeps and the Hydra multirun collector.

One row per (model, hyper-parameters, split, fold): model, n_hidden, lambda, lambda_ae, fold,
split, accuracy (fraction), fit_seconds, predict_seconds.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mmdelm.evaluation.table1 import accuracy, summarise_folds
from mmdelm.evaluation.splits import fold_indices
from mmdelm.evaluation.sweep_analysis import model_order
from mmdelm.features.dataset import PatchSet

SECONDS = ("fit_seconds", "predict_seconds")
COLUMNS = ["model", "n_hidden", "lambda", "lambda_ae", "split", "fold", "accuracy", *SECONDS]


def rows_frame(rows: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """Rows as a DataFrame with the standard columns, in order, sorted."""
    frame = pd.DataFrame(list(rows))
    missing = set(COLUMNS) - set(frame.columns)
    if missing:
        raise ValueError(f"result rows lack columns {sorted(missing)}")
    order = {m: i for i, m in enumerate(model_order(frame["model"]))}
    frame = frame[COLUMNS].assign(_order=frame["model"].map(order))
    keys = ["_order", "n_hidden", "lambda", "split", "fold"]
    return frame.sort_values(keys, kind="stable").drop(columns="_order").reset_index(drop=True)


def table1_results(frame: pd.DataFrame) -> dict[str, dict[str, dict]]:
    """``results[split][model]`` = accuracy summary over folds and total fit/predict seconds."""
    out: dict[str, dict[str, dict]] = {}
    for split, by_split in frame.groupby("split", sort=False):
        out[str(split)] = {}
        for model, rows in by_split.groupby("model", sort=False):
            rows = rows.sort_values("fold")
            out[str(split)][str(model)] = {
                "accuracy": summarise_folds(rows["accuracy"].tolist()),
                "fit_seconds": float(rows["fit_seconds"].sum()),
                "predict_seconds": float(rows["predict_seconds"].sum()),
                "n_hidden": None if pd.isna(rows["n_hidden"].iloc[0]) else int(rows["n_hidden"].iloc[0]),
                "lambda": None if pd.isna(rows["lambda"].iloc[0]) else float(rows["lambda"].iloc[0]),
            }
    return out


def hyper_parameters(params: Mapping[str, Any]) -> dict[str, Any]:
    """A result row's ``n_hidden``, ``lambda`` and ``lambda_ae`` from a model's parameters (None
    for a model that has no such parameter; ``lambda_ae`` is ``lambda`` where unset)."""
    n_hidden, lam = params.get("n_hidden"), params.get("lam")
    lam_ae = params.get("lam_ae", lam)
    return {"n_hidden": int(n_hidden) if isinstance(n_hidden, int) else None,
            "lambda": None if lam is None else float(lam), "lambda_ae": None if lam_ae is None else float(lam_ae)}


def prediction_rows(predictions: str | Path, patches: PatchSet, splits: Mapping[str, np.ndarray],
                    seconds: Mapping[str, Mapping[str, Sequence[Mapping[str, float]]]] | None = None,
                    ) -> list[dict[str, Any]]:
    """The result rows of the predictions artifact of the ``cv`` stage: every model, split and
    fold in it (``folds``: split -> number of folds), labelled with the hyper-parameters it records
    (``model_params``: each model's ``models.<name>`` node, in Table 1's order).

    ``seconds`` (the cv stage's ``metrics/cv_seconds.json``: model -> split -> one
    ``{fit_seconds, predict_seconds}`` per fold) gives each row its seconds; without it they are
    NaN. The artifact itself holds no timing, so a rerun writes it byte for byte and what reads
    only its accuracies (the sweep) stays cached."""
    rows = []
    with np.load(predictions, allow_pickle=False) as pred:
        params = json.loads(str(pred["model_params"]))
        n_folds = json.loads(str(pred["folds"]))
        for model, split in itertools.product(params, n_folds):
            for f in range(n_folds[split]):
                _, test = fold_indices(splits[split], f)
                try:
                    timed = {key: float(seconds[model][split][f][key]) for key in SECONDS} if seconds else {}
                except (KeyError, IndexError, TypeError, ValueError) as exc:
                    raise ValueError(f"cv seconds: no fit and predict seconds of {model} {split} fold {f} "
                                     f"({type(exc).__name__}: {exc})") from None
                rows.append({
                    "model": model, **hyper_parameters(params[model]), "split": split, "fold": f,
                    "accuracy": accuracy(patches.label[test], pred[f"{model}/{split}/{f}/predicted"]),
                    **{key: timed.get(key, np.nan) for key in SECONDS},
                })
    return rows


def collect_multirun(folder: str | Path, filename: str = "result.json") -> pd.DataFrame:
    """All rows of the ``result.json`` files under a Hydra multirun folder."""
    files = sorted(Path(folder).rglob(filename))
    if not files:
        raise FileNotFoundError(f"{folder}: no {filename} found (is it a Hydra multirun folder?)")
    rows = []
    for path in files:
        try:
            rows.extend(json.loads(path.read_text())["rows"])
        except (json.JSONDecodeError, KeyError) as exc:
            raise ValueError(f"{path}: not a result file ({exc})") from exc
    return rows_frame(rows)
