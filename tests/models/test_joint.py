"""Joint fitting (mmdelm.models.joint): the configured models fitted together on a fold (shared
pieces computed once) equal each model fitted alone, bit for bit; a model outside the protocol
is fitted alone; the cv and table1 stages record it faithfully."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mmdelm.evaluation.crossval import cross_validate_fold, model_inputs
from mmdelm.evaluation.splits import fold_indices, make_splits, save_splits
from mmdelm.features.dataset import PatchSet
from mmdelm.legend import legends
from mmdelm.models import MMDELM, DeepELM, ELMClassifier, ShallowFusionELM, clone
from mmdelm.models.joint import Member, fit_predict, is_joint, model_codes, plan_units
from mmdelm.models.spec import model_specs
from tests.helpers import ROOT, compose_conf, small_patches

#: The configured models at n_h = 24, lambda = lambda_AE = 10, seed 3 (k1 = k2 = 2, 4 layers).
SMALL = ["common.n_hidden=24", "common.lam=10", "common.random_state=3"]


def test_shared_units_are_the_branches_and_nothing_else():
    specs = model_specs(compose_conf(SMALL)["models"])
    units = {name: {u.key for u in plan_units(spec.build().plan(), spec.inputs)} for name, spec in specs.items()}
    mm = specs["mm_delm"].params
    # MM-DELM's k1 = 2 branch layers per modality are the single-modality networks' first layers.
    assert len(units["rgb"] & units["mm_delm"]) == mm["k1"] == 2
    assert len(units["depth"] & units["mm_delm"]) == mm["k1"]
    assert not units["rgb"] & units["depth"] and not units["shallow_fusion"] & units["mm_delm"]
    # one unit per ELM-AE layer: n_layers for the one-stack models, k1 per branch + k2 for MM-DELM
    expected = {name: spec.params["n_layers"] for name, spec in specs.items() if name != "mm_delm"}
    expected["mm_delm"] = len(specs["mm_delm"].inputs) * mm["k1"] + mm["k2"]
    assert {name: len(u) for name, u in units.items()} == expected


@pytest.mark.parametrize("overrides", [
    SMALL,
    SMALL + ["models.mm_delm.k1=1", "models.mm_delm.k2=0", "common.n_layers=2", "common.lam=1e3", "common.lam_ae=10"],
])
def test_joint_cross_validation_equals_each_model_fitted_alone(overrides):
    specs = model_specs(compose_conf(overrides)["models"])
    patches = small_patches()
    folds = make_splits(patches.image_id, patches.object_id, patches.label, 3, 0)["image"]
    train, test = fold_indices(folds, 1)
    joint = cross_validate_fold(list(specs.values()), patches, train, test, keep=("rgb", "mm_delm"))
    assert list(joint) == list(specs)
    for name, spec in specs.items():
        model = spec.build().fit(model_inputs(spec, patches, train), patches.label[train])
        X_test = model_inputs(spec, patches, test)
        np.testing.assert_array_equal(joint[name].predicted, model.predict(X_test))
        np.testing.assert_array_equal(joint[name].scores, model.decision_function(X_test))
        assert joint[name].fit_seconds > 0 and joint[name].predict_seconds > 0
        if name in ("rgb", "mm_delm"):  # the kept models, assembled from the shared units
            kept = joint[name].model
            np.testing.assert_array_equal(kept.decision_function(X_test), model.decision_function(X_test))
            assert [len(p.stack.layers_) for p in kept.pieces_ if p.stack] == [
                len(p.stack.layers_) for p in model.pieces_ if p.stack]


def _arrays(n: int = 120, seed: int = 0) -> tuple[dict[str, np.ndarray], np.ndarray]:
    rng = np.random.default_rng(seed)
    data = {"a": rng.normal(size=(n, 12)).astype(np.float32), "b": rng.normal(size=(n, 5)).astype(np.float32)}
    y = ((data["a"][:, 0] + data["b"][:, 0]) > 0).astype(int)
    return data, y


def test_a_model_outside_the_protocol_is_fitted_alone_among_joint_members():
    data, y = _arrays()
    train, test = np.arange(0, 120, 3), np.setdiff1d(np.arange(120), np.arange(0, 120, 3))
    deep = dict(n_hidden=16, lam=10.0, random_state=1)
    members = [
        Member("deep_a", DeepELM(name="a", n_layers=2, **deep), ("a",)),
        Member("classic", ELMClassifier(n_hidden=30, lam=10.0, random_state=2), ("b",)),
        Member("fusion", ShallowFusionELM(n_layers=1, **deep), ("b", "a")),
        Member("mm", MMDELM(k1=1, k2=1, modality_names=("a", "b"), **deep), ("a", "b")),
    ]
    assert [is_joint(m.model) for m in members] == [True, False, True, True]
    out = fit_predict(members, data, y, train, test, keep=("mm",))
    assert list(out) == [m.name for m in members]
    alone = ELMClassifier(n_hidden=30, lam=10.0, random_state=2).fit(data["b"][train], y[train])
    np.testing.assert_array_equal(out["classic"].predicted, alone.predict(data["b"][test]))
    np.testing.assert_array_equal(out["classic"].scores, alone.decision_function(data["b"][test]))
    assert isinstance(out["classic"].model, ELMClassifier) and out["classic"].fit_seconds > 0
    # the joint members beside it are still each the model fitted alone
    for member in (members[0], members[2], members[3]):
        X = [data[k] for k in member.inputs]
        model = clone(member.model).fit(X[0][train] if len(X) == 1 else [x[train] for x in X], y[train])
        X_test = X[0][test] if len(X) == 1 else [x[test] for x in X]
        np.testing.assert_array_equal(out[member.name].scores, model.decision_function(X_test))
    np.testing.assert_array_equal(out["mm"].model.decision_function([data["a"][test], data["b"][test]]),
                                  out["mm"].scores)


def test_model_codes_refuses_a_member_outside_the_protocol_by_name():
    data, y = _arrays()
    members = [Member("deep_a", DeepELM(n_hidden=8, n_layers=1, random_state=0), ("a",)),
               Member("classic_elm", ELMClassifier(n_hidden=8, random_state=0), ("b",))]
    with pytest.raises(ValueError, match="classic_elm") as info:
        list(model_codes(members, data, np.arange(60), np.arange(60, 120)))
    assert "deep_a" not in str(info.value) and "plan, make_readout, adopt" in str(info.value)


def _cfg(tmp_path, overrides=()):
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=[
            f"paths.data={tmp_path}/data", f"paths.metrics={tmp_path}/metrics", f"paths.reports={tmp_path}/reports",
            "common.n_hidden=40", "common.lam=10", "splits.n_folds=3", "evaluate.splits=[image,object]", *overrides,
        ])
    patches = small_patches()
    patches.save(cfg.paths.patches)
    save_splits(cfg.paths.splits, make_splits(patches.image_id, patches.object_id, patches.label, 3, 0))
    (tmp_path / "metrics").mkdir()
    (tmp_path / "metrics" / "download.json").write_text(json.dumps({"source": "test", "counts": {}}))
    return cfg


@pytest.fixture
def cfg(tmp_path):
    return _cfg(tmp_path)


def test_cv_and_table1_stages_record_the_alone_fitted_models(cfg, tmp_path):
    from stages import cv, table1

    cv.run(cfg)
    table1.run(cfg)
    patches = PatchSet.load(cfg.paths.patches)
    splits = np.load(cfg.paths.splits)
    specs = model_specs(OmegaConf.to_container(cfg.models, resolve=True))
    folds = pd.read_csv(tmp_path / "metrics" / "table1_folds.csv")
    metrics = json.loads((tmp_path / "metrics" / "table1.json").read_text())
    for split in ("image", "object"):
        for name, spec in specs.items():
            accuracies = []
            for f in range(3):
                train, test = fold_indices(splits[split], f)
                model = spec.build().fit(model_inputs(spec, patches, train), patches.label[train])
                accuracies.append(100 * np.mean(model.predict(model_inputs(spec, patches, test)) == patches.label[test]))
            rows = folds[(folds["model"] == name) & (folds["split"] == split)].sort_values("fold")
            np.testing.assert_allclose(100 * rows["accuracy"], accuracies, rtol=0, atol=1e-12)
            assert (rows["n_hidden"] == 40).all() and (rows["lambda"] == 10).all()
            assert metrics[split][name] == round(float(np.mean(accuracies)), 2)
            assert metrics[f"{split}_std"][name] == round(float(np.std(accuracies)), 2)
    with np.load(cfg.paths.predictions) as pred:  # the models the predictions were made with
        assert json.loads(str(pred["model_params"][()])) == {name: spec.config() for name, spec in specs.items()}
    text = (tmp_path / "reports" / "table1.md").read_text()
    labels = legends(OmegaConf.to_container(cfg.legend, resolve=True))
    assert "lambda = 10, n_h = 40" in text and all(labels[name].label in text for name in specs)


def test_a_cv_rerun_writes_the_same_predictions_and_table1_reads_the_seconds_beside_them(cfg, tmp_path):
    # The predictions artifact holds no timing, so a rerun leaves it (and the sweep after it) as
    # it was; each fold's seconds go to metrics/cv_seconds.json, which Table 1 reads.
    from mmdelm.evaluation.results import prediction_rows
    from stages import cv, table1

    cv.run(cfg)
    first = Path(cfg.paths.predictions).read_bytes()
    first_seconds = json.loads((tmp_path / "metrics" / "cv_seconds.json").read_text())
    cv.run(cfg)
    assert Path(cfg.paths.predictions).read_bytes() == first
    seconds = json.loads((tmp_path / "metrics" / "cv_seconds.json").read_text())
    assert seconds != first_seconds  # measured again (the clock moved), yet the artifact is the same
    table1.run(cfg)
    folds = pd.read_csv(tmp_path / "metrics" / "table1_folds.csv")
    assert len(folds) == len(seconds) * 2 * 3  # every model, both splits, 3 folds
    for row in folds.itertuples():
        timed = seconds[row.model][row.split][row.fold]
        assert row.fit_seconds == timed["fit_seconds"] > 0 and row.predict_seconds == timed["predict_seconds"] > 0
    patches, splits = PatchSet.load(cfg.paths.patches), dict(np.load(cfg.paths.splits))
    untimed = pd.DataFrame(prediction_rows(cfg.paths.predictions, patches, splits))
    assert untimed["fit_seconds"].isna().all() and untimed["predict_seconds"].isna().all()
    assert sorted(untimed["accuracy"]) == sorted(folds["accuracy"])
    del seconds["rgb"]["object"][2]
    with pytest.raises(ValueError, match="no fit and predict seconds of rgb object fold 2"):
        prediction_rows(cfg.paths.predictions, patches, splits, seconds)


def test_hydra_single_model_app_matches_table1(cfg, tmp_path):
    from stages import cv, table1
    from stages.train import cross_validate

    cv.run(cfg)
    table1.run(cfg)
    folds = pd.read_csv(tmp_path / "metrics" / "table1_folds.csv")
    for name in ("depth", "mm_delm"):
        cfg.train.model = name
        rows = cross_validate(cfg)
        for split in ("image", "object"):
            expected = folds[(folds["model"] == name) & (folds["split"] == split)].sort_values("fold")
            assert [r["accuracy"] for r in rows if r["split"] == split] == expected["accuracy"].tolist()


#: conf/models/<name>.yaml of a fifth model, as a user writes it: MM-DELM with one layer per branch
#: and one shared layer (its branches are then the first layer of the RGB and depth networks).
FIFTH = """\
# @package _global_
models:
  mm_delm_shallow:
    _target_: mmdelm.models.MMDELM
    inputs: [rgb, depth]
    n_hidden: ${common.n_hidden}
    k1: 1
    k2: 1
    lam: ${common.lam}
    lam_ae: ${common.lam_ae}
    dtype: ${common.dtype}
    random_state: ${common.random_state}
legend:
  mm_delm_shallow: {label: "MM-DELM, k1 = k2 = 1", colour: "#56B4E9", paper_accuracy: null}
"""


def test_a_fifth_model_file_reaches_cv_and_table1(tmp_path):
    """Adding a model is one config file (conf/models/<name>.yaml, selected by +models=<name>):
    the cv and table1 stages pick it up and fit it exactly as alone."""
    from stages import cv, table1

    (tmp_path / "conf" / "models").mkdir(parents=True)
    (tmp_path / "conf" / "models" / "mm_delm_shallow.yaml").write_text(FIFTH)
    cfg = _cfg(tmp_path, [f"hydra.searchpath=[file://{tmp_path}/conf]", "+models=mm_delm_shallow"])
    cv.run(cfg)
    table1.run(cfg)
    metrics = json.loads((tmp_path / "metrics" / "table1.json").read_text())
    assert "mm_delm_shallow" in metrics["image"] and "mm_delm_shallow" in metrics["object"]
    assert "MM-DELM, k1 = k2 = 1" in (tmp_path / "reports" / "table1.md").read_text()
    patches = PatchSet.load(cfg.paths.patches)
    train, test = fold_indices(np.load(cfg.paths.splits)["image"], 0)
    alone = MMDELM(n_hidden=40, k1=1, k2=1, lam=10.0, lam_ae=10.0, random_state=0, dtype="float32")
    alone.fit([patches.x_rgb[train], patches.x_depth[train]], patches.label[train])
    with np.load(cfg.paths.predictions) as pred:
        np.testing.assert_array_equal(pred["mm_delm_shallow/image/0/predicted"],
                                      alone.predict([patches.x_rgb[test], patches.x_depth[test]]))
        np.testing.assert_array_equal(pred["mm_delm_shallow/image/0/scores"],
                                      alone.decision_function([patches.x_rgb[test], patches.x_depth[test]]))
