"""Table 1 of the paper: accuracy of the configured models, ours (mean +- std over folds) beside
the paper's (labels and paper numbers from each model's ``legend`` entry,
:class:`mmdelm.legend.Legend`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mmdelm.legend import Legend


def accuracy(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Fraction of equal entries of two (N,) label arrays."""
    y_true, y_pred = np.asarray(y_true), np.asarray(y_pred)
    if y_true.shape != y_pred.shape or y_true.size == 0:
        raise ValueError(f"label arrays must be equal non-empty shapes: {y_true.shape} vs {y_pred.shape}")
    return float(np.mean(y_true == y_pred))


def summarise_folds(fold_accuracies: Sequence[float]) -> dict[str, Any]:
    """Mean and (population) std over folds and each fold's accuracy (``folds``: fold index ->
    value), all in percent."""
    acc = 100.0 * np.asarray(fold_accuracies, dtype=np.float64)
    return {"mean": float(acc.mean()), "std": float(acc.std()),
            "folds": {str(f): float(a) for f, a in enumerate(acc)}}


def table1_metrics(results: Mapping[str, Mapping[str, Mapping]]) -> dict[str, dict[str, float]]:
    """What `dvc metrics show` and `dvc exp show` list: per split, each model's mean accuracy
    (``<split>.<model>``, %) and its std over folds (``<split>_std.<model>``). Short keys keep
    the tables within 120 columns; per-fold values and times live in the folds table."""
    out: dict[str, dict[str, float]] = {}
    for split, models in results.items():
        out[split] = {m: round(r["accuracy"]["mean"], 2) for m, r in models.items()}
        out[f"{split}_std"] = {m: round(r["accuracy"]["std"], 2) for m, r in models.items()}
    return out


def table1_markdown(results: Mapping[str, Mapping[str, Mapping]], title: str = "",
                    legend: Mapping[str, Legend] | None = None) -> str:
    """Markdown Table 1, each model labelled by its ``legend`` entry (its name without one).

    ``results[split][model]`` holds ``accuracy`` ({mean, std, folds} in %), ``fit_seconds`` and
    ``predict_seconds`` (totals over folds). One table per split; the paper's column is shown
    beside ours (the paper reports the image-wise protocol only).
    """
    lines = [f"# {title}" if title else "# Table 1: recognition results for different modalities", ""]
    for split, models in results.items():
        lines += [
            f"## {split}-wise {len(next(iter(models.values()))['accuracy']['folds'])}-fold cross-validation",
            "",
            "| Modality | Accuracy (%) ours, mean +- std | per fold | Paper (%) | fit s/fold | predict s/fold |",
            "|---|---:|---|---:|---:|---:|",
        ]
        for model, row in models.items():
            acc = row["accuracy"]
            n = len(acc["folds"])
            folds = ", ".join(f"{a:.2f}" for a in acc["folds"].values())
            shown = (legend or {}).get(model)
            paper = shown.paper_accuracy if shown is not None else None
            lines.append(
                f"| {shown.label if shown is not None else model} | {acc['mean']:.2f} +- {acc['std']:.2f} | {folds} | "
                f"{'' if paper is None else f'{paper:.2f}'} | {row['fit_seconds'] / n:.2f} | "
                f"{row['predict_seconds'] / n:.3f} |"
            )
        lines.append("")
    return "\n".join(lines)
