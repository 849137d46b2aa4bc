"""Stage: reports/index.md and reports/figures/ (Table 1, Figs. 9-12, timings, data contact sheet)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from mmdelm.data.cornell import find_samples, read_rgb
from mmdelm.evaluation.splits import fold_indices, load_splits
from mmdelm.evaluation.staged import MODELS
from mmdelm.evaluation.table1 import MODEL_LABELS, PAPER_TABLE1
from mmdelm.features.dataset import PatchSet
from mmdelm.io import atomic_path, write_text
from mmdelm.report.figures import (
    best_point,
    plot_fig10,
    plot_fig11,
    plot_fig12,
    plot_table1,
    plot_timings,
    plot_verdicts,
    sweep_summary,
)
from stages._app import hydra_app, to_dict

log = logging.getLogger(__name__)


def verdict_panels(cfg: DictConfig, n_images: int) -> list[dict]:
    """Test images of fold 0 of the first evaluated split with every model's verdicts."""
    patches = PatchSet.load(cfg.paths.patches)
    split = cfg.evaluate.splits[0]
    _, test = fold_indices(load_splits(cfg.paths.splits)[split], 0)
    rgb_files = {s.image_id: s.rgb for s in find_samples(cfg.paths.raw)}
    with np.load(cfg.paths.predictions, allow_pickle=False) as pred:
        predicted = {m: pred[f"{m}/{split}/0/predicted"] for m in MODELS}
    ids, counts = np.unique(patches.image_id[test], return_counts=True)
    # Images with the most candidate rectangles show the models' differences best.
    chosen = sorted(ids[np.argsort(-counts, kind="stable")[:n_images]])
    panels = []
    for image_id in chosen:
        rows = np.flatnonzero(patches.image_id[test] == image_id)
        panels.append({
            "image_id": int(image_id), "rgb": read_rgb(rgb_files[int(image_id)]),
            "corners": patches.corners[test][rows], "truth": patches.label[test][rows],
            "predicted": {m: predicted[m][rows] for m in MODELS},
        })
    return panels


def index_markdown(cfg: DictConfig, table1: dict, sweep: pd.DataFrame, figures: Path) -> str:
    """reports/index.md: every figure with what it shows, and the provenance of the numbers."""
    rel = Path(figures.name)
    best = best_point(sweep)
    lines = [
        "# MM-DELM grasp recognition: regenerated results", "",
        f"- dataset source: **{table1['dataset_source']}** ({table1['rectangles']} rectangles; "
        f"counts {table1['dataset_counts']})",
        f"- git revision: `{table1['git_revision']}`",
        f"- splits: {', '.join(cfg.evaluate.splits)}-wise {cfg.splits.n_folds}-fold cross-validation "
        f"(seed {cfg.splits.seed}); model seed {cfg.model.random_state}; data seed "
        f"{cfg.data.synthetic.seed if cfg.data.source == 'synthetic' else 'n/a'}",
        "", "## Table 1", "",
        "| Modality | split | ours (%) mean +- std | paper (%) |", "|---|---|---:|---:|",
    ]
    for split, models in table1["results"].items():
        for m, r in models.items():
            lines.append(f"| {MODEL_LABELS[m]} | {split} | {r['accuracy']['mean']:.2f} +- "
                         f"{r['accuracy']['std']:.2f} | {PAPER_TABLE1[m]:.2f} |")
    lines += [
        "", f"Per-fold numbers and times: [table1.md](table1.md). The paper's numbers are on the real "
        f"Cornell data with the image-wise split; ours are on the **{table1['dataset_source']}** data.", "",
        f"![Table 1]({rel}/table1.png)", "",
        "## Training and prediction time", "", f"![times]({rel}/timings.png)", "",
        f"## Sensitivity (Figs. 10-12): {cfg.sweep.model}, {cfg.sweep.split}-wise split, "
        f"lambda scope `{cfg.sweep.lam_scope}`", "",
        f"Grid: n_h in {list(cfg.sweep.n_hidden)}, lambda in {[f'{v:g}' for v in cfg.sweep.lam]}. "
        f"Best mean accuracy {best['accuracy_mean']:.2f} +- {best['accuracy_std']:.2f} % at "
        f"n_h = {best['n_hidden']}, lambda = {best['lambda']:g}.", "",
        f"![Fig. 10 surface]({rel}/fig10_surface.png)", f"![Fig. 10 heatmap]({rel}/fig10_heatmap.png)", "",
        f"![Fig. 11]({rel}/fig11.png)", f"![Fig. 12]({rel}/fig12.png)", "",
        "## Verdicts on test rectangles (Fig. 9 style)", "",
        "Candidate rectangles of a few test images (fold 0), green = graspable verdict, red = not; "
        "wrong verdicts are marked.", "", f"![verdicts]({rel}/fig9_verdicts.png)", "",
        "## Data", "", f"![contact sheet]({rel}/contact_sheet.png)", "",
        "## Config", "", "```yaml",
        OmegaConf.to_yaml(OmegaConf.create({k: to_dict(cfg[k]) for k in
                                            ("data", "patches", "splits", "model", "evaluate", "sweep")})).rstrip(),
        "```", "",
    ]
    return "\n".join(lines)


def run(cfg: DictConfig) -> None:
    figures = Path(cfg.paths.figures)
    table1 = json.loads((Path(cfg.paths.metrics) / "table1.json").read_text())
    sweep = pd.read_csv(Path(cfg.paths.metrics) / "sweep.csv")
    plot_table1(table1["results"], figures / "table1")
    plot_timings(table1["results"], figures / "timings")
    plot_fig10(sweep, figures / "fig10_surface", figures / "fig10_heatmap")
    plot_fig11(sweep, cfg.sweep.fixed_lam, figures / "fig11")
    plot_fig12(sweep, cfg.sweep.fixed_n_hidden, figures / "fig12")
    plot_verdicts(verdict_panels(cfg, cfg.report.n_verdict_images), figures / "fig9_verdicts")
    summary = sweep_summary(sweep)
    plots = Path(cfg.paths.reports) / "plots"
    for name, rows in (
        ("fig11_accuracy_vs_n_hidden", summary[np.isclose(summary["lambda"], cfg.sweep.fixed_lam)]),
        ("fig12_accuracy_vs_lambda", summary[summary["n_hidden"] == cfg.sweep.fixed_n_hidden]),
    ):
        with atomic_path(plots / f"{name}.csv") as tmp:
            rows.assign(log10_lambda=np.log10(rows["lambda"])).to_csv(tmp, index=False)
    write_text(Path(cfg.paths.reports) / "index.md", index_markdown(cfg, table1, sweep, figures))
    log.info("report -> %s", Path(cfg.paths.reports) / "index.md")


main = hydra_app(run)

if __name__ == "__main__":
    main()
