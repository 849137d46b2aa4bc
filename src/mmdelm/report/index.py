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
from mmdelm.detection.detector import NO_CANDIDATE, NO_REGION
from mmdelm.report.figures.failures import (GRASPABLE, HIT, NO_MATCH, NOT_GRASPABLE, RANKED_WRONG, cause_counts,
                                            failure_examples)
from mmdelm.report.figures.style import model_label, paper_accuracy, split_label
from mmdelm.report.provenance import Provenance

#: The config groups index.md lists (those that change the numbers it shows).
CONFIG_GROUPS = ("data", "patches", "splits", "common", "models", "evaluate", "sweep", "regime", "detect", "scorer")


def fold_predictions(path: str | os.PathLike[str], split: str, fold: int) -> dict[str, np.ndarray]:
    """Every model's 0/1 verdicts on the test rows of ``fold`` of ``split``, in Table 1's order,
    from the predictions artifact (keys ``<model>/<split>/<fold>/predicted``; its ``model_params``
    list the models)."""
    with np.load(path, allow_pickle=False) as pred:
        models = list(json.loads(str(pred["model_params"])))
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


def _detection_panel(row: Any, patches: PatchSet, rgb_files: Mapping[int, Path]) -> dict[str, Any]:
    """The panel of :func:`mmdelm.report.figures.detections.figure_detections` of one row of the
    detection stage's per-image table (a namedtuple): its image, positives and top-1."""
    rows = (patches.image_id == row.image_id) & (patches.label == 1)
    top1 = np.array([[getattr(row, f"{a}{i}") for a in "xy"] for i in range(4)], dtype=float)
    return {"image_id": int(row.image_id), "rgb": read_rgb(rgb_files[int(row.image_id)]),
            "truths": patches.corners[rows], "top1": top1, "hit": bool(row.hit), "score": float(row.score)}


def detection_panels(images: pd.DataFrame, patches: PatchSet, rgb_files: Mapping[int, Path],
                     n_images: int) -> list[dict]:
    """Panels for the detection figure: test images of the first split's fold 0 from the
    detection stage's per-image table, half hits and half misses where there are enough, by
    image id; each with its positive rectangles from ``patches``."""
    fold0 = images[(images["split"] == images["split"].iloc[0]) & (images["fold"] == 0)].sort_values("image_id")
    hits, misses = fold0[fold0["hit"].astype(bool)], fold0[~fold0["hit"].astype(bool)]
    n_miss = min(len(misses), n_images // 2)
    chosen = pd.concat([hits.head(n_images - n_miss), misses.head(n_miss)]).sort_values("image_id")
    return [_detection_panel(row, patches, rgb_files) for row in chosen.itertuples(index=False)]


def failure_panels(images: pd.DataFrame, patches: PatchSet, rgb_files: Mapping[int, Path],
                   n_per_cause: int) -> list[dict]:
    """Panels for the failures figure: :func:`mmdelm.report.figures.failures.failure_examples`'
    rows of the detection stage's per-image table, each with its ``cause``."""
    return [{**_detection_panel(row, patches, rgb_files), "cause": row.cause}
            for row in failure_examples(images, n_per_cause).itertuples(index=False)]


def failures_text(images: pd.DataFrame) -> str:
    """The paragraph under the failures figure, what each cause means, and the table of test
    images per cause and split (:func:`mmdelm.report.figures.failures.cause_counts`)."""
    counts = cause_counts(images)
    lines = [
        "Every test image gets the first cause that applies: "
        f"**{NO_REGION}** (no object region found), **{NO_CANDIDATE}** (a region "
        f"without candidate rectangles), **{NO_MATCH}** (no candidate searched matches a labelled "
        f"positive by the rectangle metric: the candidates' fault), **{RANKED_WRONG}** (some candidate "
        f"matches but the top-1 does not: the ranking's fault), else **{HIT}**. On synthetic data the "
        f"generator's rule also judges the top-1: **{RANKED_WRONG} ({GRASPABLE})** is a miss by the "
        f"metric that the rule accepts, **{HIT} ({NOT_GRASPABLE})** a hit it refuses. The figure shows "
        "a few test images of each cause (first split, every fold), spread over their scores.", "",
        "| cause | " + " | ".join(f"{split_label(s)} (of {counts[s].sum()})" for s in counts.columns) + " |",
        "|---|" + "---:|" * len(counts.columns),
    ]
    lines += [f"| {cause} | " + " | ".join(str(int(n)) for n in row) + " |" for cause, row in counts.iterrows()]
    return "\n".join(lines)


def reference_detector_text(reference: Mapping[str, Any] | None, ours: Mapping[str, Any]) -> str:
    """Markdown under Table 2: a reference detector trained and judged on the same folds and test
    images (``reference``: benchmarks/results_ggcnn.json, its schema in benchmarks/bench_ggcnn.py;
    None: not run) beside ours (``ours``: metrics/detection.json), per split of both, and which
    finds a graspable top-1 more often by the generator's rule."""
    if reference is None:
        return ("No reference detector was run on these folds (benchmarks/bench_ggcnn.py writes "
                "benchmarks/results_ggcnn.json).")
    method = reference.get("method", "reference detector")
    lines = [f"{method}, trained and judged on the same folds and test images "
             f"(benchmarks/bench_ggcnn.py, {reference.get('epochs', '?')} epochs; not part of `make repro`):", "",
             "| split | detector | top-1 rectangle metric (%) | per fold | top-1 graspable by the rule (%) | "
             "hit@5 (%) |", "|---|---|---:|---|---:|---:|"]
    verdicts = []
    for split, theirs in reference.items():
        if not isinstance(theirs, Mapping) or split not in ours:
            continue
        mine = ours[split]
        folds = ", ".join(f"{f['top1_metric']:.1f}" for f in theirs["folds"].values())
        lines.append(f"| {split}-wise | {method} | {theirs['top1_metric']['mean']:.2f} +- "
                     f"{theirs['top1_metric']['std']:.2f} | {folds} | {theirs['top1_graspable']:.2f} | "
                     f"{theirs['hit_at_5']:.2f} |")
        graspable = f"{mine['oracle']:.2f}" if "oracle" in mine else ""  # (no rule on real data)
        lines.append(f"| {split}-wise | ours | {mine['acc']:.2f} +- {mine['std']:.2f} | | {graspable} | "
                     f"{mine['hit_at_5']:.2f} |")
        if "oracle" in mine:
            better = method if theirs["top1_graspable"] > mine["oracle"] else "ours"
            verdicts.append(f"{split}-wise: **{better}** finds a graspable top-1 more often by the generator's rule "
                            f"({theirs['top1_graspable']:.2f} against {mine['oracle']:.2f} %)")
    return "\n".join(lines + ([""] + ["; ".join(verdicts) + "."] if verdicts else []))


def index_markdown(config: Mapping[str, Any], results: Mapping[str, Mapping[str, Mapping[str, Any]]],
                   sweep: pd.DataFrame, provenance: Provenance, figures: str, regime_text: str,
                   table2_text: str, failures_text: str, reference_text: str = "",
                   predict_pictures: Sequence[str] = ()) -> str:
    """reports/index.md: every figure with what it shows, and the provenance of the numbers.

    ``config``: the resolved config as plain containers (at least :data:`CONFIG_GROUPS`);
    ``results[split][model]``: Table 1's summary
    (:func:`mmdelm.evaluation.results.table1_results`); ``sweep``: the sweep's tidy rows;
    ``figures``: the figures' folder relative to index.md; ``regime_text``: the paragraph under
    the hidden-nodes-against-training-samples figure; ``table2_text``: Table 2 (markdown);
    ``failures_text``: what is under the failures figure (:func:`failures_text`);
    ``reference_text``: the reference detector beside Table 2 (:func:`reference_detector_text`);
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
        *([reference_text, ""] if reference_text else []),
        f"![detections]({fig}/detections.png)", "",
        "### Typical failures, by cause", "", f"![failures]({fig}/failures.png)", "", failures_text, "",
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
