"""From a Cornell-layout folder to patches and splits: every synthetic config of conf/data/, an
image without rectangles, and rectangles that fail the validity rule (skip or error, by config).

Library functions only (mmdelm.features.dataset.extract_patches, mmdelm.evaluation.splits)."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mmdelm.data.cornell import CornellFormatError
from mmdelm.evaluation.splits import make_splits
from mmdelm.features.dataset import extract_patches
from mmdelm.synthetic import SyntheticConfig, generate_dataset

ROOT = Path(__file__).resolve().parent.parent
#: Object count the configs are cut down to: the fewest that still fill 5 object-wise folds.
FEW_OBJECTS = 5


def _compose(overrides: list[str]) -> dict:
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        return OmegaConf.to_container(compose("config", overrides=overrides), resolve=True)


def _synthetic_options() -> dict[str, list[str]]:
    """Composed ``data.synthetic`` (as JSON) -> the conf/data options that compose to it.

    Options with the same values are run once: a second run would test nothing new."""
    options: dict[str, list[str]] = {}
    for path in sorted((ROOT / "conf" / "data").glob("*.yaml")):
        data = _compose([f"data={path.stem}"])["data"]
        if data["source"] == "synthetic":
            options.setdefault(json.dumps(data["synthetic"], sort_keys=True), []).append(path.stem)
    return options


SYNTHETIC = _synthetic_options()


def _splits(patches) -> dict[str, np.ndarray]:
    n_folds = _compose([])["splits"]["n_folds"]
    return make_splits(patches.image_id, patches.object_id, patches.label, n_folds=n_folds)


def _check_splits(patches, splits: dict[str, np.ndarray]) -> None:
    """Every fold holds both classes; an image (object) never straddles two folds."""
    for kind, groups in (("image", patches.image_id), ("object", patches.object_id)):
        folds = splits[kind]
        assert folds.shape == patches.label.shape
        for f in np.unique(folds):
            assert set(patches.label[folds == f].tolist()) == {0, 1}, (kind, f)
        for g in np.unique(groups):
            assert np.unique(folds[groups == g]).size == 1, (kind, g)


def test_every_synthetic_option_is_found() -> None:
    found = {name for names in SYNTHETIC.values() for name in names}
    assert {"synthetic", "synthetic_small"} <= found


def test_default_config_has_the_real_sets_shape() -> None:
    # The real Cornell set: 1035 images of 282 objects, 8019 rectangles, 5110 positive (63.7 %).
    full = SyntheticConfig(**_compose([])["data"]["synthetic"])
    assert full.n_objects == 282
    assert abs(full.n_objects * full.images_per_object - 1035) < 10
    assert abs(full.n_objects * full.images_per_object * full.rectangles_per_image - 8019) < 400
    small = yaml.safe_load((ROOT / "conf" / "data" / "synthetic_small.yaml").read_text())["synthetic"]
    assert small["n_objects"] < full.n_objects


@pytest.mark.parametrize("key", list(SYNTHETIC), ids=["+".join(names) for names in SYNTHETIC.values()])
def test_synthetic_config_runs_through_patches_and_splits(key: str, tmp_path: Path) -> None:
    values = json.loads(key) | {"n_objects": FEW_OBJECTS}
    generated = generate_dataset(tmp_path / "raw", SyntheticConfig(**values), progress=False)
    patches, summary = extract_patches(tmp_path / "raw", progress=False)
    # Every generated image and rectangle arrives, none invalid, none left out.
    assert summary["images"] == summary["images_found"] == generated["images"]
    assert summary["images_without_rectangles"] == 0 and summary["invalid_rectangles"] == 0
    assert summary["rectangles"] == len(patches) == generated["rectangles"]
    assert summary["positives"] == int(patches.label.sum()) == generated["positives"]
    assert summary["objects"] == FEW_OBJECTS
    _check_splits(patches, _splits(patches))


# --------------------------------------------------------------------------------------------
# hand-edited folders
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> tuple[Path, dict]:
    """A small synthetic folder (5 objects, 10 images) and its generator summary."""
    out = tmp_path_factory.mktemp("inputs") / "raw"
    config = SyntheticConfig(n_objects=5, images_per_object=2.0, rectangles_per_image=6.0, seed=4)
    return out, generate_dataset(out, config, progress=False)


@pytest.fixture
def folder(generated, tmp_path: Path) -> Path:
    """A private copy of the generated folder, free to edit."""
    copy = tmp_path / "raw"
    shutil.copytree(generated[0], copy)
    return copy


def _rectangle_count(path: Path) -> int:
    return sum(1 for line in path.read_text().splitlines() if line.strip()) // 4 if path.exists() else 0


def test_an_image_without_rectangles_contributes_nothing(folder: Path, generated) -> None:
    # As the generator once wrote it: no cpos/cneg file, and so no line in z.txt.
    image = folder / "00" / "pcd0003r.png"
    removed = sum(_rectangle_count(image.with_name(f"pcd0003{s}.txt")) for s in ("cpos", "cneg"))
    assert removed > 0
    for suffix in ("cpos", "cneg"):
        image.with_name(f"pcd0003{suffix}.txt").unlink(missing_ok=True)
    z = folder / "z.txt"
    z.write_text("".join(line for line in z.read_text().splitlines(keepends=True) if not line.startswith("0003 ")))
    patches, summary = extract_patches(folder, progress=False)
    assert summary["images_without_rectangles"] == 1
    assert summary["images_found"] == generated[1]["images"] == summary["images"] + 1
    assert summary["rectangles"] == generated[1]["rectangles"] - removed
    assert 3 not in patches.image_id
    _check_splits(patches, _splits(patches))


def test_an_image_with_rectangles_but_no_object_id_names_z_txt(folder: Path) -> None:
    z = folder / "z.txt"
    z.write_text("".join(line for line in z.read_text().splitlines(keepends=True) if not line.startswith("0002 ")))
    with pytest.raises(CornellFormatError) as info:
        extract_patches(folder, progress=False)
    message = str(info.value)
    assert message.startswith(str(z)) and "image 0002 has no object id" in message
    assert "pcd0002c" in message


# Appended to an existing rectangle file: one rectangle of each kind of problem, then a valid one.
BAD_RECTANGLES = (
    "NaN NaN\nNaN NaN\nNaN NaN\nNaN NaN\n"  # non_finite
    "100 100\n100 100\n100 130\n100 130\n"  # degenerate: |p0p1| = 0
    "600 100\n660 100\n660 130\n600 130\n"  # outside_image: x = 660 on a 640 px wide image
    "300 200\n340 200\n340 220\n300 220\n"  # valid
)


def _append_bad_rectangles(folder: Path) -> tuple[Path, int]:
    """Append :data:`BAD_RECTANGLES` to image 1's cneg file; the line of the first one."""
    path = folder / "00" / "pcd0001cneg.txt"
    text = path.read_text() if path.exists() else ""
    path.write_text(text + BAD_RECTANGLES)
    return path, len(text.splitlines()) + 1


def test_invalid_rectangles_are_skipped_with_a_warning_and_counted(folder: Path, generated, caplog) -> None:
    path, first = _append_bad_rectangles(folder)
    with caplog.at_level(logging.WARNING, logger="mmdelm.features.dataset"):
        patches, summary = extract_patches(folder, progress=False)
    assert summary["invalid_rectangles"] == 3
    assert summary["invalid_rectangles_by_kind"] == {"non_finite": 1, "degenerate": 1, "outside_image": 1}
    assert summary["rectangles"] == generated[1]["rectangles"] + 1  # the valid one is cut
    messages = [r.getMessage() for r in caplog.records if "rectangle skipped" in r.getMessage()]
    assert [m.split(": ")[:2] for m in messages] == [[str(path), f"line {first + 4 * k}"] for k in range(3)]
    assert "non-finite" in messages[0] and "degenerate" in messages[1] and "outside the 640 x 480" in messages[2]
    assert np.isfinite(patches.x_rgb).all() and np.isfinite(patches.x_depth).all()


def test_an_invalid_rectangle_raises_naming_file_and_line_when_configured(folder: Path) -> None:
    path, first = _append_bad_rectangles(folder)
    with pytest.raises(CornellFormatError) as info:
        extract_patches(folder, on_invalid_rectangle="error", progress=False)
    assert str(info.value).startswith(f"{path}: line {first}: non-finite corner")
    with pytest.raises(ValueError, match="on_invalid_rectangle must be one of"):
        extract_patches(folder, on_invalid_rectangle="raise", progress=False)
