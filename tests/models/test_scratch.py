"""The scratch-memory pool: reuse once an array is gone, never while it is read, the bound, and
fits that do not depend on it."""

from __future__ import annotations

import gc
import threading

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


def _address(a: np.ndarray) -> int:
    return a.__array_interface__["data"][0]


def test_a_buffer_returns_to_the_pool_when_its_array_is_gone_and_is_reused(pool):
    a = pool.take((40, 50), np.float64)
    address = _address(a)
    assert pool.held_bytes() == 0
    del a
    assert pool.held_bytes() == 40 * 50 * 8
    b = pool.take((50, 60), np.float32, order="F")  # 12,000 bytes: fits the 16,000 kept
    assert b.shape == (50, 60) and b.dtype == np.float32 and b.flags.f_contiguous and b.flags.writeable
    assert _address(b) == address and pool.held_bytes() == 0
    c = pool.take((50, 60), np.float32)  # nothing kept any more: fresh memory
    assert c.flags.c_contiguous and not np.shares_memory(b, c)


def test_take_does_not_serve_from_a_buffer_twice_the_size_or_more(pool):
    del_me = pool.take((1000,), np.float64)
    address = _address(del_me)
    del del_me
    assert _address(pool.take((500,), np.float64)) != address  # 4,000 bytes from the 8,000 kept: fresh
    assert pool.held_bytes() == 8000 + 4000  # (the fresh one is back too)
    assert _address(pool.take((1001,), np.float64)) != address  # larger than the kept one: fresh
    assert _address(pool.take((1000,), np.float64)) == address


def test_memory_something_still_reads_is_never_reused(pool):
    a = pool.take((30, 30), np.float64)
    view = a.T[2:]  # a view of a view
    alias = a
    del a
    assert pool.held_bytes() == 0
    del alias
    assert pool.held_bytes() == 0  # the view still reads it
    view[:] = 7.0
    assert not np.shares_memory(pool.take((30, 30), np.float64), view)
    del view
    assert pool.held_bytes() == 2 * 30 * 30 * 8
    b = pool.take((900,), np.float64)
    kept = {"x": b}
    del b
    assert pool.held_bytes() == 30 * 30 * 8  # held by a container
    kept.clear()
    assert pool.held_bytes() == 2 * 30 * 30 * 8


def test_small_arrays_are_left_to_malloc(monkeypatch):
    scratch.clear()
    monkeypatch.setattr(scratch, "MIN_BYTES", 1 << 16)
    small = scratch.take(((1 << 13) - 1,), np.float64)  # one float64 below the threshold
    assert small.flags.owndata
    del small
    assert scratch.held_bytes() == 0


def test_the_pool_keeps_at_most_max_bytes_dropping_the_least_recent(pool, monkeypatch):
    monkeypatch.setattr(scratch, "MAX_BYTES", 2500)
    arrays = [pool.take((n,), np.float64) for n in (100, 110, 120)]  # 800, 880, 960 bytes
    addresses = [_address(a) for a in arrays]
    for i in range(3):
        arrays[i] = None  # the 800 first
    assert pool.held_bytes() == 880 + 960
    assert _address(pool.take((100,), np.float64)) == addresses[1]  # the smallest that fits
    pool.clear()
    assert pool.held_bytes() == 0


def test_a_buffer_freed_by_the_garbage_collector_inside_take_does_not_deadlock(pool):
    """The collector can run while take holds the pool's lock; the finaliser then must not wait
    for that lock."""
    cycle: list = [pool.take((100,), np.float64)]
    cycle.append(cycle)
    del cycle

    def collect_under_the_lock() -> None:
        with scratch._LOCK:
            gc.collect()

    worker = threading.Thread(target=collect_under_the_lock, daemon=True)
    worker.start()
    worker.join(timeout=30)
    assert not worker.is_alive()
    assert pool.held_bytes() == 800


def _poison(copies: int = 3) -> None:
    """Fill the pool with NaN buffers of 256 B to 4 MiB in steps of sqrt(2), ``copies`` of each:
    every take of this test's sizes then gets NaN memory (a buffer in [n, 2n) exists for any n)."""
    held = []
    for nbytes in np.unique(np.round(2.0 ** np.arange(8, 22.5, 0.5))).astype(int):
        for _ in range(copies):
            held.append(scratch.take((nbytes // 8,), np.float64))
            held[-1][:] = np.nan
    del held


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
