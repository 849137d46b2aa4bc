"""The detection ranker (mmdelm.detection.ranker): labelling candidates by the labelled rectangles,
mining them from an image with the detector's own steps, fitting, and scoring beside the
recognition model."""

from __future__ import annotations

import numpy as np
import pytest

from mmdelm.data.cornell import find_samples, load_sample
from mmdelm.detection import DetectionSettings, Scorer, ScoringModel, detect
from mmdelm.detection.candidates import CandidatePatches
from mmdelm.detection.detector import final_rows, propose
from mmdelm.detection.ranker import (
    MinedCandidates,
    RankerSettings,
    best_overlap,
    candidate_labels,
    fit_ranker,
    mine_image,
    mined_images,
    ranker_settings,
)
from mmdelm.evaluation.detection import grasp_match
from mmdelm.features.patches import PatchSettings
from mmdelm.geometry import rectangle_corners, rectangle_iou
from mmdelm.models.spec import model_spec
from tests.helpers import REAL_DIR, small_patches

#: A coarse search of pcd0100, so that mining it takes a fraction of a second.
COARSE = DetectionSettings(angles_deg=(0.0, 45.0, 90.0, 135.0), stride_px=16, openings_px=(40, 60, 80),
                           plate_lengths_px=(20,))
DEPTH_ELM = {"_target_": "mmdelm.models.DeepELM", "inputs": ["depth"], "n_hidden": 16, "n_layers": 1,
             "random_state": 0}


@pytest.fixture(scope="module")
def pcd0100():
    sample = load_sample(next(s for s in find_samples(REAL_DIR) if s.image_id == 100), require_depth=True)
    return sample.rgb, sample.depth, sample.positives


def test_candidate_labels_by_the_overlap_with_labelled_positives():
    overlap = np.array([0.0, 0.25, 0.3, 0.45, 0.46, 1.0])
    labels = candidate_labels(overlap, RankerSettings(positive_iou=0.45, negative_iou=0.25))
    np.testing.assert_array_equal(labels, [0, 0, -1, -1, 1, 1])  # in between: left out


def test_best_overlap_is_the_metric_graded():
    truth = rectangle_corners((100.0, 100.0), 0.0, 60.0, 20.0)
    # the same; shifted by 20 px along the closing edge (IoU 40/80); turned 90 degrees (no
    # angle match, though they overlap); turned 25 degrees (within the metric's 30); far away
    cases = [(100.0, 0.0, 1.0), (120.0, 0.0, 40 / 80), (100.0, 90.0, 0.0), (100.0, 25.0, None), (400.0, 0.0, 0.0)]
    corners = np.stack([rectangle_corners((x, 100.0), np.radians(a), 60.0, 20.0) for x, a, _ in cases])
    angles = np.array([a for _, a, _ in cases])
    got = best_overlap(corners, angles, truth[None], max_angle_deg=30.0)
    assert got[0] == pytest.approx(1.0) and got[1] == pytest.approx(0.5) and got[2] == 0.0 and got[4] == 0.0
    assert got[3] == pytest.approx(rectangle_iou(corners[3], truth)) and 0 < got[3] < 1
    # graded metric: above the metric's IoU exactly where grasp_match says it matches
    rng = np.random.default_rng(0)
    random = np.stack([rectangle_corners(rng.uniform(60, 140, 2), rng.uniform(-np.pi, np.pi), rng.uniform(20, 90),
                                         rng.uniform(10, 30)) for _ in range(200)])
    random_angles = np.degrees(np.arctan2(*(random[:, 1] - random[:, 0])[:, ::-1].T))
    graded = best_overlap(random, random_angles, truth[None], max_angle_deg=30.0)
    assert [g > 0.25 for g in graded] == [grasp_match(c, truth[None]) for c in random]
    assert best_overlap(np.zeros((0, 4, 2)), np.zeros(0), truth[None], 30.0).shape == (0,)


@pytest.mark.parametrize("config, problem", [
    ({"images": 0}, "scorer.ranker.images must be an int >= 1, got 0"),
    ({"n_hidden": 2.5}, "scorer.ranker.n_hidden must be an int >= 1, got 2.5"),
    ({"weight": 2}, "scorer.ranker.weight must be a number in [0, 1], got 2"),
    ({"positive_iou": 0.2}, "negative_iou (0.25) must be below positive_iou (0.2)"),
    ({"labelled": "yes"}, "scorer.ranker.labelled = 'yes': expected true or false"),
    ({"colour": 1}, "scorer.ranker: unknown keys ['colour']"),
])
def test_bad_ranker_settings_are_one_line_naming_the_key(config, problem):
    with pytest.raises(ValueError) as info:
        ranker_settings({"ranker": config})
    assert problem in str(info.value) and "\n" not in str(info.value)


def test_no_ranker_node_is_none_and_a_full_one_round_trips():
    assert ranker_settings({"model": "mm_delm", "ranker": None}) is None
    settings = RankerSettings(images=None, labelled=True, weight=0.25)
    assert ranker_settings({"ranker": {**settings.__dict__}}) == settings
    with pytest.raises(ValueError, match="expected a mapping of ranker settings or null"):
        ranker_settings({"ranker": 3})


def test_mined_images_are_a_seeded_sample_in_id_order():
    ids = list(range(50, 0, -1))
    chosen = mined_images(ids, RankerSettings(images=10, seed=1))
    assert chosen == sorted(chosen) and len(set(chosen)) == 10 and set(chosen) <= set(ids)
    again, other_seed = (mined_images(ids, RankerSettings(images=10, seed=seed)) for seed in (1, 0))
    assert chosen == again != other_seed
    assert mined_images(ids, RankerSettings(images=None)) == sorted(ids) == mined_images(ids, RankerSettings(images=99))


def test_mining_labels_what_the_final_model_would_score_by_the_labelled_rectangles(pcd0100):
    rgb, depth, positives = pcd0100
    ranker = RankerSettings(positive_iou=0.4)
    patch_settings = PatchSettings()
    mined = mine_image(rgb, depth, positives, [], COARSE, patch_settings, ranker)
    # Independently: the detector's candidates, each labelled by brute force over the positives.
    proposal = propose(rgb, depth, COARSE)
    candidates = proposal.candidates
    rows = final_rows(proposal, [], patch_settings)
    iou = np.array([max((rectangle_iou(candidates.corners[k], t) for t in positives
                         if grasp_match(candidates.corners[k], t[None], min_iou=0.0)), default=0.0) for k in rows])
    expected = np.where(iou > 0.4, 1, np.where(iou <= 0.25, 0, -1))
    np.testing.assert_array_equal(mined.labels, expected[expected >= 0])
    assert 0 < mined.labels.sum() < len(mined)  # both kinds on the real image
    assert mined.features["rgb"].shape == (len(mined), 1728) and mined.features["depth"].shape == (len(mined), 576)


def test_mining_an_image_without_a_region_gives_nothing(pcd0100):
    rgb, depth, positives = pcd0100
    flat = np.full_like(depth, 0.7)
    mined = mine_image(rgb, flat, positives, [], COARSE, PatchSettings(), RankerSettings())
    assert len(mined) == 0 and mined.features == {}


def test_fit_ranker_needs_both_classes_and_the_labelled_rectangles_it_asks_for():
    patches = small_patches()
    spec = model_spec("depth", DEPTH_ELM)
    features = {"rgb": patches.x_rgb, "depth": patches.x_depth}
    one_class = MinedCandidates(features, np.zeros(len(patches), dtype=np.int64))
    with pytest.raises(ValueError, match=r"lack the classes \[1\] \(160 candidates\)"):
        fit_ranker(spec, [one_class], RankerSettings(n_hidden=8))
    with pytest.raises(ValueError, match="labelled is true but no labelled rectangles"):
        fit_ranker(spec, [one_class], RankerSettings(n_hidden=8, labelled=True))
    # (an image that gave nothing, as mine_image returns it, adds nothing)
    nothing = MinedCandidates({}, np.zeros(0, dtype=np.int64))
    fitted = fit_ranker(spec, [nothing, one_class], RankerSettings(n_hidden=8, labelled=True),
                        (features, patches.label))
    assert fitted.spec.params["n_hidden"] == 8 and fitted.model.n_hidden == 8
    alone = spec.replace(n_hidden=8).build().fit(np.concatenate([patches.x_depth] * 2),
                                                 np.r_[np.zeros(len(patches), int), patches.label])
    np.testing.assert_array_equal(fitted.model.decision_function(patches.x_depth),
                                  alone.decision_function(patches.x_depth))


def test_the_ranker_weighs_in_beside_the_recognition_model(pcd0100):
    rgb, depth, _ = pcd0100
    patches = small_patches()
    spec = model_spec("depth", DEPTH_ELM)
    final = ScoringModel(spec.build().fit(patches.x_depth, patches.label), spec)
    other = spec.replace(random_state=1)
    ranker = ScoringModel(other.build().fit(patches.x_depth, 1 - patches.label), other)
    features = CandidatePatches(np.arange(len(patches)), None, patches.x_depth)
    for weight in (0.0, 0.3, 1.0):
        scorer = Scorer(final, ranker=ranker, ranker_weight=weight)
        scores = [m.model.decision_function(patches.x_depth)[:, 1].astype(np.float64) for m in (final, ranker)]
        expected = (1 - weight) * scores[0] + weight * scores[1]
        np.testing.assert_allclose(scorer.rank(features), expected, rtol=1e-12)
    # Weight 0: the recognition model's ranking, grasp for grasp.
    alone = detect(rgb, depth, Scorer(final), COARSE)
    weighed = detect(rgb, depth, Scorer(final, ranker=ranker, ranker_weight=0.0), COARSE)
    assert [g.to_dict() for g in weighed.grasps] == [g.to_dict() for g in alone.grasps]
    with pytest.raises(ValueError, match=r"ranker_weight must be in \[0, 1\], got -0.5"):
        Scorer(final, ranker=ranker, ranker_weight=-0.5)


def test_the_pruning_model_weighs_in_with_its_share():
    patches = small_patches()
    spec = model_spec("depth", DEPTH_ELM)
    final, ranker, prune = (ScoringModel(spec.replace(random_state=seed).build().fit(patches.x_depth, patches.label),
                                         spec.replace(random_state=seed)) for seed in (0, 1, 2))
    features = CandidatePatches(np.arange(len(patches)), None, patches.x_depth)
    scores = [m.model.decision_function(patches.x_depth)[:, 1].astype(np.float64) for m in (final, ranker, prune)]
    three = Scorer(final, prune=prune, ranker=ranker, ranker_weight=0.5, prune_weight=0.2)
    assert [w for _, w in three.ranking_models()] == pytest.approx([0.4, 0.4, 0.2], abs=1e-15)
    np.testing.assert_allclose(three.rank(features), 0.4 * scores[0] + 0.4 * scores[1] + 0.2 * scores[2], rtol=1e-12)
    two = Scorer(final, prune=prune, prune_weight=0.25)  # no ranker: the final model keeps the rest
    np.testing.assert_allclose(two.rank(features), 0.75 * scores[0] + 0.25 * scores[2], rtol=1e-12)
    # Weight 0: the pruning model only chooses the candidates, the ranking is the two models' alone.
    np.testing.assert_array_equal(Scorer(final, prune=prune, ranker=ranker).rank(features),
                                  Scorer(final, ranker=ranker).rank(features))
    for weight, message in ((1.0, r"prune_weight must be in \[0, 1\), got 1.0"),
                            (-0.1, r"prune_weight must be in \[0, 1\), got -0.1")):
        with pytest.raises(ValueError, match=message):
            Scorer(final, prune=prune, prune_weight=weight)
    with pytest.raises(ValueError, match="no pruning model to weigh in"):
        Scorer(final, prune_weight=0.2)


def test_a_model_of_weight_zero_is_not_evaluated():
    patches = small_patches()
    depth, rgb = model_spec("depth", DEPTH_ELM), model_spec("rgb", {**DEPTH_ELM, "inputs": ["rgb"]})
    final = ScoringModel(depth.build().fit(patches.x_depth, patches.label), depth)
    ranker = ScoringModel(rgb.build().fit(patches.x_rgb, patches.label), rgb)
    no_rgb = CandidatePatches(np.arange(len(patches)), None, patches.x_depth)
    weight_0 = Scorer(final, ranker=ranker, ranker_weight=0.0)
    assert weight_0.final_inputs() == ("depth",)
    np.testing.assert_array_equal(weight_0.rank(no_rgb), Scorer(final).rank(no_rgb))  # (the ranker needs rgb)
    weight_1 = Scorer(final, ranker=ranker, ranker_weight=1.0)
    assert weight_1.final_inputs() == ("rgb",)
    with pytest.raises(ValueError, match="rgb"):
        weight_1.rank(no_rgb)
