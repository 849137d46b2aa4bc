"""``mmdelm predict``: ranked grasps and a picture for a real Cornell image, with a tiny shipped
model; every kind of bad input is one line on stderr naming the file, exit status 2, nothing written."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from mmdelm.cli import main
from mmdelm.data.cornell import read_depth_tiff, read_rgb, write_depth_tiff, write_point_cloud
from mmdelm.io import sha256_file
from mmdelm.models import RidgeReadout
from mmdelm.models._base import ModelFileError, load_model_with_metadata
from mmdelm.predict import InputError, load_shipped
from tests.helpers import REAL_DIR, ROOT, compose_cfg, compose_conf, rewrite_meta, ship_inputs, small_patches, tiny_model

RGB = REAL_DIR / "pcd0100r.png"
DEPTH = REAL_DIR / "pcd0100d.tiff"
TOP_K = 3


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> Path:
    """A tiny mm_delm model, its pruning model and its ranker, shipped by the ship stage."""
    from stages import ship

    tmp = tmp_path_factory.mktemp("ship")
    cfg = compose_cfg(tmp)
    ship_inputs(cfg, tmp, images=True)
    return ship.run(cfg)


def predict(capsys, *args: str | Path) -> tuple[int, list[str]]:
    """Exit status and stderr lines of ``mmdelm predict ARGS``."""
    status = main(["predict", *map(str, args)])
    return status, capsys.readouterr().err.splitlines()


def check_prediction(json_path: Path, model: Path, k: int = TOP_K) -> dict:
    """The JSON of a prediction of pcd0100, after checking its grasps and its picture."""
    document = json.loads(json_path.read_text())
    grasps = document["grasps"]
    assert len(grasps) == k and [g["rank"] for g in grasps] == list(range(1, k + 1))
    scores = [g["score"] for g in grasps]
    assert scores == sorted(scores, reverse=True)
    for g in grasps:
        corners = np.asarray(g["corners"])
        assert corners.shape == (4, 2)
        np.testing.assert_allclose(corners.mean(axis=0), g["centre"], atol=1e-9)
        np.testing.assert_allclose(np.hypot(*(corners[1] - corners[0])), g["opening_px"], rtol=1e-9)
        np.testing.assert_allclose(np.hypot(*(corners[2] - corners[1])), g["plate_length_px"], rtol=1e-9)
        assert 0 <= g["angle_deg"] < 180
    assert document["model"]["file"] == str(model) and document["model"]["model"] == "mm_delm"
    assert document["model"]["prune"]["model"] == "mm_delm" and document["model"]["data"]["rectangles"] == 160
    assert document["model"]["prefilter"]["file"] == "mm_delm.prefilter.npz"
    assert document["model"]["ranker"]["file"] == "mm_delm.rank.npz" and document["model"]["ranker"]["weight"] == 0.5
    picture = cv2.imread(str(json_path.with_suffix(".png")))
    assert picture.shape == read_rgb(RGB).shape
    return document


def test_predict_writes_ranked_grasps_and_a_picture(tmp_path, model, capsys):
    status, err = predict(capsys, "--rgb", RGB, "--depth", DEPTH, "--model", model, "--out", tmp_path / "out",
                          "--top-k", TOP_K)
    assert (status, err) == (0, [])
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["pcd0100r.json", "pcd0100r.png"]
    document = check_prediction(tmp_path / "out" / "pcd0100r.json", model)
    assert document["rgb"] == str(RGB) and document["depth"] == str(DEPTH) and document["candidates"] > TOP_K
    # The best grasp is drawn in green on the picture, where it is.
    picture = cv2.cvtColor(cv2.imread(str(tmp_path / "out" / "pcd0100r.png")), cv2.COLOR_BGR2RGB)
    best = np.asarray(document["grasps"][0]["corners"])
    x, y = np.round(best[:2].mean(axis=0)).astype(int)  # middle of the closing edge p0 -> p1
    assert tuple(picture[y, x]) == (0, 255, 0)


def test_predict_reads_a_point_cloud(tmp_path, model, capsys):
    cloud = tmp_path / "pcd0100.txt"
    write_point_cloud(cloud, read_depth_tiff(DEPTH), read_rgb(RGB), 525.0, 525.0, 319.5, 239.5)
    status, err = predict(capsys, "--rgb", RGB, "--depth", cloud, "--model", model, "--out", tmp_path, "--top-k", 2)
    assert (status, err) == (0, [])
    assert check_prediction(tmp_path / "pcd0100r.json", model, k=2)["depth"] == str(cloud)


def test_folder_predicts_every_image_and_reports_each_bad_one(tmp_path, model, capsys):
    folder = tmp_path / "cornell"
    for name in ("pcd0100r.png", "pcd0100d.tiff", "pcd0101r.png"):  # pcd0101 without its depth
        (folder / "01").mkdir(parents=True, exist_ok=True)
        shutil.copy(REAL_DIR / name, folder / "01" / name)
    (folder / "02").mkdir()
    shutil.copy(RGB, folder / "02" / "pcd0200r.png")
    write_depth_tiff(folder / "02" / "pcd0200d.tiff", read_depth_tiff(DEPTH) * 1000)  # millimetres
    shutil.copy(RGB, folder / "02" / "pcd0201r.png")
    shutil.copy(DEPTH, folder / "02" / "pcd0201d.tiff")
    (tmp_path / "out" / "pcd0201r.json").mkdir(parents=True)  # its JSON cannot be written
    status, err = predict(capsys, "--folder", folder, "--model", model, "--out", tmp_path / "out", "--top-k", TOP_K)
    assert status == 2
    err = [line for line in err if line.startswith("mmdelm predict: ")]  # (not the progress bar)
    assert err[:3] == [
        f"mmdelm predict: error: {folder / '01' / 'pcd0101d.tiff'}: no such file",
        f"mmdelm predict: error: {folder / '02' / 'pcd0200d.tiff'}: depth median 1204 m (range 33.21-2035) after "
        "reading the TIFF file, expected metres of a tabletop scene (median 0.3-3 m); looks like millimetres: "
        "divide by 1000",
        f"mmdelm predict: error: {tmp_path / 'out' / 'pcd0201r.json'}: cannot write the prediction (Is a directory)",
    ]
    assert err[3:] == [f"mmdelm predict: {folder}: 1 done, 3 skipped: 1 no such file, 1 depth units, 1 cannot write"]
    # The others are still predicted; nothing of the skipped ones is left behind.
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["pcd0100r.json", "pcd0100r.png", "pcd0201r.json"]
    assert not any((tmp_path / "out" / "pcd0201r.json").iterdir())
    check_prediction(tmp_path / "out" / "pcd0100r.json", model)


# ---------------------------------------------------------------------------------------------
# the outputs


def test_a_new_prediction_replaces_the_pair_json_last(tmp_path, model, capsys, monkeypatch):
    """The old JSON goes first and the new one comes last, each file and the folder fsynced:
    an interrupt before the JSON leaves a PNG alone (no prediction), never a mixed pair."""
    import mmdelm.io
    import mmdelm.predict

    out = tmp_path / "out"
    out.mkdir()
    (out / "pcd0100r.json").write_text("{}")
    (out / "pcd0100r.png").write_bytes(b"old")
    synced: list[tuple[str, bool]] = []

    def fsync(path):  # what was fsynced, and whether the old JSON was there at that moment
        synced.append((Path(path).name, (out / "pcd0100r.json").exists()))

    written = []

    def write(path, data):
        if path.suffix == ".json":
            raise KeyboardInterrupt
        real_write(path, data)
        written.append(path.name)

    real_write = mmdelm.predict._write
    monkeypatch.setattr(mmdelm.io, "fsync_path", fsync)
    monkeypatch.setattr(mmdelm.predict, "fsync_path", fsync)
    monkeypatch.setattr(mmdelm.predict, "_write", write)
    with pytest.raises(KeyboardInterrupt):
        predict(capsys, "--rgb", RGB, "--depth", DEPTH, "--model", model, "--out", out)
    assert written == ["pcd0100r.png"] and sorted(p.name for p in out.iterdir()) == ["pcd0100r.png"]
    assert (out / "pcd0100r.png").read_bytes() != b"old"
    # The folder after the old JSON's removal, then the PNG's temporary file before its rename, the folder after.
    assert [name for name, _ in synced] == ["out", synced[1][0], "out"] and synced[1][0].endswith(".tmp.png")
    assert not any(json_there for _, json_there in synced)
    monkeypatch.setattr(mmdelm.predict, "_write", real_write)
    status, err = predict(capsys, "--rgb", RGB, "--depth", DEPTH, "--model", model, "--out", out)
    assert (status, err) == (0, [])
    assert [name.endswith(".tmp.json") for name, _ in synced[-2:]] == [True, False]  # the JSON last, then the folder
    check_prediction(out / "pcd0100r.json", model, k=5)


def test_outputs_are_strict_json(tmp_path):
    from mmdelm.predict import write_outputs

    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        write_outputs(tmp_path / "out", "x", {"score": float("nan")}, read_rgb(RGB))
    assert not (tmp_path / "out").exists()


def test_non_finite_scores_are_refused(tmp_path, model, capsys):
    """Finite weights so large that the scores overflow: refused, nothing written."""
    shutil.copytree(model.parent, tmp_path / "huge")
    craft(model, tmp_path / "huge" / model.name, lambda doc, arrays: arrays["readout.coef"].__setitem__(
        (slice(None), 1), np.float32(3e38)))
    status, err = predict(capsys, "--rgb", RGB, "--depth", DEPTH, "--model", tmp_path / "huge" / model.name,
                          "--out", tmp_path / "out")
    assert status == 2 and len(err) == 1, err
    assert err[0].startswith(f"mmdelm predict: error: {tmp_path / 'huge' / model.name}: gives non-finite scores (")
    assert err[0].endswith(f") on {RGB}: a broken model")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("case", ["a file", "under a file"])
def test_an_unusable_out_is_refused_before_anything(tmp_path, model, capsys, case):
    (tmp_path / "file").write_text("keep")
    out = tmp_path / "file" if case == "a file" else tmp_path / "file" / "sub" / "out"
    problem = "is not a folder" if case == "a file" else f"cannot be created: {tmp_path / 'file'} is not a folder"
    for args in (["--rgb", RGB, "--depth", DEPTH], ["--folder", REAL_DIR]):
        status, err = predict(capsys, *args, "--model", model, "--out", out)
        assert (status, err) == (2, [f"mmdelm predict: error: {out}: --out {problem}"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"] and (tmp_path / "file").read_text() == "keep"


# ---------------------------------------------------------------------------------------------
# bad input


def _corrupt_png(tmp: Path, model: Path) -> tuple[list, Path, str]:
    (tmp / "bad.png").write_bytes(RGB.read_bytes()[:5000])  # truncated: no IEND chunk
    return ["--rgb", tmp / "bad.png", "--depth", DEPTH, "--model", model], tmp / "bad.png", "truncated PNG"


def _small_depth(tmp: Path, model: Path) -> tuple[list, Path, str]:
    write_depth_tiff(tmp / "small.tiff", np.ones((120, 160), np.float32))
    return (["--rgb", RGB, "--depth", tmp / "small.tiff", "--model", model], tmp / "small.tiff",
            f"depth is 160 x 120 px, the RGB image {RGB} 640 x 480 px")


def _unknown_depth_format(tmp: Path, model: Path) -> tuple[list, Path, str]:
    shutil.copy(DEPTH, tmp / "depth.npy")
    return ["--rgb", RGB, "--depth", tmp / "depth.npy", "--model", model], tmp / "depth.npy", "unknown depth format"


def _millimetre_tiff(tmp: Path, model: Path) -> tuple[list, Path, str]:
    write_depth_tiff(tmp / "mm.tiff", read_depth_tiff(DEPTH) * 1000)
    return (["--rgb", RGB, "--depth", tmp / "mm.tiff", "--model", model], tmp / "mm.tiff",
            "depth median 1204 m (range 33.21-2035) after reading the TIFF file, expected metres of a tabletop scene "
            "(median 0.3-3 m); looks like millimetres: divide by 1000")


def _metre_point_cloud(tmp: Path, model: Path) -> tuple[list, Path, str]:
    depth = read_depth_tiff(DEPTH) / 1000  # written as if millimetres: the file holds metres
    depth[60:] = np.nan  # (fewer rows to write: 12.5 % of the pixels, still enough)
    write_point_cloud(tmp / "m.txt", depth, read_rgb(RGB), 525.0, 525.0, 319.5, 239.5)
    return (["--rgb", RGB, "--depth", tmp / "m.txt", "--model", model], tmp / "m.txt",
            "after reading the PCD file, expected metres of a tabletop scene (median 0.3-3 m); looks like metres, "
            "but a PCD file holds millimetres: multiply by 1000")


def _sparse_depth(tmp: Path, model: Path) -> tuple[list, Path, str]:
    depth = read_depth_tiff(DEPTH)
    depth[:, 6:] = np.nan  # 6 of 640 columns left
    write_depth_tiff(tmp / "sparse.tiff", depth)
    return (["--rgb", RGB, "--depth", tmp / "sparse.tiff", "--model", model], tmp / "sparse.tiff",
            "only 2880 of 307200 pixels (0.9%) have a depth (finite, > 0), fewer than 10%: too little to find grasps on")


def _huge_png_header(tmp: Path, model: Path) -> tuple[list, Path, str]:
    data = bytearray(RGB.read_bytes())
    data[16:24] = (8000).to_bytes(4, "big") * 2  # IHDR says 8000 x 8000 (the pixels are not there: not decoded)
    (tmp / "huge.png").write_bytes(bytes(data))
    return (["--rgb", tmp / "huge.png", "--depth", DEPTH, "--model", model], tmp / "huge.png",
            "64000000 pixels, more than the limit of 4000000 (--max-pixels)")


def _big_tiff(tmp: Path, model: Path) -> tuple[list, Path, str]:
    write_depth_tiff(tmp / "big.tiff", np.ones((481, 640), np.float32))
    return (["--rgb", RGB, "--depth", tmp / "big.tiff", "--model", model, "--max-pixels", 640 * 480], tmp / "big.tiff",
            "307840 pixels, more than the limit of 307200 (--max-pixels)")


def _big_point_cloud(tmp: Path, model: Path) -> tuple[list, Path, str]:
    header = "FIELDS x y z rgb index\nCOUNT 1 1 1 1 1\nWIDTH 400000\nHEIGHT 1\nPOINTS 400000\nDATA ascii\n"
    (tmp / "big.pcd").write_text(header)  # no data rows: the header alone is read
    return (["--rgb", RGB, "--depth", tmp / "big.pcd", "--model", model, "--max-pixels", 640 * 480], tmp / "big.pcd",
            "400000 points, more than the limit of 307200 (--max-pixels)")


def _other_format(tmp: Path, model: Path) -> tuple[list, Path, str]:
    rewrite_meta(model, tmp / "v2.npz", format="mmdelm.models/2")
    return (["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "v2.npz"], tmp / "v2.npz",
            "unsupported format 'mmdelm.models/2' (expected 'mmdelm.models/1')")


def _no_metadata(tmp: Path, model: Path) -> tuple[list, Path, str]:
    tiny_model(small_patches()).save(tmp / "plain.npz")
    return ["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "plain.npz"], tmp / "plain.npz", "no shipping metadata"


def _not_the_described_model(tmp: Path, model: Path) -> tuple[list, Path, str]:
    patches = small_patches()
    readout = RidgeReadout().fit(patches.x_depth, patches.label)
    readout.save(tmp / "readout.npz", metadata=load_model_with_metadata(model)[1])
    return (["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "readout.npz"], tmp / "readout.npz",
            "holds RidgeReadout(), not the model 'mm_delm' its metadata describes (MMDELM(")


def _missing_prune(tmp: Path, model: Path) -> tuple[list, Path, str]:
    (tmp / "alone").mkdir()
    shutil.copy(model, tmp / "alone" / model.name)
    return (["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "alone" / model.name],
            tmp / "alone" / "mm_delm.prune.npz", "no such file")


def _changed_ranker(tmp: Path, model: Path) -> tuple[list, Path, str]:
    shutil.copytree(model.parent, tmp / "changed")
    tiny_model(small_patches()).save(tmp / "changed" / "mm_delm.rank.npz")
    return (["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "changed" / model.name],
            tmp / "changed" / "mm_delm.rank.npz", "not the ranker")


def _changed_prefilter(tmp: Path, model: Path) -> tuple[list, Path, str]:
    shutil.copytree(model.parent, tmp / "changed")
    tiny_model(small_patches()).save(tmp / "changed" / "mm_delm.prefilter.npz")
    return (["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "changed" / model.name],
            tmp / "changed" / "mm_delm.prefilter.npz", "not the prefilter")


def _changed_prune(tmp: Path, model: Path) -> tuple[list, Path, str]:
    shutil.copytree(model.parent, tmp / "changed")
    tiny_model(small_patches()).save(tmp / "changed" / "mm_delm.prune.npz")
    return (["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "changed" / model.name],
            tmp / "changed" / "mm_delm.prune.npz", "sha256 differs")


BAD_INPUTS = {
    "missing rgb": lambda tmp, model: (["--rgb", tmp / "nope.png", "--depth", DEPTH, "--model", model],
                                       tmp / "nope.png", "no such file"),
    "missing depth": lambda tmp, model: (["--rgb", RGB, "--depth", tmp / "nope.tiff", "--model", model],
                                         tmp / "nope.tiff", "no such file"),
    "unreadable rgb": _corrupt_png,
    "depth of another size": _small_depth,
    "unknown depth format": _unknown_depth_format,
    "depth tiff in millimetres": _millimetre_tiff,
    "point cloud in metres": _metre_point_cloud,
    "depth with too few valid pixels": _sparse_depth,
    "rgb over the size limit": _huge_png_header,
    "depth tiff over the size limit": _big_tiff,
    "point cloud over the size limit": _big_point_cloud,
    "missing model": lambda tmp, model: (["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "nope.npz"],
                                         tmp / "nope.npz", "no such file"),
    "model of another format version": _other_format,
    "model without shipping metadata": _no_metadata,
    "model not the one its metadata describes": _not_the_described_model,
    "pruning model missing": _missing_prune,
    "pruning model changed": _changed_prune,
    "prefilter changed": _changed_prefilter,
    "ranker changed": _changed_ranker,
    "missing folder": lambda tmp, model: (["--folder", tmp / "nowhere", "--model", model], tmp / "nowhere",
                                          "no such folder"),
}


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_bad_input_is_one_line_naming_the_file_and_writes_nothing(tmp_path, model, capsys, case):
    args, culprit, problem = BAD_INPUTS[case](tmp_path, model)
    status, err = predict(capsys, *args, "--out", tmp_path / "out")
    assert status == 2
    assert len(err) == 1 and err[0].startswith(f"mmdelm predict: error: {culprit}: ") and problem in err[0], err
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------
# crafted model files


def craft(source: Path, target: Path, edit) -> None:
    """Copy the model file ``source`` to ``target`` after ``edit(doc, arrays)`` changed its
    ``__meta__`` description ``doc`` or its ``arrays`` in place."""
    with np.load(source) as z:
        doc = json.loads(str(z["__meta__"][()]))
        arrays = {k: z[k] for k in z.files if k != "__meta__"}
    edit(doc, arrays)
    meta = arrays.pop("__meta__", np.array(json.dumps(doc)))
    with open(target, "wb") as fh:
        np.savez(fh, __meta__=meta, **arrays)


def _set(mapping: dict, key: str, value) -> None:
    mapping[key] = value


W0 = "piece0.stack.layer0.W"
MODEL_FILES = {  # case -> (edit, the problem the message names)
    "array missing": (lambda doc, a: a.pop("readout.coef"), "state.readout.state: array 'readout.coef' is missing"),
    "junk member": (lambda doc, a: _set(a, "junk", np.zeros(3)), "members ['junk'] belong to no part of the MMDELM"),
    "unknown parameter": (lambda doc, a: _set(doc["params"], "colour", "red"), "params: unknown 'colour'"),
    "parameter missing": (lambda doc, a: doc["params"].pop("lam"), "params: missing 'lam'"),
    "metadata not an object": (lambda doc, a: _set(doc, "metadata", ["mm_delm"]),
                               "metadata: expected a JSON object, got ['mm_delm']"),
    "unknown description key": (lambda doc, a: _set(doc, "extra", 1), "description: unknown 'extra'"),
    "state value of the wrong type": (lambda doc, a: _set(doc["state"], "n_features_code", "24"),
                                      "state.n_features_code: expected an int >= 1, got '24'"),
    "unknown state entry": (lambda doc, a: _set(doc["state"]["pieces"][0], "colour", 1),
                            "state.pieces[0]: unknown 'colour'"),
    "array of another dtype": (lambda doc, a: _set(a, W0, a[W0].astype(np.float64)),
                               f"array '{W0}' is float64 (1728, 24), expected float32 (1728, 24)"),
    "array of another shape": (lambda doc, a: _set(a, "piece0.stack.layer0.b", np.zeros(25, np.float32)),
                               "array 'piece0.stack.layer0.b' is float32 (25,), expected float32 (24,)"),
    "layers that do not chain": (lambda doc, a: _set(a, "piece2.stack.layer0.W", np.zeros((24, 24), np.float32)),
                                 "array 'piece2.stack.layer0.W' is float32 (24, 24), expected float32 (48, 24)"),
    "a piece reading a later one": (lambda doc, a: _set(doc["state"]["pieces"][0], "inputs", ["shared"]),
                                    "state.pieces[0]: reads ['shared'] that no earlier step makes"),
    "pieces not the plan": (lambda doc, a: [_set(doc["state"]["pieces"][0], "name", "colour"),
                                            _set(doc["state"]["pieces"][2], "inputs", ["colour", "depth"])],
                            "pieces are not this model's plan"),
    "object array": (lambda doc, a: _set(a, "readout.classes", np.array([0, 1], dtype=object)),
                     "member 'readout.classes' is an object array, which needs pickle"),
    "NaN weights": (lambda doc, a: a["readout.coef"].__setitem__((0, 0), np.nan),
                    "array 'readout.coef' holds 1 NaN or infinite values"),
    "labels not sorted": (lambda doc, a: _set(a, "readout.classes", a["readout.classes"][::-1].copy()),
                          "expected sorted distinct labels"),
    "__meta__ not a string": (lambda doc, a: _set(a, "__meta__", np.zeros(2)),
                              "__meta__ is float64 (2,), expected a 0-d string"),
    "shipping metadata of the wrong type": (lambda doc, a: _set(doc["metadata"], "prune", "mm_delm.prune.npz"),
                                            "shipping metadata of the wrong type (prune is str)"),
    "pruning model outside the folder": (lambda doc, a: _set(doc["metadata"]["prune"], "file", "../x.npz"),
                                         "the pruning model's file '../x.npz' is not a plain file name"),
    "ranker outside the folder": (lambda doc, a: _set(doc["metadata"]["ranker"], "file", "/etc/x.npz"),
                                  "the ranker's file '/etc/x.npz' is not a plain file name"),
    "ranker weight out of range": (lambda doc, a: _set(doc["metadata"]["ranker"], "weight", 1.5),
                                   "ranker_weight must be in [0, 1], got 1.5"),
    "ranker entry without its weight": (lambda doc, a: doc["metadata"]["ranker"].pop("weight"),
                                        "incomplete shipping metadata (missing weight)"),
    "pruning model's weight out of range": (lambda doc, a: _set(doc["metadata"]["prune"], "weight", 1.0),
                                            "prune_weight must be in [0, 1), got 1.0"),
    "pruning model's entry without its weight": (lambda doc, a: doc["metadata"]["prune"].pop("weight"),
                                                 "incomplete shipping metadata (missing weight)"),
    "patch settings of the wrong type": (lambda doc, a: _set(doc["metadata"]["patches"], "size", "24"),
                                         "the metadata's patches have size of the wrong type"),
}


@pytest.mark.parametrize("case", MODEL_FILES)
def test_a_crafted_model_file_is_refused_by_name(tmp_path, model, capsys, case):
    edit, problem = MODEL_FILES[case]
    shutil.copytree(model.parent, tmp_path / "ship")  # with its pruning model
    crafted = tmp_path / "ship" / model.name
    craft(model, crafted, edit)
    if not any(word in problem for word in ("metadata", "pruning", "prune_weight", "patches", "ranker")):  # the model file itself
        with pytest.raises(ModelFileError, match=f"^{crafted}: ") as info:
            load_model_with_metadata(crafted)
        assert problem in str(info.value) and "\n" not in str(info.value)
    status, err = predict(capsys, "--rgb", RGB, "--depth", DEPTH, "--model", crafted, "--out", tmp_path / "out")
    assert status == 2
    assert len(err) == 1 and err[0].startswith(f"mmdelm predict: error: {crafted}: ") and problem in err[0], err
    assert not (tmp_path / "out").exists()


def test_the_shipped_scorer_weighs_its_models_as_configured(model):
    """The loaded scorer mixes the final model, the ranker and the pruning model with the
    shares the ship stage recorded: the config's scorer.ranker.weight and scorer.prune_weight."""
    cfg = compose_conf()["scorer"]
    scorer = load_shipped(model).scorer
    assert (scorer.ranker_weight, scorer.prune_weight) == (cfg["ranker"]["weight"], cfg["prune_weight"]) == (0.5, 0.2)
    models, weights = zip(*scorer.ranking_models())
    assert models == (scorer.final, scorer.ranker, scorer.prune) and weights == pytest.approx((0.4, 0.4, 0.2))


@pytest.mark.parametrize("part", ["final", "ranker"])
def test_a_model_that_cannot_score_is_refused_when_loaded(tmp_path, model, capsys, part):
    """A file that builds a model that fails in use (here fitted on the labels 0 and 2, which
    the detector cannot rank by) is named as a bad model file when loaded, before any image."""
    shutil.copytree(model.parent, tmp_path / "ship")
    final = tmp_path / "ship" / model.name
    with np.load(final) as z:
        ranker = json.loads(str(z["__meta__"][()]))["metadata"]["ranker"]["file"]
    crafted = final if part == "final" else tmp_path / "ship" / ranker
    craft(crafted, crafted, lambda doc, a: _set(a, "readout.classes", np.array([0, 2], a["readout.classes"].dtype)))
    if part == "ranker":  # the final model pins its ranker by sha256
        craft(final, final, lambda doc, a: _set(doc["metadata"]["ranker"], "sha256", sha256_file(crafted)))
    with pytest.raises(InputError, match=f"^{crafted}: its model cannot score a candidate .*labels \\[0, 1\\]") as info:
        load_shipped(final)
    assert info.value.reason == "model file" and "\n" not in str(info.value)
    status, err = predict(capsys, "--rgb", RGB, "--depth", DEPTH, "--model", final, "--out", tmp_path / "out")
    assert status == 2 and len(err) == 1 and err[0].startswith(f"mmdelm predict: error: {crafted}: "), err
    assert not (tmp_path / "out").exists()


def _model_config(key: str, value):
    """An edit of the shipped ``model_config`` (the ``models.<name>`` node it was built from)."""
    return lambda doc, a: _set(doc["metadata"]["model_config"], key, value)


#: The metadata of mmdelm.ship/1: model_config was the shared `model` config group.
SHIP1_MODEL_CONFIG = {"name": "mm_delm", "n_hidden": 24, "lam": 10, "lam_ae": 10, "n_layers": 2, "k1": 1, "k2": 1,
                      "dtype": "float32", "random_state": 0}
CANNOT_BUILD = "model_config cannot build 'mm_delm' (models.mm_delm."
HOSTILE_METADATA = {  # case -> (edit, the problem the message names)
    "an old ship/1 file": (lambda doc, a: doc["metadata"].update(schema="mmdelm.ship/1",
                                                                 model_config=SHIP1_MODEL_CONFIG),
                           "a MMDELM with shipping metadata 'mmdelm.ship/1', not 'mmdelm.ship/6'; "
                           "ship one with `python -m stages.ship`"),
    "a ship/2 file (no ranker entry)": (lambda doc, a: [doc["metadata"].update(schema="mmdelm.ship/2"),
                                                        doc["metadata"].pop("ranker")],
                                        "a MMDELM with shipping metadata 'mmdelm.ship/2', not 'mmdelm.ship/6'"),
    "a ship/3 file (no prefilter entry)": (lambda doc, a: [doc["metadata"].update(schema="mmdelm.ship/3"),
                                                           doc["metadata"].pop("prefilter")],
                                           "a MMDELM with shipping metadata 'mmdelm.ship/3', not 'mmdelm.ship/6'"),
    "a ship/4 file (no prune weight)": (lambda doc, a: [doc["metadata"].update(schema="mmdelm.ship/4"),
                                                        doc["metadata"]["prune"].pop("weight")],
                                        "a MMDELM with shipping metadata 'mmdelm.ship/4', not 'mmdelm.ship/6'"),
    "a ship/5 file (detects without smoothing)": (lambda doc, a: [doc["metadata"].update(schema="mmdelm.ship/5"),
                                                                  doc["metadata"]["detect"].pop("smooth_weight")],
                                                  "a MMDELM with shipping metadata 'mmdelm.ship/5', not 'mmdelm.ship/6'"),
    "a _target_ outside the models": (_model_config("_target_", "os.system"),
                                      f"{CANNOT_BUILD}_target_ = 'os.system': expected the dotted name of a model "
                                      "class in mmdelm.models"),
    "a _target_ that is no model": (_model_config("_target_", "mmdelm.models.spec.ModelSpec"),
                                    f"{CANNOT_BUILD}_target_ = mmdelm.models.spec.ModelSpec: mmdelm.models.spec has "
                                    "no model class ModelSpec"),
    "an unknown parameter": (_model_config("colour", "red"),
                             f"{CANNOT_BUILD}colour: not a parameter of mmdelm.models.deep.MMDELM"),
    "an unknown modality": (_model_config("inputs", ["rgb", "thermal"]),
                            f"{CANNOT_BUILD}inputs = ['rgb', 'thermal']: expected distinct modalities of rgb, depth"),
    "the parameters of another model": (_model_config("n_hidden", 48),
                                        "not the model 'mm_delm' its metadata describes (MMDELM(n_hidden=48,"),
}


@pytest.mark.parametrize("case", HOSTILE_METADATA)
def test_hostile_shipping_metadata_is_refused_as_a_model_file(tmp_path, model, capsys, monkeypatch, case):
    edit, problem = HOSTILE_METADATA[case]
    shutil.copytree(model.parent, tmp_path / "ship")  # with its pruning model
    crafted = tmp_path / "ship" / model.name
    craft(model, crafted, edit)
    monkeypatch.setattr(os, "system", lambda *args: pytest.fail("a model file ran os.system"))
    with pytest.raises(InputError) as info:
        load_shipped(crafted)
    assert info.value.reason == "model file"  # what a folder's summary counts it under
    status, err = predict(capsys, "--rgb", RGB, "--depth", DEPTH, "--model", crafted, "--out", tmp_path / "out")
    assert status == 2
    assert len(err) == 1 and err[0].startswith(f"mmdelm predict: error: {crafted}: ") and problem in err[0], err
    assert not (tmp_path / "out").exists()


def test_usage_errors_exit_2(capsys):
    for args in (["predict", "--rgb", str(RGB)], ["predict", "--folder", "x", "--depth", str(DEPTH)],
                 ["predict", "--rgb", str(RGB), "--depth", str(DEPTH), "--top-k", "0"], []):
        with pytest.raises(SystemExit) as info:
            main(args)
        assert info.value.code == 2
    assert "--rgb and --depth go together" in capsys.readouterr().err


def test_help_documents_the_command():
    done = subprocess.run([sys.executable, "-m", "mmdelm", "predict", "--help"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0
    for option in ("--rgb PNG", "--depth TIFF|PCD", "--folder DIR", "--model NPZ", "--out DIR", "--top-k K",
                   "data/model/mm_delm.npz", "Exit status", "Cornell order"):
        assert option in done.stdout, option
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
