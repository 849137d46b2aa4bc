"""Random weights of the ELM layers: iid standard normal numbers drawn on all cores, and
Haar-distributed matrices with orthonormal columns (Kasun et al. 2013) by Cholesky-QR or
Stewart's (1980) reflectors."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.linalg import blas, lapack

from .. import scratch
from . import threads
from .common import float_dtype
from .reflectors import householder_q

__all__ = ["random_orthonormal", "random_reflectors", "standard_normal", "orthonormal_flops"]


def random_orthonormal(rng: np.random.Generator, m: int, k: int, dtype: Any = np.float32) -> np.ndarray:
    """Haar-distributed ``m x k`` matrix with orthonormal columns (``m >= k``), Fortran order.

    Mathematically the Q factor, with a positive-diagonal R, of an ``m x k`` standard Gaussian
    matrix (Kasun et al. 2013). Two exact ways of drawing it, picked by shape:

    * ``m >= 2k`` (condition number of the Gaussian < 6): Cholesky-QR, ``Q = G R^{-1}`` with
      ``R = chol(G^T G)`` (``?syrk``, ``?potrf``, ``?trsm``): the unique QR with ``R_ii > 0``.
    * otherwise (square-ish, ill-conditioned Gaussians): Stewart (1980): the Householder vectors of
      the QR of a Gaussian are themselves independent Gaussians of decreasing length (``m - j``
      numbers for the ``j``-th), so only those are drawn (the lower trapezoid of ``G``) and only
      the Q factor is accumulated (no ``?geqrf``); columns are sign-corrected to ``R_ii > 0``,
      giving exactly the Haar distribution.

    The Gaussians come from :func:`standard_normal` (drawn in float64 in fixed chunks, so float32
    and float64 models see the same random numbers, whatever the number of threads).
    """
    dtype = float_dtype(dtype)
    if not (m >= k >= 1):
        raise ValueError(f"random_orthonormal needs m >= k >= 1, got {m} x {k}")
    if m < 2 * k:
        return _random_orthonormal_stewart(rng, m, k, dtype)
    G = standard_normal(rng, m * k, dtype).reshape((m, k), order="F")  # F-order m x k
    syrk = blas.get_blas_funcs("syrk", (G,))
    potrf = lapack.get_lapack_funcs("potrf", (G,))
    trsm = blas.get_blas_funcs("trsm", (G,))
    C = syrk(1.0, G, beta=0.0, c=scratch.take((k, k), dtype, order="F"), trans=1, overwrite_c=1)
    R, info = potrf(C, lower=0, overwrite_a=1, clean=0)  # (trsm reads the upper triangle only)
    del C
    if info == 0:
        Q = trsm(1.0, R, G, side=1, lower=0, overwrite_b=1)
        return Q
    # (never seen for m >= 2k) the Householder construction
    return _random_orthonormal_stewart(rng, m, k, dtype)


def _random_orthonormal_stewart(rng: np.random.Generator, m: int, k: int, dtype: np.dtype) -> np.ndarray:
    """Stewart's (1980) Haar matrix: ``k`` Gaussian reflectors of lengths ``m, m-1, ...``."""
    G, tau, sign = random_reflectors(rng, m, k, dtype)
    Q = householder_q(G, tau)
    del G
    Q *= sign[None, :]
    return Q


def random_reflectors(rng: np.random.Generator, m: int, k: int, dtype: Any = np.float32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Householder form ``(G, tau, sign)`` of the Haar matrix that :func:`random_orthonormal`
    returns for ``m < 2k`` (the same random numbers): ``Q = H_0 ... H_{k-1}[:, :k] diag(sign)``,
    the reflectors ``H_j = I - tau_j v_j v_j^T`` below the diagonal of the F-ordered ``G``."""
    dtype = float_dtype(dtype)
    lengths = np.arange(m, m - k, -1)
    z = standard_normal(rng, int(lengths.sum()), dtype)
    G = scratch.take((m, k), dtype, order="F")
    G.fill(0)
    start = 0
    for j, n_j in enumerate(lengths):  # column j, rows j.. (F-order columns are contiguous)
        G[j:, j] = z[start : start + n_j]
        start += n_j
    del z
    tau, sign = _stewart_reflectors(G)
    return G, tau, sign


#: normals per independent stream of :func:`standard_normal` (fixed: the numbers depend only on
#: the generator and the count, never on the number of threads)
_RNG_CHUNK = 1 << 20
#: float64 numbers per thread buffered by :func:`standard_normal` for a cast (512 KiB: it stays
#: in the L2 cache, instead of a chunk-sized 8 MiB of fresh memory per thread)
_RNG_CAST_BLOCK = 1 << 16


def standard_normal(rng: np.random.Generator, count: int, dtype: Any = np.float64) -> np.ndarray:
    """``count`` iid standard normal numbers (1-D, ``dtype``), drawn in float64 and rounded to
    ``dtype`` (float32 and float64 callers get the same numbers).

    Chunk ``i`` (``_RNG_CHUNK`` numbers) comes from the ``i``-th child of ``rng.spawn``, the
    chunks drawn on all cores at once (numpy's generators release the GIL): about 4x faster than
    one ``rng.standard_normal(count)`` plus a cast on two cores, and deterministic given ``rng``
    (``spawn`` does not consume ``rng``'s stream; it advances its count of children, so a second
    call gives new numbers). Other dtypes go through a float64 buffer of ``_RNG_CAST_BLOCK``
    numbers per thread, a chunk's stream drawn into it piece by piece (the same numbers as one
    draw: the generator is sequential) and cast while it is in the cache.
    """
    dtype = np.dtype(dtype)
    count = int(count)
    out = scratch.take((count,), dtype)
    n_chunks = -(-count // _RNG_CHUNK)
    if n_chunks == 0:
        return out
    children = rng.spawn(n_chunks)
    n_workers = min(threads.n_threads(), n_chunks)

    def work(w: int) -> None:
        buf = np.empty(min(_RNG_CAST_BLOCK, count), dtype=np.float64)
        for i in range(w, n_chunks, n_workers):
            a, b = i * _RNG_CHUNK, min((i + 1) * _RNG_CHUNK, count)
            if dtype == np.float64:
                children[i].standard_normal(out=out[a:b])
                continue
            for s in range(a, b, _RNG_CAST_BLOCK):
                e = min(s + _RNG_CAST_BLOCK, b)
                children[i].standard_normal(out=buf[: e - s])
                out[s:e] = buf[: e - s]

    threads.parallel(work, [(w,) for w in range(n_workers)])
    return out


def orthonormal_flops(m: int, k: int) -> float:
    """Flops :func:`random_orthonormal` spends on orthonormalising its ``m x k`` Gaussian:
    Cholesky-QR ``2 m k^2 + k^3/3`` (``m >= 2k``), else accumulating ``k`` reflectors
    ``2 m k^2 - 2 k^3/3`` (the ``?orgqr`` count)."""
    m, k = max(m, k), min(m, k)
    return 2.0 * m * k * k + k**3 / 3.0 if m >= 2 * k else 2.0 * m * k * k - 2.0 * k**3 / 3.0



def _stewart_reflectors(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turn the Gaussian ``G`` (``m x k``, F-order, in place) into Householder vectors below its
    diagonal (unit diagonal implied; LAPACK ``?larfg`` convention ``v = x - beta e_1`` from
    ``x = G[j:, j]``) and return ``(tau, sign)``: ``Q = H_0 ... H_{k-1}[:, :k] diag(sign)`` is
    then Haar distributed (Stewart 1980)."""
    m, k = G.shape
    dtype = G.dtype
    nrm = np.empty(k, dtype=np.float64)
    for j in range(k):
        col = G[j:, j]
        nrm[j] = np.sqrt(float(np.dot(col, col)))
    alpha = np.diagonal(G).astype(np.float64)
    beta = -np.copysign(nrm, alpha)
    denom = alpha - beta
    ok = denom != 0
    tau = np.zeros(k, dtype=dtype)
    tau[ok] = ((beta[ok] - alpha[ok]) / beta[ok]).astype(dtype)
    scale = np.ones(k, dtype=np.float64)
    scale[ok] = 1.0 / denom[ok]
    G *= scale.astype(dtype)[None, :]  # the part above the diagonal is ignored
    sign = np.where(beta < 0, -1.0, 1.0).astype(dtype)
    return tau, sign

