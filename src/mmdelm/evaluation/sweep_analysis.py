"""Analysis of the sensitivity sweep's tidy rows (paper section 5.3): summaries over folds, the
best grid point, the one-parameter slices of Figs. 11-12 and the grid of Fig. 10.

A sweep frame holds the rows of :mod:`mmdelm.evaluation.results` (model, n_hidden, lambda,
lambda_ae, split, fold, accuracy, fit_seconds, predict_seconds) with accuracies as fractions
(0..1). Summaries are in percent, and their standard deviation over folds is the population one
(``ddof=0``), as in :func:`~mmdelm.evaluation.table1.summarise_folds`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pandas as pd

SUMMARY_KEYS = ["model", "split", "n_hidden", "lambda"]
SUMMARY_COLUMNS = SUMMARY_KEYS + ["accuracy_mean", "accuracy_std", "n_folds", "fit_seconds_mean",
                                  "predict_seconds_mean"]
SWEEP_COLUMNS = ["model", "n_hidden", "lambda", "split", "fold", "accuracy"]
#: The grid's two hyper-parameters (summary columns).
GRID_PARAMETERS = ("n_hidden", "lambda")


def model_order(models: Iterable[str]) -> list[str]:
    """The distinct ``models`` in the order they first appear (the cv stage writes Table 1's,
    the order of the ``models`` config node)."""
    return list(dict.fromkeys(models))


def check_sweep(sweep: pd.DataFrame) -> pd.DataFrame:
    """``sweep`` itself, after checking its columns and that accuracies are fractions."""
    if not isinstance(sweep, pd.DataFrame):
        raise TypeError(f"sweep must be a pandas DataFrame, got {type(sweep).__name__}")
    missing = [c for c in SWEEP_COLUMNS if c not in sweep.columns]
    if missing:
        raise ValueError(f"sweep lacks columns {missing}")
    acc = pd.to_numeric(sweep["accuracy"], errors="coerce")
    if (acc > 1.0 + 1e-9).any() or (acc < -1e-9).any():
        raise ValueError("sweep accuracy must be a fraction in [0, 1] (got values outside it; percent?)")
    return sweep


def sweep_summary(sweep: pd.DataFrame) -> pd.DataFrame:
    """One row per (model, split, n_hidden, lambda), sorted: ``accuracy_mean`` and
    ``accuracy_std`` (percent; population std over folds), ``n_folds``, ``fit_seconds_mean``
    and ``predict_seconds_mean`` (seconds per fold). Folds with a missing accuracy are left out."""
    sweep = check_sweep(sweep)
    frame = sweep.assign(
        n_hidden=sweep["n_hidden"].astype(np.int64),
        **{"lambda": sweep["lambda"].astype(np.float64)},
        accuracy=100.0 * pd.to_numeric(sweep["accuracy"], errors="coerce"),
    )
    for col in ("fit_seconds", "predict_seconds"):
        frame[col] = pd.to_numeric(frame[col], errors="coerce") if col in frame else np.nan
    frame = frame[frame["accuracy"].notna()]
    grouped = frame.groupby(SUMMARY_KEYS, sort=False)
    out = pd.DataFrame({
        "accuracy_mean": grouped["accuracy"].mean(),
        "accuracy_std": grouped["accuracy"].std(ddof=0),
        "n_folds": grouped["accuracy"].size().astype(np.int64),
        "fit_seconds_mean": grouped["fit_seconds"].mean(),
        "predict_seconds_mean": grouped["predict_seconds"].mean(),
    }).reset_index()
    if out.empty:
        return pd.DataFrame({c: pd.Series(dtype=object if c in ("model", "split") else float)
                             for c in SUMMARY_COLUMNS})
    order = {m: i for i, m in enumerate(model_order(out["model"]))}
    out = out.assign(_order=out["model"].map(order))
    out = out.sort_values(["_order", "split", "n_hidden", "lambda"], kind="stable")
    return out.drop(columns="_order")[SUMMARY_COLUMNS].reset_index(drop=True)


def best_row(summary: pd.DataFrame) -> pd.Series:
    """The summary row with the highest mean accuracy; ties: smaller std, then fewer hidden
    nodes, then smaller lambda (the cheaper, steadier model wins)."""
    ranked = summary.sort_values(
        ["accuracy_mean", "accuracy_std", "n_hidden", "lambda"],
        ascending=[False, True, True, True], kind="stable",
    )
    return ranked.iloc[0]


def best_point(sweep: pd.DataFrame, model: str | None = None, split: str | None = None) -> dict[str, Any]:
    """``{"n_hidden", "lambda", "accuracy_mean", "accuracy_std"}`` (percent) of the grid point
    with the highest mean accuracy over folds (ties as in :func:`best_row`). ``model``/``split``
    restrict the search (None: all rows)."""
    summary = sweep_summary(sweep)
    if model is not None:
        summary = summary[summary["model"] == model]
    if split is not None:
        summary = summary[summary["split"] == split]
    if summary.empty:
        raise ValueError("best_point: no grid point with an accuracy")
    row = best_row(summary)
    return {
        "n_hidden": int(row["n_hidden"]),
        "lambda": float(row["lambda"]),
        "accuracy_mean": float(row["accuracy_mean"]),
        "accuracy_std": float(row["accuracy_std"]),
    }


def select(summary: pd.DataFrame, model: str | None, split: str | None,
           one_model: bool) -> tuple[pd.DataFrame, str, str | None]:
    """Summary rows of one split and, with ``one_model``, of one model: (rows, split, model).

    ``split=None`` picks ``"image"`` if present, else the first split; with ``one_model``,
    ``model=None`` picks ``"mm_delm"`` if present, else the first model in Table 1's order.
    """
    if summary.empty:
        raise ValueError("the sweep has no rows with an accuracy")
    splits = list(dict.fromkeys(summary["split"]))
    if split is None:
        split = "image" if "image" in splits else splits[0]
    elif split not in splits:
        raise ValueError(f"split {split!r} not in the sweep (has {splits})")
    rows = summary[summary["split"] == split]
    models = model_order(rows["model"])
    if model is not None:
        if model not in models:
            raise ValueError(f"model {model!r} not in the sweep's {split} rows (has {models})")
        rows = rows[rows["model"] == model]
    elif one_model:
        model = "mm_delm" if "mm_delm" in models else models[0]
        rows = rows[rows["model"] == model]
    return rows, split, model


def nearest(values: Sequence[float], target: float, log: bool) -> float:
    """The value of ``values`` closest to ``target`` (in log10 distance with ``log``, when all
    are positive); ties go to the smaller value."""
    values = np.asarray(sorted(set(float(v) for v in values)))
    if log and target > 0 and (values > 0).all():
        distance = np.abs(np.log10(values) - math.log10(target))
    else:
        distance = np.abs(values - float(target))
    return float(values[int(np.argmin(distance))])  # sorted, and argmin takes the first


def fixed_slice(summary: pd.DataFrame, fixed: str, target: float) -> tuple[pd.DataFrame, float]:
    """Summary rows where the grid parameter ``fixed`` ("n_hidden" or "lambda") equals the value
    in the sweep nearest to ``target`` (log distance for lambda), and that value.

    Figs. 11 and 12 vary the other parameter along these rows; a requested value that the sweep
    lacks falls back to its neighbour instead of an empty slice.
    """
    if fixed not in GRID_PARAMETERS:
        raise ValueError(f"fixed must be one of {GRID_PARAMETERS}, got {fixed!r}")
    if summary.empty:
        raise ValueError("the sweep has no rows with an accuracy")
    value = nearest(summary[fixed], float(target), log=fixed == "lambda")
    if fixed == "n_hidden":
        return summary[summary["n_hidden"].astype(int) == int(value)], float(int(value))
    return summary[np.isclose(summary["lambda"].astype(float), value, rtol=1e-9)], value


def accuracy_grid(rows: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lambdas, n_hiddens, mean accuracy % indexed [lambda, n_hidden]) of one model's summary
    rows, both axes sorted; NaN where the sweep has no value."""
    lams = np.array(sorted(set(rows["lambda"].astype(float))))
    nhs = np.array(sorted(set(rows["n_hidden"].astype(int))))
    table = rows.pivot_table(index="lambda", columns="n_hidden", values="accuracy_mean", aggfunc="mean")
    return lams, nhs, table.reindex(index=lams, columns=nhs).to_numpy(dtype=float)
