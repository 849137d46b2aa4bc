"""Householder reflectors in blocks: the unit lower trapezoidal ``V`` and the UT transform
``I - V T V^T`` of ``k`` reflectors (Puglisi 1992; Joffrain et al. 2006), applied by GEMMs (the
polar factor's subspace split) or accumulated into a Q factor (the random orthonormal weights)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas

from .. import scratch

__all__ = ["unit_lower", "ut_factor", "ut_apply", "householder_q"]


def unit_lower(R: np.ndarray) -> np.ndarray:
    """The Householder vectors below the diagonal of ``R`` (``n x k``) as an explicit unit lower
    trapezoidal F-ordered matrix."""
    V = np.array(R, order="F")
    for c in range(V.shape[1]):
        V[:c, c] = 0
        V[c, c] = 1
    return V


def ut_factor(V: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``T^{-1} = striu(V^T V) + diag(1/tau)`` of the UT transform: ``H_0 ... H_{k-1} = I - V T V^T``
    with ``T = (T^{-1})^{-1}`` upper triangular (Puglisi 1992; Joffrain et al. 2006)."""
    syrk = blas.get_blas_funcs("syrk", (V,))
    Tinv = syrk(1.0, V, trans=1)  # upper triangle of V^T V (the lower one is zero)
    Tinv.flat[:: V.shape[1] + 1] = 1.0 / tau
    return Tinv


def ut_apply(V: np.ndarray, Tinv: np.ndarray, C: np.ndarray, *, right: bool, trans: bool) -> None:
    """``C <- Q C``, ``Q^T C``, ``C Q`` or ``C Q^T`` in place (``C`` F-ordered), for the block
    reflector ``Q = I - V T V^T`` given by ``(V, T^{-1})``: two GEMMs and a small ``?trsm``."""
    gemm, trsm = blas.get_blas_funcs(("gemm", "trsm"), (C,))
    if not right:  # Q C = C - V T (V^T C);  Q^T C = C - V T^T (V^T C)
        W = gemm(1.0, V, C, trans_a=1)
        W = trsm(1.0, Tinv, W, side=0, lower=0, trans_a=1 if trans else 0, overwrite_b=1)
        out = gemm(-1.0, V, W, beta=1.0, c=C, overwrite_c=1)
    else:  # C Q = C - (C V) T V^T;  C Q^T = C - (C V) T^T V^T
        Y = gemm(1.0, C, V)
        Y = trsm(1.0, Tinv, Y, side=1, lower=0, trans_a=1 if trans else 0, overwrite_b=1)
        out = gemm(-1.0, Y, V, beta=1.0, c=C, trans_b=1, overwrite_c=1)
    if out is not C:  # (f2py copied: the caller's buffer must hold the result)
        C[...] = out


#: reflectors per block when a Q factor is accumulated (:func:`householder_q`)
_HOUSEHOLDER_BLOCK = 512


def householder_q(G: np.ndarray, tau: np.ndarray, nb: int = _HOUSEHOLDER_BLOCK) -> np.ndarray:
    """``Q = H_0 H_1 ... H_{k-1}`` (first ``k`` columns, F-order) of the reflectors
    ``H_j = I - tau_j v_j v_j^T`` stored below the diagonal of ``G`` (``m x k``, unit diagonal
    implied, LAPACK convention): what ``?orgqr`` computes, with blocks of ``nb`` reflectors
    instead of LAPACK's 32.

    Backward accumulation: the block ``J`` of reflectors (columns ``j..e``) is the UT transform
    ``I - V T V^T`` (:func:`ut_factor`), applied by two GEMMs and a small triangular solve to the
    trailing block ``diag(I, C)`` accumulated so far. About ``(4/3) k^3 (1 + 3 nb / 2k)`` flops
    for ``m = k``; big GEMMs instead of ``?orgqr``'s narrow ``?larfb`` calls, which also degrade
    badly when other processes share the cores.
    """
    m, k = G.shape
    trsm, gemm = blas.get_blas_funcs(("trsm", "gemm"), (G,))
    # two flat buffers hold the growing trailing blocks in turn (contiguous F-order prefixes):
    # taken once
    bufs = [scratch.take((m * k,), G.dtype), scratch.take((m * k,), G.dtype)]
    C: np.ndarray | None = None  # Q[e:, e:] accumulated so far (F-order)
    for step, j in enumerate(reversed(range(0, k, nb))):
        e = min(j + nb, k)
        b = e - j
        V = unit_lower(G[j:, j:e])  # (m-j) x b
        Tinv = ut_factor(V, tau[j:e])
        W = np.empty((b, k - j), dtype=G.dtype, order="F")  # V^T diag(I, C), blockwise
        W[:, :b] = V[:b].T
        D = bufs[step % 2][: (m - j) * (k - j)].reshape((m - j, k - j), order="F")
        D[:, :b] = 0
        D[np.arange(b), np.arange(b)] = 1
        if C is not None:
            W[:, b:] = gemm(1.0, V[b:], C, trans_a=1)
            D[:b, b:] = 0
            D[b:, b:] = C
        W = trsm(1.0, Tinv, W, side=0, lower=0, overwrite_b=1)
        C = gemm(-1.0, V, W, beta=1.0, c=D, overwrite_c=1)
        assert np.shares_memory(C, D)
        del D, V, W
    assert C is not None
    del bufs  # (the one C is not in goes back to the pool)
    return C

