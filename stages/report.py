"""Stage: reports/index.md, reports/plots/ and reports/figures/ (Table 1, Figs. 9-12, timings,
detections and their failures by cause).

Reads the per-fold Table 1 rows, the sweep, the fold-0 predictions and the data; the figures
and the page are drawn by :mod:`mmdelm.report`.
"""

from __future__ import annotations

import json
import logging
import os
from typing import Any
from pathlib import Path

import pandas as pd
from omegaconf import DictConfig

from mmdelm.checks import check_int
from mmdelm.data.cornell import find_samples
from mmdelm.evaluation.regime import train_rows_per_fold
from mmdelm.evaluation.results import table1_results
from mmdelm.evaluation.splits import fold_indices, load_splits
from mmdelm.features.dataset import PatchSet
from mmdelm.io import atomic_path, write_text
from mmdelm.legend import legends
from mmdelm.report.figures.fig9_verdicts import plot_verdicts
from mmdelm.report.figures.fig10 import plot_fig10
from mmdelm.report.figures.fig11_12 import plot_fig11, plot_fig12, slice_tables
from mmdelm.report.figures.regime import plot_regime, regime_paragraph
from mmdelm.report.figures.table1 import plot_table1
from mmdelm.report.figures.timings import plot_timings
from mmdelm.report.figures.detections import plot_detections
from mmdelm.report.figures.failures import cause_counts, plot_failures
from mmdelm.report.index import (detection_panels, failure_panels, failures_text, fold_predictions, index_markdown,
                                 reference_detector_text, verdict_panels)
from mmdelm.report.figures.style import using_legend
from mmdelm.report.provenance import Provenance
from stages._app import hydra_app, to_dict
from stages._checked import checked

log = logging.getLogger(__name__)

#: Fig. 9 shows this fold of the first evaluated split.
VERDICT_FOLD = 0


def _json(path: Path) -> Any:
    """The JSON document at ``path``, None where there is no such file (the reference detector
    is run by hand)."""
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def run(cfg: DictConfig) -> None:
    # (not in mmdelm.config.RULES: a key there is a dependency of every stage in dvc.yaml)
    n_failure_images = checked(lambda: check_int(cfg.report.n_failure_images, "report.n_failure_images", 1))
    metrics, reports, figures = Path(cfg.paths.metrics), Path(cfg.paths.reports), Path(cfg.paths.figures)
    results = table1_results(pd.read_csv(metrics / "table1_folds.csv"))
    sweep = pd.read_csv(metrics / "sweep.csv")
    regime = pd.read_csv(metrics / "regime.csv")
    detections = pd.read_csv(metrics / "detection_images.csv")
    patches = PatchSet.load(cfg.paths.patches)
    split = cfg.evaluate.splits[0]
    _, test = fold_indices(load_splits(cfg.paths.splits)[split], VERDICT_FOLD)
    rgb_files = {s.image_id: s.rgb for s in find_samples(cfg.paths.raw)}
    panels = verdict_panels(patches, test, rgb_files, fold_predictions(cfg.paths.predictions, split, VERDICT_FOLD),
                            cfg.report.n_verdict_images)

    with using_legend(legends(to_dict(cfg.legend))):
        plot_table1(results, figures / "table1")
        plot_timings(results, figures / "timings")
        plot_fig10(sweep, figures / "fig10_surface", figures / "fig10_heatmap")
        plot_fig11(sweep, cfg.sweep.fixed_lam, figures / "fig11")
        plot_fig12(sweep, cfg.sweep.fixed_n_hidden, figures / "fig12")
        plot_verdicts(panels, figures / "fig9_verdicts")
        n_train = train_rows_per_fold(len(patches), cfg.splits.n_folds)
        plot_regime(sweep, regime, n_train, figures / "regime")
        plot_detections(detection_panels(detections, patches, rgb_files, cfg.report.n_detection_images),
                        figures / "detections")
        plot_failures(failure_panels(detections, patches, rgb_files, n_failure_images),
                      cause_counts(detections).iloc[:, 0], figures / "failures")
        for name, rows in slice_tables(sweep, cfg.sweep.fixed_lam, cfg.sweep.fixed_n_hidden).items():
            with atomic_path(reports / "plots" / f"{name}.csv") as tmp:
                rows.to_csv(tmp, index=False)

        provenance = Provenance.collect(metrics / "download.json", len(patches))
        markdown = index_markdown(to_dict(cfg), results, sweep, provenance, os.path.relpath(figures, reports),
                                  regime_text=regime_paragraph(sweep, regime, n_train),
                                  table2_text=(reports / "table2.md").read_text(),
                                  reference_text=reference_detector_text(
                                      _json(Path(cfg.paths.ggcnn_results)), _json(metrics / "detection.json")),
                                  failures_text=failures_text(detections),
                                  predict_pictures=sorted(p.stem for p in (reports / "predict").glob("*.png")))
    write_text(reports / "index.md", markdown)
    log.info("report -> %s", reports / "index.md")


main = hydra_app(run)

if __name__ == "__main__":
    main()
