"""Sweeps: per-point caching, the classifier-only shortcut, and DVC path == Hydra multirun path."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pandas as pd
import pytest

from mmdelm.evaluation.splits import fold_indices, make_splits, save_splits
from mmdelm.evaluation.crossval import cross_validate_fold
from mmdelm.evaluation.sweep import fit_predict_fold, point_spec, readout_sweep_fold, run_sweep, same_encoder
from mmdelm.models import NumericalWarning
from mmdelm.models.spec import model_specs
from tests.helpers import ROOT, compose_conf, small_patches

#: The configured MM-DELM (lam = lam_ae = 1, k1 = k2 = 2, random_state 0), the model
#: `python -m stages.train` cross-validates by default.
BASE = model_specs(compose_conf(["common.n_hidden=30"])["models"])["mm_delm"]


@pytest.fixture(scope="module")
def data():
    patches = small_patches(120)
    folds = make_splits(patches.image_id, patches.object_id, patches.label, 3, 0)["image"]
    return patches, folds


def test_classifier_scope_shortcut_equals_full_fits(data):
    patches, folds = data
    lams = [1.0, 100.0, 1e6]
    shortcut = readout_sweep_fold(point_spec(BASE, 30, lams[0], "classifier"), lams, patches, folds, 1, "image")
    for row, lam in zip(shortcut, lams):
        full = fit_predict_fold(point_spec(BASE, 30, lam, "classifier"), patches, folds, 1, "image")
        assert row["accuracy"] == full["accuracy"] and row["lambda"] == lam and row["lambda_ae"] == 1.0


def test_a_lambda_grid_shares_the_first_layers_and_equals_separate_fits(data, tmp_path):
    # lam_scope=all: each modality's first layer (weights, hidden output, Gram) is computed once
    # for the whole grid; every model is still the one fitted alone, bit for bit
    patches, folds = data
    train, test = fold_indices(folds, 0)
    starts: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)  # lambda = 1e8 takes the float64 paths
        for lam in (1.0, 1e4, 1e8):
            spec = point_spec(BASE, 30, lam, "all")
            shared = cross_validate_fold([spec], patches, train, test, starts=starts)["mm_delm"]
            alone = cross_validate_fold([spec], patches, train, test)["mm_delm"]
            np.testing.assert_array_equal(shared.scores, alone.scores)
    assert len(starts) == 2  # the RGB and the depth branch's first layer, not one per lambda
    rows, _ = run_sweep(BASE, [30], [1.0, 1e4], "all", patches, folds, "image", tmp_path, "fp")
    for row in rows:
        alone = fit_predict_fold(point_spec(BASE, 30, row["lambda"], "all"), patches, folds, row["fold"], "image")
        assert row["accuracy"] == alone["accuracy"]


def test_a_fitted_fold_model_encodes_instead_of_a_fit_with_the_same_rows(data):
    patches, folds = data
    lams = [1.0, 1e4]
    spec = point_spec(BASE, 30, lams[0], "classifier")
    train, _ = fold_indices(folds, 1)
    fitted = cross_validate_fold([spec.replace(lam=7.0)], patches, train, train,
                                 keep=("mm_delm",))["mm_delm"].model  # another readout lambda: same encoder
    assert same_encoder(fitted, spec)
    assert not same_encoder(fitted, spec.replace(n_hidden=31))
    fresh = readout_sweep_fold(spec, lams, patches, folds, 1, "image")
    reused = readout_sweep_fold(spec, lams, patches, folds, 1, "image", encoder=fitted)
    assert [r["accuracy"] for r in reused] == [r["accuracy"] for r in fresh]
    # not that point's encoder (k1 differs): it is fitted, as without one
    other = readout_sweep_fold(spec.replace(k1=1), lams, patches, folds, 1, "image", encoder=fitted)
    alone = readout_sweep_fold(spec.replace(k1=1), lams, patches, folds, 1, "image")
    assert [r["accuracy"] for r in other] == [r["accuracy"] for r in alone]


def test_adding_a_grid_point_computes_only_that_point(data, tmp_path):
    patches, folds = data
    rows, computed = run_sweep(BASE, [20, 30], [1.0, 1e4], "all", patches, folds, "image", tmp_path, "fp")
    assert computed == 2 * 2 * 3 and len(rows) == 12
    rows2, computed2 = run_sweep(BASE, [20, 30], [1.0, 1e4, 1e8], "all", patches, folds, "image", tmp_path, "fp")
    assert computed2 == 2 * 3 and len(rows2) == 18
    old = {(r["n_hidden"], r["lambda"], r["fold"]): r["accuracy"] for r in rows}
    assert all(old[k] == r["accuracy"] for r in rows2 if (k := (r["n_hidden"], r["lambda"], r["fold"])) in old)
    _, computed3 = run_sweep(BASE, [20, 30], [1.0, 1e4], "all", patches, folds, "image", tmp_path, "other-data")
    assert computed3 == 12  # new data fingerprint: nothing reused


def test_table1_rows_are_reused_on_the_grid_and_extend_it(data, tmp_path):
    patches, folds = data
    table1 = [fit_predict_fold(point_spec(BASE, n_h, 1.0, "all"), patches, folds, f, "image")
              for n_h in (30, 40) for f in range(3)]
    marked = [dict(r, fit_seconds=-1.0) for r in table1]  # recognisable: never what a fit reports
    rows, computed = run_sweep(BASE, [20, 30], [1.0, 1e4], "all", patches, folds, "image", tmp_path, "fp",
                               known=marked)
    assert computed == 2 * 2 * 3 - 3  # (30, lambda=1) comes from Table 1 on every fold
    reused = [r for r in rows if r["fit_seconds"] == -1.0]
    assert sorted((r["n_hidden"], r["fold"]) for r in reused) == [(30, 0), (30, 1), (30, 2), (40, 0), (40, 1), (40, 2)]
    assert len(rows) == 12 + 3  # the grid, then Table 1's n_h = 40 beside it
    # a known row of another lambda_ae (lam_scope=classifier keeps lam_ae) is not the same point
    _, computed2 = run_sweep(BASE.replace(lam_ae=5.0), [30], [1.0], "classifier", patches, folds, "image",
                             tmp_path / "c", "fp", known=marked)
    assert computed2 == 3


_DVC_PATH = """
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from mmdelm.evaluation.sweep import run_sweep
from mmdelm.features.dataset import PatchSet
from tests.evaluation.test_sweep import BASE
data, out = sys.argv[1], sys.argv[2]
folds = np.load(f"{data}/splits.npz")["image"]
rows, _ = run_sweep(BASE, [20, 30], [1.0, 1e4], "all", PatchSet.load(f"{data}/patches.npz"), folds,
                    "image", Path(f"{out}.cache"), "fp")
pd.DataFrame(rows).to_csv(out, index=False)
"""


@pytest.mark.slow
def test_hydra_multirun_with_joblib_gives_the_dvc_sweep_table(data, tmp_path):
    patches, _ = data
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    patches.save(data_dir / "patches.npz")
    save_splits(data_dir / "splits.npz", make_splits(patches.image_id, patches.object_id, patches.label, 3, 0))
    sweep_dir = tmp_path / "multirun"
    # Bit-identical only at the same BLAS thread count (OpenBLAS's products are not the same
    # with 1 and 2 threads on every CPU), and joblib's workers get cpu_count // n_jobs threads
    # unless it is set: both paths run single-threaded here.
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "stages.train", "-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
           f"hydra.sweep.dir={sweep_dir}", f"paths.data={data_dir}", "evaluate.splits=[image]",
           "common.n_hidden=20,30", "common.lam=1,1e4"]
    subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True, timeout=300)
    out = tmp_path / "multirun.csv"
    subprocess.run([sys.executable, "-m", "stages.collect", str(sweep_dir), "--out", str(out)],
                   cwd=ROOT, env=env, check=True, capture_output=True, timeout=120)
    multirun = pd.read_csv(out)
    dvc_out = tmp_path / "dvc.csv"
    subprocess.run([sys.executable, "-c", _DVC_PATH, str(data_dir), str(dvc_out)],
                   cwd=ROOT, env=env, check=True, capture_output=True, timeout=300)
    dvc = pd.read_csv(dvc_out)
    key = ["n_hidden", "lambda", "fold"]
    merged = multirun.merge(dvc, on=key, suffixes=("_multirun", "_dvc"))
    assert len(merged) == len(multirun) == 12
    assert (merged["accuracy_multirun"] == merged["accuracy_dvc"]).all()
    assert (merged["lambda_ae_multirun"] == merged["lambda_ae_dvc"]).all()
    # every job recorded the model it ran: train.model's node at that grid point
    results = [json.loads(path.read_text()) for path in sweep_dir.rglob("result.json")]
    assert len(results) == 4
    for result in results:
        row = result["rows"][0]
        assert {r["model"] for r in result["rows"]} == {"mm_delm"}
        assert result["config"]["model"] == point_spec(BASE, row["n_hidden"], row["lambda"], "all").config()
