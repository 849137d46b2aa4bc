"""The value checks and message helper shared by the estimators, the config check and the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from mmdelm.checks import check_choice, check_int, check_lam, check_real, one_line


def test_one_line_joins_every_run_of_whitespace():
    assert one_line(ValueError("a.npz:\n  array 'x'\tis missing  ")) == "a.npz: array 'x' is missing"
    assert one_line("already one line") == "already one line"


def test_check_int_takes_ints_at_or_above_the_minimum_only():
    assert check_int(np.int64(3), "k1", 1) == 3 and type(check_int(np.int64(3), "k1", 1)) is int
    for bad in (0, True, 2.5, "2"):
        with pytest.raises(ValueError, match=r"k1 must be an int >= 1, got"):
            check_int(bad, "k1", 1)


def test_check_real_check_lam_and_check_choice_name_the_value():
    assert check_real(0.5, "w", 0.0, 1.0) == 0.5
    with pytest.raises(ValueError, match="w"):
        check_real(True, "w", 0.0, 1.0)
    with pytest.raises(ValueError, match="w"):
        check_real(1.5, "w", 0.0, 1.0)
    assert check_lam(None) is None and check_lam(float("inf")) is None and check_lam(10) == 10.0
    with pytest.raises(ValueError, match="lam"):
        check_lam(-1.0)
    assert check_choice("svd", ("svd", "newton"), "method") == "svd"
    with pytest.raises(ValueError, match="method"):
        check_choice("lu", ("svd", "newton"), "method")
