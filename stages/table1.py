"""Stage: Table 1 (four models, mean +- std over folds, the paper's numbers beside ours)."""

from __future__ import annotations

import json
import logging
import subprocess
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from mmdelm.evaluation.results import rows_frame, table1_results
from mmdelm.evaluation.splits import fold_indices, load_splits
from mmdelm.evaluation.staged import MODELS
from mmdelm.evaluation.table1 import PAPER_TABLE1, accuracy, table1_markdown
from mmdelm.features.dataset import PatchSet
from mmdelm.io import atomic_path, write_json, write_text
from stages._app import hydra_app, to_dict

log = logging.getLogger(__name__)


def git_revision() -> str:
    """Short git revision of the working tree ('+dirty' when its sources have uncommitted
    changes), or 'unknown'."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
        # The pipeline's own outputs (dvc.lock, metrics/, reports/) change during a run.
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
             ":!dvc.lock", ":!metrics", ":!reports"], capture_output=True, text=True,
        ).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run(cfg: DictConfig) -> None:
    patches = PatchSet.load(cfg.paths.patches)
    splits = load_splits(cfg.paths.splits)
    rows = []
    with np.load(cfg.paths.predictions, allow_pickle=False) as pred:
        timings = json.loads(str(pred["timings"]))
        for name in MODELS:
            for split in cfg.evaluate.splits:
                for f, t in enumerate(timings[name][split]):
                    _, test = fold_indices(splits[split], f)
                    rows.append({
                        "model": name, "n_hidden": cfg.classify.n_hidden, "lambda": cfg.classify.lam,
                        "lambda_ae": cfg.classify.lam_ae, "split": split, "fold": f,
                        "accuracy": accuracy(patches.label[test], pred[f"{name}/{split}/{f}/predicted"]), **t,
                    })
    frame = rows_frame(rows)
    results = table1_results(frame)
    manifest = json.loads((Path(cfg.paths.metrics) / "download.json").read_text())
    record = {
        "dataset_source": manifest["source"],
        "dataset_counts": manifest["counts"],
        "rectangles": len(patches),
        "git_revision": git_revision(),
        "config": {k: to_dict(cfg[k]) for k in ("model", "encode", "fuse", "classify", "splits", "evaluate")},
        "paper": PAPER_TABLE1,
        "results": results,
    }
    metrics = Path(cfg.paths.metrics)
    write_json(metrics / "table1.json", record)
    with atomic_path(metrics / "table1_folds.csv") as tmp:
        frame.to_csv(tmp, index=False)
    title = (f"Table 1 ({manifest['source']} data, {len(patches)} rectangles, "
             f"lambda = {cfg.classify.lam:g}, n_h = {cfg.classify.n_hidden})")
    write_text(Path(cfg.paths.reports) / "table1.md", table1_markdown(results, title))
    for split, models in results.items():
        log.info("%s-wise: %s", split, ", ".join(f"{m} {r['accuracy']['mean']:.2f}%" for m, r in models.items()))


main = hydra_app(run)

if __name__ == "__main__":
    main()
