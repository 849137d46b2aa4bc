"""Seconds and flops of the model kernels, phase by phase (for benchmarks and the stages'
metrics; off unless a :func:`profile` block is active).

The kernels (:mod:`mmdelm.models.linalg`, :mod:`mmdelm.models.elm`) report each phase with
``t0 = tic()`` ... ``toc(phase, t0, flops)``; both cost nothing outside a :func:`profile` block.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager

import numpy as np

__all__ = ["profile", "executed_gflop", "sgemm_peak", "tic", "toc"]

_PROFILE: dict[str, list[float]] | None = None


@contextmanager
def profile() -> Iterator[dict[str, list[float]]]:
    """Collect ``{phase: [seconds, flops, calls]}`` of the kernels run inside the block.

    Phases: ``"weights"`` (drawing and orthonormalising random weights), ``"projection"``
    (``g(X A + b)``: GEMM + activation, also the ELM-AE update), ``"gram"`` (``H^T H`` and the
    right-hand sides ``H^T T``, Procrustes ``M = H^T T``), ``"solve"`` (Cholesky, triangular
    solves, condition estimate, fallbacks) and ``"polar"`` (the polar factor). Flops are the
    analytic counts of the operations actually run (one multiply-add = 2). Not thread-safe:
    profile one fit at a time.
    """
    global _PROFILE
    outer, _PROFILE = _PROFILE, {}
    try:
        yield _PROFILE
    finally:
        _PROFILE = outer


def executed_gflop(phases: Mapping[str, Sequence[float]]) -> float:
    """Total GFLOP of a :func:`profile` record: its phases, without their ``"a/b"`` parts (which
    their phase already counts)."""
    return sum(float(rec[1]) for name, rec in phases.items() if "/" not in name) / 1e9


def tic() -> float:
    """Start of a phase (``time.perf_counter()`` inside a :func:`profile` block, else 0)."""
    return time.perf_counter() if _PROFILE is not None else 0.0


def toc(phase: str, t0: float, flops: float) -> None:
    """Add the seconds since ``t0`` (from :func:`tic`), ``flops`` and one call to ``phase``."""
    if _PROFILE is not None:
        rec = _PROFILE.setdefault(phase, [0.0, 0.0, 0])
        rec[0] += time.perf_counter() - t0
        rec[1] += flops
        rec[2] += 1


def sgemm_peak(n: int = 2000, repeats: int = 3) -> float:
    """Best float32 GFLOP/s of an ``n`` x ``n`` matrix product in this process: the anchor that
    the stages' and benchmarks' own GFLOP/s are read against (these shared machines' peak moves
    by 20 %, and with the BLAS kernel chosen)."""
    a = np.random.default_rng(0).standard_normal((n, n)).astype(np.float32)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        a @ a
        best = min(best, time.perf_counter() - start)
    return 2 * n**3 / best / 1e9
