"""Grasp detection: settings, object region, candidates and their batched patches, scoring, detect()."""

from __future__ import annotations

import dataclasses
import json
import logging

import cv2
import numpy as np
import pytest
import yaml

from mmdelm.data.cornell import read_depth_tiff, read_rectangles, read_rgb
from mmdelm.detection import (
    DetectionSettings,
    Scorer,
    ScoringModel,
    cut_patches,
    detect,
    detect_images,
    find_candidates,
    height_above_table,
    non_maximum_suppression,
    object_region,
    rotate_views,
    score_candidates,
)
from mmdelm.detection.candidates import Candidates, CandidatePatches, RotatedView, stack_patches
from mmdelm.detection.detector import final_rows, propose
from mmdelm.detection.scoring import lattice_neighbours, smoothed_scores
from mmdelm.evaluation.detection import angle_difference_deg, grasp_match
from mmdelm.features.dataset import PatchSet
from mmdelm.features.patches import (
    PatchSettings,
    crop_affine,
    extract_patch,
    fit_to_square,
    normalise_depth,
    rgb_to_yuv,
)
from mmdelm.geometry import closing_angle_deg, rectangle_corners, rectangle_geometry, rectangle_problem
from mmdelm.models.spec import model_input, model_specs
from tests.helpers import ROOT, compose_conf


# ---------------------------------------------------------------------------------------------
# a synthetic scene with a known answer: a box on a tilted table, seen by a pinhole camera


FOCAL_PX = 525.0
SHAPE = (480, 640)


def _unit_rays() -> np.ndarray:
    """(H, W, 3) unit viewing rays (x right, y down, z forward) of every pixel."""
    v, u = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    rays = np.stack([(u - (SHAPE[1] - 1) / 2) / FOCAL_PX, (v - (SHAPE[0] - 1) / 2) / FOCAL_PX, np.ones(SHAPE)], -1)
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def box_scene(box_height_m: float = 0.03, tilt_deg: float = 12.0, noise_m: float = 0.001, wall: bool = True):
    """Depth (H, W) float32, Euclidean distance from the sensor as Cornell's TIFFs, and the true
    box mask (H, W) bool: a 10 x 6 cm box on a table plane 0.7 m away, tilted by ``tilt_deg``;
    with ``wall``, a board standing on the table at the top of the image (it touches the border,
    as the board behind real Cornell tables does)."""
    t = np.radians(tilt_deg)
    normal = np.array([0.0, -np.sin(t), -np.cos(t)])  # table normal, pointing at the camera
    distance = 0.7  # camera to table plane (m)
    rays = _unit_rays()
    facing = -(rays @ normal)
    table = distance / facing
    # In-plane axes through the table point on the optical axis: x right, y along the tilt.
    origin = np.array([0.0, 0.0, distance / np.cos(t)])
    ex = np.array([1.0, 0.0, 0.0])
    ey = np.cross(normal, ex)
    top = (distance - box_height_m) / facing
    hit = top[..., None] * rays - origin
    on_box = (np.abs(hit @ ex - 0.02) < 0.05) & (np.abs(hit @ ey) < 0.03)
    depth = np.where(on_box, top, table)
    if wall:
        v = np.arange(SHAPE[0])[:, None]
        depth = np.where(v < 60, depth - 0.15, depth)
    depth = depth + np.random.default_rng(0).normal(0.0, noise_m, SHAPE)
    return depth.astype(np.float32), on_box


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


# ---------------------------------------------------------------------------------------------
# settings


def test_config_group_holds_the_dataclass_defaults():
    config = yaml.safe_load((ROOT / "conf" / "detect" / "default.yaml").read_text())
    assert DetectionSettings.from_config(config) == DetectionSettings()
    assert set(config) == {f.name for f in dataclasses.fields(DetectionSettings)}


def test_default_angles_are_lenz_twelve_orientations():
    assert DetectionSettings().angles_deg == tuple(range(0, 180, 15))


def test_settings_errors_name_the_problem():
    with pytest.raises(ValueError, match="detect: unknown keys .*'strid'"):
        DetectionSettings.from_config({"strid": 3})
    with pytest.raises(ValueError, match="stride_px must be >= 1"):
        DetectionSettings(stride_px=0)
    with pytest.raises(ValueError, match=r"angles_deg .* \[0, 180\)"):
        DetectionSettings(angles_deg=(0.0, 180.0))
    with pytest.raises(ValueError, match="openings_px must be .*whole pixels"):
        DetectionSettings(openings_px=(20.5,))
    with pytest.raises(ValueError, match="min_on_object"):
        DetectionSettings(min_on_object=0.0)
    with pytest.raises(ValueError, match=r"prefilter_keep \(100\) must be >= cascade_keep \(150\)"):
        DetectionSettings(prefilter_keep=100, cascade_keep=150)


# ---------------------------------------------------------------------------------------------
# object region


def test_region_of_a_box_on_a_tilted_table():
    depth, truth = box_scene()
    height = height_above_table(depth)
    assert np.median(height[truth]) == pytest.approx(0.03, abs=0.003)
    table = ~truth
    table[:70] = False  # the wall
    assert np.percentile(np.abs(height[table]), 99) < 0.005
    region = object_region(depth)
    # The wall is in front of the table too, but touches the border: only the box remains.
    assert iou(region, truth) > 0.95


def test_region_keeps_border_components_when_told_and_drops_small_ones():
    depth, truth = box_scene()
    depth[300:305, 100:105] -= 0.05  # a 25-pixel speck in front of the table
    both = object_region(depth, DetectionSettings(drop_border_components=False, max_components=3))
    assert both[:50].all(axis=None) and iou(both[60:], truth[60:]) > 0.95
    assert not both[300:305, 100:105].any()  # below min_component_px


def test_region_of_an_empty_table_is_empty():
    depth, _ = box_scene(box_height_m=0.0, wall=False)
    assert not object_region(depth).any()


def test_background_subtraction_narrows_the_region():
    depth, truth = box_scene()
    rgb = np.full(SHAPE + (3,), 200, np.uint8)
    background = rgb.copy()
    rows, cols = np.nonzero(truth)
    left = truth & (np.arange(SHAPE[1])[None, :] < np.median(cols))
    rgb[left] = (30, 60, 90)  # only the left half of the box differs from the empty scene
    region = object_region(depth, DetectionSettings(), rgb, background)
    assert iou(region, truth) > 0.95  # colour confirms the depth component, removes none of it (issue 18)
    with pytest.raises(ValueError, match="both the image"):
        object_region(depth, DetectionSettings(), rgb=rgb)
    with pytest.raises(ValueError, match="background image must be"):
        object_region(depth, DetectionSettings(), rgb, background[:10])


def test_real_pcd0100_region_is_the_remote(real_dir):
    region = object_region(read_depth_tiff(real_dir / "pcd0100d.tiff"))
    rows, cols = np.nonzero(region)
    # The remote control lies at about x 262-303, y 254-360 (drawn rectangles: x 251-321).
    assert 2500 < region.sum() < 4500
    assert 250 <= cols.min() and cols.max() <= 315 and 240 <= rows.min() and rows.max() <= 370
    for corners in read_rectangles(real_dir / "pcd0100cpos.txt"):
        x, y = np.round(corners.mean(axis=0)).astype(int)
        assert region[y, x]  # every labelled grasp is centred on it


# ---------------------------------------------------------------------------------------------
# candidates and their patches


@pytest.fixture(scope="module")
def real(real_dir):
    """pcd0100: rgb, depth, positive rectangles and the object region."""
    rgb = read_rgb(real_dir / "pcd0100r.png")
    depth = read_depth_tiff(real_dir / "pcd0100d.tiff")
    return rgb, depth, read_rectangles(real_dir / "pcd0100cpos.txt"), object_region(depth)


#: Odd and even sides, so both parities of the crop centre are covered.
EQUALITY_SETTINGS = DetectionSettings(
    angles_deg=(0.0, 15.0, 45.0, 90.0, 120.0, 165.0), openings_px=(25, 40, 63), plate_lengths_px=(15, 22)
)


def test_batched_patches_equal_extract_patch_on_real_pcd0100(real):
    rgb, depth, _, region = real
    yuv = rgb_to_yuv(rgb)
    views = rotate_views(yuv, depth, region, EQUALITY_SETTINGS)
    candidates = find_candidates(views, EQUALITY_SETTINGS, depth.shape)
    # A few candidates of every (orientation, opening, plate length) group.
    groups = {}
    for k, key in enumerate(zip(candidates.view.tolist(), map(tuple, candidates.size.tolist()))):
        groups.setdefault(key, []).append(k)
    assert len(groups) == 6 * 3 * 2
    rows = np.array([k for members in groups.values() for k in members[:: max(1, len(members) // 3)]])
    patches = cut_patches(views, candidates, PatchSettings(), rows=rows)
    worst_rgb = worst_depth = 0.0
    for i, k in enumerate(rows):
        colour, depth_features, _ = extract_patch(yuv, depth, candidates.corners[k], PatchSettings())
        worst_rgb = max(worst_rgb, float(np.abs(colour - patches.x_rgb[i]).max()))
        worst_depth = max(worst_depth, float(np.abs(depth_features - patches.x_depth[i]).max()))
    # Same warp shifted by whole pixels, same scaling and normalisation functions: equal up to
    # float32 rounding (measured: exactly equal).
    assert worst_rgb <= 1e-6 and worst_depth <= 1e-6


def test_candidates_follow_the_search_grid(real):
    rgb, depth, _, region = real
    settings = DetectionSettings()
    views = rotate_views(rgb_to_yuv(rgb), depth, region, settings)
    candidates = find_candidates(views, settings, depth.shape)
    assert 2500 < len(candidates) < 4500  # 3531 with the defaults (1725 with min_on_object 0.5)
    assert set(candidates.angle_deg.tolist()) == set(settings.angles_deg)
    assert set(candidates.size[:, 0].tolist()) <= set(settings.openings_px)
    assert set(candidates.size[:, 1].tolist()) <= set(settings.plate_lengths_px)
    assert (candidates.on_object >= settings.min_on_object).all()
    for k in np.random.default_rng(0).choice(len(candidates), 50, replace=False):
        corners = candidates.corners[k]
        assert rectangle_problem(corners, depth.shape) is None
        geometry = rectangle_geometry(corners)
        assert geometry.opening == pytest.approx(candidates.size[k, 0])
        assert geometry.plate_length == pytest.approx(candidates.size[k, 1])
        assert angle_difference_deg(closing_angle_deg(corners), candidates.angle_deg[k]) < 1e-9
        # The on-object fraction is that of the rectangle's own crop pixels in the object mask.
        affine, w, h = crop_affine(geometry)
        crop = cv2.warpAffine(region.astype(np.uint8), affine, (w, h), flags=cv2.INTER_NEAREST)
        assert candidates.on_object[k] == pytest.approx(crop.mean(), abs=1e-12)


def test_cut_patches_computes_only_the_modalities_asked(real):
    rgb, depth, _, region = real
    settings = dataclasses.replace(DetectionSettings(), angles_deg=(0.0,))
    views = rotate_views(rgb_to_yuv(rgb), depth, region, settings)
    candidates = find_candidates(views, settings, depth.shape)
    patches = cut_patches(views, candidates, PatchSettings(), ("rgb",), rows=np.arange(5))
    assert patches.x_rgb.shape == (5, 1728) and patches.x_depth is None
    with pytest.raises(ValueError, match="depth features .* not computed"):
        patches.modality("depth")
    with pytest.raises(ValueError, match="unknown modalities"):
        cut_patches(views, candidates, PatchSettings(), ("ir",))
    with pytest.raises(ValueError, match="region is empty"):
        rotate_views(rgb_to_yuv(rgb), depth, np.zeros_like(region), settings)


def _per_candidate_depth(views, candidates, settings: PatchSettings) -> tuple[np.ndarray, int]:
    """Every candidate's depth row cut one by one with fit_to_square and normalise_depth (the way
    extract_patch does), and how many of them drop outliers."""
    rows, outlying = [], 0
    for v, (x, y), (w, h) in zip(candidates.view, candidates.offset, candidates.size):
        patch, mask = fit_to_square(views[v].depth[y : y + h, x : x + w], settings.size)
        values = patch[mask]
        outlying += bool((np.abs(values - values.mean()) > settings.depth_outlier_sigma * values.std()).any())
        rows.append(normalise_depth(patch, mask, settings.depth_outlier_sigma, settings.depth_std_floor).reshape(-1))
    return np.array(rows), outlying


def test_batched_depth_equals_per_candidate_normalisation_on_real_pcd0100_with_spikes(real):
    rgb, depth, _, region = real
    # Depth spikes (3 x 3 px, 30 cm either way) on the object, so many patches drop outliers.
    spiked = depth.copy()
    rng = np.random.default_rng(0)
    ys, xs = np.nonzero(region)
    for k in rng.choice(ys.size, 40, replace=False):
        spiked[ys[k] - 1 : ys[k] + 2, xs[k] - 1 : xs[k] + 2] += rng.choice([-0.3, 0.3])
    settings = DetectionSettings()
    views = rotate_views(rgb_to_yuv(rgb), spiked, region, settings)
    candidates = find_candidates(views, settings, depth.shape)
    expected, outlying = _per_candidate_depth(views, candidates, PatchSettings())
    assert 500 < outlying < len(candidates) - 500  # both branches: 2899 of the 3531 candidates (2 unspiked)
    batched = cut_patches(views, candidates, PatchSettings(), ("depth",))
    # The same float32 reductions in the same order (measured: exactly equal).
    assert np.abs(batched.x_depth - expected).max() <= 1e-6


def test_batched_depth_hand_made():
    # Three crops on one 24 x 60 canvas, two sizes, none scaled (the longer side is 24 px):
    # A (24 x 12 at x 0): 1.00 / 1.02 m checkerboard with two 2 m spikes -> +-1, spikes 0;
    # B (24 x 12 at x 24): 0.800 / 0.802 m checkerboard, std 1 mm below the 5 mm floor -> +-0.2;
    # C (12 x 24 at x 48): rows of 0.90 / 0.94 m -> +-1.
    checker = np.indices((12, 24)).sum(axis=0) % 2
    canvas = np.full((24, 60), 1.5, np.float32)
    canvas[:12, :24] = 1.0 + 0.02 * checker
    canvas[0, 0] = canvas[11, 22] = 2.0  # one of each colour, so the inliers still balance
    canvas[:12, 24:48] = 0.8 + 0.002 * checker
    canvas[:, 48:] = (0.9 + 0.04 * (np.arange(24) % 2))[:, None]
    view = RotatedView(0.0, np.eye(2, 3), np.zeros((24, 60, 3), np.float32), canvas, np.zeros((25, 61), np.int32))
    n = 3
    candidates = Candidates(
        view=np.zeros(n, np.int32),
        offset=np.array([[0, 0], [24, 0], [48, 0]], np.int32),
        size=np.array([[24, 12], [24, 12], [12, 24]], np.int32),
        angle_deg=np.zeros(n), centre=np.zeros((n, 2)), corners=np.zeros((n, 4, 2)), on_object=np.ones(n),
    )
    patches = cut_patches([view], candidates, PatchSettings(), ("depth",), rows=np.array([2, 0, 1]))
    sign = 2.0 * checker - 1.0
    a, b, c = (np.zeros((24, 24)) for _ in range(3))
    a[6:18] = sign
    a[6, 0] = a[17, 22] = 0.0
    b[6:18] = 0.2 * sign
    c[:, 6:18] = (2.0 * (np.arange(24) % 2) - 1.0)[:, None]
    assert patches.rows.tolist() == [2, 0, 1] and patches.x_depth.dtype == np.float32
    np.testing.assert_allclose(patches.x_depth, np.stack([c, a, b]).reshape(n, -1), atol=1e-4)


# ---------------------------------------------------------------------------------------------
# scoring


#: The configured models, tiny: n_h = 16, lambda = lambda_AE = 1, one ELM-AE layer (k1 = k2 = 1).
TINY = ["common.n_hidden=16", "common.lam=1.0", "common.n_layers=1", "models.mm_delm.k1=1", "models.mm_delm.k2=1"]


@pytest.fixture(scope="module")
def tiny_specs():
    return model_specs(compose_conf(TINY)["models"])


def _model_input(spec, x_rgb, x_depth):
    return model_input(spec.inputs, {"rgb": x_rgb, "depth": x_depth})


@pytest.fixture(scope="module")
def tiny_models(real, tiny_specs):
    """Tiny configured models fitted on pcd0100: jittered labelled rectangles are graspable,
    random rectangles elsewhere on the table are not."""
    rgb, depth, positives, _ = real
    yuv = rgb_to_yuv(rgb)
    rng = np.random.default_rng(0)
    rectangles = [p + rng.normal(0.0, 1.0, (1, 2)) for p in positives for _ in range(6)]
    labels = [1] * len(rectangles)
    for _ in range(24):
        centre = (rng.uniform(120, 480), rng.uniform(150, 420))
        rectangles.append(rectangle_corners(centre, rng.uniform(0, np.pi), 50.0, 25.0))
        labels.append(0)
    rows = [extract_patch(yuv, depth, r) for r in rectangles]
    x_rgb, x_depth = np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows])
    models = {}
    for name in ("rgb", "depth", "mm_delm"):
        spec = tiny_specs[name]
        model = spec.build().fit(_model_input(spec, x_rgb, x_depth), np.array(labels))
        models[name] = ScoringModel(model, spec)
    return models


def test_score_candidates_is_column_one_of_the_decision_function(tiny_models):
    rng = np.random.default_rng(1)
    features = CandidatePatches(
        rows=np.arange(7), x_rgb=rng.random((7, 1728), dtype=np.float32), x_depth=rng.random((7, 576), dtype=np.float32)
    )
    for scoring in tiny_models.values():
        expected = scoring.model.decision_function(_model_input(scoring.spec, features.x_rgb, features.x_depth))[:, 1]
        np.testing.assert_allclose(score_candidates(scoring.model, scoring.spec, features), expected)
    rgb_only = CandidatePatches(rows=np.arange(7), x_rgb=features.x_rgb, x_depth=None)
    with pytest.raises(ValueError, match="depth features"):
        score_candidates(tiny_models["mm_delm"].model, tiny_models["mm_delm"].spec, rgb_only)


def test_score_candidates_refuses_a_model_of_other_labels(tiny_specs):
    rng = np.random.default_rng(2)
    x = rng.random((20, 1728), dtype=np.float32)
    model = tiny_specs["rgb"].build().fit(x, np.repeat([1, 2], 10))
    features = CandidatePatches(rows=np.arange(20), x_rgb=x, x_depth=None)
    with pytest.raises(ValueError, match=r"fitted on labels \[0, 1\]"):
        score_candidates(model, tiny_specs["rgb"], features)


def test_non_maximum_suppression_hand_made():
    a = rectangle_corners((100.0, 100.0), 0.0, 60.0, 30.0)
    shifted = a + [10.0, 0.0]  # IoU 50/70 = 0.71 with a
    far = a + [200.0, 0.0]
    corners = np.stack([a, shifted, far])
    assert non_maximum_suppression(corners, np.array([0.9, 0.8, 0.5]), 0.25, 5).tolist() == [0, 2]
    assert non_maximum_suppression(corners, np.array([0.1, 0.8, 0.5]), 0.25, 5).tolist() == [1, 2]
    assert non_maximum_suppression(corners, np.array([0.9, 0.8, 0.5]), 0.8, 5).tolist() == [0, 1, 2]
    assert non_maximum_suppression(corners, np.array([0.9, 0.8, 0.5]), 0.8, 2).tolist() == [0, 1]


def _candidates(angles, centres, sizes) -> Candidates:
    """Candidates of these closing-edge angles (degrees), centres (x, y) and (opening, plate) sizes."""
    n = len(angles)
    corners = np.stack([rectangle_corners(c, np.radians(a), *s) for a, c, s in zip(angles, centres, sizes)])
    return Candidates(view=np.zeros(n, np.int32), offset=np.zeros((n, 2), np.int32), size=np.asarray(sizes, np.int32),
                      angle_deg=np.asarray(angles, float), centre=np.asarray(centres, float), corners=corners,
                      on_object=np.ones(n))


def test_lattice_neighbours_are_one_search_step_apart_in_every_dimension():
    # The default lattice: angles 15 degrees apart, stride 12 px (centres within 18), openings
    # 20 px apart, plates 15 px apart.
    candidates = _candidates(
        angles=[0.0, 15.0, 165.0, 30.0, 0.0, 0.0],
        centres=[(100, 100), (110, 105), (100, 100), (100, 100), (119, 100), (100, 100)],
        sizes=[(40, 15), (60, 15), (40, 30), (40, 15), (40, 15), (80, 15)],
    )
    near = lattice_neighbours(candidates, np.arange(6), DetectionSettings())
    expected = np.eye(6, dtype=bool)
    for a, b in ((0, 1), (0, 2), (1, 3), (1, 5), (1, 4)):
        # 1: one orientation, 11 px and an opening step from 0; 2: 165 is 15 degrees from 0 (modulo
        # 180) with the next plate; 3 and 5 one step from 1; 4 is 19 px from 0 but 10 from 1
        expected[a, b] = expected[b, a] = True
    np.testing.assert_array_equal(near, expected)
    # Only the rows asked, in their order; a coarser lattice reaches farther.
    np.testing.assert_array_equal(lattice_neighbours(candidates, np.array([3, 0]), DetectionSettings()), np.eye(2, dtype=bool))
    coarse = dataclasses.replace(DetectionSettings(), angles_deg=(0.0, 30.0, 60.0, 90.0, 120.0, 150.0))
    assert lattice_neighbours(candidates, np.array([3, 0]), coarse)[0, 1]


def test_smoothed_scores_mix_each_score_with_its_neighbours_mean():
    scores = np.array([1.0, 2.0, 4.0])
    near = np.array([[1, 1, 0], [1, 1, 1], [0, 1, 1]], dtype=bool)
    np.testing.assert_allclose(smoothed_scores(scores, near, 0.5), [0.5 + 0.75, 1.0 + 7 / 6, 2.0 + 1.5], rtol=1e-12)
    np.testing.assert_array_equal(smoothed_scores(scores, near, 0.0), scores)
    np.testing.assert_allclose(smoothed_scores(scores, np.eye(3, dtype=bool), 0.7), scores, rtol=1e-12)  # isolated
    # A peak with weak neighbours falls behind a slightly lower grasp whose neighbours hold up.
    peaked = np.array([3.0, 2.9, 0.0, 2.8])  # 0 the peak, its neighbour 2 weak; 1's neighbour 3 strong
    pairs = np.array([[1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1]], bool)
    assert np.argmax(peaked) == 0 and np.argmax(smoothed_scores(peaked, pairs, 0.5)) == 1


def test_detect_ranks_by_the_smoothed_scores(real, tiny_models):
    rgb, depth, _, _ = real
    settings = dataclasses.replace(DetectionSettings(), angles_deg=(0.0, 30.0, 60.0, 90.0, 120.0, 150.0), cascade_keep=60)
    scorer = Scorer(tiny_models["mm_delm"], prune=tiny_models["rgb"])
    proposal = propose(rgb, depth, settings)
    rows = final_rows(proposal, scorer.cascade(settings), PatchSettings())
    raw = scorer.rank(cut_patches(proposal.views, proposal.candidates, PatchSettings(), scorer.final_inputs(), rows))
    for weight in (0.0, 0.5, 1.0):
        found = detect(rgb, depth, scorer, dataclasses.replace(settings, smooth_weight=weight), top_k=3)
        by_hand = smoothed_scores(raw, lattice_neighbours(proposal.candidates, rows, settings), weight)
        best = int(np.argmax(by_hand))
        np.testing.assert_array_equal(found.grasps[0].corners, proposal.candidates.corners[rows[best]])
        assert found.grasps[0].score == pytest.approx(by_hand[best], rel=1e-6)
        assert (weight == 0.0) == np.array_equal(by_hand, raw)  # the candidates do have neighbours
    with pytest.raises(ValueError, match=r"smooth_weight must be in \[0, 1\], got 1.5"):
        dataclasses.replace(settings, smooth_weight=1.5)


# ---------------------------------------------------------------------------------------------
# detect()


def test_detect_on_real_pcd0100(real, tiny_models):
    rgb, depth, positives, region = real
    result = detect(rgb, depth, Scorer(tiny_models["mm_delm"], prune=tiny_models["rgb"]), top_k=5)
    assert result.n_candidates == 3531
    assert np.array_equal(result.region, region)
    assert 1 <= len(result.grasps) <= 5
    scores = [g.score for g in result.grasps]
    assert scores == sorted(scores, reverse=True)
    for g in result.grasps:
        geometry = rectangle_geometry(g.corners)
        assert geometry.centre == pytest.approx(g.centre)
        assert np.degrees(geometry.angle) % 180 == pytest.approx(g.angle_deg, abs=1e-9)
        assert (geometry.opening, geometry.plate_length) == pytest.approx((g.opening_px, g.plate_length_px))
    as_json = json.loads(json.dumps([g.to_dict() for g in result.grasps]))
    assert as_json[0]["corners"] == result.grasps[0].corners.tolist()
    # The search can find the labelled grasps: each positive is matched by some candidate (which
    # of them a tiny model ranks first depends on its random weights, so that is not asserted).
    views = rotate_views(rgb_to_yuv(rgb), depth, region, DetectionSettings())
    candidates = find_candidates(views, DetectionSettings(), depth.shape)
    for positive in positives:
        assert any(grasp_match(c, positive[None]) for c in candidates.corners)
    expected = {"region", "rotate", "candidates", "patches_prune", "score_prune", "patches_final",
                "score_final", "nms", "total"}
    assert set(result.timings) == expected
    assert result.timings["total"] >= sum(v for k, v in result.timings.items() if k != "total") * 0.99


def test_cascade_keeping_everything_equals_the_final_model_alone(real, tiny_models):
    rgb, depth, _, _ = real
    settings = dataclasses.replace(DetectionSettings(), angles_deg=(0.0, 90.0), prefilter_keep=10_000,
                                   cascade_keep=10_000)
    alone = detect(rgb, depth, Scorer(tiny_models["mm_delm"]), settings, top_k=3)
    cascade = detect(rgb, depth, Scorer(tiny_models["mm_delm"], prune=tiny_models["depth"]), settings, top_k=3)
    assert [g.to_dict() for g in alone.grasps] == [g.to_dict() for g in cascade.grasps]
    # Pruned to 5, the final model can only pick among the depth model's 5 best.
    pruned = dataclasses.replace(settings, cascade_keep=5)
    five = detect(rgb, depth, Scorer(tiny_models["mm_delm"], prune=tiny_models["depth"]), pruned, top_k=10)
    assert 1 <= len(five.grasps) <= 5


def test_the_prefilter_passes_its_best_to_the_pruning_model_which_passes_its_best_on(real, tiny_models):
    rgb, depth, _, _ = real
    settings = dataclasses.replace(DetectionSettings(), angles_deg=(0.0, 60.0, 120.0), prefilter_keep=300,
                                   cascade_keep=40)
    proposal = propose(rgb, depth, settings)
    candidates = proposal.candidates
    # By hand: the depth model's 300 best of all candidates, then the rgb model's 40 best of those.
    everything = cut_patches(proposal.views, candidates, PatchSettings())
    first = score_candidates(tiny_models["depth"].model, tiny_models["depth"].spec, everything)
    passed = np.argsort(-first, kind="stable")[:300]
    second = score_candidates(tiny_models["rgb"].model, tiny_models["rgb"].spec,
                              cut_patches(proposal.views, candidates, PatchSettings(), rows=np.sort(passed)))
    expected = np.sort(np.sort(passed)[np.argsort(-second, kind="stable")[:40]])
    scorer = Scorer(tiny_models["mm_delm"], prune=tiny_models["rgb"], prefilter=tiny_models["depth"])
    levels = scorer.cascade(settings)
    assert [(level.name, level.keep) for level in levels] == [("prefilter", 300), ("prune", 40)]
    timings: dict[str, float] = {}
    rows = final_rows(proposal, levels, PatchSettings(), timings)
    np.testing.assert_array_equal(rows, expected)
    assert set(timings) == {"patches_prefilter", "score_prefilter", "patches_prune", "score_prune"}
    # Without a pruning model the prefilter passes cascade_keep to the final model itself.
    alone = Scorer(tiny_models["mm_delm"], prefilter=tiny_models["depth"]).cascade(settings)
    assert [(level.name, level.keep) for level in alone] == [("prefilter", 40)]
    np.testing.assert_array_equal(final_rows(proposal, alone, PatchSettings()), np.sort(passed[:40]))
    # A prefilter that passes every candidate changes nothing.
    everything_passes = dataclasses.replace(settings, prefilter_keep=len(candidates))
    with_it = detect(rgb, depth, scorer, everything_passes, top_k=3)
    without = detect(rgb, depth, Scorer(tiny_models["mm_delm"], prune=tiny_models["rgb"]), everything_passes, top_k=3)
    assert [g.to_dict() for g in with_it.grasps] == [g.to_dict() for g in without.grasps]
    assert {"patches_prefilter", "score_prefilter"} <= set(with_it.timings)


def test_detect_images_scores_them_together_as_detect_scores_each(real, real_dir, tiny_models):
    rgb, depth, _, _ = real
    empty_depth, _ = box_scene(box_height_m=0.0, wall=False)
    images = [
        (rgb, depth, None),
        (np.full(SHAPE + (3,), 128, np.uint8), empty_depth, None),  # no object: no region, nothing scored
        (read_rgb(real_dir / "pcd0101r.png"), read_depth_tiff(real_dir / "pcd0101d.tiff"), None),
        (rgb[:, ::-1].copy(), depth[:, ::-1].copy(), None),
    ]
    settings = dataclasses.replace(DetectionSettings(), angles_deg=(0.0, 45.0, 90.0, 135.0), cascade_keep=40)
    scorer = Scorer(tiny_models["mm_delm"], prune=tiny_models["rgb"], ranker=tiny_models["depth"], ranker_weight=0.5)
    alone = [detect(r, d, scorer, settings, top_k=3, background=b) for r, d, b in images]
    together = detect_images(images, scorer, settings, top_k=3)
    assert len(together) == len(images)
    for one, joint in zip(alone, together):
        assert (joint.reason, joint.n_candidates) == (one.reason, one.n_candidates)
        np.testing.assert_array_equal(joint.region, one.region)
        # One product over every image's rows sums each row as BLAS blocks it: float32 rounding apart.
        np.testing.assert_allclose([g.score for g in joint.grasps], [g.score for g in one.grasps], rtol=1e-5, atol=1e-6)
        for a, b in zip(joint.grasps, one.grasps):
            np.testing.assert_array_equal(a.corners, b.corners)
        assert set(joint.timings) == set(one.timings)
    assert together[1].reason == "no region" and "score_final" not in together[1].timings
    assert together[1].timings["total"] > 0
    # Each scored image's score_final is its share, by rows (cascade_keep each), of one product.
    shares = [together[k].timings["score_final"] for k in (0, 2, 3)]
    assert shares[0] > 0 and np.allclose(shares, shares[0], rtol=1e-9)
    with pytest.raises(ValueError, match="top_k"):
        detect_images(images, scorer, settings, top_k=0)


def test_detect_fold_judges_the_top_1_of_each_image_whatever_the_batch(real, real_dir, tiny_models):
    from mmdelm.evaluation.detection_cv import LabelledImages, detect_fold

    rgb, depth, positives, _ = real
    width = rgb.shape[1]
    mirrored = positives.copy()
    mirrored[..., 0] = width - 1 - mirrored[..., 0]
    views = {
        7: (rgb, depth, None),
        8: (rgb[:, ::-1].copy(), depth[:, ::-1].copy(), None),
        9: (read_rgb(real_dir / "pcd0101r.png"), read_depth_tiff(real_dir / "pcd0101d.tiff"), None),
    }
    corners = np.concatenate([positives, mirrored, positives[:1]]).astype(np.float32)
    image_id = np.array([7] * len(positives) + [8] * len(mirrored) + [9], np.int32)
    label = np.array([1] * (2 * len(positives)) + [0], np.int8)  # image 9: a negative only
    n = len(label)
    patches = PatchSet(np.zeros((n, 1728), np.float32), np.zeros((n, 576), np.float32), np.ones((n, 576), bool),
                       label, image_id, image_id + 100, corners)

    class InMemory(LabelledImages):
        def load(self, image_id):
            return views[image_id]

    images = InMemory(patches, {}, PatchSettings(), lambda image_id: None)
    settings = dataclasses.replace(DetectionSettings(), angles_deg=(0.0, 90.0), openings_px=(40, 60), cascade_keep=40)
    scorer = Scorer(tiny_models["mm_delm"], prune=tiny_models["rgb"], ranker=tiny_models["depth"])
    judged = []

    def judge(image_id, top1):  # stands in for the generator's rule: left half of the image
        judged.append(image_id)
        return bool(top1[:, 0].mean() < width / 2)

    test = np.arange(n)
    alone = detect_fold("image", 3, scorer, images, test, settings, judge, batch_images=1)
    together = detect_fold("image", 3, scorer, images, test, settings, judge, batch_images=2)
    # Image 9 has no positive rectangle to match: not counted, not judged.
    assert [r.image_id for r in alone] == [r.image_id for r in together] == [7, 8]
    assert judged == [7, 8, 7, 8]
    for image, one, joint in zip((7, 8), alone, together):
        found = detect(*views[image][:2], scorer, settings, top_k=5)
        truths = positives if image == 7 else mirrored
        top1 = found.grasps[0].corners
        assert (one.split, one.fold, one.object_id, one.reason) == ("image", 3, image + 100, "")
        assert one.hit == grasp_match(top1, truths)
        assert one.hit_at_5 == any(grasp_match(g.corners, truths) for g in found.grasps)
        assert one.oracle == (top1[:, 0].mean() < width / 2)
        np.testing.assert_array_equal(one.corners, top1)
        for name in ("hit", "hit_at_5", "covered", "reason", "oracle", "n_candidates"):
            assert getattr(joint, name) == getattr(one, name), name
        np.testing.assert_array_equal(joint.corners, one.corners)
        assert joint.score == pytest.approx(one.score, rel=1e-5, abs=1e-6)
    with pytest.raises(ValueError, match="batch_images must be >= 1"):
        detect_fold("image", 3, scorer, images, test, settings, judge, batch_images=0)


def test_backgrounds_are_decoded_once_read_only_and_none_where_missing(tmp_path):
    from mmdelm.evaluation.detection_cv import backgrounds

    (tmp_path / "backgrounds").mkdir()
    image = np.random.default_rng(0).integers(0, 256, (6, 8, 3), dtype=np.uint8)
    assert cv2.imwrite(str(tmp_path / "backgrounds" / "pcdb_0000r.png"), image[..., ::-1])  # OpenCV writes BGR
    (tmp_path / "backgroundMapping.txt").write_text(
        "pcd0000r.png pcdb_0000r.png\npcd0001r.png pcdb_0000r.png\npcd0002r.png pcdb_0001r.png\n")
    lookup = backgrounds(tmp_path)
    first, second = lookup(0), lookup(1)
    np.testing.assert_array_equal(first, image)
    assert second is first and not first.flags.writeable  # one decode, shared, safe to share
    assert lookup(2) is None  # mapped to a file that does not exist
    assert lookup(3) is None  # not in the mapping
    assert backgrounds(tmp_path / "nowhere")(0) is None  # no mapping file: no backgrounds


def test_stack_patches_joins_the_parts_in_turn():
    rng = np.random.default_rng(3)
    parts = [CandidatePatches(rows=np.arange(n), x_rgb=rng.random((n, 12), dtype=np.float32), x_depth=None)
             for n in (3, 1, 2)]
    stacked = stack_patches(parts)
    assert stacked.rows.tolist() == [0, 1, 2, 0, 0, 1] and stacked.x_depth is None
    np.testing.assert_array_equal(stacked.x_rgb, np.concatenate([p.x_rgb for p in parts]))
    with_depth = CandidatePatches(rows=np.arange(1), x_rgb=parts[0].x_rgb[:1], x_depth=np.zeros((1, 4), np.float32))
    with pytest.raises(ValueError, match="x_depth is computed in some parts"):
        stack_patches([parts[0], with_depth])
    with pytest.raises(ValueError, match="no parts"):
        stack_patches([])


def test_detect_without_an_object_returns_no_grasps(tiny_models, caplog):
    depth, _ = box_scene(box_height_m=0.0, wall=False)
    rgb = np.full(SHAPE + (3,), 128, np.uint8)
    with caplog.at_level(logging.WARNING):
        result = detect(rgb, depth, Scorer(tiny_models["rgb"]))
    assert result.grasps == [] and result.n_candidates == 0 and "no object region" in caplog.text


def test_detect_without_a_candidate_on_the_object_returns_no_grasps(real, tiny_models, caplog):
    rgb, depth, _, _ = real
    # No 80 x 30 rectangle lies wholly on a remote control 40 px wide.
    settings = DetectionSettings(openings_px=(80,), plate_lengths_px=(30,), min_on_object=1.0)
    with caplog.at_level(logging.WARNING):
        result = detect(rgb, depth, Scorer(tiny_models["rgb"]), settings)
    assert result.grasps == [] and result.n_candidates == 0 and "no candidate" in caplog.text


def test_detect_input_errors_name_the_problem(real, tiny_models):
    rgb, depth, _, _ = real
    scorer = Scorer(tiny_models["rgb"])
    holes = depth.copy()
    holes[10, 10] = np.nan
    with pytest.raises(ValueError, match="1 missing pixels.*fill_missing_depth"):
        detect(rgb, holes, scorer)
    with pytest.raises(ValueError, match=r"depth is \(480, 320\).*\(480, 640\)"):
        detect(rgb, depth[:, :320], scorer)
    with pytest.raises(ValueError, match="uint8"):
        detect(rgb.astype(np.float32), depth, scorer)
    with pytest.raises(ValueError, match="top_k"):
        detect(rgb, depth, scorer, top_k=0)


# ---------------------------------------------------------------------------------------------
# issue 18: every image with an object gets a region; candidates cover the labelled widths


def test_region_keeps_an_object_whose_colour_equals_the_background():
    depth, truth = box_scene()
    rgb = np.full(SHAPE + (3,), 200, np.uint8)
    region = object_region(depth, DetectionSettings(), rgb, rgb.copy())
    assert iou(region, truth) > 0.95


def test_colour_confirms_components_and_removes_no_pixel_of_one():
    depth, truth = box_scene()
    depth[300:370, 30:150] -= 0.05  # a larger object of the table's colour, left of the box
    rgb = np.full(SHAPE + (3,), 200, np.uint8)
    background = rgb.copy()
    left = truth & (np.arange(SHAPE[1])[None, :] < np.median(np.nonzero(truth)[1]))
    rgb[left] = (30, 60, 90)  # only the left half of the box differs from the empty scene
    region = object_region(depth, DetectionSettings(), rgb, background)
    # The box (confirmed by colour) wins over the larger unconfirmed one, and stays whole.
    assert iou(region, truth) > 0.95
    assert iou(object_region(depth), truth) == 0  # by depth alone, the larger one


def test_region_finds_an_object_lower_than_min_height_by_its_colour():
    depth, truth = box_scene(box_height_m=0.002)
    assert DetectionSettings().min_height_m > 0.002 and not object_region(depth).any()
    rgb = np.full(SHAPE + (3,), 200, np.uint8)
    background = rgb.copy()
    rgb[truth] = (30, 60, 90)
    rgb[350:400, 100:200] = (30, 60, 90)  # a flat paper on the table: colour alone is no object
    depth[350:400, 100:200] += 0.002  # (slightly below the table's surface)
    assert iou(object_region(depth, DetectionSettings(), rgb, background), truth) > 0.8


def test_region_finds_a_300_pixel_object_of_which_colour_confirms_a_third():
    depth, _ = box_scene(box_height_m=0.0, wall=False)
    truth = np.zeros(SHAPE, bool)
    truth[200:215, 300:320] = True  # 300 px, 3 cm high
    depth[truth] -= 0.03
    rgb = np.full(SHAPE + (3,), 200, np.uint8)
    background = rgb.copy()
    rgb[200:205, 300:320] = (30, 60, 90)  # its other pixels look like the empty table
    assert iou(object_region(depth, DetectionSettings(), rgb, background), truth) > 0.8


def test_region_finds_a_thin_object_whose_depth_the_opening_removes():
    depth, _ = box_scene(box_height_m=0.0, wall=False)
    truth = np.zeros(SHAPE, bool)
    truth[200:210, 300:340] = True  # 400 px, 10 px across ...
    speckled = truth & (np.add.outer(np.arange(SHAPE[0]), np.arange(SHAPE[1])) % 2 == 0)
    depth[speckled] -= 0.03  # ... of which every other pixel has its depth
    region = object_region(depth)
    assert not (region & ~truth).any() and region.sum() == speckled.sum()


def test_openings_cover_the_labelled_widths():
    settings = DetectionSettings()
    assert settings.with_openings_for(np.array([25.0, 70.0, 133.0])).openings_px == (20, 40, 60, 80, 100, 120, 140)
    assert settings.with_openings_for(np.array([64.0])).openings_px == (60, 80)
    fixed = DetectionSettings(openings_from_training=False)
    assert fixed.with_openings_for(np.array([200.0])) == fixed
    with pytest.raises(ValueError, match="no labelled positive rectangles"):
        settings.with_openings_for(np.zeros(0))


def test_detect_says_why_there_is_no_grasp(real, depth_scorer):
    rgb, depth, _, _ = real
    flat, _ = box_scene(box_height_m=0.0, wall=False)
    nothing = detect(np.full(SHAPE + (3,), 128, np.uint8), flat, depth_scorer)
    assert (nothing.grasps, nothing.reason, nothing.candidates) == ([], "no region", None)
    tight = DetectionSettings(openings_px=(80,), plate_lengths_px=(30,), min_on_object=1.0)
    none = detect(rgb, depth, depth_scorer, tight)
    assert none.grasps == [] and none.reason == "no candidate" and len(none.candidates) == 0
    found = detect(rgb, depth, depth_scorer, dataclasses.replace(DetectionSettings(), angles_deg=(0.0,)))
    assert found.grasps and found.reason == "" and len(found.candidates) == found.n_candidates > 0



@pytest.fixture(scope="module")
def depth_scorer(real) -> Scorer:
    """A tiny depth-only DeepELM fitted on pcd0100's positives and copies of them moved off the object."""
    from mmdelm.models.spec import ModelSpec

    rgb, depth, positives, _ = real
    corners = np.concatenate([positives, positives + np.array([150.0, 0.0])])
    x = np.stack([extract_patch(rgb_to_yuv(rgb), depth, c, PatchSettings())[1] for c in corners])
    y = np.r_[np.ones(len(positives), int), np.zeros(len(positives), int)]
    spec = ModelSpec("depth", "mmdelm.models.DeepELM", ("depth",), {"n_hidden": 16, "n_layers": 1, "random_state": 0})
    return Scorer(ScoringModel(spec.build().fit(x, y), spec))


def test_a_region_smaller_than_every_rectangle_still_has_candidates(depth_scorer):
    depth, _ = box_scene(box_height_m=0.0, wall=False)
    depth[200:207, 300:307] -= 0.03  # 49 px, a sixth of the smallest 20 x 15 px rectangle
    rgb = np.full(SHAPE + (3,), 128, np.uint8)
    settings = DetectionSettings(min_component_px=40)
    found = detect(rgb, depth, depth_scorer, settings)
    share = 0.5 * found.region.sum() / 300  # each holds half the region, or more
    assert found.reason == "" and found.grasps and (found.candidates.on_object >= share - 1e-9).all()
    assert found.candidates.on_object.max() < settings.min_on_object
