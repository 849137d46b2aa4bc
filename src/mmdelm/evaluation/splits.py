"""Grouped k-fold cross-validation: image-wise and object-wise splits of Lenz et al. 2015.

A fold assignment is an (N,) int array: rectangle i is tested in fold ``folds[i]`` and used for
training in every other fold. All rectangles of one group (image or object) share a fold.
"""

from __future__ import annotations

import os

import numpy as np

from mmdelm.config import SPLIT_KINDS
from mmdelm.io import write_npz


def group_kfold(
    groups: np.ndarray, labels: np.ndarray, n_folds: int = 5, seed: int = 0, max_tries: int = 100
) -> np.ndarray:
    """Assign whole groups to ``n_folds`` folds of near-equal size, every fold holding both classes.

    Groups are visited largest first (ties in seeded random order), each going to the currently
    smallest fold (greedy balancing, ties broken at random). If a fold ends up with a single
    class, another seeded order is tried, up to ``max_tries`` times.
    ``groups``, ``labels``: (N,) arrays. Returns (N,) int64 fold indices in [0, n_folds).
    """
    groups = np.asarray(groups)
    labels = np.asarray(labels)
    if groups.shape != labels.shape or groups.ndim != 1:
        raise ValueError(f"groups {groups.shape} and labels {labels.shape} must be equal 1-D shapes")
    unique, inverse, counts = np.unique(groups, return_inverse=True, return_counts=True)
    if n_folds < 2:
        raise ValueError(f"n_folds must be >= 2, got {n_folds}")
    if unique.size < n_folds:
        raise ValueError(f"{unique.size} groups cannot fill {n_folds} folds")
    classes = np.unique(labels)
    rng = np.random.default_rng(seed)
    for _ in range(max_tries):
        order = rng.permutation(unique.size)
        # Stable sort by decreasing size keeps the random order among equal sizes.
        order = order[np.argsort(-counts[order], kind="stable")]
        fold_of_group = np.empty(unique.size, dtype=np.int64)
        fold_sizes = np.zeros(n_folds, dtype=np.int64)
        for g in order:
            fold = int(np.argmin(fold_sizes + rng.random(n_folds) * 1e-3))
            fold_of_group[g] = fold
            fold_sizes[fold] += counts[g]
        folds = fold_of_group[inverse]
        if all(np.unique(labels[folds == f]).size == classes.size for f in range(n_folds)):
            return folds
    raise ValueError(f"no assignment of {unique.size} groups to {n_folds} folds has both classes in every fold")


def make_splits(
    image_id: np.ndarray, object_id: np.ndarray, labels: np.ndarray, n_folds: int = 5, seed: int = 0
) -> dict[str, np.ndarray]:
    """Image-wise and object-wise fold assignments, keyed by split kind."""
    return {
        "image": group_kfold(image_id, labels, n_folds, seed),
        "object": group_kfold(object_id, labels, n_folds, seed),
    }


def save_splits(path: str | os.PathLike[str], splits: dict[str, np.ndarray]) -> None:
    """Write fold assignments to one ``.npz`` atomically."""
    write_npz(path, **splits)


def load_splits(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read fold assignments written by :func:`save_splits`."""
    with np.load(path, allow_pickle=False) as data:
        missing = set(SPLIT_KINDS) - set(data.files)
        if missing:
            raise ValueError(f"{path}: not a splits artifact (missing {sorted(missing)})")
        return {k: data[k] for k in SPLIT_KINDS}


def fold_indices(folds: np.ndarray, fold: int) -> tuple[np.ndarray, np.ndarray]:
    """(train indices, test indices) of one fold."""
    test = folds == fold
    return np.flatnonzero(~test), np.flatnonzero(test)
