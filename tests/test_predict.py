"""``mmdelm predict``: ranked grasps and a picture for a real Cornell image, with a tiny shipped
model; every kind of bad input is one line on stderr naming the file, exit status 2, nothing written."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from mmdelm.cli import main
from mmdelm.data.cornell import read_depth_tiff, read_rgb, write_depth_tiff, write_point_cloud
from mmdelm.models import RidgeReadout
from mmdelm.models._base import load_model_with_metadata
from tests.conftest import REAL_DIR, REPO
from tests.test_ship import compose_cfg, rewrite_meta, ship_inputs, tiny_model
from tests.test_staged import small_patches

RGB = REAL_DIR / "pcd0100r.png"
DEPTH = REAL_DIR / "pcd0100d.tiff"
TOP_K = 3


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> Path:
    """A tiny mm_delm model and its pruning model, shipped by the ship stage."""
    from stages import ship

    tmp = tmp_path_factory.mktemp("ship")
    cfg = compose_cfg(tmp)
    ship_inputs(cfg, tmp)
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
    assert document["model"]["prune"]["model"] == "rgb" and document["model"]["data"]["rectangles"] == 160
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
    folder = tmp_path / "cornell" / "01"
    folder.mkdir(parents=True)
    for name in ("pcd0100r.png", "pcd0100d.tiff", "pcd0101r.png"):  # pcd0101 without its depth
        shutil.copy(REAL_DIR / name, folder / name)
    status, err = predict(capsys, "--folder", tmp_path / "cornell", "--model", model, "--out", tmp_path / "out",
                          "--top-k", TOP_K)
    assert status == 2
    lines = [line for line in err if "error" in line]
    assert lines == [f"mmdelm predict: error: {folder / 'pcd0101d.tiff'}: no such file",
                     f"mmdelm predict: error: {tmp_path / 'cornell'}: 1 of 2 images failed (nothing written for them)"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["pcd0100r.json", "pcd0100r.png"]
    check_prediction(tmp_path / "out" / "pcd0100r.json", model)


# ---------------------------------------------------------------------------------------------
# bad input


def _corrupt_png(tmp: Path, model: Path) -> tuple[list, Path]:
    (tmp / "bad.png").write_bytes(RGB.read_bytes()[:5000])  # truncated: no IEND chunk
    return ["--rgb", tmp / "bad.png", "--depth", DEPTH, "--model", model], tmp / "bad.png"


def _small_depth(tmp: Path, model: Path) -> tuple[list, Path]:
    write_depth_tiff(tmp / "small.tiff", np.ones((120, 160), np.float32))
    return ["--rgb", RGB, "--depth", tmp / "small.tiff", "--model", model], tmp / "small.tiff"


def _unknown_depth_format(tmp: Path, model: Path) -> tuple[list, Path]:
    shutil.copy(DEPTH, tmp / "depth.npy")
    return ["--rgb", RGB, "--depth", tmp / "depth.npy", "--model", model], tmp / "depth.npy"


def _other_format(tmp: Path, model: Path) -> tuple[list, Path]:
    rewrite_meta(model, tmp / "v2.npz", format="mmdelm.models/2")
    return ["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "v2.npz"], tmp / "v2.npz"


def _no_metadata(tmp: Path, model: Path) -> tuple[list, Path]:
    tiny_model(small_patches()).save(tmp / "plain.npz")
    return ["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "plain.npz"], tmp / "plain.npz"


def _not_a_registry_model(tmp: Path, model: Path) -> tuple[list, Path]:
    patches = small_patches()
    readout = RidgeReadout().fit(patches.x_depth, patches.label)
    readout.save(tmp / "readout.npz", metadata=load_model_with_metadata(model)[1])
    return ["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "readout.npz"], tmp / "readout.npz"


def _missing_prune(tmp: Path, model: Path) -> tuple[list, Path]:
    (tmp / "alone").mkdir()
    shutil.copy(model, tmp / "alone" / model.name)
    return ["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "alone" / model.name], tmp / "alone" / "mm_delm.prune.npz"


def _changed_prune(tmp: Path, model: Path) -> tuple[list, Path]:
    shutil.copytree(model.parent, tmp / "changed")
    tiny_model(small_patches()).save(tmp / "changed" / "mm_delm.prune.npz")
    return ["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "changed" / model.name], tmp / "changed" / "mm_delm.prune.npz"


BAD_INPUTS = {
    "missing rgb": lambda tmp, model: (["--rgb", tmp / "nope.png", "--depth", DEPTH, "--model", model], tmp / "nope.png"),
    "missing depth": lambda tmp, model: (["--rgb", RGB, "--depth", tmp / "nope.tiff", "--model", model],
                                         tmp / "nope.tiff"),
    "unreadable rgb": _corrupt_png,
    "depth of another size": _small_depth,
    "unknown depth format": _unknown_depth_format,
    "missing model": lambda tmp, model: (["--rgb", RGB, "--depth", DEPTH, "--model", tmp / "nope.npz"],
                                         tmp / "nope.npz"),
    "model of another format version": _other_format,
    "model without shipping metadata": _no_metadata,
    "model not a registry model": _not_a_registry_model,
    "pruning model missing": _missing_prune,
    "pruning model changed": _changed_prune,
    "missing folder": lambda tmp, model: (["--folder", tmp / "nowhere", "--model", model], tmp / "nowhere"),
}


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_bad_input_is_one_line_naming_the_file_and_writes_nothing(tmp_path, model, capsys, case):
    args, culprit = BAD_INPUTS[case](tmp_path, model)
    status, err = predict(capsys, *args, "--out", tmp_path / "out")
    assert status == 2
    assert len(err) == 1 and err[0].startswith(f"mmdelm predict: error: {culprit}"), err
    assert not (tmp_path / "out").exists()


def test_usage_errors_exit_2(capsys):
    for args in (["predict", "--rgb", str(RGB)], ["predict", "--folder", "x", "--depth", str(DEPTH)],
                 ["predict", "--rgb", str(RGB), "--depth", str(DEPTH), "--top-k", "0"], []):
        with pytest.raises(SystemExit) as info:
            main(args)
        assert info.value.code == 2
    assert "--rgb and --depth go together" in capsys.readouterr().err


def test_help_documents_the_command():
    done = subprocess.run([sys.executable, "-m", "mmdelm", "predict", "--help"], cwd=REPO, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0
    for option in ("--rgb PNG", "--depth TIFF|PCD", "--folder DIR", "--model NPZ", "--out DIR", "--top-k K",
                   "data/model/mm_delm.npz", "Exit status", "Cornell order"):
        assert option in done.stdout, option
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
