"""Stage: Table 1 (every configured model, mean +- std over folds, the paper's numbers beside ours).

Reads the cv stage's predictions and its per-fold seconds (metrics/cv_seconds.json).

Writes metrics/table1.json (metrics only: accuracy mean and std, seconds per fold), the per-fold
rows metrics/table1_folds.csv and reports/table1.md.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from omegaconf import DictConfig

from mmdelm.evaluation.results import prediction_rows, rows_frame, table1_results
from mmdelm.evaluation.splits import load_splits
from mmdelm.evaluation.table1 import table1_markdown, table1_metrics
from mmdelm.features.dataset import PatchSet
from mmdelm.io import atomic_path, write_json, write_text
from mmdelm.legend import legends
from stages._app import hydra_app, to_dict

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> None:
    patches = PatchSet.load(cfg.paths.patches)
    metrics = Path(cfg.paths.metrics)
    seconds = json.loads((metrics / "cv_seconds.json").read_text())
    frame = rows_frame(prediction_rows(cfg.paths.predictions, patches, load_splits(cfg.paths.splits), seconds))
    results = table1_results(frame)
    write_json(metrics / "table1.json", table1_metrics(results))
    with atomic_path(metrics / "table1_folds.csv") as tmp:
        frame.to_csv(tmp, index=False)
    source = json.loads((metrics / "download.json").read_text())["source"]
    first = frame.iloc[0]
    title = (f"Table 1 ({source} data, {len(patches)} rectangles, "
             f"lambda = {first['lambda']:g}, n_h = {first['n_hidden']})")
    write_text(Path(cfg.paths.reports) / "table1.md", table1_markdown(results, title, legends(to_dict(cfg.legend))))
    for split, models in results.items():
        log.info("%s-wise: %s", split, ", ".join(f"{m} {r['accuracy']['mean']:.2f}%" for m, r in models.items()))


main = hydra_app(run)

if __name__ == "__main__":
    main()
