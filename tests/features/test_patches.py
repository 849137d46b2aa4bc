"""Gripper-aligned patches: geometry, invariances, normalisation and the real pcd0100 files."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from mmdelm.features.patches import (
    PatchSettings,
    SquarePlacement,
    crop_affine,
    extract_patch,
    fit_to_square,
    normalise_depth,
    rgb_to_yuv,
    square_placement,
)
from mmdelm.geometry import rectangle_corners, rectangle_geometry, rectangle_problem


def axis_rectangle(x0: float, y0: float, w: float, h: float) -> np.ndarray:
    """p0 top-left, p1 top-right (closing edge horizontal), p2 bottom-right, p3 bottom-left."""
    return np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]], dtype=np.float64)


def test_geometry_of_an_axis_aligned_rectangle():
    g = rectangle_geometry(axis_rectangle(10, 20, 60, 30))
    assert g.centre == (40.0, 35.0)
    assert g.angle == 0.0 and g.opening == 60.0 and g.plate_length == 30.0


@pytest.mark.parametrize("order", [[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1]])
def test_crop_affine_puts_p0_top_left_and_p1_top_right(order):
    corners = np.array([[253, 319.7], [309, 324], [307, 350], [251, 345.7]])[order]
    affine, w, h = crop_affine(rectangle_geometry(corners))
    mapped = corners @ affine[:, :2].T + affine[:, 2] + 0.5  # continuous crop coordinates
    np.testing.assert_allclose(mapped, [[0, 0], [w, 0], [w, h], [0, h]], atol=0.6)


def test_degenerate_rectangle_is_refused():
    with pytest.raises(ValueError, match="degenerate"):
        rectangle_geometry(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        rectangle_geometry(np.full((4, 2), np.nan))


def test_corners_of_a_hand_computed_rectangle():
    # angle 90 degrees: p0->p1 points down the image; p1->p2 turns clockwise on screen, to -x.
    corners = rectangle_corners((100.0, 50.0), np.pi / 2, 40.0, 10.0)
    np.testing.assert_allclose(corners, [[105, 30], [105, 70], [95, 70], [95, 30]], atol=1e-12)
    mirrored = rectangle_corners((100.0, 50.0), np.pi / 2, 40.0, 10.0, mirrored=True)
    np.testing.assert_allclose(mirrored, [[95, 30], [95, 70], [105, 70], [105, 30]], atol=1e-12)


@pytest.mark.parametrize("mirrored", [False, True])
@pytest.mark.parametrize("angle", [-2.8, -0.3, 0.0, 1.2, 3.0])
def test_geometry_inverts_corners(angle, mirrored):
    g = rectangle_geometry(rectangle_corners((210.5, 99.0), angle, 55.0, 22.0, mirrored))
    assert g.centre == pytest.approx((210.5, 99.0)) and g.angle == pytest.approx(angle)
    assert g.opening == pytest.approx(55.0) and g.plate_length == pytest.approx(22.0)
    assert g.mirrored is mirrored


# The rule: finite corners; sides >= 1 px and area >= 1 px^2; corners within half a pixel of the
# outermost pixel centres, i.e. x in [-0.5, W - 0.5], y in [-0.5, H - 0.5].
@pytest.mark.parametrize(
    ("corners", "kind"),
    [
        (axis_rectangle(10, 20, 60, 30), None),
        (axis_rectangle(-0.5, -0.5, 640.0, 480.0), None),  # exactly the whole image
        (axis_rectangle(10, 20, 1.0, 1.0), None),  # the smallest valid square: 1 px sides, 1 px^2
        (np.array([[10, 20], [np.nan, 20], [70, 50], [10, 50]]), "non_finite"),
        (np.array([[10, 20], [np.inf, 20], [70, 50], [10, 50]]), "non_finite"),
        (axis_rectangle(10, 20, 0.9, 30), "degenerate"),  # opening under 1 px
        (axis_rectangle(10, 20, 60, 0.0), "degenerate"),  # plate length 0
        (np.array([[0, 0], [10, 0], [20, 0], [30, 0]]), "degenerate"),  # 10 px sides, on one line
        (axis_rectangle(-0.51, 20, 60, 30), "outside_image"),
        (axis_rectangle(580, 20, 60, 30), "outside_image"),  # right edge at x = 640 > 639.5
        (axis_rectangle(10, 450, 60, 29.6), "outside_image"),  # bottom at y = 479.6 > 479.5
    ],
)
def test_rectangle_validity_rule(corners, kind):
    problem = rectangle_problem(corners, (480, 640))
    assert (problem and problem.kind) == kind


def test_validity_rule_messages_and_no_image_bounds():
    outside = axis_rectangle(580, 20, 60, 30)
    assert rectangle_problem(outside, None) is None  # without an image size only shape counts
    detail = rectangle_problem(outside, (480, 640)).detail
    assert "corner p1 (640, 20) outside the 640 x 480 image" in detail
    detail = rectangle_problem(axis_rectangle(10, 20, 60, 0.0), (480, 640)).detail
    assert "|p1p2| = 0 px" in detail
    with pytest.raises(ValueError, match="shape"):
        rectangle_problem(np.zeros((3, 2)), (480, 640))


def test_fit_to_square_keeps_aspect_ratio_and_masks_padding():
    canvas, mask = fit_to_square(np.ones((30, 60), dtype=np.float32), 24)
    assert canvas.shape == (24, 24) and mask.sum() == 24 * 12
    rows = np.flatnonzero(mask.any(axis=1))
    assert rows.tolist() == list(range(6, 18))  # centred vertically
    assert np.all(canvas[~mask] == 0) and np.all(canvas[mask] == 1)


def test_square_placement_hand_computed_and_as_fit_to_square_places():
    import cv2

    # 63 x 30 shrinks by 24/63: 24 x 11.43 -> 24 x 11, rows 6..16; 20 x 10 grows by 1.2: 24 x 12.
    assert square_placement(30, 63, 24) == SquarePlacement(24, 11, 6, 0, cv2.INTER_AREA)
    assert square_placement(10, 20, 24) == SquarePlacement(24, 12, 6, 0, cv2.INTER_LINEAR)
    assert square_placement(47, 15, 24) == SquarePlacement(8, 24, 0, 8, cv2.INTER_AREA)
    for h, w in ((30, 63), (10, 20), (47, 15), (24, 24), (1, 120)):
        place = square_placement(h, w, 24)
        _, mask = fit_to_square(np.ones((h, w), np.float32), 24)
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        assert (rows[0], rows.size, cols[0], cols.size) == (place.top, place.new_h, place.left, place.new_w)


def test_yuv_of_white_and_grey():
    yuv = rgb_to_yuv(np.array([[[255, 255, 255], [128, 128, 128]]], dtype=np.uint8))
    np.testing.assert_allclose(yuv[0, 0], [1.0, 128 / 255, 128 / 255], atol=1 / 255)
    np.testing.assert_allclose(yuv[0, 1, 1:], [128 / 255, 128 / 255], atol=1 / 255)


def test_depth_normalisation_zero_mean_unit_std_and_outliers_dropped():
    rng = np.random.default_rng(0)
    depth = 0.7 + 0.02 * rng.standard_normal((24, 24))
    depth[3, 3] = 5.0  # a far outlier
    mask = np.ones((24, 24), dtype=bool)
    mask[:, :4] = False
    out = normalise_depth(depth, mask, outlier_sigma=4.0, std_floor=0.005)
    assert out[3, 3] == 0.0 and np.all(out[~mask] == 0)
    kept = mask.copy()
    kept[3, 3] = False
    assert abs(out[kept].mean()) < 1e-5 and abs(out[kept].std() - 1) < 1e-4


def test_flat_depth_is_not_blown_up_by_the_floor():
    depth = np.full((24, 24), 0.7) + 1e-4 * np.arange(576).reshape(24, 24) / 576
    out = normalise_depth(depth, np.ones((24, 24), bool), std_floor=0.005)
    assert np.abs(out).max() < 0.02  # std ~3e-5 m, divided by the 5 mm floor


def test_patch_sizes_and_content_of_a_half_black_half_white_step():
    rgb = np.zeros((480, 640, 3), dtype=np.uint8)
    rgb[:, 320:] = 255
    depth = np.full((480, 640), 0.7, dtype=np.float32)
    depth[:, 320:] = 0.65  # the bright side is nearer
    colour, d, mask = extract_patch(rgb_to_yuv(rgb), depth, axis_rectangle(290, 225, 60, 30))
    assert colour.shape == (1728,) and d.shape == (576,) and mask.shape == (576,)
    y = colour[:576].reshape(24, 24)
    m = mask.reshape(24, 24)
    assert m.sum() == 24 * 12
    assert np.all(y[m.any(axis=1)][:, :10] < 0.05) and np.all(y[m.any(axis=1)][:, 14:] > 0.95)
    dd = d.reshape(24, 24)
    assert dd[12, 2] > 0 > dd[12, 21]  # far side positive after mean subtraction


def test_patch_is_invariant_to_rotating_image_and_rectangle_together():
    rng = np.random.default_rng(1)
    rgb = (rng.random((480, 640, 3)) * 255).astype(np.uint8)
    rgb = np.repeat(np.repeat(rgb[::8, ::8], 8, axis=0), 8, axis=1)  # smooth-ish blocks
    depth = (0.6 + 0.1 * rng.random((480, 640))).astype(np.float32)
    corners = axis_rectangle(300, 200, 48, 24)
    a_col, a_dep, a_mask = extract_patch(rgb_to_yuv(rgb), depth, corners)
    # Rotate the scene 90 degrees clockwise: pixel (x, y) -> (H - 1 - y, x).
    rot_rgb = np.ascontiguousarray(np.rot90(rgb, k=-1))
    rot_depth = np.ascontiguousarray(np.rot90(depth, k=-1))
    rot_corners = np.stack([479 - corners[:, 1], corners[:, 0]], axis=1)
    b_col, b_dep, b_mask = extract_patch(rgb_to_yuv(rot_rgb), rot_depth, rot_corners)
    assert np.array_equal(a_mask, b_mask)
    np.testing.assert_allclose(a_col, b_col, atol=1e-4)
    np.testing.assert_allclose(a_dep, b_dep, atol=1e-3)


def test_real_pcd0100_patches(real_dir, tmp_path):
    from mmdelm.data.cornell import MissingDepthError
    from mmdelm.features.dataset import PatchSet, extract_patches

    for name in ("pcd0100r.png", "pcd0100d.tiff", "pcd0100cpos.txt", "pcd0312r.png",
                 "pcd0312cpos.txt", "pcd0312cneg.txt", "z.txt"):
        dest = tmp_path / ("z.txt" if name == "z.txt" else f"{name[3:5]}/{name}")
        dest.parent.mkdir(exist_ok=True)
        shutil.copy(real_dir / name, dest)
    patches, summary = extract_patches(tmp_path, PatchSettings(), progress=False)
    # pcd0312 has no depth: skipped; pcd0100 has 4 positives, no cneg file.
    assert summary["skipped_images_without_depth"] == [312]
    assert len(patches) == 4 and patches.label.tolist() == [1, 1, 1, 1]
    assert patches.object_id.tolist() == [26] * 4 and patches.image_id.tolist() == [100] * 4
    assert patches.x_rgb.shape == (4, 1728) and patches.x_depth.shape == (4, 576)
    assert np.all(np.isfinite(patches.x_rgb)) and np.all(np.isfinite(patches.x_depth))
    np.testing.assert_allclose(patches.corners[0, 0], [253, 319.7], atol=1e-4)
    patches.save(tmp_path / "p.npz")
    again = PatchSet.load(tmp_path / "p.npz")
    assert np.array_equal(again.x_depth, patches.x_depth)
    with pytest.raises(MissingDepthError, match="pcd0312"):
        extract_patches(tmp_path, on_missing_depth="error", progress=False)
