"""From a Cornell-layout folder to patches and splits: every synthetic config of conf/data/, an
image without rectangles, and rectangles that fail the validity rule (skip or error, by config).

Library functions only (mmdelm.features.dataset.extract_patches, mmdelm.evaluation.splits)."""

from __future__ import annotations

import itertools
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
from tests.helpers import ROOT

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


VALID = "300 200\n340 200\n340 220\n300 220\n"
# One rectangle of each kind of problem: (its lines, the line at fault within them, kind, what the
# message says). The incomplete one must come last: a file ends in it.
BAD = [
    ("NaN NaN\nNaN NaN\nNaN NaN\nNaN NaN\n", 0, "non_finite", "non-finite"),
    ("100 100\n100 100\n100 130\n100 130\n", 0, "degenerate", "degenerate"),  # |p0p1| = 0
    ("600 100\n660 100\n660 130\n600 130\n", 0, "outside_image", "outside the 640 x 480"),  # x = 660
    ("100 100\n3_00 100\n300 130\n100 130\n", 1, "malformed_line", "'3_00' is not a number"),  # float(): 300
    ("100 100\n300 100 7\n300 130\n100 130\n", 1, "malformed_line", "expected 2 values 'x y', got 3"),
    ("100 100\n0x10 100\n300 130\n100 130\n", 1, "malformed_line", "'0x10' is not a number"),
    ("100 100\n30\xff 100\n300 130\n100 130\n", 1, "malformed_line", "not UTF-8 text"),
    ("100 100\n300 100\n", 0, "incomplete", "incomplete rectangle"),
]


def _append(folder: Path, groups: list[str]) -> tuple[Path, list[int]]:
    """Append ``groups`` (rectangles' lines) to image 1's cneg file; the line each one begins at."""
    path = folder / "00" / "pcd0001cneg.txt"
    text = path.read_bytes() if path.exists() else b""
    starts = list(itertools.accumulate((g.count("\n") for g in groups[:-1]), initial=len(text.splitlines()) + 1))
    path.write_bytes(text + "".join(groups).encode("latin-1"))
    return path, starts


def test_invalid_rectangles_are_skipped_with_a_warning_and_counted(folder: Path, generated, caplog) -> None:
    # A valid rectangle after the first bad one and before the last: a bad line spoils only its own.
    groups = [BAD[0][0], VALID, *(b[0] for b in BAD[1:-1]), VALID, BAD[-1][0]]
    path, starts = _append(folder, groups)
    with caplog.at_level(logging.WARNING, logger="mmdelm.features.dataset"):
        patches, summary = extract_patches(folder, progress=False)
    assert summary["invalid_rectangles"] == len(BAD)
    assert summary["invalid_rectangles_by_kind"] == {
        "non_finite": 1, "degenerate": 1, "outside_image": 1, "malformed_line": 4, "incomplete": 1}
    assert summary["rectangles"] == generated[1]["rectangles"] + 2  # the valid ones are cut
    messages = [r.getMessage() for r in caplog.records if "rectangle skipped" in r.getMessage()]
    bad_starts = [start for start, group in zip(starts, groups) if group != VALID]
    assert [m.split(": ")[:2] for m in messages] == [
        [str(path), f"line {start + fault}"] for start, (_, fault, _, _) in zip(bad_starts, BAD)]
    assert all(detail in message for (_, _, _, detail), message in zip(BAD, messages, strict=True))
    assert np.isfinite(patches.x_rgb).all() and np.isfinite(patches.x_depth).all()


@pytest.mark.parametrize("k", range(len(BAD)), ids=[f"{b[2]}-{b[3]}" for b in BAD])
def test_an_invalid_rectangle_raises_naming_file_and_line_when_configured(folder: Path, k: int) -> None:
    # The k-th kind of problem first, then every other kind: the first one stops the stage.
    later = [b[0] for b in BAD if b is not BAD[k]] if BAD[k][2] != "incomplete" else []
    path, starts = _append(folder, [VALID, BAD[k][0], *later])
    with pytest.raises(CornellFormatError) as info:
        extract_patches(folder, on_invalid_rectangle="error", progress=False)
    message = str(info.value)
    assert message.startswith(f"{path}: line {starts[1] + BAD[k][1]}: ") and BAD[k][3] in message
    assert "\n" not in message


def test_an_unknown_on_invalid_rectangle_is_refused(folder: Path) -> None:
    with pytest.raises(ValueError, match="on_invalid_rectangle must be one of"):
        extract_patches(folder, on_invalid_rectangle="raise", progress=False)


def test_empty_rectangle_files_count_as_an_image_without_rectangles(folder: Path, generated) -> None:
    # Empty files, even without depth (as without the files: the depth is not read).
    image = folder / "00" / "pcd0003r.png"
    removed = sum(_rectangle_count(image.with_name(f"pcd0003{s}.txt")) for s in ("cpos", "cneg"))
    for suffix in ("cpos", "cneg"):
        image.with_name(f"pcd0003{suffix}.txt").write_text("\n  \n")
    image.with_name("pcd0003d.tiff").unlink()
    patches, summary = extract_patches(folder, on_missing_depth="error", on_invalid_rectangle="error",
                                       progress=False)
    assert summary["images_without_rectangles"] == 1 and summary["invalid_rectangles"] == 0
    assert summary["rectangles"] == generated[1]["rectangles"] - removed and 3 not in patches.image_id
