"""The pipeline's cross-validation (every registered model at once, shared pieces computed once)
equals each model fitted alone, bit for bit; the cv and table1 stages record it faithfully."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_dir

from mmdelm.evaluation.splits import fold_indices, make_splits, save_splits
from mmdelm.evaluation.staged import cross_validate_fold, model_inputs, plan_units
from mmdelm.features.dataset import PatchSet
from mmdelm.models.registry import REGISTRY, build_model
from tests.helpers import ROOT, small_patches

PARAMS = {"name": "mm_delm", "n_hidden": 24, "lam": 10.0, "lam_ae": 10.0, "k1": 2, "k2": 2, "n_layers": 4,
          "dtype": "float32", "random_state": 3}


def test_shared_units_are_the_branches_and_nothing_else():
    units = {name: {u.key for u in plan_units(build_model(name, PARAMS).plan(), spec.inputs)}
             for name, spec in REGISTRY.items()}
    # MM-DELM's k1 = 2 branch layers per modality are the single-modality networks' first layers.
    assert len(units["rgb"] & units["mm_delm"]) == 2 and len(units["depth"] & units["mm_delm"]) == 2
    assert not units["rgb"] & units["depth"] and not units["shallow_fusion"] & units["mm_delm"]
    assert [len(u) for u in units.values()] == [4, 4, 4, 2 + 2 + 2]


@pytest.mark.parametrize("params", [PARAMS, dict(PARAMS, k1=1, k2=0, n_layers=2, lam=1e3)])
def test_joint_cross_validation_equals_each_model_fitted_alone(params):
    patches = small_patches()
    folds = make_splits(patches.image_id, patches.object_id, patches.label, 3, 0)["image"]
    train, test = fold_indices(folds, 1)
    joint = cross_validate_fold(list(REGISTRY), params, patches, train, test, keep=("rgb", "mm_delm"))
    for name, spec in REGISTRY.items():
        model = build_model(name, params).fit(model_inputs(spec, patches, train), patches.label[train])
        X_test = model_inputs(spec, patches, test)
        np.testing.assert_array_equal(joint[name].predicted, model.predict(X_test))
        np.testing.assert_array_equal(joint[name].scores, model.decision_function(X_test))
        assert joint[name].fit_seconds > 0 and joint[name].predict_seconds > 0
        if name in ("rgb", "mm_delm"):  # the kept models, assembled from the shared units
            kept = joint[name].model
            np.testing.assert_array_equal(kept.decision_function(X_test), model.decision_function(X_test))
            assert [len(p.stack.layers_) for p in kept.pieces_ if p.stack] == [
                len(p.stack.layers_) for p in model.pieces_ if p.stack]


@pytest.fixture
def cfg(tmp_path):
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=[
            f"paths.data={tmp_path}/data", f"paths.metrics={tmp_path}/metrics", f"paths.reports={tmp_path}/reports",
            "model.n_hidden=40", "model.lam=10", "splits.n_folds=3", "evaluate.splits=[image,object]",
        ])
    patches = small_patches()
    patches.save(cfg.paths.patches)
    save_splits(cfg.paths.splits, make_splits(patches.image_id, patches.object_id, patches.label, 3, 0))
    (tmp_path / "metrics").mkdir()
    (tmp_path / "metrics" / "download.json").write_text(json.dumps({"source": "test", "counts": {}}))
    return cfg


def test_cv_and_table1_stages_record_the_alone_fitted_models(cfg, tmp_path):
    from stages import cv, table1

    cv.run(cfg)
    table1.run(cfg)
    patches = PatchSet.load(cfg.paths.patches)
    splits = np.load(cfg.paths.splits)
    params = dict(cfg.model)
    folds = pd.read_csv(tmp_path / "metrics" / "table1_folds.csv")
    metrics = json.loads((tmp_path / "metrics" / "table1.json").read_text())
    for split in ("image", "object"):
        for name, spec in REGISTRY.items():
            accuracies = []
            for f in range(3):
                train, test = fold_indices(splits[split], f)
                model = build_model(name, params).fit(model_inputs(spec, patches, train), patches.label[train])
                accuracies.append(100 * np.mean(model.predict(model_inputs(spec, patches, test)) == patches.label[test]))
            rows = folds[(folds["model"] == name) & (folds["split"] == split)].sort_values("fold")
            np.testing.assert_allclose(100 * rows["accuracy"], accuracies, rtol=0, atol=1e-12)
            assert (rows["n_hidden"] == 40).all() and (rows["lambda"] == 10).all()
            assert metrics[split][name] == round(float(np.mean(accuracies)), 2)
            assert metrics[f"{split}_std"][name] == round(float(np.std(accuracies)), 2)
    text = (tmp_path / "reports" / "table1.md").read_text()
    assert "lambda = 10, n_h = 40" in text and all(spec.label in text for spec in REGISTRY.values())


def test_hydra_single_model_app_matches_table1(cfg, tmp_path):
    from stages import cv, table1
    from stages.train import cross_validate

    cv.run(cfg)
    table1.run(cfg)
    folds = pd.read_csv(tmp_path / "metrics" / "table1_folds.csv")
    for name in ("depth", "mm_delm"):
        cfg.model.name = name
        rows = cross_validate(cfg)
        for split in ("image", "object"):
            expected = folds[(folds["model"] == name) & (folds["split"] == split)].sort_values("fold")
            assert [r["accuracy"] for r in rows if r["split"] == split] == expected["accuracy"].tolist()


def test_a_fifth_registry_entry_reaches_cv_and_table1(cfg, tmp_path, monkeypatch):
    """Adding a model is one registry entry (plus conf/model/<name>.yaml for stages.train):
    the cv and table1 stages pick it up and fit it exactly as alone."""
    from mmdelm.models import MMDELM
    from mmdelm.models.registry import COMMON_KEYS, ModelSpec
    from stages import cv, table1

    def build(params):
        return MMDELM(n_hidden=int(params["n_hidden"]), k1=1, k2=1, lam=params["lam"], lam_ae=params["lam_ae"],
                      random_state=int(params["random_state"]), dtype=params["dtype"])

    spec = ModelSpec("mm_delm_shallow", "MM-DELM, k1 = k2 = 1", "#56B4E9", ("rgb", "depth"), COMMON_KEYS, build)
    monkeypatch.setitem(REGISTRY, spec.name, spec)
    cv.run(cfg)
    table1.run(cfg)
    metrics = json.loads((tmp_path / "metrics" / "table1.json").read_text())
    assert spec.name in metrics["image"] and spec.name in metrics["object"]
    assert spec.label in (tmp_path / "reports" / "table1.md").read_text()
    patches = PatchSet.load(cfg.paths.patches)
    train, test = fold_indices(np.load(cfg.paths.splits)["image"], 0)
    alone = build(dict(cfg.model)).fit(model_inputs(spec, patches, train), patches.label[train])
    with np.load(cfg.paths.predictions) as pred:
        np.testing.assert_array_equal(pred[f"{spec.name}/image/0/predicted"],
                                      alone.predict(model_inputs(spec, patches, test)))
