"""Regularised least squares (paper eqs. 5-8): Gram matrices, the lambda-free ridge system and
its solve by Cholesky, with a float64 fallback.

``H`` is the ``N x L`` hidden-layer output, ``T`` the ``N x q`` target, the output weights
``beta`` are ``L x q`` with ``H @ beta ~ T``. The Gram matrix is formed by ``?syrk`` on a
transposed view (no copy) and factored by ``?potrf``; an explicit inverse is never formed. A
factorisation that fails or is too ill-conditioned falls back to a robust float64 solver with a
:class:`~mmdelm.models.linalg.common.NumericalWarning`; a non-finite result raises
:class:`numpy.linalg.LinAlgError`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy.linalg import blas, lapack

from ...profiling import tic, toc
from .. import scratch
from .common import NumericalWarning, SolveInfo, require_finite

__all__ = ["gram", "RidgeSystem", "ridge_system", "solve_ridge"]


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
    t0 = tic()
    if H.flags.c_contiguous:
        # H.T is an F-contiguous (L x N) view: a a^T = H^T H, a^T a = H H^T
        G = syrk(1.0, H.T, beta=0.0, c=G, trans=1 if dual else 0, overwrite_c=1)
    else:
        # F-contiguous (or other) H: a = H, a^T a = H^T H, a a^T = H H^T
        G = syrk(1.0, np.asfortranarray(H), beta=0.0, c=G, trans=0 if dual else 1, overwrite_c=1)
    toc("gram", t0, float(N) * N * L if dual else float(N) * L * L)
    return G


def _sym_upper_norm2(A: np.ndarray, iters: int = 25) -> float:
    """Largest eigenvalue of the PSD matrix whose upper triangle is stored in ``A`` (power
    iteration with ``?symv``, fixed start vector: deterministic; a slight underestimate). Kept
    apart from the polar factor's :func:`~mmdelm.models.linalg.polar._power_norm2` (``A^T A``
    by two products, normalised in float64): see there."""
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
    projection and Gram are then computed once (see :mod:`mmdelm.models.joint`).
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
    t0 = tic()
    if dual:
        B = np.array(T, order="F", copy=True)
    else:
        # (T^T H)^T: C-order (q x L) result, i.e. the F-order (L x q) matrix H^T T, no copy.
        B = (T.T @ H).T
    toc("gram", t0, 0.0 if dual else 2.0 * H.shape[0] * H.shape[1] * T.shape[1])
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
    t0 = tic()
    norm2 = _sym_upper_norm2(G)
    toc("solve", t0, 0.0)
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
        require_finite(beta, "Moore-Penrose solution")
        return beta, info
    lam = float(lam)
    if not lam > 0 or not np.isfinite(lam):
        raise ValueError(f"lam must be > 0, None or inf, got {lam!r}")
    rmin = _default_rcond_min(dtype) if rcond_min is None else float(rcond_min)
    private = system is None  # its arrays may be overwritten
    if private:
        system = ridge_system(H, T, form=form, check_finite=False)
    dual = system.dual
    t0 = tic()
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
        require_finite(beta, "ridge solution")
    toc("solve", t0, flops)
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

