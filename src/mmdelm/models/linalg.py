"""Dense linear algebra of the ELM: Gram matrices, regularised least squares, polar factors,
random orthonormal weights.

Everything here works in the dtype of its inputs (float32 or float64), calls BLAS/LAPACK
through :mod:`scipy.linalg` directly (``syrk``, ``potrf``/``potrs``, ``getrf``/``trtri``,
``symm``, ``trsm``, ``gemm``, ``geqrf``), keeps Fortran/C orders such that no hidden transposed
copy is made, and never forms an explicit inverse of a Gram matrix. Memory-bound elementwise
passes (activation, Newton updates, Gaussian draws) run in cache-sized blocks on a small thread
pool (:func:`_n_threads`: the usable CPUs, capped by ``MMDELM_NUM_THREADS`` /
``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS``); their results never depend on the number of
threads. :func:`profile` collects the seconds and flops of each phase. Failures are never silent: a
factorisation that fails or is too ill-conditioned falls back to a robust float64 solver with a
:class:`NumericalWarning`, and a non-finite result raises :class:`numpy.linalg.LinAlgError`.

Conventions (paper, eqs. 2-8, 13): ``H`` is the ``N x L`` hidden-layer output, ``T`` the
``N x q`` target, the output weights ``beta`` are ``L x q`` with ``H @ beta ~ T``.
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
from scipy.linalg import blas, lapack

from . import scratch

__all__ = [
    "NumericalWarning",
    "SolveInfo",
    "sigmoid_",
    "bias_sigmoid_",
    "profile",
    "executed_gflop",
    "gram",
    "solve_ridge",
    "ridge_system",
    "RidgeSystem",
    "polar_factor",
    "polar_target",
    "procrustes",
    "random_orthonormal",
    "float_dtype",
    "polar_flops",
    "orthonormal_flops",
    "standard_normal",
    "random_reflectors",
]

#: Polar factors of matrices smaller than this are computed by an SVD under ``method="auto"``.
POLAR_SVD_MAX_N = 256


class NumericalWarning(RuntimeWarning):
    """A factorisation failed or was too ill-conditioned and a slower robust path was used."""


@dataclass
class SolveInfo:
    """How a least-squares / polar problem was solved (for logs and tests)."""

    path: str  # "primal", "dual", "pinv", "newton", "svd", ...
    fallback: str | None = None  # set when a robust fallback replaced the fast path
    rcond: float | None = None  # ridge: 1 / (1 + lam ||H||_2^2), a bound on 1/cond of the system
    iterations: int = 0  # polar: Newton + Newton-Schulz steps
    extra: dict[str, Any] = field(default_factory=dict)


def float_dtype(dtype: Any) -> np.dtype:
    """Normalise ``dtype`` to float32 or float64; anything else is a ``ValueError``."""
    try:
        dt = np.dtype(dtype)
    except TypeError as exc:
        raise ValueError(f"dtype must be float32 or float64, got {dtype!r}") from exc
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {dtype!r}")
    return dt


# --------------------------------------------------------------------------------------------
# phase profile (for benchmarks; off unless a `profile()` block is active)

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


def _tic() -> float:
    return time.perf_counter() if _PROFILE is not None else 0.0


def _toc(phase: str, t0: float, flops: float) -> None:
    if _PROFILE is not None:
        rec = _PROFILE.setdefault(phase, [0.0, 0.0, 0])
        rec[0] += time.perf_counter() - t0
        rec[1] += flops
        rec[2] += 1


# --------------------------------------------------------------------------------------------
# threads for the memory-bound elementwise passes (BLAS has its own threads)


def _n_threads() -> int:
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


def _parallel(fn: Callable[..., Any], tasks: Sequence[tuple]) -> list[Any]:
    """``[fn(*t) for t in tasks]``, run on a shared thread pool (numpy releases the GIL in its
    loops); rebuilt after a fork or when the thread count changes. ``fn`` must not call
    ``_parallel`` itself."""
    if len(tasks) <= 1:
        return [fn(*t) for t in tasks]
    global _POOL, _POOL_KEY
    key = (os.getpid(), _n_threads())
    with _POOL_LOCK:
        if _POOL is None or _POOL_KEY != key:
            _POOL = ThreadPoolExecutor(max_workers=key[1], thread_name_prefix="mmdelm-elementwise")
            _POOL_KEY = key
        pool = _POOL
    futures = [pool.submit(fn, *t) for t in tasks]
    return [f.result() for f in futures]


def _spans(n: int, parts: int, align: int = 1) -> list[tuple[int, int]]:
    """``[0, n)`` cut into at most ``parts`` contiguous spans (boundaries multiples of ``align``)."""
    step = -(-n // max(1, parts))
    step = -(-step // align) * align
    return [(a, min(a + step, n)) for a in range(0, n, step)] if n > 0 else []


#: elementwise work is done in blocks of about this many bytes (they stay in the L2 cache)
_BLOCK_BYTES = 1 << 20
#: arrays with fewer elements than this are processed by the calling thread alone
_PARALLEL_MIN = 1 << 18


# --------------------------------------------------------------------------------------------
# activation


def _sigmoid_rows(Z: np.ndarray, b: np.ndarray | None, r0: int, r1: int, rb: int) -> None:
    """``g(Z[r0:r1] + b)`` in place, ``rb`` rows at a time; ``b`` is a row ``(L,)`` or a column
    ``(N, 1)`` (sliced with the rows)."""
    half = Z.dtype.type(0.5)
    column = b is not None and b.ndim == 2
    for i in range(r0, r1, rb):
        j = min(i + rb, r1)
        blk = Z[i:j]
        if b is not None:
            blk += b[i:j] if column else b
        blk *= half
        np.tanh(blk, out=blk)
        blk *= half
        blk += half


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
        half = Z.dtype.type(0.5)
        if b is not None:
            Z += b
        Z *= half
        np.tanh(Z, out=Z)
        Z *= half
        Z += half
        return Z
    n_rows, row = Z2.shape
    rb = max(1, _BLOCK_BYTES // max(1, row * Z2.itemsize))
    if Z2.size < _PARALLEL_MIN or n_rows < 2 * rb:
        _sigmoid_rows(Z2, b2, 0, n_rows, rb)
    else:
        _parallel(_sigmoid_rows, [(Z2, b2, r0, r1, rb) for r0, r1 in _spans(n_rows, _n_threads(), rb)])
    return Z


def sigmoid_(Z: np.ndarray) -> np.ndarray:
    """Logistic sigmoid in place (:func:`bias_sigmoid_` without a bias)."""
    return bias_sigmoid_(Z)


# --------------------------------------------------------------------------------------------
# Gram matrices


def gram(H: np.ndarray, *, dual: bool = False) -> np.ndarray:
    """``H^T H`` (``dual=False``, ``L x L``) or ``H H^T`` (``dual=True``, ``N x N``) via ``?syrk``.

    Only the upper triangle of the returned Fortran-ordered matrix is written (the lower one is
    undefined: the matrix is a :func:`~mmdelm.models.scratch.take` buffer); ``?potrf(lower=0)``,
    ``?symv`` and ``eigh(lower=False)`` read exactly that triangle. ``H`` is used through a
    transposed view, so no copy is made for a C-contiguous ``H``.
    """
    syrk = blas.get_blas_funcs("syrk", (H,))
    N, L = H.shape
    n = N if dual else L
    G = scratch.take((n, n), H.dtype, order="F")
    t0 = _tic()
    if H.flags.c_contiguous:
        # H.T is an F-contiguous (L x N) view: a a^T = H^T H, a^T a = H H^T
        G = syrk(1.0, H.T, beta=0.0, c=G, trans=1 if dual else 0, overwrite_c=1)
    else:
        # F-contiguous (or other) H: a = H, a^T a = H^T H, a a^T = H H^T
        G = syrk(1.0, np.asfortranarray(H), beta=0.0, c=G, trans=0 if dual else 1, overwrite_c=1)
    _toc("gram", t0, float(N) * N * L if dual else float(N) * L * L)
    return G


def _sym_upper_norm2(A: np.ndarray, iters: int = 25) -> float:
    """Largest eigenvalue of the PSD matrix whose upper triangle is stored in ``A`` (power
    iteration with ``?symv``, fixed start vector: deterministic; a slight underestimate)."""
    symv = blas.get_blas_funcs("symv", (A,))
    x = np.random.default_rng(12345).standard_normal(A.shape[0]).astype(A.dtype)
    x /= np.linalg.norm(x.astype(np.float64))
    lam = 0.0
    for _ in range(iters):
        y = symv(1.0, A, x, lower=0)
        ny = float(np.linalg.norm(y.astype(np.float64)))
        if ny == 0.0 or not np.isfinite(ny):
            return ny
        x = (y / ny).astype(A.dtype)
        if abs(ny - lam) <= 1e-4 * ny:
            return ny
        lam = ny
    return lam


def _default_rcond_min(dtype: np.dtype) -> float:
    """Default floor on the reciprocal condition number of the ridge system: ``eps / 100``, i.e.
    the fast path is kept while the regulariser ``1/lam`` is at least 1% of the rounding level
    ``eps * ||H||^2`` of the Gram matrix."""
    return 1e-2 * float(np.finfo(dtype).eps)


#: right-hand sides up to this many are solved column by column with ``?trsv`` (see
#: :func:`_chol_solve`)
_TRSV_MAX_Q = 4


def _chol_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray | None:
    """Solve ``A X = B`` with ``A`` (``n x n``) SPD (upper triangle), ``B`` ``n x q``, overwriting
    both; None when the factorisation fails or the result is not finite.

    ``?potrf``, then the two triangular solves ``R^T Y = B``, ``R X = Y``: by ``?potrs`` (a BLAS-3
    ``?trsm``) for many right-hand sides, column by column with ``?trsv`` for at most
    ``_TRSV_MAX_Q`` (a classifier's few classes): ``?trsm`` packs the whole ``n x n`` factor for
    each solve, several times slower than ``?trsv``'s single pass over the triangle there.
    """
    potrf, potrs = lapack.get_lapack_funcs(("potrf", "potrs"), (A,))
    c, info = potrf(A, lower=0, overwrite_a=1, clean=0)
    if info != 0:
        return None
    if B.ndim == 2 and B.shape[1] <= _TRSV_MAX_Q:
        trsv = blas.get_blas_funcs("trsv", (c,))
        X = B if B.flags.f_contiguous else np.asfortranarray(B)
        for j in range(X.shape[1]):  # (F-order: each column is contiguous and solved in place)
            y = trsv(c, X[:, j], lower=0, trans=1, overwrite_x=1)  # R^T y = b
            X[:, j] = trsv(c, y, lower=0, trans=0, overwrite_x=1)  # R x = y
    else:
        X, info = potrs(c, B, lower=0, overwrite_b=1)
        if info != 0:
            return None
    if not np.isfinite(X).all():
        return None
    return X


def _eigh64(G64: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigendecomposition ``(w, V)`` of the symmetric float64 matrix whose upper triangle is
    stored in ``G64`` (not overwritten)."""
    return scipy.linalg.eigh(G64, lower=False, driver="evd", check_finite=False)


def _eigh_solve64(w: np.ndarray, V: np.ndarray, shift: float, B64: np.ndarray) -> np.ndarray:
    """``(G + shift I)^+ B`` from the eigendecomposition ``G = V diag(w) V^T`` (float64): the
    eigenvalues of the system are ``w + shift``; those at or below the rounding level
    ``n * eps * max|w + shift|`` are treated as zero (pseudo-inverse on that subspace)."""
    ws = w + shift
    tol = ws.shape[0] * np.finfo(np.float64).eps * max(float(np.abs(ws).max(initial=0.0)), np.finfo(float).tiny)
    inv = np.zeros_like(ws)
    keep = ws > tol
    inv[keep] = 1.0 / ws[keep]
    return V @ (inv[:, None] * (V.T @ B64))


@dataclass
class RidgeSystem:
    """The part of a ridge solve (eq. 7 / 8) for one ``(H, T)`` that does not depend on lambda.

    ``gram``: the upper triangle of ``H^T H`` (primal, ``L x L``) or ``H H^T`` (dual, ``N x N``),
    Fortran order, without the regulariser; ``rhs``: ``H^T T`` (primal, ``L x q``) or ``T``;
    ``norm2``: the Gram's largest eigenvalue (power iteration), so the system matrix
    ``gram + I/lam`` has ``||.||_2 = norm2 + 1/lam``. The float64 system and its
    eigendecomposition, which only the robust fallback needs, are built on first use and kept.
    :func:`solve_ridge` with ``system=`` solves it for one lambda; along a lambda grid the
    projection and Gram are then computed once (see :mod:`mmdelm.evaluation.staged`).
    """

    H: np.ndarray
    T: np.ndarray
    dual: bool
    gram: np.ndarray
    rhs: np.ndarray
    norm2: float
    _float64: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    _eigh64: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    _overwritten: bool = field(default=False, repr=False)  # gram / rhs used as factor memory

    def float64(self) -> tuple[np.ndarray, np.ndarray]:
        """``(gram, rhs)`` rebuilt from ``H`` and ``T`` in float64 (kept)."""
        if self._float64 is None:
            if self.H.dtype == np.float64 and not self._overwritten:
                self._float64 = (self.gram, self.rhs)
            else:
                self._float64 = _gram_rhs(self.H.astype(np.float64), self.T.astype(np.float64), self.dual)
        return self._float64

    def eigh64(self) -> tuple[np.ndarray, np.ndarray]:
        """Eigendecomposition of the float64 Gram (kept)."""
        if self._eigh64 is None:
            self._eigh64 = _eigh64(self.float64()[0])
        return self._eigh64


def _gram_rhs(H: np.ndarray, T: np.ndarray, dual: bool) -> tuple[np.ndarray, np.ndarray]:
    """``(H^T H, H^T T)`` (primal) or ``(H H^T, T)`` (dual), the Gram Fortran-ordered with its
    upper triangle valid, the right-hand side Fortran-ordered."""
    G = gram(H, dual=dual)
    t0 = _tic()
    if dual:
        B = np.array(T, order="F", copy=True)
    else:
        # (T^T H)^T: C-order (q x L) result, i.e. the F-order (L x q) matrix H^T T, no copy.
        B = (T.T @ H).T
    _toc("gram", t0, 0.0 if dual else 2.0 * H.shape[0] * H.shape[1] * T.shape[1])
    return G, B


def _check_ridge_inputs(H: np.ndarray, T: np.ndarray, check_finite: bool) -> None:
    if H.ndim != 2 or T.ndim != 2 or H.shape[0] != T.shape[0]:
        raise ValueError(f"H {H.shape} and T {T.shape} must be 2-D with the same number of rows")
    if H.dtype != T.dtype:
        raise ValueError(f"H and T must share a dtype, got {H.dtype} and {T.dtype}")
    if check_finite and (not np.isfinite(H).all() or not np.isfinite(T).all()):
        raise ValueError("H or T contains NaN or infinity")


def _dual_form(form: str, N: int, L: int) -> bool:
    if form == "auto":
        return N < L
    if form in ("primal", "dual"):
        return form == "dual"
    raise ValueError(f"form must be 'auto', 'primal' or 'dual', got {form!r}")


def ridge_system(H: np.ndarray, T: np.ndarray, *, form: str = "auto", check_finite: bool = True) -> RidgeSystem:
    """The lambda-free part of :func:`solve_ridge` for ``H`` (``N x L``) and ``T`` (``N x q``):
    Gram, right-hand side and the Gram's norm (``form`` as there)."""
    _check_ridge_inputs(H, T, check_finite)
    dual = _dual_form(form, *H.shape)
    G, B = _gram_rhs(H, T, dual)
    t0 = _tic()
    norm2 = _sym_upper_norm2(G)
    _toc("solve", t0, 0.0)
    return RidgeSystem(H, T, dual, G, B, norm2)


def solve_ridge(
    H: np.ndarray,
    T: np.ndarray,
    lam: float | None,
    *,
    form: str = "auto",
    rcond_min: float | None = None,
    check_finite: bool = True,
    system: RidgeSystem | None = None,
) -> tuple[np.ndarray, SolveInfo]:
    """Output weights ``beta`` (``L x q``, Fortran order) minimising
    ``||beta||^2 + lam ||H beta - T||^2`` (paper eq. 5).

    * ``lam`` finite and > 0: eq. (7) ``(I/lam + H^T H)^{-1} H^T T`` (``form="primal"``) or eq. (8)
      ``H^T (I/lam + H H^T)^{-1} T`` (``form="dual"``; the paper misprints the inverse). ``"auto"``
      takes the primal form when ``N >= L`` and the dual one otherwise (the smaller system).
      Solved by Cholesky (``?potrf``/``?potrs``) of the ``?syrk`` Gram. The exact spectrum of the
      system matrix lies in ``[1/lam, ||H||^2 + 1/lam]``, so ``rcond = 1/(1 + lam ||H||_2^2)``
      (``||H||_2`` by power iteration) bounds its reciprocal condition number. If ``rcond <
      rcond_min`` (default ``eps/100``: the regulariser is below 1% of the Gram's rounding level)
      or the factorisation fails, the system is rebuilt and solved in float64 (Cholesky, or an
      eigendecomposition pseudo-solve when even float64 is not enough) with a
      :class:`NumericalWarning`.
    * ``lam`` None or inf: eq. (6) ``pinv(H) T`` via ``?gelsd`` (minimum-norm least squares).

    ``system``: :func:`ridge_system` of these ``H``, ``T`` and ``form``, computed once for
    several lambdas (left unchanged; the result is the same bit for bit as without it).
    ``check_finite=False`` skips the NaN/inf scan of the inputs (callers that validated them);
    the result is always checked.
    """
    if system is None:
        _check_ridge_inputs(H, T, check_finite)
    elif system.H is not H or system.T is not T or system.dual != _dual_form(form, *H.shape):
        raise ValueError("system was not computed from these H, T and form")
    N, L = H.shape
    dtype = H.dtype

    if lam is None or np.isposinf(lam):
        beta, _res, _rank, _sv = scipy.linalg.lstsq(H, T, lapack_driver="gelsd", check_finite=False)
        beta = np.asfortranarray(beta)
        info = SolveInfo(path="pinv")
        _require_finite(beta, "Moore-Penrose solution")
        return beta, info
    lam = float(lam)
    if not lam > 0 or not np.isfinite(lam):
        raise ValueError(f"lam must be > 0, None or inf, got {lam!r}")
    rmin = _default_rcond_min(dtype) if rcond_min is None else float(rcond_min)
    private = system is None  # its arrays may be overwritten
    if private:
        system = ridge_system(H, T, form=form, check_finite=False)
    dual = system.dual
    t0 = _tic()
    # exact spectrum of A = G + I/lam lies in [1/lam, ||G|| + 1/lam]: cond(A) <= 1 + lam ||G||
    rcond = 1.0 / (1.0 + lam * system.norm2)
    info = SolveInfo(path="dual" if dual else "primal", rcond=rcond)
    X = None
    n, q = system.gram.shape[0], system.rhs.shape[1]
    if rcond >= rmin:
        if private:
            A = system.gram
        else:
            A = scratch.take(system.gram.shape, system.gram.dtype, order="F")
            np.copyto(A, system.gram)
        system._overwritten = private
        A.flat[:: A.shape[0] + 1] += A.dtype.type(1.0 / lam)
        X = _chol_solve(A, system.rhs if private else system.rhs.copy(order="F"))
        if not private:
            scratch.give(A)
        del A
    flops = n**3 / 3.0 + 2.0 * n * n * q  # potrf + potrs
    if X is None:
        reason = (f"condition bound 1/rcond = {1 / rcond:.2e} > {1 / rmin:.2e}" if rcond < rmin
                  else "Cholesky factorisation failed")
        if dtype != np.float64:
            reason += "; use dtype='float64' to avoid this"
        warnings.warn(
            f"ridge system ({'dual' if dual else 'primal'}, n={N if dual else L}, lam={lam:g}, "
            f"{dtype}): {reason}; solving in float64",
            NumericalWarning,
            stacklevel=2,
        )
        X, info.fallback = _ridge_fallback64(system, lam)
    if dual:
        beta = H.T @ X
        flops += 2.0 * N * L * q
    else:
        beta = X
    beta = np.asfortranarray(beta, dtype=dtype)
    if dual or info.fallback is not None:  # (the fast primal result was checked by _chol_solve)
        _require_finite(beta, "ridge solution")
    if private:
        scratch.give(system.gram)  # (the Cholesky factor, or the unused Gram: this solve's own)
    _toc("solve", t0, flops)
    return beta, info


def _ridge_fallback64(system: RidgeSystem, lam: float) -> tuple[np.ndarray, str]:
    """The ridge system in float64: Cholesky while cond <= 1/(100 eps64), else (or if it
    fails) the eigendecomposition pseudo-solve."""
    G64, B64 = system.float64()
    if system.H.dtype != np.float64 and 1.0 / (1.0 + lam * system.norm2) >= _default_rcond_min(np.dtype(np.float64)):
        A = G64.copy(order="F")
        A.flat[:: A.shape[0] + 1] += 1.0 / lam
        X = _chol_solve(A, B64.copy(order="F"))
        if X is not None:
            return X, "float64-cholesky"
    w, V = system.eigh64()
    return _eigh_solve64(w, V, 1.0 / lam, B64), "float64-eigh"


def _require_finite(X: np.ndarray, what: str) -> None:
    if not np.isfinite(X).all():
        raise np.linalg.LinAlgError(f"{what} is not finite even after the robust fallback")


# --------------------------------------------------------------------------------------------
# polar factor / orthogonal Procrustes (eq. 13)


def _power_norm2(A: np.ndarray, iters: int = 30, rtol: float = 1e-3) -> float:
    """Estimate of ``||A||_2`` (power iteration on ``A^T A`` with a fixed start: deterministic).
    The iterate is renormalised after every product and norms are taken in float64, so huge
    matrices (inverses of nearly singular ones) do not overflow."""
    x = np.random.default_rng(12345).standard_normal(A.shape[1])
    x = (x / np.linalg.norm(x)).astype(A.dtype)
    s = 0.0
    for _ in range(iters):
        y = A @ x
        ny = float(np.linalg.norm(y.astype(np.float64)))
        if ny == 0.0 or not np.isfinite(ny):
            return ny
        y = (y.astype(np.float64) / ny).astype(A.dtype)
        x = A.T @ y
        nx = float(np.linalg.norm(x.astype(np.float64)))
        if not np.isfinite(nx):
            return nx
        x = (x.astype(np.float64) / nx).astype(A.dtype)
        s_new = float(np.sqrt(ny * nx))
        if abs(s_new - s) <= rtol * s_new:
            return s_new
        s = s_new
    return s


def _polar_svd(M: np.ndarray) -> np.ndarray:
    try:
        U, _s, Vt = scipy.linalg.svd(M, full_matrices=False, lapack_driver="gesdd", check_finite=False)
    except np.linalg.LinAlgError:
        U, _s, Vt = scipy.linalg.svd(M, full_matrices=False, lapack_driver="gesvd", check_finite=False)
    return np.asfortranarray(U @ Vt)


def _lu_inverse(X: np.ndarray, lu_buf: np.ndarray, out: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(Z, pinv)`` with ``X^{-1} = Z[:, pinv]`` (``Z = U^{-1} L^{-1}`` of the partial-pivoting LU
    ``X = P L U``), or ``(None, None)`` if ``U`` is exactly singular.

    ``?getrf`` (2n^3/3 flops) in ``lu_buf``; ``U^{-1}`` by ``?trtri`` (n^3/3) on a copy of the upper
    triangle in ``out``; then ``Z = U^{-1} L^{-1}`` by ``?trsm`` (n^3) in ``out``: 2 n^3 flops in all
    (the ``?getri`` count), against 8n^3/3 for solving with the identity (``?getrs``), and in
    big BLAS-3 calls (LAPACK's ``?getri`` works in narrow panels and is slower here).
    """
    n = X.shape[0]
    getrf, trtri = lapack.get_lapack_funcs(("getrf", "trtri"), (X,))
    trsm = blas.get_blas_funcs("trsm", (X,))
    np.copyto(lu_buf, X)
    lu, piv, info = getrf(lu_buf, overwrite_a=1)
    if info != 0:
        return None, None
    np.copyto(out, lu)
    for j in range(n - 1):  # keep the upper triangle (U) only: F-order columns are contiguous
        out[j + 1 :, j] = 0
    Ui, info = trtri(out, lower=0, overwrite_c=1)
    if info != 0:
        return None, None
    Z = trsm(1.0, lu, Ui, side=1, lower=1, diag=1, overwrite_b=1)  # U^{-1} L^{-1} (L unit lower)
    # X = P L U with P = P_0 P_1 ... (row i swapped with piv[i]); X^{-1} = Z P^T = Z[:, pinv]
    perm = np.arange(n)
    for i, p in enumerate(piv):
        if p != i:
            perm[i], perm[p] = perm[p], perm[i]
    pinv = np.empty_like(perm)
    pinv[perm] = np.arange(n)
    return Z, pinv


def _newton_update(out: np.ndarray, X: np.ndarray, Zp: np.ndarray, a: float, b: float,
                   tile: int = 256, diff: bool = True) -> tuple[float, float]:
    """``out = a X + b Zp^T`` for F-ordered square arrays, in ``tile x tile`` blocks (the
    transposed operand is read a cache-sized tile at a time), the column blocks shared by the
    cores; returns ``(||out - X||_F, ||out||_F)`` (the first NaN unless ``diff``)."""
    n = X.shape[0]
    dt = X.dtype.type
    a_, b_ = dt(a), dt(b)

    def cols(j0: int, j1: int) -> float:
        buf = np.empty(tile * tile, dtype=X.dtype)
        ss_d = 0.0
        for j in range(j0, j1, tile):
            je = min(j + tile, j1)
            for i in range(0, n, tile):
                ie = min(i + tile, n)
                o = out[i:ie, j:je]
                x = X[i:ie, j:je]
                t = buf[: (ie - i) * (je - j)].reshape(ie - i, je - j)  # contiguous
                np.multiply(x, a_, out=o)
                np.multiply(Zp[j:je, i:ie].T, b_, out=t)
                o += t
                if diff:
                    np.subtract(o, x, out=t)
                    ss_d += float(np.dot(t.ravel(), t.ravel()))
        return ss_d

    parts = _parallel(cols, _spans(n, _n_threads(), tile))
    d = float(np.sqrt(sum(parts))) if diff else float("nan")
    return d, float(np.linalg.norm(out.reshape(-1, order="F")))


def polar_target(n: int, dtype: Any) -> float:
    """How far from 1 the Newton path leaves the singular values of an ``n x n`` polar factor:
    ``10 sqrt(n) eps``, the rounding level of an ``n x n`` product (so ``|Q^T Q - I|`` is within
    about twice that)."""
    return 10.0 * np.sqrt(n) * float(np.finfo(dtype).eps)


def _polar_newton(
    M: np.ndarray, max_iter: int, ns_switch: float, trace: list[float] | None = None,
    norm2: float | None = None, overwrite: bool = False,
) -> tuple[np.ndarray | None, Any]:
    """Scaled Newton iteration ``X <- (z X + X^{-T}/z)/2`` (Higham 1986) with the Byers-Xu (2008)
    scaling sequence, then Newton-Schulz ``X <- X (3I - X^T X)/2`` polishing once the iterate is in
    the quadratic regime. Returns ``(Q, (newton_steps, schulz_steps))``, or ``(None, k)`` when it
    does not converge; ``trace`` (if given) receives ``-kappa_estimate`` and each step's relative
    change.

    Each Newton step: LU + inverse from the LU factors (:func:`_lu_inverse`, 2 n^3 flops), then
    the update with the transposed inverse in cache-sized tiles. Three ``n x n`` buffers are
    rotated: the iterate, the LU / permuted inverse, the inverse / next iterate.
    """
    n = M.shape[0]
    dtype = M.dtype
    eps = float(np.finfo(dtype).eps)
    tol = polar_target(n, dtype)
    a = _power_norm2(M) if norm2 is None else float(norm2)  # (norm2: an estimate of ||M||_2 known already)
    if a == 0.0:
        return np.eye(n, dtype=dtype, order="F"), 0
    if not np.isfinite(a):
        return None, 0
    if overwrite and M.flags.f_contiguous:  # (M is the caller's scratch: scale it in place)
        X = np.divide(M, dtype.type(a), out=M)
    else:
        X = np.divide(M, dtype.type(a), out=scratch.take((n, n), dtype, order="F"))
    buf1 = scratch.take((n, n), dtype, order="F")
    buf2 = scratch.take((n, n), dtype, order="F")
    deltas: list[float] = trace if trace is not None else []
    zeta: float | None = None
    zeta_next = 1.0
    shifted = False
    err = np.inf  # predicted deviation of the current iterate's singular values from 1
    k = 0
    while k < max_iter:
        t_lu = _tic()
        Z, pinv = _lu_inverse(X, buf1, buf2)  # Z lives in buf2; buf1 holds the LU factors
        _toc("polar/lu-inverse", t_lu, 2.0 * n**3)
        beta = 0.0
        ok = Z is not None
        if ok and zeta is None:
            s_inv = _power_norm2(Z, iters=20, rtol=1e-2)  # ||X^{-1}|| = ||Z||: 1/sigma_min(X)
            ok = np.isfinite(s_inv) and s_inv > 0
            beta = 1.0 / s_inv if ok else 0.0  # (sigma_max(X) ~ 1 after the scaling)
            ok = ok and beta > eps * eps
        if not ok:
            # (numerically) singular far beyond the working precision: tie-break the null space
            # with X + eps I (changes tr(Q^T M) by at most 2 n eps ||M||), then start again
            if shifted or zeta is not None:
                return None, k
            X.flat[:: n + 1] += dtype.type(eps)
            shifted = True
            continue
        if zeta is None:
            # Byers & Xu: z0 = 1/sqrt(alpha*beta), z1 = sqrt(2 sqrt(ab)/(a+b)), z_{k+1} = 1/sqrt((z_k+1/z_k)/2)
            alpha = 1.0
            beta = min(beta, alpha)
            zeta = 1.0 / np.sqrt(alpha * beta)
            deltas.append(-1.0 / beta)  # (diagnostics: -kappa estimate)
            zeta_next = np.sqrt(2.0 * np.sqrt(alpha * beta) / (alpha + beta))
        else:
            zeta = zeta_next
            zeta_next = 1.0 / np.sqrt((zeta + 1.0 / zeta) / 2.0)
        np.take(Z.T, pinv, axis=0, out=buf1.T, mode="clip")  # X^{-1} = Z[:, pinv], in the LU's memory
        t_up = _tic()
        # the change of the iterate decides the stop, which needs zeta ~ 1 as well: before that
        # (the first steps) it is not computed
        late = abs(zeta - 1.0) < 0.1
        d_num, d_den = _newton_update(buf2, X, buf1, 0.5 * zeta, 0.5 / zeta, diff=late)  # next iterate, in Z's memory
        _toc("polar/update", t_up, 0.0)
        if not np.isfinite(d_den) or d_den == 0.0 or (late and not np.isfinite(d_num)):
            return None, k  # (an overflowing inverse: the caller falls back to the SVD)
        d = d_num / d_den
        deltas.append(d)
        X, buf2 = buf2, X  # the old iterate's memory becomes the next inverse buffer
        k += 1
        if late:
            err = 0.5 * d * d  # Newton: e_{k+1} ~ e_k^2 / 2 and d_{k+1} ~ e_k
            if d <= ns_switch:
                break
    else:
        return None, k
    scratch.give(buf1)
    scratch.give(buf2)
    del buf1, buf2
    symm, syrk = blas.get_blas_funcs(("symm", "syrk"), (X,))
    ns = 0
    t_ns = _tic()
    while err > tol and ns < 4:
        S = syrk(1.0, X, beta=0.0, c=scratch.take((n, n), dtype, order="F"), trans=1, overwrite_c=1)  # X^T X (upper)
        # -0.5 X S (B and C must not alias in BLAS)
        P = symm(-0.5, S, X, beta=0.0, c=scratch.take((n, n), dtype, order="F"), side=1, lower=0, overwrite_c=1)
        scratch.give(S)
        del S
        P += dtype.type(1.5) * X
        scratch.give(X)
        X = P
        err = 1.5 * err * err
        ns += 1
    _toc("polar/newton-schulz", t_ns, 3.0 * n**3 * ns)
    return np.asfortranarray(X), (k, ns)


def polar_factor(
    M: np.ndarray, *, method: str = "auto", max_iter: int = 30, ns_switch: float = 5e-2,
    check_finite: bool = True, overwrite_m: bool = False,
) -> tuple[np.ndarray, SolveInfo]:
    """Orthogonal polar factor ``U V^T`` of the square matrix ``M = U S V^T`` (eq. 13).

    ``method="newton"``: scaled Newton iteration (LU and the inverse from its factors, 2 n^3 flops
    per step, 5-7 steps for the very ill-conditioned Procrustes matrices of the ELM-AE), after
    splitting off a dominant singular subspace when one is separated by a large gap
    (:func:`_polar_deflated`: one or two steps fewer), with Newton-Schulz polishing when the last
    step leaves more than the rounding level; ``"svd"``: ``?gesdd`` (``?gesvd`` if it fails);
    ``"auto"``: SVD below ``n = POLAR_SVD_MAX_N``, Newton above. The Newton result is checked
    (finite, orthogonal on random probes) and replaced by the SVD one, with a
    :class:`NumericalWarning`, if it fails. For a rank-deficient ``M`` any orthogonal completion
    on the null space is a maximiser of ``tr(Q^T M)``; which one is returned depends on the
    method (rounding decides it). ``check_finite=False`` skips the NaN/inf scan (callers whose
    ``M`` comes from validated data); ``overwrite_m=True`` lets the Newton path use ``M``'s
    memory (its content is then undefined).
    """
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise ValueError(f"polar_factor needs a square matrix, got {M.shape}")
    if check_finite and not np.isfinite(M).all():
        raise ValueError("M contains NaN or infinity")
    n = M.shape[0]
    if method == "auto":
        method = "svd" if n < POLAR_SVD_MAX_N else "newton"
    t0 = _tic()
    Q, info = _polar(M, method, max_iter, ns_switch, overwrite_m)
    _toc("polar", t0, polar_flops(n, info))
    return Q, info


def polar_flops(n: int, info: SolveInfo) -> float:
    """Analytic flops of a polar factor computed as ``info`` says: ``2 n^3`` per Newton step (LU +
    inverse), ``3 n^3`` per Newton-Schulz step (``?syrk`` + ``?symm``), ``~22 n^3`` for an SVD
    (``U``, ``S``, ``V^T`` by ``?gesdd`` plus the product ``U V^T``)."""
    f = 0.0
    if info.path == "newton":
        f += 2.0 * n**3 * info.extra.get("newton_steps", info.iterations)
        f += 3.0 * n**3 * info.extra.get("newton_schulz_steps", 0)
        k = info.extra.get("deflated", 0)
        if k:  # subspace iteration (3 x 2 GEMMs with n x p) + the four block-reflector products
            f += 12.0 * n * n * min(DEFLATE_MAX_K + 8, n // 4) + 16.0 * n * n * k
    if info.path == "svd" or info.fallback == "svd":
        f += 22.0 * n**3
    return f


#: largest dominant subspace that is split off, and the smallest matrix this is tried on
DEFLATE_MAX_K = 64
DEFLATE_MIN_N = 256
#: required gap sigma_k / sigma_{k+1} between the split-off subspace and the rest
DEFLATE_MIN_GAP = 50.0
#: largest backward error of the split, in units of eps ||M||_F (the rounding level of the two
#: block-reflector products is a few units)
DEFLATE_MAX_OFF = 16.0


def _unit_lower(R: np.ndarray) -> np.ndarray:
    """The Householder vectors below the diagonal of ``R`` (``n x k``) as an explicit unit lower
    trapezoidal F-ordered matrix."""
    V = np.array(R, order="F")
    for c in range(V.shape[1]):
        V[:c, c] = 0
        V[c, c] = 1
    return V


def _ut_factor(V: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``T^{-1} = striu(V^T V) + diag(1/tau)`` of the UT transform: ``H_0 ... H_{k-1} = I - V T V^T``
    with ``T = (T^{-1})^{-1}`` upper triangular (Puglisi 1992; Joffrain et al. 2006)."""
    syrk = blas.get_blas_funcs("syrk", (V,))
    Tinv = syrk(1.0, V, trans=1)  # upper triangle of V^T V (the lower one is zero)
    Tinv.flat[:: V.shape[1] + 1] = 1.0 / tau
    return Tinv


def _ut_apply(V: np.ndarray, Tinv: np.ndarray, C: np.ndarray, *, right: bool, trans: bool) -> None:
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


def _orth64(Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Q, R)`` with ``Y = Q R``, ``Q`` (float64) with orthonormal columns: Cholesky-QR twice in
    float64 (a few BLAS calls; LAPACK's QR of a tall thin matrix is dominated by its panel
    overheads), Householder QR when the Gram matrix is too ill-conditioned for that."""
    Q = np.asarray(Y, dtype=np.float64)
    R = np.eye(Q.shape[1])
    try:
        for _ in range(2):
            C = np.linalg.cholesky(Q.T @ Q).T  # upper: Q^T Q = C^T C
            Q = scipy.linalg.solve_triangular(C, Q.T, trans="T", lower=False, check_finite=False).T
            R = C @ R
        if np.abs(Q.T @ Q - np.eye(Q.shape[1])).max() < 1e-10:
            return Q, R
    except np.linalg.LinAlgError:
        pass
    return np.linalg.qr(np.asarray(Y, dtype=np.float64))


def _dominant_subspace(M: np.ndarray, p: int, iters: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Approximate top-``p`` singular triplets ``(U_p, s_p, V_p)`` of ``M`` by subspace iteration
    from a fixed Gaussian start (deterministic) and a Rayleigh-Ritz step: the Ritz values and
    vectors of ``U^T M V = R^T`` from the last orthonormalisation (:func:`_orth64`). A subspace
    behind a gap ``g`` is then accurate to about ``g^(-2 iters)`` (default 2 iterations in
    float32, 3 in float64): below the rounding level for the gaps that are used
    (``>= DEFLATE_MIN_GAP``); whether it is accurate enough is checked afterwards anyway."""
    n = M.shape[0]
    dtype = M.dtype
    if iters is None:
        iters = 2 if np.finfo(dtype).eps > 1e-10 else 3
    V = _orth64(np.random.default_rng(2024).standard_normal((n, p)))[0].astype(dtype)
    R = U = None
    for _ in range(iters):
        U = _orth64(M @ V)[0].astype(dtype)
        V, R = _orth64(M.T @ U)
        V = V.astype(dtype)
    Ub, s, Vbt = np.linalg.svd(R.T)  # R^T = U^T M V
    return (U @ Ub.astype(dtype)), s, (V @ Vbt.T.astype(dtype))


def _polar_deflated(
    M: np.ndarray, max_iter: int, ns_switch: float, trace: list[float], overwrite: bool = False
) -> tuple[np.ndarray | None, Any, int]:
    """The polar factor of ``M`` with a dominant singular subspace split off first, when ``M`` has
    one: ``(Q, newton_steps_info, k)``, or ``(None, None, 0)`` when there is no (clean) split.

    The top singular vectors of the Procrustes matrices of the ELM-AE are separated from the rest
    by large gaps (the mean of the sigmoid codes: ``sigma_1 / sigma_2 ~ 300-4000``; often the
    intrinsic dimension of the data after it). With orthonormal ``U_k, V_k`` spanning those
    singular subspaces (subspace iteration; ``k <= DEFLATE_MAX_K`` the widest split with a gap
    ``sigma_k / sigma_{k+1} >= DEFLATE_MIN_GAP``) and Householder completions ``Q_u``, ``Q_v``,
    ``B = Q_u^T M Q_v`` is block diagonal up to ``E = [0 B12; B21 0]``; then
    ``Q = Q_u diag(polar(B11), polar(B22)) Q_v^T`` is exactly the polar factor of ``M - Q_u E Q_v^T``.
    The split is taken only when ``||E||_F <= 16 eps ||M||_F`` (a backward error below the rounding
    of ``M = H^T T`` itself, ~ ``eps sqrt(N) ||M||``). ``B22`` has the condition ``sigma_{k+1} / sigma_n``, smaller by the
    gap, so Newton needs one step fewer or two (2 n^3 flops each) for ~16 n^2 k flops here.
    """
    n = M.shape[0]
    dtype = M.dtype
    eps = float(np.finfo(dtype).eps)
    if n < DEFLATE_MIN_N:
        return None, None, 0
    p = min(DEFLATE_MAX_K + 8, n // 4)
    t_split = _tic()
    Up, s, Vp = _dominant_subspace(M, p)
    ratios = s[: p - 8] / np.maximum(s[1 : p - 7], np.finfo(np.float64).tiny)
    gaps = np.flatnonzero(ratios >= DEFLATE_MIN_GAP)
    if gaps.size == 0:
        return None, None, 0
    k = int(gaps[-1]) + 1  # the widest split behind a large gap: the smallest condition left
    geqrf = lapack.get_lapack_funcs("geqrf", (M,))
    Vu, tau_u, _w, info_u = geqrf(np.asfortranarray(Up[:, :k]))
    Vv, tau_v, _w, info_v = geqrf(np.asfortranarray(Vp[:, :k]))
    if info_u != 0 or info_v != 0 or not (np.all(tau_u != 0) and np.all(tau_v != 0)):
        return None, None, 0
    Vu, Vv = _unit_lower(Vu), _unit_lower(Vv)
    Tu, Tv = _ut_factor(Vu, tau_u), _ut_factor(Vv, tau_v)
    in_place = overwrite and M.flags.f_contiguous
    norm_m = float(np.linalg.norm(M.reshape(-1, order="F")))
    B = M if in_place else np.array(M, order="F")

    def restore() -> None:  # M = Q_u B Q_v^T again (up to rounding) for the caller's fallback
        if in_place:
            _ut_apply(Vu, Tu, B, right=False, trans=False)
            _ut_apply(Vv, Tv, B, right=True, trans=True)

    _ut_apply(Vu, Tu, B, right=False, trans=True)  # Q_u^T M
    _ut_apply(Vv, Tv, B, right=True, trans=False)  # Q_u^T M Q_v
    off = np.sqrt(float(np.linalg.norm(B[:k, k:]) ** 2 + np.linalg.norm(B[k:, :k]) ** 2))
    if not off <= DEFLATE_MAX_OFF * eps * norm_m:
        restore()
        return None, None, 0
    B22 = scratch.take((n - k, n - k), dtype, order="F")
    np.copyto(B22, B[k:, k:])
    B11 = B[:k, :k].astype(np.float64)
    _toc("polar/split", t_split, 12.0 * n * n * p + 8.0 * n * n * k)
    Q22, its = _polar_newton(B22, max_iter, ns_switch, trace, norm2=float(s[k]),  # ||B22|| ~ sigma_{k+1}
                             overwrite=True)
    if Q22 is None:
        scratch.give(B22)
        del B22
        restore()
        return None, its, k
    U11, _s, V11t = np.linalg.svd(B11)
    Q = B  # (B's memory, no longer needed) diag(polar(B11), polar(B22))
    Q[:k, k:] = 0
    Q[k:, :k] = 0
    Q[:k, :k] = U11 @ V11t
    Q[k:, k:] = Q22
    if not np.shares_memory(Q22, B22):  # (the iterate may end in B22's memory)
        scratch.give(Q22)
    del Q22
    scratch.give(B22)
    del B22, B
    t_back = _tic()
    _ut_apply(Vu, Tu, Q, right=False, trans=False)  # Q_u diag(...)
    _ut_apply(Vv, Tv, Q, right=True, trans=True)  # ... Q_v^T
    _toc("polar/split", t_back, 8.0 * n * n * k)
    return Q, its, k


def _polar(M: np.ndarray, method: str, max_iter: int, ns_switch: float,
           overwrite: bool = False) -> tuple[np.ndarray, SolveInfo]:
    n = M.shape[0]
    if method == "svd":
        Q = _polar_svd(M)
        _require_finite(Q, "polar factor (SVD)")
        return Q, SolveInfo(path="svd")
    if method != "newton":
        raise ValueError(f"method must be 'auto', 'newton' or 'svd', got {method!r}")
    trace: list[float] = []
    Q, its, k = _polar_deflated(M, max_iter, ns_switch, trace, overwrite)
    if Q is None:
        trace.clear()
        k = 0
        Q, its = _polar_newton(M, max_iter, ns_switch, trace)
    newton, schulz = its if isinstance(its, tuple) else (its, 0)
    if Q is not None and _looks_orthogonal(Q):
        return Q, SolveInfo(path="newton", iterations=newton + schulz,
                            extra={"newton_steps": newton, "newton_schulz_steps": schulz,
                                   "deflated": k, "trace": trace})
    warnings.warn(
        f"Newton polar iteration failed (n={n}, {M.dtype}, {its} steps); using an SVD",
        NumericalWarning,
        stacklevel=3,
    )
    # M itself, or (when the split's result overwrote M's memory) the almost orthogonal
    # result, whose polar factor is the nearest orthogonal matrix to it
    Q = _polar_svd(Q if (overwrite and k and Q is not None and np.isfinite(Q).all()) else M)
    _require_finite(Q, "polar factor (SVD fallback)")
    return Q, SolveInfo(path="newton", fallback="svd", iterations=newton + schulz,
                        extra={"newton_steps": newton, "newton_schulz_steps": schulz, "deflated": k})


def _looks_orthogonal(Q: np.ndarray, probes: int = 3) -> bool:
    if not np.isfinite(Q).all():
        return False
    tol = 1e3 * float(np.finfo(Q.dtype).eps) * np.sqrt(Q.shape[0]) + 1e-6
    x = np.random.default_rng(54321).standard_normal((Q.shape[1], probes)).astype(Q.dtype)
    ratio = np.linalg.norm(Q @ x, axis=0) / np.linalg.norm(x, axis=0)
    ratio_t = np.linalg.norm(Q.T @ x, axis=0) / np.linalg.norm(x, axis=0)
    return bool(np.all(np.abs(ratio - 1) < tol) and np.all(np.abs(ratio_t - 1) < tol))


def procrustes(
    H: np.ndarray, T: np.ndarray, *, method: str = "auto", check_finite: bool = True
) -> tuple[np.ndarray, SolveInfo]:
    """Orthogonal ``beta`` (``L x L``) minimising ``||H beta - T||_F`` (eq. 13): the polar factor
    of ``M = H^T T``. ``H`` and ``T`` must have the same shape; ``check_finite=False`` skips the
    NaN/inf scan (callers that validated ``H`` and ``T``)."""
    if H.shape != T.shape:
        raise ValueError(f"Procrustes needs H and T of equal shape, got {H.shape} and {T.shape}")
    t0 = _tic()
    M = np.matmul(T.T, H, out=scratch.take((T.shape[1], H.shape[1]), np.result_type(H, T))).T  # F-order H^T T
    _toc("gram", t0, 2.0 * H.shape[0] * H.shape[1] * T.shape[1])
    return polar_factor(M, method=method, check_finite=check_finite, overwrite_m=True)  # (M is ours)


# --------------------------------------------------------------------------------------------
# random orthonormal weights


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
        scratch.give(R)
        return Q
    # (never seen for m >= 2k) the Householder construction
    return _random_orthonormal_stewart(rng, m, k, dtype)


def _random_orthonormal_stewart(rng: np.random.Generator, m: int, k: int, dtype: np.dtype) -> np.ndarray:
    """Stewart's (1980) Haar matrix: ``k`` Gaussian reflectors of lengths ``m, m-1, ...``."""
    G, tau, sign = random_reflectors(rng, m, k, dtype)
    Q = _householder_q(G, tau)
    scratch.give(G)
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
    n_workers = min(_n_threads(), n_chunks)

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

    _parallel(work, [(w,) for w in range(n_workers)])
    return out


def orthonormal_flops(m: int, k: int) -> float:
    """Flops :func:`random_orthonormal` spends on orthonormalising its ``m x k`` Gaussian:
    Cholesky-QR ``2 m k^2 + k^3/3`` (``m >= 2k``), else accumulating ``k`` reflectors
    ``2 m k^2 - 2 k^3/3`` (the ``?orgqr`` count)."""
    m, k = max(m, k), min(m, k)
    return 2.0 * m * k * k + k**3 / 3.0 if m >= 2 * k else 2.0 * m * k * k - 2.0 * k**3 / 3.0


#: reflectors per block when a Q factor is accumulated (:func:`_householder_q`)
_HOUSEHOLDER_BLOCK = 512


def _householder_q(G: np.ndarray, tau: np.ndarray, nb: int = _HOUSEHOLDER_BLOCK) -> np.ndarray:
    """``Q = H_0 H_1 ... H_{k-1}`` (first ``k`` columns, F-order) of the reflectors
    ``H_j = I - tau_j v_j v_j^T`` stored below the diagonal of ``G`` (``m x k``, unit diagonal
    implied, LAPACK convention): what ``?orgqr`` computes, with blocks of ``nb`` reflectors
    instead of LAPACK's 32.

    Backward accumulation: the block ``J`` of reflectors (columns ``j..e``) is the UT transform
    ``I - V T^{-1} V^T`` with ``T^{-1} = striu(V^T V) + diag(1/tau)`` (Puglisi 1992; Joffrain et
    al. 2006), applied by two GEMMs and a small triangular solve to the trailing block
    ``diag(I, C)`` accumulated so far. About ``(4/3) k^3 (1 + 3 nb / 2k)`` flops for ``m = k``; big
    GEMMs instead of ``?orgqr``'s narrow ``?larfb`` calls, which also degrade badly when other
    processes share the cores.
    """
    m, k = G.shape
    syrk, trsm, gemm = blas.get_blas_funcs(("syrk", "trsm", "gemm"), (G,))
    # two flat buffers hold the growing trailing blocks in turn (contiguous F-order prefixes):
    # taken once
    bufs = [scratch.take((m * k,), G.dtype), scratch.take((m * k,), G.dtype)]
    C: np.ndarray | None = None  # Q[e:, e:] accumulated so far (F-order)
    for step, j in enumerate(reversed(range(0, k, nb))):
        e = min(j + nb, k)
        b = e - j
        V = np.array(G[j:, j:e], order="F")  # (m-j) x b, unit lower trapezoidal
        for c in range(b):
            V[:c, c] = 0
            V[c, c] = 1
        Tinv = syrk(1.0, V, trans=1)  # upper triangle of V^T V
        Tinv.flat[:: b + 1] = 1.0 / tau[j:e]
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
    spare = bufs.pop(0 if np.shares_memory(bufs[1], C) else 1)
    del bufs
    scratch.give(spare)
    return C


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

