"""Cornell readers: real files (tests/data/cornell-real), malformed inputs, round trips."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mmdelm.data.cornell import (
    FORMAT_PROBLEM_KINDS,
    CornellFormatError,
    MissingDepthError,
    SampleFiles,
    fill_missing_depth,
    find_samples,
    image_objects,
    load_sample,
    read_background_mapping,
    read_depth_tiff,
    read_point_cloud,
    read_rectangle_file,
    read_rectangles,
    read_rectangles_with_lines,
    read_rgb,
    read_z_txt,
    write_point_cloud,
    write_rectangles,
)

KINECT = dict(fx=585.0, fy=585.0, cx=319.5, cy=239.5)

PCD_HEADER = (
    "# .PCD v.7 - Point Cloud Data file format\n"
    "FIELDS x y z rgb index\n"
    "SIZE 4 4 4 4 4\n"
    "TYPE F F F F U\n"
    "COUNT 1 1 1 1 1\n"
    "WIDTH {n}\n"
    "HEIGHT 1\n"
    "VIEWPOINT 0 0 0 1 0 0 0\n"
    "POINTS {n}\n"
    "DATA ascii\n"
)

# The first data rows of the real pcd0100.txt as published in a public write-up of the dataset
# (the file itself is too large to keep here): x forward, y left, z up, millimetres.
REAL_PCD0100_ROWS = (
    "1924.064 -647.111 -119.4176 0 25547\n"
    "1924.412 -649.678 -119.7147 0 25548\n"
    "1919.929 -650.5591 -116.9839 0 25549\n"
    "1920.276 -653.1166 -117.2799 0 25550\n"
)


def write(path: Path, text: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="ascii", newline="")
    return path


def error_of(exc_type, func, *args, **kwargs) -> str:
    with pytest.raises(exc_type) as info:
        func(*args, **kwargs)
    return str(info.value)


def real_files(real_dir: Path, image_id: int) -> SampleFiles:
    return {s.image_id: s for s in find_samples(real_dir)}[image_id]


# --------------------------------------------------------------------------------------------
# real files
# --------------------------------------------------------------------------------------------


def test_real_pcd0100_rgb_is_rgb_ordered_uint8(real_dir):
    rgb = read_rgb(real_dir / "pcd0100r.png")
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    bgr = cv2.imread(str(real_dir / "pcd0100r.png"), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(rgb, bgr[:, :, ::-1])


def test_real_pcd0100_depth_tiff(real_dir):
    depth = read_depth_tiff(real_dir / "pcd0100d.tiff")
    assert depth.shape == (480, 640) and depth.dtype == np.float32
    assert np.isfinite(depth).all() and depth.min() > 0
    # 0.76-2.02 m holds for 99.9 % of the pixels; a few at the left border are inpainting
    # artefacts of the Kaggle conversion (down to 0.03 m).
    low, high = np.percentile(depth, [0.1, 100])
    assert 0.74 < low < 0.77 and 2.0 < high < 2.05


def test_real_pcd0100_sample(real_dir):
    sample = load_sample(real_files(real_dir, 100), require_depth=True)
    assert sample.image_id == 100
    assert sample.rgb.shape == (480, 640, 3) and sample.rgb.dtype == np.uint8
    assert sample.depth.shape == (480, 640) and sample.depth.dtype == np.float32
    assert not np.isnan(sample.depth).any()
    assert sample.positives.shape == (4, 4, 2) and sample.positives.dtype == np.float64
    np.testing.assert_allclose(sample.positives[0, 0], [253.0, 319.7])
    assert sample.positive_lines.tolist() == [1, 5, 9, 13] and sample.negative_lines.shape == (0,)
    assert not (real_dir / "pcd0100cneg.txt").exists()
    assert sample.negatives.shape == (0, 4, 2)


def test_real_pcd0312_crlf_rectangles_and_no_depth(real_dir):
    assert b"\r\n" in (real_dir / "pcd0312cpos.txt").read_bytes()
    assert b"\r\n" in (real_dir / "pcd0312cneg.txt").read_bytes()
    files = real_files(real_dir, 312)
    assert files.depth_tiff is None and files.point_cloud is None
    sample = load_sample(files)
    assert sample.depth is None
    assert sample.positives.shape == (10, 4, 2) and sample.negatives.shape == (1, 4, 2)
    assert np.isfinite(sample.positives).all()
    message = error_of(MissingDepthError, load_sample, files, require_depth=True)
    assert "pcd0312" in message and "no depth" in message
    assert str(real_dir / "pcd0312d.tiff") in message and str(real_dir / "pcd0312.txt") in message


@pytest.mark.parametrize("name", ["pcd0116cneg.txt", "pcd0140cneg.txt"])
def test_real_negative_only_files(real_dir, name):
    rects = read_rectangles(real_dir / name)
    assert rects.shape == (3, 4, 2) and np.isfinite(rects).all()
    assert ((rects >= 0) & (rects < 640)).all()


def test_real_z_txt(real_dir):
    z = read_z_txt(real_dir / "z.txt")
    assert list(z.columns) == ["image_id", "object_id", "description", "background"]
    assert len(z) == 7037
    row = z[z.image_id == 100].iloc[0]
    assert (row.object_id, row.description, row.background) == (26, "Remote_Controller", "pcdb_0013")
    assert z.image_id.nunique() == 1035 and z.object_id.nunique() == 282
    objects = image_objects(z)
    assert len(objects) == 1035 and objects[100] == 26 and objects[312] == 83


def test_real_background_mapping_agrees_with_z_txt(real_dir):
    mapping = read_background_mapping(real_dir / "backgroundMapping.txt")
    assert len(mapping) == 1035 and mapping[0] == "pcdb_0002" and mapping[100] == "pcdb_0013"
    z = read_z_txt(real_dir / "z.txt")
    assert all(mapping[i] == bg for i, bg in zip(z.image_id, z.background))


def test_real_pcd_rows_give_the_kaggle_tiff_depth(real_dir, tmp_path):
    """The tiff is the Euclidean norm of the points (not z): checked on published real rows."""
    path = write(tmp_path / "pcd0100.txt", PCD_HEADER.format(n=4) + REAL_PCD0100_ROWS)
    depth = read_point_cloud(path)
    tiff = read_depth_tiff(real_dir / "pcd0100d.tiff")
    rows, cols = np.divmod(np.arange(25547, 25551), 640)
    np.testing.assert_allclose(depth[rows, cols], tiff[rows, cols], rtol=1e-6)
    assert np.isnan(depth).sum() == 480 * 640 - 4


def test_find_samples_original_and_nested_layout(real_dir, tmp_path):
    root = tmp_path / "cornell"
    layout = {
        "01": ["pcd0100r.png", "pcd0100d.tiff", "pcd0100cpos.txt"],
        "03": ["pcd0312r.png", "pcd0312cpos.txt", "pcd0312cneg.txt"],
        "extra/deeper/04": ["pcd0460r.png"],
        ".": ["pcd0101r.png", "pcd0101d.tiff", "z.txt"],  # flat files beside the folders
    }
    for folder, names in layout.items():
        (root / folder).mkdir(parents=True, exist_ok=True)
        for name in names:
            shutil.copy(real_dir / name, root / folder / name)
    shutil.copy(real_dir / "pcd0100r.png", root / "01" / ".pcd0100r.abc.tmp.png")  # atomic-write leftover
    (root / "backgrounds").mkdir()
    shutil.copy(real_dir / "pcd0460r.png", root / "backgrounds" / "pcdb_0013r.png")

    samples = find_samples(root)
    assert [s.image_id for s in samples] == [100, 101, 312, 460]
    s100, s101, s312, s460 = samples
    assert s100.rgb == root / "01" / "pcd0100r.png"
    assert s100.depth_tiff == root / "01" / "pcd0100d.tiff"
    assert s100.cpos == root / "01" / "pcd0100cpos.txt"
    assert s100.point_cloud is None and s100.cneg is None
    assert s101.rgb == root / "pcd0101r.png" and s101.depth_tiff is not None
    assert s312.cneg == root / "03" / "pcd0312cneg.txt" and s312.depth_tiff is None
    assert s460.rgb == root / "extra" / "deeper" / "04" / "pcd0460r.png" and s460.cpos is None
    assert load_sample(s100).positives.shape == (4, 4, 2)


def test_find_samples_duplicate_id_names_both_paths(real_dir, tmp_path):
    for folder in ("01", "02"):
        (tmp_path / folder).mkdir()
        shutil.copy(real_dir / "pcd0100r.png", tmp_path / folder / "pcd0100r.png")
    message = error_of(CornellFormatError, find_samples, tmp_path)
    assert str(tmp_path / "01" / "pcd0100r.png") in message
    assert str(tmp_path / "02" / "pcd0100r.png") in message
    assert "duplicate image id 0100" in message


def test_load_sample_depth_sources(real_dir, tmp_path):
    """auto prefers the tiff; pcd reads the point cloud (written here from the tiff)."""
    for name in ("pcd0100r.png", "pcd0100d.tiff", "pcd0100cpos.txt"):
        shutil.copy(real_dir / name, tmp_path / name)
    tiff = read_depth_tiff(tmp_path / "pcd0100d.tiff")
    holey = tiff.copy()
    holey[200:220, 300:330] = np.nan
    write_point_cloud(tmp_path / "pcd0100.txt", holey, read_rgb(tmp_path / "pcd0100r.png"), **KINECT)
    (files,) = find_samples(tmp_path)
    assert files.point_cloud == tmp_path / "pcd0100.txt"

    np.testing.assert_array_equal(load_sample(files, depth_source="auto").depth, tiff)
    np.testing.assert_array_equal(load_sample(files, depth_source="tiff").depth, tiff)
    raw = load_sample(files, depth_source="pcd", fill_depth=False).depth
    assert np.isnan(raw[200:220, 300:330]).all()
    np.testing.assert_allclose(raw[~np.isnan(raw)], tiff[~np.isnan(holey)], atol=1e-4)
    filled = load_sample(files, depth_source="pcd").depth
    assert np.isfinite(filled).all() and (filled > 0).all()
    assert np.abs(filled[200:220, 300:330] - tiff[200:220, 300:330]).max() < 0.05

    no_pcd = SampleFiles(100, files.rgb, files.depth_tiff, None, files.cpos, None)
    assert load_sample(no_pcd, depth_source="pcd").depth is None
    message = error_of(MissingDepthError, load_sample, no_pcd, depth_source="pcd", require_depth=True)
    assert str(tmp_path / "pcd0100.txt") in message
    with pytest.raises(ValueError, match="depth_source"):
        load_sample(files, depth_source="kinect")


def test_load_sample_depth_shape_must_match_rgb(real_dir, tmp_path):
    shutil.copy(real_dir / "pcd0100r.png", tmp_path / "pcd0100r.png")
    tifffile.imwrite(tmp_path / "pcd0100d.tiff", np.ones((240, 320), np.float32))
    (files,) = find_samples(tmp_path)
    message = error_of(CornellFormatError, load_sample, files)
    assert message.startswith(str(tmp_path / "pcd0100d.tiff")) and "(240, 320) != RGB shape (480, 640)" in message


# --------------------------------------------------------------------------------------------
# rectangles
# --------------------------------------------------------------------------------------------

SQUARE = "10 20\n30 20\n30 40\n10 40\n"


def test_rectangles_line_endings_and_trailing_blanks(tmp_path):
    expected = np.array([[[10, 20], [30, 20], [30, 40], [10, 40]]], dtype=np.float64)
    variants = {
        "lf.txt": SQUARE,
        "crlf.txt": SQUARE.replace("\n", "\r\n"),
        "spaces.txt": SQUARE.replace("\n", " \n") + "\n\n  \n",
        "no_final_newline.txt": SQUARE.rstrip("\n"),
        "mixed.txt": "10 20 \r\n30 20\n30 40\r\n10 40",
    }
    for name, text in variants.items():
        rects = read_rectangles(write(tmp_path / name, text))
        assert rects.dtype == np.float64
        np.testing.assert_array_equal(rects, expected, err_msg=name)


@pytest.mark.parametrize(
    "text, line, problem",
    [
        (SQUARE.replace("30 20", "3_00 20"), 2, "'3_00' is not a number"),  # float() reads 300
        (SQUARE.replace("30 20", "0x10 20"), 2, "'0x10' is not a number"),
        (SQUARE.replace("30 40", "30 1e"), 3, "'1e' is not a number"),
        (SQUARE.replace("30 40", "30 inf"), 3, "'inf' is not a number"),
        (SQUARE.replace("30 40", "30 \uff14\uff10").encode(), 3, "is not a number"),  # full-width digits
        (SQUARE.replace("30 20", "30 abc"), 2, "'abc' is not a number"),
        (SQUARE.replace("30 20", "30 20 5"), 2, "expected 2 values 'x y', got 3: '30 20 5'"),
        (SQUARE.replace("30 20", "30"), 2, "expected 2 values 'x y', got 1"),
        (SQUARE + "1 2\n", 5, "incomplete rectangle: the file ends after 1 of its 4 corner lines"),
        ("\n" + SQUARE[:-6], 2, "incomplete rectangle: the file ends after 3 of its 4 corner lines"),
        (("10 20\r\n\r\n30 2O\r\n" + SQUARE).encode(), 3, "'2O' is not a number"),  # CRLF, a blank line
        (SQUARE.encode().replace(b"30 40", b"30 \xff40"), 3, "not UTF-8 text (invalid start byte at byte 4"),
    ],
)
def test_rectangles_malformed_line_names_file_and_line(tmp_path, text, line, problem):
    path = write(tmp_path / "pcd0001cpos.txt", text)
    message = error_of(CornellFormatError, read_rectangles, path)
    assert message.startswith(f"{path}: line {line}: ") and problem in message, message
    assert "\n" not in message


@pytest.mark.parametrize("text", ["", "\n\n", "  \r\n", "\ufeff".encode()])
def test_rectangles_empty_file_holds_no_rectangle(tmp_path, text):
    path = write(tmp_path / "pcd0001cneg.txt", text)
    corners, lines = read_rectangles_with_lines(path)
    assert corners.shape == (0, 4, 2) and corners.dtype == np.float64 and lines.shape == (0,)
    assert len(read_rectangle_file(path)) == 0


def test_rectangle_file_keeps_the_readable_rectangles_and_names_the_others(tmp_path):
    # A BOM, a rectangle with a bad line (line 6), a good one, then 2 lines of an incomplete one.
    text = "\ufeff" + SQUARE + SQUARE.replace("30 20", "30 20 5") + SQUARE + "1 2\n3 4\n"
    rectangles = read_rectangle_file(write(tmp_path / "pcd0001cpos.txt", text.encode()))
    np.testing.assert_array_equal(rectangles.corners, read_rectangles(write(tmp_path / "two.txt", SQUARE * 2)))
    assert rectangles.lines.tolist() == [1, 9] and len(rectangles) == 4
    assert [(p.line, p.kind) for p in rectangles.problems] == [(6, "malformed_line"), (13, "incomplete")]
    assert {p.kind for p in rectangles.problems} <= set(FORMAT_PROBLEM_KINDS)


def test_rectangles_missing_file(tmp_path):
    path = tmp_path / "pcd0001cpos.txt"
    assert str(path) in error_of(FileNotFoundError, read_rectangles, path)


def test_rectangles_are_returned_as_written_with_their_lines(tmp_path):
    # NaN rectangles are kept: the validity rule, not the reader, decides (features.patches).
    nan_rect = "NaN NaN\nNaN NaN\nNaN NaN\nNaN NaN\n"
    text = SQUARE + nan_rect + "\n  \n" + SQUARE + "5 NaN\n1 1\n2 2\n3 3\n"
    path = write(tmp_path / "pcd0001cpos.txt", text)
    corners, lines = read_rectangles_with_lines(path)
    assert corners.shape == (4, 4, 2) and lines.tolist() == [1, 5, 11, 15]
    assert np.isnan(corners[1]).all() and np.isnan(corners[3, 0, 1]) and np.isfinite(corners[[0, 2]]).all()
    np.testing.assert_array_equal(read_rectangles(path), corners)


def test_rectangles_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    corners = rng.uniform(0, 640, (7, 4, 2))
    write_rectangles(tmp_path / "pcd0001cpos.txt", corners)
    np.testing.assert_allclose(read_rectangles(tmp_path / "pcd0001cpos.txt"), corners, atol=0.005 + 1e-9)


# --------------------------------------------------------------------------------------------
# RGB and TIFF
# --------------------------------------------------------------------------------------------


def test_truncated_png(real_dir, tmp_path):
    data = (real_dir / "pcd0100r.png").read_bytes()
    path = write(tmp_path / "pcd0100r.png", data[: len(data) // 2])
    message = error_of(CornellFormatError, read_rgb, path)
    assert message.startswith(str(path)) and "truncated PNG" in message


def test_png_missing_only_iend(real_dir, tmp_path):
    data = (real_dir / "pcd0100r.png").read_bytes()
    path = write(tmp_path / "pcd0100r.png", data[:-12])  # image data complete, IEND cut off
    message = error_of(CornellFormatError, read_rgb, path)
    assert message.startswith(str(path)) and "IEND" in message


def test_not_a_png(tmp_path):
    path = write(tmp_path / "pcd0100r.png", b"GIF89a not really")
    message = error_of(CornellFormatError, read_rgb, path)
    assert message.startswith(str(path)) and "not a PNG" in message


def test_bad_tiff(real_dir, tmp_path):
    data = (real_dir / "pcd0100d.tiff").read_bytes()
    for name, content in (("garbage.tiff", b"not a tiff at all"), ("half.tiff", data[:200])):
        path = write(tmp_path / name, content)
        message = error_of(CornellFormatError, read_depth_tiff, path)
        assert message.startswith(str(path)) and "TIFF" in message


def test_integer_tiff_rejected(tmp_path):
    path = tmp_path / "pcd0001d.tiff"
    tifffile.imwrite(path, np.ones((4, 4), np.uint16))
    message = error_of(CornellFormatError, read_depth_tiff, path)
    assert message.startswith(str(path)) and "uint16" in message


# --------------------------------------------------------------------------------------------
# point clouds
# --------------------------------------------------------------------------------------------

ROWS_3 = "1000 0 0 0 5\n0 2000 0 0 6\n0 0 -1500 0 700\n"


def test_point_cloud_small_file(tmp_path):
    path = write(tmp_path / "pcd0001.txt", PCD_HEADER.format(n=3) + ROWS_3.replace("\n", " \r\n"))
    depth = read_point_cloud(path, height=4, width=640)
    assert depth.shape == (4, 640) and depth.dtype == np.float32
    assert depth[0, 5] == 1.0 and depth[0, 6] == 2.0 and depth[1, 60] == 1.5
    assert np.isnan(depth).sum() == 4 * 640 - 3


@pytest.mark.parametrize(
    "header, problem",
    [
        (PCD_HEADER.replace("FIELDS x y z rgb index\n", ""), "no FIELDS line"),
        (PCD_HEADER.replace("FIELDS x y z rgb index", "FIELDS x y z rgb"), "lacks index"),
        (PCD_HEADER.replace("DATA ascii", "DATA binary"), "DATA 'binary' not supported"),
        (PCD_HEADER.replace("DATA ascii\n", ""), "no DATA line"),
        (PCD_HEADER.replace("POINTS {n}\n", ""), "no POINTS line"),
        (
            PCD_HEADER.replace("POINTS {n}", "POINTS 5").replace("WIDTH {n}", "WIDTH 5"),
            "POINTS 5 but the file holds 3 data rows",
        ),
        (PCD_HEADER.replace("WIDTH {n}", "WIDTH 2"), "WIDTH 2 x HEIGHT 1 != POINTS 3"),
        (PCD_HEADER.replace("COUNT 1 1 1 1 1", "COUNT 1 1 1 1 2"), "COUNT '1 1 1 1 2' not supported"),
        (PCD_HEADER.replace("TYPE F F F F U", "TYPE F F F U"), "TYPE has 4 entries for 5 FIELDS"),
        (PCD_HEADER.replace("HEIGHT 1", "COLOUR 1"), "unknown keyword 'COLOUR'"),
    ],
)
def test_point_cloud_bad_header(tmp_path, header, problem):
    path = write(tmp_path / "pcd0001.txt", header.format(n=3) + ROWS_3)
    message = error_of(CornellFormatError, read_point_cloud, path)
    assert message.startswith(str(path)) and problem in message


# PCD_HEADER is 10 lines: the data rows begin at line 11.
@pytest.mark.parametrize(
    "rows, line, problem",
    [
        ("1000 0 0 0 5\n0 2000 0 0 307200\n0 0 1 0 7\n", 12, "point index 307200 outside [0, 307200)"),
        ("1000 0 0 0 -1\n0 2000 0 0 6\n0 0 1 0 -7\n", 11, "index -1 outside [0, 307200) (wrong image size?) (2 such rows)"),
        ("1000 0 0 0 5\n\n0 2000 0 0 6.5\n0 0 1 0 7\n", 13, "index 6.5 is not an integer"),  # after a blank line
        ("1000 0 0 0 5\n0 2000 0 0 6\n0 0 1 0 nan\n", 13, "point index is NaN"),
        ("1000 0 0 0 5\n0 2000 zero 0 6\n0 0 1 0 7\n", 12, "'zero' is not a number"),
        ("1000 0 0 0 5\n0 2000 3_00 0 6\n0 0 1 0 7\n", 12, "'3_00' is not a number"),
        ("1000 0 0 0 5\n0 2000 inf 0 6\n0 0 1 0 7\n", 12, "'inf' is not a number"),  # pandas reads inf
        ("1000 0 0 0 5\n0 2000 NULL 0 6\n0 0 1 0 7\n", 12, "'NULL' is not a number"),  # pandas reads NaN
        ("1000 0 0 0 5\n0 2000 0 0\n0 0 1 0 7\n", 12, "expected 5 values 'x y z rgb index', got 4: '0 2000 0 0'"),
        ("1000 0 0 0 5\n0 2000 0 0 6 9\n0 0 1 0 7\n", 12, "expected 5 values 'x y z rgb index', got 6"),
        ("1000 0 0 0 5 9\n0 2000 0 0 6 9\n0 0 1 0 7 9\n", 11, "expected 5 values 'x y z rgb index', got 6"),
        ("1000 0 0 0 5\r\n0 2000 0 \xff 6\r\n0 0 1 0 7\r\n", 12, "not UTF-8 text"),
    ],
)
def test_point_cloud_bad_rows_name_the_line(tmp_path, rows, line, problem):
    path = write(tmp_path / "pcd0001.txt", PCD_HEADER.format(n=3).encode() + rows.encode("latin-1"))
    message = error_of(CornellFormatError, read_point_cloud, path)
    assert message.startswith(f"{path}: line {line}: ") and problem in message, message


def test_point_cloud_nan_points_and_duplicates(tmp_path, caplog):
    rows = "nan nan nan 0 5\n1000 0 0 0 6\n0 0 0 0 7\n2000 0 0 0 6\n"
    path = write(tmp_path / "pcd0001.txt", PCD_HEADER.format(n=4) + rows)
    with caplog.at_level(logging.WARNING, logger="mmdelm.data.cornell"):
        depth = read_point_cloud(path)
    assert np.isnan(depth[0, 5]) and np.isnan(depth[0, 7])  # NaN point, point at the origin
    assert depth[0, 6] == 2.0  # the last point of a shared index wins
    assert any("1 point(s) share a pixel index" in r.getMessage() for r in caplog.records)


def test_point_cloud_empty(tmp_path):
    path = write(tmp_path / "pcd0001.txt", PCD_HEADER.format(n=0))
    assert np.isnan(read_point_cloud(path)).all()


def test_point_cloud_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    rows, cols = np.mgrid[0:480, 0:640]
    depth = (0.8 + 1.2 * rows / 480 + 0.05 * np.sin(cols / 30)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = np.nan
    depth[100:140, 200:260] = np.nan
    depth[0, :5] = 0.0  # <= 0 counts as "no point" as well
    rgb = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    path = tmp_path / "pcd0001.txt"
    write_point_cloud(path, depth, rgb, **KINECT)
    back = read_point_cloud(path)
    missing = ~(depth > 0)
    np.testing.assert_array_equal(np.isnan(back), missing)
    np.testing.assert_allclose(back[~missing], depth[~missing], atol=1e-4)
    # The writer uses the real files' frame: x (first column) is forward, z is not the depth.
    first = np.loadtxt(path, skiprows=10, max_rows=1)
    assert first[0] > 500 and abs(first[2]) < first[0]


# --------------------------------------------------------------------------------------------
# inpainting
# --------------------------------------------------------------------------------------------


def test_fill_missing_depth_small_case():
    rows, cols = np.mgrid[0:9, 0:9]
    depth = (0.9 + 0.01 * rows + 0.02 * cols).astype(np.float32)
    holey = depth.copy()
    holey[3:6, 3:6] = np.nan
    holey[4, 4] = 0.0
    holey[3, 5] = -1.0
    holey[5, 3] = np.inf
    filled = fill_missing_depth(holey)
    assert filled.dtype == np.float32 and np.isfinite(filled).all() and (filled > 0).all()
    ring = depth[2:7, 2:7].copy()
    ring[1:4, 1:4] = np.nan  # the valid pixels bordering the hole
    hole = filled[3:6, 3:6]
    assert np.nanmin(ring) <= hole.min() and hole.max() <= np.nanmax(ring)
    np.testing.assert_allclose(hole, depth[3:6, 3:6], atol=0.03)  # a smooth ramp is nearly recovered
    valid = np.ones_like(depth, dtype=bool)
    valid[3:6, 3:6] = False
    np.testing.assert_array_equal(filled[valid], depth[valid])
    assert np.isnan(holey[3, 3])  # input untouched


def test_fill_missing_depth_large_holes_stay_in_range():
    rng = np.random.default_rng(3)
    rows, cols = np.mgrid[0:480, 0:640]
    depth = (0.76 + 1.26 * rows / 480).astype(np.float32)
    holey = depth.copy()
    holey[rng.random(depth.shape) < 0.3] = np.nan
    holey[:, :40] = np.nan  # a hole along the border
    filled = fill_missing_depth(holey)
    assert np.isfinite(filled).all()
    assert filled.min() >= np.nanmin(holey) and filled.max() <= np.nanmax(holey)
    assert np.abs(filled - depth).mean() < 0.01


def test_fill_missing_depth_edge_cases():
    full = np.full((4, 5), 1.5, np.float32)
    out = fill_missing_depth(full)
    np.testing.assert_array_equal(out, full)
    assert out is not full
    with pytest.raises(ValueError, match="no valid pixel"):
        fill_missing_depth(np.full((4, 5), np.nan, np.float32))
    with pytest.raises(ValueError, match="no valid pixel"):
        fill_missing_depth(np.zeros((4, 5), np.float32))


# --------------------------------------------------------------------------------------------
# z.txt, backgroundMapping.txt
# --------------------------------------------------------------------------------------------


def test_z_txt_bad_lines(tmp_path):
    good = "0000 0 Aluminum_Can pcdb_0002\n"
    cases = {
        "three fields": (good + "0001 0 pcdb_0002\n", "line 2: expected 4 fields"),
        "bad id": (good + good + "00x1 0 Can pcdb_0002\n", "line 3: image id '00x1'"),
        "bad object": (good + "0001 -3 Can pcdb_0002\n", "line 2: object id '-3'"),
        "blank middle": (good + "\n" + good, "line 2: expected 4 fields"),
        "empty": ("\n", "empty file"),
    }
    for name, (text, problem) in cases.items():
        path = write(tmp_path / f"{name}.txt", text)
        message = error_of(CornellFormatError, read_z_txt, path)
        assert message.startswith(str(path)) and problem in message, name


def test_z_txt_tolerates_crlf_and_trailing_blank_lines(tmp_path):
    path = write(tmp_path / "z.txt", "0000 0 Can pcdb_0002\r\n0001 0 Can pcdb_0002 \r\n\r\n")
    z = read_z_txt(path)
    assert z.image_id.tolist() == [0, 1] and z.description.tolist() == ["Can", "Can"]


def test_image_objects_conflict(tmp_path):
    path = write(tmp_path / "z.txt", "0000 0 Can pcdb_0002\n0000 1 Cup pcdb_0002\n0001 1 Cup pcdb_0002\n")
    message = error_of(CornellFormatError, image_objects, read_z_txt(path))
    assert message.startswith(str(path)) and "image 0000 -> [0, 1]" in message


def test_background_mapping_bad_line(tmp_path):
    path = write(tmp_path / "backgroundMapping.txt", "pcd0000r.png pcdb_0002r.png\npcd0001r.png\n")
    message = error_of(CornellFormatError, read_background_mapping, path)
    assert message.startswith(str(path)) and "line 2" in message
    path = write(tmp_path / "dup.txt", "pcd0000r.png pcdb_0002r.png\npcd0000r.png pcdb_0003r.png\n")
    assert "image 0000 mapped twice" in error_of(CornellFormatError, read_background_mapping, path)


# --------------------------------------------------------------------------------------------
# property-based: the rectangle and PCD parsers fail only with a CornellFormatError naming a line
# --------------------------------------------------------------------------------------------

FUZZ = settings(max_examples=100, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture])
# Numbers in every spelling the grammar takes, and tokens float() or pandas take that it refuses.
NUMBERS = st.one_of(
    st.floats(allow_infinity=False).map(repr),  # -0.0, 1e+16, 5e-324, nan
    st.floats(-1e4, 1e4).map(lambda x: f"{x:.2f}"),
    st.floats(-1e4, 1e4).map(lambda x: f"{x:+E}"),
    st.integers(0, 999).map(lambda i: f".{i}"),
    st.integers(0, 999).map(lambda i: f"{i}."),
    st.sampled_from(["NaN", "NAN", "nan", "007"]),
)
NOT_NUMBERS = st.sampled_from(
    ["3_00", "0x10", "1e", "e5", ".", "-", "inf", "-inf", "Infinity", "NULL", "N/A", "-nan", "+nan", "1,5", "1d5",
     "\uff13", "\u0663", "1.5.5", "--1", "'1'", '"1"', "#1", "1e5.0", "\xff", "\x00", "nanx"]
)


def _line(tokens: list[str], ending: str) -> bytes:
    return (" ".join(tokens) + ending).encode()


@FUZZ
@given(data=st.binary(max_size=300))
def test_rectangle_reader_takes_any_bytes(tmp_path, data):
    path = write(tmp_path / "pcd0001cpos.txt", data)
    rectangles = read_rectangle_file(path)  # never raises: every problem is a FormatProblem
    assert rectangles.corners.shape == (len(rectangles.lines), 4, 2)
    assert all(p.kind in FORMAT_PROBLEM_KINDS and p.line >= 1 and "\n" not in p.detail for p in rectangles.problems)
    try:
        read_rectangles_with_lines(path)
    except CornellFormatError as exc:
        assert rectangles.problems and str(exc).startswith(f"{path}: line {rectangles.problems[0].line}: ")


@FUZZ
@given(
    groups=st.lists(
        st.tuples(st.lists(st.tuples(NUMBERS, NUMBERS), min_size=4, max_size=4),
                  st.none() | st.tuples(st.integers(0, 3), st.one_of(NOT_NUMBERS.map(lambda t: [t, "1"]),
                                                                   st.lists(NUMBERS, min_size=3, max_size=3),
                                                                   st.lists(NUMBERS, min_size=1, max_size=1)))),
        max_size=6),
    endings=st.lists(st.sampled_from(["\n", "\r\n", "\r", " \n", "\t\n", "\n\n", "\n \n"]), min_size=24, max_size=24),
    tail=st.integers(0, 3),
)
def test_rectangle_reader_keeps_good_rectangles_and_names_each_bad_line(tmp_path, groups, endings, tail):
    """Groups of 4 lines, some with one bad line; the file may end inside one more group."""
    data, line, expected, bad_lines = b"", 1, [], []
    ending = iter(endings)
    for k, (corners, spoiled) in enumerate(groups + [([("1", "2")] * tail, None)] if tail else groups):
        first = line
        for j, tokens in enumerate(corners):
            bad = spoiled is not None and spoiled[0] == j
            text = spoiled[1] if bad else list(tokens)
            if bad:
                bad_lines.append(line)
            end = next(ending, "\n")
            data += _line(text, end)
            line += end.count("\n") + end.count("\r") - end.count("\r\n")
        if spoiled is None and len(corners) == 4:
            expected.append((first, [[float(x), float(y)] for x, y in corners]))
        elif len(corners) < 4:
            bad_lines.append(first)
    rectangles = read_rectangle_file(write(tmp_path / "pcd0001cpos.txt", data))
    assert rectangles.lines.tolist() == [first for first, _ in expected]
    np.testing.assert_array_equal(rectangles.corners.reshape(-1, 4, 2),
                                  np.asarray([c for _, c in expected], dtype=np.float64).reshape(-1, 4, 2))
    assert [p.line for p in rectangles.problems] == bad_lines


@FUZZ
@given(data=st.binary(max_size=400), header=st.booleans())
def test_point_cloud_reader_fails_only_with_a_format_error(tmp_path, data, header):
    path = write(tmp_path / "pcd0001.txt", (PCD_HEADER.format(n=2).encode() if header else b"") + data)
    try:
        depth = read_point_cloud(path, height=4, width=8)
    except CornellFormatError as exc:
        assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
    else:
        assert depth.shape == (4, 8) and depth.dtype == np.float32


@FUZZ
@given(
    rows=st.lists(st.tuples(NUMBERS, NUMBERS, NUMBERS, NUMBERS, st.integers(0, 31).map(str)), min_size=1, max_size=8),
    bad=st.none() | st.tuples(st.integers(0, 7), st.integers(0, 4), NOT_NUMBERS),
    endings=st.lists(st.sampled_from(["\n", "\r\n", " \n", "\n\n"]), min_size=8, max_size=8),
)
def test_point_cloud_rows_parse_or_name_the_first_bad_line(tmp_path, rows, bad, endings):
    """Valid rows, or one token of one row replaced: the error names that row's line."""
    rows = [list(r) for r in rows]
    if bad is not None:
        row, column, token = bad[0] % len(rows), bad[1], bad[2]
        rows[row][column] = token
    text, line, lines = PCD_HEADER.format(n=len(rows)), 11, []
    for r, end in zip(rows, endings):
        text += " ".join(r) + end
        lines.append(line)
        line += end.count("\n")
    path = write(tmp_path / "pcd0001.txt", text.encode())
    if bad is None:
        depth = read_point_cloud(path, height=4, width=8)
        assert depth.shape == (4, 8)
    else:
        message = error_of(CornellFormatError, read_point_cloud, path)
        assert message.startswith(f"{path}: line {lines[bad[0] % len(rows)]}: "), message

