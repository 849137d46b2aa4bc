"""The hidden-nodes-against-training-samples analysis: the object subset and the figure's data."""

from __future__ import annotations

import numpy as np
import pandas as pd

from mmdelm.evaluation.regime import object_subset, train_rows_per_fold
from mmdelm.report.figures.regime import figure_regime, regime_curves, regime_paragraph
from tests.helpers import small_patches


def test_object_subset_keeps_whole_objects_deterministically():
    patches = small_patches(160)  # 20 objects of 8 rectangles
    small = object_subset(patches, 0.25, seed=1)
    objects = np.unique(small.object_id)
    assert objects.size == 5
    assert len(small) == int(np.isin(patches.object_id, objects).sum())  # every rectangle of each
    again = object_subset(patches, 0.25, seed=1)
    np.testing.assert_array_equal(small.x_rgb, again.x_rgb)
    assert not np.array_equal(np.unique(object_subset(patches, 0.25, seed=2).object_id), objects)
    assert train_rows_per_fold(8000, 5) == 6400 and train_rows_per_fold(1942, 5) == 1554


def _rows(n_train: int, accuracies: list[float]) -> pd.DataFrame:
    lams = [1.0, 1e4, 1e10]
    return pd.DataFrame([
        {"model": "mm_delm", "n_hidden": 2000, "lambda": lam, "lambda_ae": lam, "split": "image", "fold": f,
         "accuracy": acc, "fit_seconds": 1.0, "predict_seconds": 0.1, "train_rectangles": n_train}
        for lam, acc in zip(lams, accuracies) for f in range(2)
    ])


def test_regime_curves_pair_the_full_sweep_with_the_subset():
    sweep = pd.concat([_rows(6400, [0.84, 0.84, 0.84]), _rows(6400, [0.8, 0.8, 0.8]).assign(n_hidden=1000)])
    regime = _rows(1554, [0.84, 0.67, 0.62])
    (full_label, full), (small_label, small) = regime_curves(sweep, regime, 6400)
    assert "N = 6400" in full_label and "n_h / N = 0.31" in full_label
    assert "N = 1554" in small_label and "n_h / N = 1.29" in small_label
    np.testing.assert_allclose(full["accuracy_mean"], [84, 84, 84])  # n_h = 1000 rows left out
    np.testing.assert_allclose(small["accuracy_mean"], [84, 67, 62])
    text = regime_paragraph(sweep, regime, 6400)
    assert "from 84.00 % at lambda = 1 to 62.00 % at lambda = 1e+10" in text
    assert len(figure_regime(sweep, regime, 6400).axes[0].lines) >= 2
