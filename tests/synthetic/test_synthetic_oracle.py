"""The generator's grasp judge (mmdelm.synthetic.oracle): the scene files written beside the
Cornell files reproduce every written label (before label noise), judge moved rectangles, and
fail clearly; the Cornell readers and the download normalisation are not disturbed."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from mmdelm.data.cornell import IMAGE_HEIGHT, IMAGE_WIDTH, find_samples, read_rectangles
from mmdelm.data.download import prepare_raw
from mmdelm.geometry import rectangle_geometry
from mmdelm.synthetic import SyntheticConfig, generate_dataset
from mmdelm.synthetic.oracle import (
    SceneFileError,
    judge,
    load_scene,
    pack_height,
    read_scene,
    scene_relpath,
    unpack_height,
    write_scene,
)

# much label noise, so that flipped labels are certainly among the few rectangles
TINY = SyntheticConfig(n_objects=2, images_per_object=2.0, seed=5, label_noise=0.3)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("oracle") / "raw"
    generate_dataset(out, TINY, progress=False)
    return out


def _written(out: Path) -> list[tuple[int, np.ndarray, bool, bool]]:
    """(image id, corners (4, 2), label as written, label before noise) of every rectangle."""
    rows = []
    for files in find_samples(out):
        scene = load_scene(out, files.image_id)
        for path, written, flipped in ((files.cpos, True, scene.cpos_flipped),
                                       (files.cneg, False, scene.cneg_flipped)):
            rects = read_rectangles(path) if path is not None else np.zeros((0, 4, 2))
            assert len(rects) == len(flipped), path
            rows += [(files.image_id, r, written, written != bool(f)) for r, f in zip(rects, flipped)]
    return rows


def test_every_written_rectangle_is_judged_as_labelled_before_noise(tiny) -> None:
    rows = _written(tiny)
    assert len({image for image, *_ in rows}) == 4
    assert sum(written != truth for _, _, written, truth in rows) > 0  # noise is accounted for
    scenes = {image: load_scene(tiny, image) for image, *_ in rows}
    for image, corners, _, truth in rows:
        verdict = judge(scenes[image], corners)
        assert verdict.positive == truth, (image, corners, verdict)


def test_a_positive_moved_off_the_object_is_not_graspable(tiny) -> None:
    image, corners, _, _ = next(row for row in _written(tiny) if row[3])
    scene = load_scene(tiny, image)
    assert judge(scene, corners).positive
    for dx, dy in ((-220, 0), (220, 0), (0, -170), (0, 170), (-220, -170), (220, 170)):
        moved = corners + (dx, dy)
        x, y = np.rint(rectangle_geometry(moved).centre).astype(int)
        inside = (moved >= 2).all() and (moved[:, 0] < IMAGE_WIDTH - 2).all() and (moved[:, 1] < IMAGE_HEIGHT - 2).all()
        if inside and not scene.mask[y, x]:
            break
    else:
        pytest.fail("no shift moves the rectangle off the object inside the image")
    verdict = judge(scene, moved)
    assert not verdict.positive and verdict.reason == "centre_off_object"


def test_missing_scene_names_the_file(tiny) -> None:
    with pytest.raises(FileNotFoundError, match=r"scenes/pcd0999scene\.npz: no scene file"):
        load_scene(tiny, 999)


def test_bad_scene_files_name_the_file(tiny, tmp_path: Path) -> None:
    wrong = tmp_path / scene_relpath(1)
    write_scene(wrong, load_scene(tiny, 0))  # image 0's scene under image 1's name
    with pytest.raises(SceneFileError, match=r"pcd0001scene\.npz: holds image 0000, not 0001"):
        load_scene(tmp_path, 1)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(SceneFileError, match=r"junk\.npz: not a scene file"):
        read_scene(junk)
    with pytest.raises(ValueError, match=r"corners must have shape \(4, 2\)"):
        judge(load_scene(tiny, 0), np.zeros((3, 2)))


def test_height_packing_is_lossless_bit_for_bit() -> None:
    bits = np.random.default_rng(0).integers(0, 2**32, size=(5, 7), dtype=np.uint32)
    heights = bits.view(np.float32)  # any pattern, NaNs and infinities included
    packed = pack_height(heights)
    assert packed.shape == (4, 5, 7) and packed.dtype == np.uint8
    back = unpack_height(packed)
    assert back.dtype == np.float32 and np.array_equal(back.view(np.uint32), bits)


def test_cornell_readers_ignore_scene_files(tiny) -> None:
    samples = find_samples(tiny)
    assert [s.image_id for s in samples] == [0, 1, 2, 3]
    assert all(s.rgb.parent.name == "00" for s in samples)
    assert (tiny / scene_relpath(0)).is_file()


def test_prepare_raw_keeps_and_lists_scene_files(tiny, tmp_path: Path) -> None:
    out = tmp_path / "prepared"
    manifest = prepare_raw(out, "synthetic", populate=lambda d: shutil.copytree(tiny, d, dirs_exist_ok=True))
    listed = {f["path"] for f in manifest["files"]}
    for image in range(4):
        rel = scene_relpath(image)
        assert rel in listed
        assert (out / rel).read_bytes() == (tiny / rel).read_bytes()
    assert [s.image_id for s in find_samples(out)] == [0, 1, 2, 3]
