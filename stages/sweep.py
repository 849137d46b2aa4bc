"""Stage: the n_hidden x lambda sensitivity sweep -> metrics/sweep.csv (Figs. 10-12).

Each (grid point, fold) row is cached in paths.sweep_cache under a hash of its parameters, the
data artifacts and the library code it ran, so adding a grid point computes only that point.
Rows Table 1's cross-validation computed (sweep.model at its configured n_hidden and lam) are
taken from its predictions, on the grid or beside it; with lam_scope=classifier its saved fold
models (of scorer.model, when that is sweep.model) encode that n_hidden instead of fitting it again. The same
table comes from a Hydra multirun of stages.train collected with stages.collect.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

from omegaconf import DictConfig
from tqdm import tqdm

from mmdelm.evaluation.results import prediction_rows, rows_frame
from mmdelm.evaluation.splits import load_splits
from mmdelm.evaluation.crossval import fold_model_path
from mmdelm.evaluation.sweep import code_fingerprint, file_fingerprint, run_sweep
from mmdelm.features.dataset import PatchSet
from mmdelm.io import atomic_path, write_json
from mmdelm.models import BaseModel, NumericalWarning, load_model
from stages._app import hydra_app
from stages._compute import compute_record
from stages._models import one_model

log = logging.getLogger(__name__)

def run(cfg: DictConfig) -> None:
    s = cfg.sweep
    spec = one_model(cfg.models, s.model, "sweep.model")
    patches = PatchSet.load(cfg.paths.patches)
    splits = load_splits(cfg.paths.splits)
    folds = splits[s.split]
    # Table 1's cross-validation already fitted sweep.model at its own n_hidden and lam
    known = prediction_rows(cfg.paths.predictions, patches, splits)
    fingerprint = file_fingerprint([cfg.paths.patches, cfg.paths.splits]) + code_fingerprint()

    def table1_model(n_hidden: int, fold: int) -> BaseModel | None:
        """The cv stage's fold model, where it may be a point's encoder (lam_scope=classifier)."""
        path = fold_model_path(cfg.paths.fold_models, s.split, fold)
        fitted = s.model == cfg.scorer.model and n_hidden == spec.params["n_hidden"] and path.exists()
        return load_model(path) if fitted else None

    cache = Path(cfg.paths.sweep_cache)
    cache.mkdir(parents=True, exist_ok=True)
    # Large lambdas make float32 ridge systems ill-conditioned; the solver then works in float64
    # and warns once per layer. Summarise instead of printing hundreds of warnings.
    with compute_record("sweep") as record, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", NumericalWarning)
        rows, computed = run_sweep(
            spec, list(s.n_hidden), list(s.lam), s.lam_scope, patches, folds, s.split, cache,
            fingerprint, known=known, progress=lambda jobs: tqdm(jobs, desc="sweep (n_hidden, fold)", unit="job"),
            encoders=table1_model,
        )
    numerical = [w for w in caught if issubclass(w.category, NumericalWarning)]
    for w in caught:
        if not issubclass(w.category, NumericalWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if numerical:
        log.warning("%d ill-conditioned float32 solves were redone in float64 (first: %s)",
                    len(numerical), numerical[0].message)
    out = Path(cfg.paths.metrics) / "sweep.csv"
    with atomic_path(out) as tmp:
        rows_frame(rows).to_csv(tmp, index=False)
    write_json(Path(cfg.paths.metrics) / "sweep.json",
               {**record, "rows_computed": computed, "rows_cached": len(rows) - computed})
    log.info("%d rows (%d computed now, %d cached) in %.1f s (%.0f GFLOP/s) -> %s", len(rows), computed,
             len(rows) - computed, record["sweep_s"], record["gflop_per_s"], out)


main = hydra_app(run)

if __name__ == "__main__":
    main()
