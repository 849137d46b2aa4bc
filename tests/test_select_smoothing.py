"""benchmarks/select_smoothing.py's hold-out: whole training objects, a seeded share of them."""

import numpy as np

from benchmarks.select_smoothing import held_out_rows
from tests.helpers import small_patches


def test_the_held_out_rows_are_whole_objects_of_the_training_rows():
    patches = small_patches(160)  # 40 images of 4 rectangles, two images per object: 20 objects
    train = np.arange(20, 160)  # the training rows: 18 objects
    kept, held = held_out_rows(patches, train, 0.2, seed=3)
    assert np.array_equal(np.sort(np.concatenate([kept, held])), train)  # a partition of train
    held_objects = set(patches.object_id[held].tolist())
    assert not held_objects & set(patches.object_id[kept].tolist())  # no object on both sides
    assert len(held_objects) == round(0.2 * len(np.unique(patches.object_id[train])))
    assert held_objects <= set(patches.object_id[train].tolist())
    again, _ = held_out_rows(patches, train, 0.2, seed=3)
    other, _ = held_out_rows(patches, train, 0.2, seed=4)
    assert np.array_equal(again, kept) and not np.array_equal(other, kept)  # seeded
