"""The DVC path (encode -> fuse -> classify -> table1 stages) equals the in-memory models.

Runs the real stage functions on a small patch artifact in a temporary `paths.data` and checks
each fold's predictions against `build_model(...).fit(...).predict(...)` and against the Hydra
single-model app (`stages.train`), which the multirun path uses.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from mmdelm.evaluation.splits import fold_indices, make_splits, save_splits
from mmdelm.evaluation.staged import MODELS, build_model, load_codes, model_inputs
from mmdelm.features.dataset import PatchSet
from tests.test_config import ROOT


def small_patches(n: int = 160, seed: int = 0) -> PatchSet:
    """Rectangles whose label depends on both modalities (so every model has signal)."""
    rng = np.random.default_rng(seed)
    x_rgb = rng.normal(size=(n, 1728)).astype(np.float32)
    x_depth = rng.normal(size=(n, 576)).astype(np.float32)
    label = ((x_rgb[:, :50].sum(1) + x_depth[:, :50].sum(1)) > 0).astype(np.int8)
    image_id = np.repeat(np.arange(n // 4), 4).astype(np.int32)
    return PatchSet(x_rgb, x_depth, np.ones((n, 576), bool), label, image_id, image_id // 2,
                    np.zeros((n, 4, 2), np.float32))


@pytest.fixture
def cfg(tmp_path):
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=[
            f"paths.data={tmp_path}/data", f"paths.metrics={tmp_path}/metrics",
            f"paths.reports={tmp_path}/reports", "model.n_hidden=40", "model.lam=10", "splits.n_folds=3", "evaluate.splits=[image,object]",
        ], return_hydra_config=False)
    patches = small_patches()
    patches.save(cfg.paths.patches)
    save_splits(cfg.paths.splits, make_splits(patches.image_id, patches.object_id, patches.label, 3, 0))
    (tmp_path / "metrics").mkdir()
    (tmp_path / "metrics" / "download.json").write_text(json.dumps({"source": "test", "counts": {}}))
    return cfg


def test_staged_pipeline_equals_in_memory_models(cfg, tmp_path):
    from stages import classify, encode, fuse, table1

    encode.run(cfg)
    fuse.run(cfg)
    classify.run(cfg)
    table1.run(cfg)
    patches = PatchSet.load(cfg.paths.patches)
    splits = np.load(cfg.paths.splits)
    model_params = dict(cfg.model)
    with np.load(cfg.paths.predictions) as pred:
        for name in MODELS:
            for split in ("image", "object"):
                for f in range(3):
                    train, test = fold_indices(splits[split], f)
                    model = build_model(name, model_params)
                    model.fit(model_inputs(name, patches, train), patches.label[train])
                    expected = model.predict(model_inputs(name, patches, test))
                    assert np.array_equal(pred[f"{name}/{split}/{f}/predicted"], expected), (name, split, f)
    codes = load_codes(f"{cfg.paths.encodings}/rgb.npz")
    assert codes["image"][0].train.shape[1] == 40
    record = json.loads((tmp_path / "metrics" / "table1.json").read_text())
    assert set(record["results"]["image"]) == set(MODELS)
    assert record["dataset_source"] == "test"
    assert "Proposed method" in (tmp_path / "reports" / "table1.md").read_text()


def test_hydra_single_model_app_matches_table1(cfg, tmp_path):
    from stages import classify, encode, fuse, table1
    from stages.train import cross_validate

    for stage in (encode, fuse, classify, table1):
        stage.run(cfg)
    record = json.loads((tmp_path / "metrics" / "table1.json").read_text())
    for name in ("depth", "mm_delm"):
        cfg.model.name = name
        rows = cross_validate(cfg)
        for split in ("image", "object"):
            accs = [100 * r["accuracy"] for r in rows if r["split"] == split]
            assert accs == list(record["results"][split][name]["accuracy"]["folds"].values())
