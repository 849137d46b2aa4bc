"""A small thread pool for the memory-bound elementwise passes (activation, Newton updates,
Gaussian draws); BLAS has its own threads. Callers split their work so that the result never
depends on the number of threads, and call these through the module (``threads.n_threads()``),
so that a test sets the thread count in one place."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

__all__ = ["n_threads", "parallel", "spans"]


def n_threads() -> int:
    """Threads for elementwise passes: the CPUs this process may use, capped by
    ``MMDELM_NUM_THREADS``, else ``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS`` when set (a
    process told to use one core, e.g. a worker of a parallel sweep, stays on one)."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    for var in ("MMDELM_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        v = os.environ.get(var, "").strip()
        if v.isdigit() and int(v) > 0:
            n = min(n, int(v))
            break
    return max(1, min(n, 16))


_POOL: ThreadPoolExecutor | None = None
_POOL_KEY: tuple[int, int] | None = None
_POOL_LOCK = threading.Lock()


def parallel(fn: Callable[..., Any], tasks: Sequence[tuple]) -> list[Any]:
    """``[fn(*t) for t in tasks]``, run on a shared thread pool (numpy releases the GIL in its
    loops); rebuilt after a fork or when the thread count changes. ``fn`` must not call
    ``parallel`` itself."""
    if len(tasks) <= 1:
        return [fn(*t) for t in tasks]
    global _POOL, _POOL_KEY
    key = (os.getpid(), n_threads())
    with _POOL_LOCK:
        if _POOL is None or _POOL_KEY != key:
            _POOL = ThreadPoolExecutor(max_workers=key[1], thread_name_prefix="mmdelm-elementwise")
            _POOL_KEY = key
        pool = _POOL
    futures = [pool.submit(fn, *t) for t in tasks]
    return [f.result() for f in futures]


def spans(n: int, parts: int, align: int = 1) -> list[tuple[int, int]]:
    """``[0, n)`` cut into at most ``parts`` contiguous spans (boundaries multiples of ``align``)."""
    step = -(-n // max(1, parts))
    step = -(-step // align) * align
    return [(a, min(a + step, n)) for a in range(0, n, step)] if n > 0 else []

