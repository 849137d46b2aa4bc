"""Grouped k-fold: no group in two folds, both classes per fold, balanced, deterministic."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmdelm.evaluation.splits import fold_indices, group_kfold, load_splits, make_splits, save_splits


def random_groups(seed: int, n_groups: int = 40):
    rng = np.random.default_rng(seed)
    sizes = rng.integers(2, 14, n_groups)
    groups = np.repeat(np.arange(n_groups), sizes)
    labels = (rng.random(groups.size) < 0.64).astype(int)
    return groups, labels


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n_folds=st.integers(2, 8))
def test_groups_never_straddle_folds_and_every_fold_has_both_classes(seed, n_folds):
    groups, labels = random_groups(seed)
    folds = group_kfold(groups, labels, n_folds, seed)
    assert folds.shape == groups.shape and set(np.unique(folds)) == set(range(n_folds))
    for g in np.unique(groups):
        assert np.unique(folds[groups == g]).size == 1
    for f in range(n_folds):
        assert set(labels[folds == f]) == {0, 1}


def test_folds_are_balanced_and_deterministic():
    groups, labels = random_groups(3, n_groups=200)
    folds = group_kfold(groups, labels, 5, seed=7)
    sizes = np.bincount(folds)
    assert sizes.max() - sizes.min() <= 13  # at most one group's size apart
    assert np.array_equal(folds, group_kfold(groups, labels, 5, seed=7))
    assert not np.array_equal(folds, group_kfold(groups, labels, 5, seed=8))


def test_too_few_groups_and_single_class_folds_are_errors():
    with pytest.raises(ValueError, match="cannot fill"):
        group_kfold(np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1]), 3)
    # Each group has one class only and there are as many groups as folds: impossible.
    with pytest.raises(ValueError, match="both classes"):
        group_kfold(np.array([0, 1, 2]), np.array([1, 1, 0]), 3)


def test_make_splits_round_trip(tmp_path):
    groups, labels = random_groups(5)
    objects = groups // 3
    splits = make_splits(groups, objects, labels, 4, 0)
    save_splits(tmp_path / "s.npz", splits)
    loaded = load_splits(tmp_path / "s.npz")
    assert all(np.array_equal(loaded[k], splits[k]) for k in ("image", "object"))
    train, test = fold_indices(loaded["object"], 0)
    assert np.intersect1d(objects[train], objects[test]).size == 0
    assert train.size + test.size == groups.size
