"""Tidy per-fold result rows, shared by Table 1, the sweeps and the Hydra multirun collector.

One row per (model, hyper-parameters, split, fold): model, n_hidden, lambda, lambda_ae, fold,
split, accuracy (fraction), fit_seconds, predict_seconds.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from mmdelm.evaluation.table1 import MODEL_LABELS, summarise_folds

COLUMNS = ["model", "n_hidden", "lambda", "lambda_ae", "split", "fold", "accuracy", "fit_seconds", "predict_seconds"]


def rows_frame(rows: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """Rows as a DataFrame with the standard columns, in order, sorted."""
    frame = pd.DataFrame(list(rows))
    missing = set(COLUMNS) - set(frame.columns)
    if missing:
        raise ValueError(f"result rows lack columns {sorted(missing)}")
    # Table 1's model order (rgb, depth, shallow fusion, MM-DELM), then any other name.
    order = {m: i for i, m in enumerate(MODEL_LABELS)}
    frame = frame[COLUMNS].assign(_order=frame["model"].map(lambda m: order.get(m, len(order))))
    keys = ["_order", "model", "n_hidden", "lambda", "split", "fold"]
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
                "n_hidden": int(rows["n_hidden"].iloc[0]),
                "lambda": float(rows["lambda"].iloc[0]),
            }
    return out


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
