"""reports/index.md, the report's front page, and the Fig. 9 panels it shows.

The page lists the provenance of the numbers, Table 1 (ours beside the paper's), every figure
with what it shows, and the config groups that produced them.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from mmdelm.data.cornell import read_rgb
from mmdelm.evaluation.sweep_analysis import best_point
from mmdelm.features.dataset import PatchSet
from mmdelm.report.figures.style import model_label, paper_accuracy
from mmdelm.report.provenance import Provenance

#: The config groups index.md lists (those that change the numbers it shows).
CONFIG_GROUPS = ("data", "patches", "splits", "common", "models", "evaluate", "sweep", "regime", "detect", "scorer")


def fold_predictions(path: str | os.PathLike[str], split: str, fold: int) -> dict[str, np.ndarray]:
    """Every model's 0/1 verdicts on the test rows of ``fold`` of ``split``, in Table 1's order,
    from the predictions artifact (keys ``<model>/<split>/<fold>/predicted``; its ``timings``
    list the models)."""
    with np.load(path, allow_pickle=False) as pred:
        models = list(json.loads(str(pred["timings"])))
        missing = [m for m in models if f"{m}/{split}/{fold}/predicted" not in pred.files]
        if missing:
            raise ValueError(f"{path}: no {split} fold {fold} predictions of {missing}")
        return {m: pred[f"{m}/{split}/{fold}/predicted"] for m in models}


def verdict_panels(patches: PatchSet, test: np.ndarray, rgb_files: Mapping[int, os.PathLike[str]],
                   predicted: Mapping[str, np.ndarray], n_images: int) -> list[dict[str, Any]]:
    """Panels of :func:`mmdelm.report.figures.fig9_verdicts.plot_verdicts` for the ``n_images``
    test images with the most rectangles (sorted by id).

    ``test``: the fold's test rows of ``patches``; ``rgb_files``: image id -> RGB file;
    ``predicted[model]``: verdicts on the test rows, in their order.
    """
    test_ids = patches.image_id[test]
    ids, counts = np.unique(test_ids, return_counts=True)
    # Images with the most candidate rectangles show the models' differences best.
    chosen = sorted(ids[np.argsort(-counts, kind="stable")[:n_images]])
    panels = []
    for image_id in chosen:
        rows = np.flatnonzero(test_ids == image_id)
        panels.append({
            "image_id": int(image_id), "rgb": read_rgb(rgb_files[int(image_id)]),
            "corners": patches.corners[test][rows], "truth": patches.label[test][rows],
            "predicted": {m: np.asarray(p)[rows] for m, p in predicted.items()},
        })
    return panels


def _provenance_lines(config: Mapping[str, Any], provenance: Provenance) -> list[str]:
    data, splits = config["data"], config["splits"]
    data_seed = data["synthetic"]["seed"] if data["source"] == "synthetic" else "n/a"
    return [
        f"- dataset source: **{provenance.source}** ({provenance.rectangles} rectangles; "
        f"counts {dict(provenance.counts)})",
        f"- git revision: `{provenance.revision}`",
        f"- splits: {', '.join(config['evaluate']['splits'])}-wise {splits['n_folds']}-fold cross-validation "
        f"(seed {splits['seed']}); model seed {config['common']['random_state']}; data seed {data_seed}",
    ]


def _table1_lines(results: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> list[str]:
    lines = ["| Modality | split | ours (%) mean +- std | paper (%) |", "|---|---|---:|---:|"]
    for split, models in results.items():
        for model, row in models.items():
            paper = paper_accuracy(model)
            lines.append(f"| {model_label(model)} | {split} | {row['accuracy']['mean']:.2f} +- "
                         f"{row['accuracy']['std']:.2f} | {'' if paper is None else f'{paper:.2f}'} |")
    return lines


def _sweep_lines(sweep_config: Mapping[str, Any], sweep: pd.DataFrame) -> list[str]:
    best = best_point(sweep)
    return [
        f"## Sensitivity (Figs. 10-12): {sweep_config['model']}, {sweep_config['split']}-wise split, "
        f"lambda scope `{sweep_config['lam_scope']}`", "",
        f"Grid: n_h in {list(sweep_config['n_hidden'])}, lambda in {[f'{v:g}' for v in sweep_config['lam']]}. "
        f"Best mean accuracy {best['accuracy_mean']:.2f} +- {best['accuracy_std']:.2f} % at "
        f"n_h = {best['n_hidden']}, lambda = {best['lambda']:g}.",
    ]


def _config_lines(config: Mapping[str, Any]) -> list[str]:
    groups = OmegaConf.create({k: config[k] for k in CONFIG_GROUPS})
    return ["```yaml", OmegaConf.to_yaml(groups).rstrip(), "```"]


def detection_panels(images: pd.DataFrame, patches: PatchSet, rgb_files: Mapping[int, Path],
                     n_images: int) -> list[dict]:
    """Panels for the detection figure: test images of the first split's fold 0 from the
    detection stage's per-image table, half hits and half misses where there are enough, by
    image id; each with its positive rectangles from ``patches``."""
    fold0 = images[(images["split"] == images["split"].iloc[0]) & (images["fold"] == 0)].sort_values("image_id")
    hits, misses = fold0[fold0["hit"].astype(bool)], fold0[~fold0["hit"].astype(bool)]
    n_miss = min(len(misses), n_images // 2)
    chosen = pd.concat([hits.head(n_images - n_miss), misses.head(n_miss)]).sort_values("image_id")
    panels = []
    for row in chosen.itertuples(index=False):
        rows = (patches.image_id == row.image_id) & (patches.label == 1)
        top1 = np.array([[getattr(row, f"{a}{i}") for a in "xy"] for i in range(4)], dtype=float)
        panels.append({"image_id": int(row.image_id), "rgb": read_rgb(rgb_files[int(row.image_id)]),
                       "truths": patches.corners[rows], "top1": top1, "hit": bool(row.hit), "score": float(row.score)})
    return panels


def index_markdown(config: Mapping[str, Any], results: Mapping[str, Mapping[str, Mapping[str, Any]]],
                   sweep: pd.DataFrame, provenance: Provenance, figures: str, regime_text: str,
                   table2_text: str, predict_pictures: Sequence[str] = ()) -> str:
    """reports/index.md: every figure with what it shows, and the provenance of the numbers.

    ``config``: the resolved config as plain containers (at least :data:`CONFIG_GROUPS`);
    ``results[split][model]``: Table 1's summary
    (:func:`mmdelm.evaluation.results.table1_results`); ``sweep``: the sweep's tidy rows;
    ``figures``: the figures' folder relative to index.md; ``regime_text``: the paragraph under
    the hidden-nodes-against-training-samples figure; ``table2_text``: Table 2 (markdown);
    ``predict_pictures``: stems of the `mmdelm predict` pictures in ``predict/`` beside index.md.
    """
    fig = Path(figures).as_posix()
    lines = [
        "# MM-DELM grasp recognition: regenerated results", "",
        *_provenance_lines(config, provenance),
        "", "## Table 1", "",
        *_table1_lines(results),
        "", f"Per-fold numbers and times: [table1.md](table1.md). The paper's numbers are on the real "
        f"Cornell data with the image-wise split; ours are on the **{provenance.source}** data.", "",
        f"![Table 1]({fig}/table1.png)", "",
        "## Training and prediction time", "", f"![times]({fig}/timings.png)", "",
        *_sweep_lines(config["sweep"], sweep), "",
        f"![Fig. 10 surface]({fig}/fig10_surface.png)", f"![Fig. 10 heatmap]({fig}/fig10_heatmap.png)", "",
        f"![Fig. 11]({fig}/fig11.png)", f"![Fig. 12]({fig}/fig12.png)", "",
        "## Hidden nodes against training samples (beyond the paper)", "", regime_text, "",
        f"![regime]({fig}/regime.png)", "",
        "## Verdicts on test rectangles (Fig. 9 style)", "",
        "Candidate rectangles of a few test images (fold 0), green = graspable verdict, red = not; "
        "wrong verdicts are marked.", "", f"![verdicts]({fig}/fig9_verdicts.png)", "",
        "## Grasp detection (Table 2, beyond the paper)", "",
        *table2_text.splitlines()[1:], "",
        f"![detections]({fig}/detections.png)", "",
        "### `mmdelm predict` on real Cornell images", "",
        "The shipped model (fitted on every rectangle of this run's data) on the real samples with "
        "depth (tests/data/cornell-real): the best grasp green, the next ones amber. A qualitative "
        "look only: no accuracy is claimed on two images.", "",
        *[f"![{name}](predict/{name}.png)" for name in predict_pictures], "",
        "## Data", "", f"![contact sheet]({fig}/contact_sheet.png)", "",
        "## Config", "",
        *_config_lines(config), "",
    ]
    return "\n".join(lines)
