"""The regime the experiment runs in: hidden nodes against training samples.

An ELM-AE layer with ``n_h`` nodes fitted on ``N`` training rows is underdetermined when
``n_h > N``: with lambda large (little regularisation) its output weights interpolate the
training rows, and the codes of the test rows degrade. The paper's Cornell set gives about
6,400 training rectangles per fold (5-fold), so n_h <= 5000 stays below N; a quarter of it
(about 1,550) does not. To show this on the same data distribution, the patch set is cut down
to a random fraction of its objects (all their images, as a smaller data set would be) and the
lambda sweep at one n_h is run on both.
"""

from __future__ import annotations

import numpy as np

from mmdelm.features.dataset import PatchSet


def object_subset(patches: PatchSet, fraction: float, seed: int) -> PatchSet:
    """The rectangles of ``round(fraction * n_objects)`` objects drawn at random (seed ``seed``)."""
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    objects = np.unique(patches.object_id)
    n = max(2, int(round(fraction * objects.size)))
    chosen = np.random.default_rng(seed).choice(objects, size=min(n, objects.size), replace=False)
    return patches.subset(np.flatnonzero(np.isin(patches.object_id, chosen)))


def train_rows_per_fold(n_rectangles: int, n_folds: int) -> int:
    """Training rectangles of one fold of a k-fold cross-validation (about ``N (k-1)/k``)."""
    return int(round(n_rectangles * (n_folds - 1) / n_folds))
