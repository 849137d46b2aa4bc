"""The kernels' flop profile (:mod:`mmdelm.profiling`)."""

from __future__ import annotations

import numpy as np
import pytest

from mmdelm import profiling
from mmdelm.models import ELMClassifier


def test_profile_records_phases_and_flops():
    rng = np.random.default_rng(17)
    X = rng.standard_normal((300, 20))
    y = (X[:, 0] > 0).astype(int)
    with profiling.profile() as prof:
        ELMClassifier(n_hidden=50, random_state=0, dtype="float64").fit(X, y)
    assert {"weights", "projection", "gram", "solve"} <= set(prof)
    assert prof["projection"][1] == 2.0 * 300 * 20 * 50
    assert prof["gram"][1] >= 300 * 50 * 50
    assert profiling._PROFILE is None  # off again outside the block


def test_executed_gflop_counts_phases_not_their_parts():
    phases = {"polar": [1.0, 3e9, 1], "polar/lu-inverse": [0.8, 2e9, 6], "gram": [0.5, 1.5e9, 2]}
    assert profiling.executed_gflop(phases) == pytest.approx(4.5)
    assert profiling.executed_gflop({}) == 0.0
