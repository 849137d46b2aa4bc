"""The logistic sigmoid of the hidden layers, in place, in cache-sized blocks on the
:mod:`~mmdelm.models.linalg.threads` pool (the result does not depend on the blocking)."""

from __future__ import annotations

import numpy as np

from . import threads

__all__ = ["sigmoid_", "bias_sigmoid_"]


#: elementwise work is done in blocks of about this many bytes (they stay in the L2 cache)
_BLOCK_BYTES = 1 << 20
#: arrays with fewer elements than this are processed by the calling thread alone
_PARALLEL_MIN = 1 << 18


def _sigmoid_block(Z: np.ndarray, b: np.ndarray | None) -> None:
    """``g(Z + b)`` in place by five elementwise passes (``b`` broadcast against ``Z``; None: no
    bias): the same operations in the same order for a block and for a whole array."""
    half = Z.dtype.type(0.5)
    if b is not None:
        Z += b
    Z *= half
    np.tanh(Z, out=Z)
    Z *= half
    Z += half


def _sigmoid_rows(Z: np.ndarray, b: np.ndarray | None, r0: int, r1: int, rb: int) -> None:
    """``g(Z[r0:r1] + b)`` in place, ``rb`` rows at a time; ``b`` is a row ``(L,)`` or a column
    ``(N, 1)`` (sliced with the rows)."""
    column = b is not None and b.ndim == 2
    for i in range(r0, r1, rb):
        j = min(i + rb, r1)
        _sigmoid_block(Z[i:j], b[i:j] if column else b)


def bias_sigmoid_(Z: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """``g(Z + b)`` in place (``b`` added to every row of the 2-D ``Z``; None: no bias), the
    logistic sigmoid ``g`` computed as ``0.5 tanh(z/2) + 0.5``: numpy's SIMD ``tanh``, twice as
    fast as ``scipy.special.expit`` for float32, no overflow, exact limits 0 and 1; the error is
    absolute, ~eps, not relative, for outputs near 0.

    The five elementwise operations run on cache-sized row blocks (one trip through memory
    instead of five), the blocks shared by the available cores. Every element goes through the
    same operations in the same order whatever the blocking, so the result does not depend on
    the number of threads or on the array's size or memory order.
    """
    if b is not None and (Z.ndim != 2 or b.shape != (Z.shape[1],)):
        raise ValueError(f"bias of shape {b.shape} does not match an array of shape {Z.shape}")
    if Z.ndim == 2 and Z.flags.c_contiguous:
        Z2, b2 = Z, b
    elif Z.ndim == 2 and Z.flags.f_contiguous:
        Z2, b2 = Z.T, (None if b is None else b[:, None])  # the bias runs down the rows of Z^T
    elif Z.ndim == 1 and Z.flags.c_contiguous:
        Z2, b2 = Z[None, :], None
    else:  # anything else (a non-contiguous view, a scalar): plain passes
        _sigmoid_block(Z, b)
        return Z
    n_rows, row = Z2.shape
    rb = max(1, _BLOCK_BYTES // max(1, row * Z2.itemsize))
    if Z2.size < _PARALLEL_MIN or n_rows < 2 * rb:
        _sigmoid_rows(Z2, b2, 0, n_rows, rb)
    else:
        threads.parallel(_sigmoid_rows, [(Z2, b2, r0, r1, rb) for r0, r1 in threads.spans(n_rows, threads.n_threads(), rb)])
    return Z


def sigmoid_(Z: np.ndarray) -> np.ndarray:
    """Logistic sigmoid in place (:func:`bias_sigmoid_` without a bias)."""
    return bias_sigmoid_(Z)

