"""The scratch-memory pool: reuse, refusals, the bound, and fits that do not depend on it."""

from __future__ import annotations

import numpy as np
import pytest

from mmdelm.models import MMDELM, ELMAEStack, ELMClassifier, polar_factor, scratch


@pytest.fixture
def pool(monkeypatch):
    """An empty pool that takes every array, however small."""
    scratch.clear()
    monkeypatch.setattr(scratch, "MIN_BYTES", 0)
    yield scratch
    scratch.clear()


def test_take_reuses_a_given_buffer_of_a_fitting_size(pool):
    a = np.ones((40, 50), dtype=np.float64)
    address = a.__array_interface__["data"][0]
    pool.give(a)
    del a
    assert pool.held_bytes() == 40 * 50 * 8
    b = pool.take((50, 60), np.float32, order="F")  # 12,000 bytes: fits the 16,000 kept
    assert b.shape == (50, 60) and b.dtype == np.float32 and b.flags.f_contiguous
    assert b.__array_interface__["data"][0] == address and pool.held_bytes() == 0
    c = pool.take((50, 60), np.float32)  # nothing kept any more: fresh memory
    assert c.flags.c_contiguous and not np.shares_memory(b, c)


def test_take_does_not_serve_from_a_buffer_twice_the_size_or_more(pool):
    pool.give(np.ones(1000))
    assert pool.take((500,), np.float64).base is None  # 4,000 bytes from the 8,000 kept: fresh
    assert pool.held_bytes() == 8000
    assert pool.take((1001,), np.float64).base is None  # larger than the kept one: fresh
    assert pool.held_bytes() == 8000


def test_give_leaves_alone_what_something_else_still_reads(pool):
    a = np.ones((30, 30))
    alias = a
    pool.give(a)  # a second name
    assert pool.held_bytes() == 0
    del alias
    view = a[:5]
    pool.give(a)  # a live view
    assert pool.held_bytes() == 0
    del view
    rows = a[:10]
    pool.give(rows)  # a view whose owner has another name (a)
    assert pool.held_bytes() == 0
    b = np.ones(900)
    kept = {"x": b}
    pool.give(b)  # also held by a container
    assert pool.held_bytes() == 0
    readonly = np.ones(900)
    readonly.flags.writeable = False
    pool.give(readonly)
    foreign = np.frombuffer(bytearray(8 * 900), dtype=np.float64)  # memory numpy does not own
    pool.give(foreign)
    assert pool.held_bytes() == 0
    del rows
    pool.give(a)  # now the caller's one name: kept
    assert pool.held_bytes() == 30 * 30 * 8


def test_small_arrays_are_left_to_malloc(monkeypatch):
    scratch.clear()
    monkeypatch.setattr(scratch, "MIN_BYTES", 1 << 16)
    small = np.ones((1 << 13) - 1)  # one float64 below the threshold
    scratch.give(small)
    assert scratch.held_bytes() == 0
    assert scratch.take(small.shape, np.float64).base is None


def test_the_pool_keeps_at_most_max_bytes_dropping_the_least_recent(pool, monkeypatch):
    monkeypatch.setattr(scratch, "MAX_BYTES", 2500)
    for n in (100, 110, 120):  # 800, 880, 960 bytes
        pool.give(np.ones(n))
    assert pool.held_bytes() == 880 + 960
    assert pool.take((100,), np.float64).base.nbytes == 880  # the smallest that fits
    pool.clear()
    assert pool.held_bytes() == 0


def _poison(copies: int = 3) -> None:
    """Fill the pool with NaN buffers of 256 B to 4 MiB in steps of sqrt(2), ``copies`` of each:
    every take of this test's sizes then gets NaN memory (a buffer in [n, 2n) exists for any n)."""
    for nbytes in np.unique(np.round(2.0 ** np.arange(8, 22.5, 0.5))).astype(int):
        for _ in range(copies):
            scratch.give(np.full(nbytes // 8, np.nan))


@pytest.mark.parametrize("kind", ["elm", "stack", "mmdelm"])
def test_fits_are_the_same_bit_for_bit_on_reused_nan_filled_memory(pool, kind):
    """Every buffer taken is written before it is read: a pool full of NaN changes nothing."""
    rng = np.random.default_rng(0)
    xa = rng.standard_normal((300, 40)).astype(np.float32)
    xb = rng.standard_normal((300, 12)).astype(np.float32)
    y = (xa[:, 0] + xb[:, 0] > 0).astype(int)

    def fit():
        if kind == "elm":
            m = ELMClassifier(n_hidden=64, random_state=1).fit(xa, y)
            return [m.readout_.coef_, m.decision_function(xa)]
        if kind == "stack":
            s = ELMAEStack((40, 40, 30), random_state=1, name="rgb")
            return [s.fit_transform(xa), *(layer.W_ for layer in s.layers_)]
        m = MMDELM(n_hidden=48, k1=2, k2=2, random_state=1).fit([xa, xb], y)
        return [m.decision_function([xa, xb]), m.readout_.coef_]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(scratch, "MAX_BYTES", 0)  # no reuse at all
        clean = [np.array(r) for r in fit()]
    for _ in range(2):
        _poison()
        again = fit()
        for c, r in zip(clean, again):
            np.testing.assert_array_equal(c, r)


def test_polar_newton_on_reused_nan_filled_memory(pool):
    n = 300  # above POLAR_SVD_MAX_N: the Newton iteration and its buffers
    rng = np.random.default_rng(3)
    M = (rng.standard_normal((n, n)) @ np.diag(np.logspace(0, 4, n))).astype(np.float32)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(scratch, "MAX_BYTES", 0)
        clean = polar_factor(M.copy(), method="newton")[0]
    _poison(6)
    again = polar_factor(M.copy(), method="newton")[0]
    np.testing.assert_array_equal(clean, again)
