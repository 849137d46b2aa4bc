"""Model metadata in the npz format, and the ship stage that fits the detection's models on every
rectangle and saves them with what ``mmdelm predict`` needs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import mmdelm
from mmdelm.shipping import SHIP_SCHEMA
from mmdelm.detection import DetectionSettings
from mmdelm.evaluation.crossval import model_inputs
from mmdelm.io import sha256_file
from mmdelm.models import DeepELM, load_model
from mmdelm.models._base import FORMAT, load_model_with_metadata
from mmdelm.models.spec import model_spec
from stages._app import to_dict
from tests.helpers import NO_RANKER, compose_cfg, rewrite_meta, ship_inputs, small_patches, tiny_model

# ---------------------------------------------------------------------------------------------
# metadata in the model file


def test_metadata_round_trip(tmp_path):
    patches = small_patches()
    model = tiny_model(patches)
    metadata = {"schema": "x/1", "counts": {"images": 3}, "sizes": (20, 40), "none": None}
    model.save(tmp_path / "m.npz", metadata=metadata)
    loaded, read = load_model_with_metadata(tmp_path / "m.npz")
    assert read == {"schema": "x/1", "counts": {"images": 3}, "sizes": [20, 40], "none": None}  # JSON: lists
    np.testing.assert_array_equal(loaded.decision_function(patches.x_depth), model.decision_function(patches.x_depth))
    assert load_model(tmp_path / "m.npz").get_params() == model.get_params()  # load_model unchanged


def test_a_file_without_metadata_still_loads(tmp_path):
    model = tiny_model(small_patches())
    model.save(tmp_path / "old.npz")  # as every file before metadata existed
    with np.load(tmp_path / "old.npz") as z:
        assert "metadata" not in json.loads(str(z["__meta__"][()]))
    loaded, metadata = load_model_with_metadata(tmp_path / "old.npz")
    assert metadata == {} and isinstance(loaded, DeepELM)


@pytest.mark.parametrize("metadata", [{"a": {1, 2}}, {"a": float("nan")}, ["not", "a", "mapping"]])
def test_metadata_must_be_json(tmp_path, metadata):
    with pytest.raises(ValueError, match="metadata must be"):
        tiny_model(small_patches()).save(tmp_path / "m.npz", metadata=metadata)
    assert not (tmp_path / "m.npz").exists()


def test_errors_name_the_file_in_one_line(tmp_path):
    tiny_model(small_patches()).save(tmp_path / "m.npz")
    rewrite_meta(tmp_path / "m.npz", tmp_path / "v2.npz", format="mmdelm.models/2")
    (tmp_path / "junk.npz").write_bytes(b"not a zip archive")
    with open(tmp_path / "array.npz", "wb") as fh:
        np.save(fh, np.zeros(3))
    for name in ("v2.npz", "missing.npz", "junk.npz", "array.npz"):
        path = tmp_path / name
        with pytest.raises((ValueError, FileNotFoundError)) as info:
            load_model_with_metadata(path)
        message = str(info.value)
        assert message.startswith(str(path)) and "\n" not in message, message
    with pytest.raises(ValueError, match=rf"unsupported format 'mmdelm.models/2' \(expected '{FORMAT}'\)"):
        load_model(tmp_path / "v2.npz")


# ---------------------------------------------------------------------------------------------
# the ship stage


def test_ship_fits_on_every_rectangle_and_records_what_predict_needs(tmp_path):
    from stages import ship

    cfg = compose_cfg(tmp_path, [NO_RANKER])
    patches = ship_inputs(cfg, tmp_path)
    path = ship.run(cfg)
    assert path == Path(cfg.paths.model) / f"{cfg.scorer.model}.npz"
    model, metadata = load_model_with_metadata(path)
    rows = np.arange(len(patches))
    node = to_dict(cfg.models[cfg.scorer.model])  # models.mm_delm: _target_, inputs and its parameters
    spec = model_spec(cfg.scorer.model, node)
    alone = spec.build().fit(model_inputs(spec, patches, rows), patches.label)
    np.testing.assert_array_equal(model.decision_function(model_inputs(spec, patches, rows)),
                                  alone.decision_function(model_inputs(spec, patches, rows)))
    assert metadata["schema"] == SHIP_SCHEMA == "mmdelm.ship/6" and metadata["model"] == "mm_delm"
    assert metadata["model_config"] == spec.config() == node
    assert metadata["patches"] == dict(cfg.patches)
    # (small_patches' rectangles have no width: the openings are one step)
    assert DetectionSettings.from_config(metadata["detect"]) == DetectionSettings.from_config(
        {**dict(cfg.detect), "openings_px": [cfg.detect.opening_step_px]})
    assert metadata["data"] == {
        "source": "test", "counts": {"images": 40}, "rectangles": 160, "positives": int(patches.label.sum()),
        "images": 40, "patches_file": cfg.paths.patches, "patches_sha256": sha256_file(cfg.paths.patches),
    }
    assert metadata["mmdelm_version"] == mmdelm.__version__
    assert metadata["ranker"] is None
    # The cascade's pruning model and prefilter beside it, pinned by their hashes, at their n_hidden.
    for key, suffix in (("prune", "prune"), ("prefilter", "prefilter")):
        name = cfg.scorer[key]
        level_path = path.parent / metadata[key]["file"]
        weight = {"weight": cfg.scorer.prune_weight} if key == "prune" else {}  # the pruner's share of the score
        assert metadata[key] == {"file": f"mm_delm.{suffix}.npz", "model": name, "sha256": sha256_file(level_path),
                                 **weight}
        level, level_metadata = load_model_with_metadata(level_path)
        assert level_metadata["model"] == name
        assert level_metadata["model_config"] == {**to_dict(cfg.models[name]), "n_hidden": 16}
        assert all(level_metadata[k] is None for k in ("prune", "prefilter", "ranker"))
        level_spec = model_spec(name, level_metadata["model_config"])
        expected = level_spec.build().fit(model_inputs(level_spec, patches, rows), patches.label)
        np.testing.assert_array_equal(level.decision_function(model_inputs(level_spec, patches, rows)),
                                      expected.decision_function(model_inputs(level_spec, patches, rows)))
    assert (cfg.scorer.prune, cfg.scorer.prefilter) == ("mm_delm", "depth")


def test_ship_records_openings_that_cover_every_labelled_positive(tmp_path):
    from stages import ship

    cfg = compose_cfg(tmp_path, [NO_RANKER])
    patches = ship_inputs(cfg, tmp_path)
    # positives 35 px and 90 px wide (|p0 p1|), every negative 300 px: openings 20..100 px in 20 px steps
    width = np.where(patches.label == 1, np.where(np.arange(len(patches)) % 2 == 0, 35.0, 90.0), 300.0)
    corners = np.zeros((len(patches), 4, 2), np.float32)
    corners[:, 1, 0] = width
    dataclasses.replace(patches, corners=corners).save(cfg.paths.patches)
    _, metadata = load_model_with_metadata(ship.run(cfg))
    assert cfg.detect.openings_from_training and cfg.detect.opening_step_px == 20
    assert metadata["detect"]["openings_px"] == [20, 40, 60, 80, 100]
    assert DetectionSettings.from_config(metadata["detect"]) == DetectionSettings.from_config(
        {**dict(cfg.detect), "openings_px": [20, 40, 60, 80, 100]})


def test_ship_without_cascade_replaces_the_whole_folder(tmp_path):
    from stages import ship

    cfg = compose_cfg(tmp_path)
    ship_inputs(cfg, tmp_path, images=True)
    ship.run(cfg)
    path = ship.run(compose_cfg(tmp_path, ["scorer.prune=null", "scorer.prefilter=null", "scorer.model=depth",
                                           NO_RANKER]))
    assert sorted(p.name for p in path.parent.iterdir()) == ["depth.npz"]  # nothing of the last run lingers
    assert load_model_with_metadata(path)[1]["prune"] is None is load_model_with_metadata(path)[1]["prefilter"]


def test_ship_refuses_a_patch_artifact_of_another_size(tmp_path):
    from stages import ship

    cfg = compose_cfg(tmp_path, ["patches.size=16", NO_RANKER])
    ship_inputs(cfg, tmp_path)
    with pytest.raises(ValueError, match="576 depth features per rectangle, patches.size = 16 means 256"):
        ship.run(cfg)
    assert not Path(cfg.paths.model).exists()


def test_ship_mines_the_ranker_from_the_images_and_pins_it(tmp_path):
    from stages import ship

    cfg = compose_cfg(tmp_path)
    patches = ship_inputs(cfg, tmp_path, images=True)
    path = ship.run(cfg)
    _, metadata = load_model_with_metadata(path)
    rank_path = path.parent / metadata["ranker"]["file"]
    assert metadata["ranker"] == {"file": "mm_delm.rank.npz", "model": "mm_delm", "sha256": sha256_file(rank_path),
                                  "weight": cfg.scorer.ranker.weight}
    ranker, rank_metadata = load_model_with_metadata(rank_path)
    assert rank_metadata["model_config"] == {**to_dict(cfg.models.mm_delm), "n_hidden": cfg.scorer.ranker.n_hidden}
    assert all(rank_metadata[k] is None for k in ("prune", "prefilter", "ranker"))
    # The same model as fitted by hand on the candidates of pcd0100, labelled by its rectangles.
    from mmdelm.data.cornell import load_sample, find_samples
    from mmdelm.detection import ScoringModel
    from mmdelm.detection.ranker import RankerSettings, fit_ranker, mine_image
    from mmdelm.detection.scoring import cascade_levels
    from mmdelm.features.patches import PatchSettings

    settings = DetectionSettings.from_config(metadata["detect"])

    def level(key):  # the shipped level, read back as saved
        model, level_metadata = load_model_with_metadata(path.parent / metadata[key]["file"])
        return ScoringModel(model, model_spec(cfg.scorer[key], level_metadata["model_config"]))

    cascade = cascade_levels(level("prefilter"), level("prune"), settings)
    assert [(c.name, c.keep) for c in cascade] == [("prefilter", settings.prefilter_keep),
                                                    ("prune", settings.cascade_keep)]
    sample = load_sample(find_samples(cfg.paths.raw)[0], require_depth=True)
    ranking = RankerSettings.from_config(to_dict(cfg.scorer.ranker))
    mined = mine_image(sample.rgb, sample.depth, patches.corners[patches.label == 1], cascade, settings,
                       PatchSettings.from_config(cfg.patches), ranking)
    assert set(mined.labels.tolist()) == {0, 1}
    expected = fit_ranker(model_spec("mm_delm", to_dict(cfg.models.mm_delm)), [mined], ranking)
    inputs = [mined.features["rgb"], mined.features["depth"]]
    np.testing.assert_array_equal(ranker.decision_function(inputs), expected.model.decision_function(inputs))


def test_ship_refuses_a_ranker_without_images(tmp_path):
    from stages import ship

    cfg = compose_cfg(tmp_path)
    ship_inputs(cfg, tmp_path)  # no paths.raw
    with pytest.raises(FileNotFoundError, match="raw: no such folder"):
        ship.run(cfg)
    assert not Path(cfg.paths.model).exists()
