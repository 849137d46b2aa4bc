"""Dense linear algebra of the ELM: Gram matrices, regularised least squares, polar factors,
random orthonormal weights.

Everything here works in the dtype of its inputs (float32 or float64), calls BLAS/LAPACK
through :mod:`scipy.linalg` directly (``syrk``, ``potrf``/``potrs``, ``getrf``/``getrs``,
``symm``, ``trsm``, ``orgqr``), keeps Fortran/C orders such that no hidden transposed copy is
made, and never forms an explicit inverse of a Gram matrix. Failures are never silent: a
factorisation that fails or is too ill-conditioned falls back to a robust float64 solver with a
:class:`NumericalWarning`, and a non-finite result raises :class:`numpy.linalg.LinAlgError`.

Conventions (paper, eqs. 2-8, 13): ``H`` is the ``N x L`` hidden-layer output, ``T`` the
``N x q`` target, the output weights ``beta`` are ``L x q`` with ``H @ beta ~ T``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
from scipy.linalg import blas, lapack

__all__ = [
    "NumericalWarning",
    "SolveInfo",
    "sigmoid_",
    "gram",
    "solve_ridge",
    "polar_factor",
    "procrustes",
    "random_orthonormal",
    "float_dtype",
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
# activation


def sigmoid_(Z: np.ndarray) -> np.ndarray:
    """Logistic sigmoid in place, as ``0.5 tanh(z/2) + 0.5`` (numpy's SIMD ``tanh``: twice as
    fast as ``scipy.special.expit`` for float32, no overflow, exact limits 0 and 1; the error is
    absolute, ~eps, not relative, for outputs near 0)."""
    half = Z.dtype.type(0.5)
    Z *= half
    np.tanh(Z, out=Z)
    Z *= half
    Z += half
    return Z


# --------------------------------------------------------------------------------------------
# Gram matrices


def gram(H: np.ndarray, *, dual: bool = False) -> np.ndarray:
    """``H^T H`` (``dual=False``, ``L x L``) or ``H H^T`` (``dual=True``, ``N x N``) via ``?syrk``.

    Only the upper triangle of the returned Fortran-ordered matrix is meaningful (the lower one
    is left as zeros); ``?potrf(lower=0)`` reads exactly that triangle. ``H`` is used through a
    transposed view, so no copy is made for a C-contiguous ``H``.
    """
    syrk = blas.get_blas_funcs("syrk", (H,))
    if H.flags.c_contiguous:
        # H.T is an F-contiguous (L x N) view: a a^T = H^T H, a^T a = H H^T
        return syrk(1.0, H.T, trans=1 if dual else 0)
    # F-contiguous (or other) H: a = H, a^T a = H^T H, a a^T = H H^T
    return syrk(1.0, np.asfortranarray(H), trans=0 if dual else 1)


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


def _chol_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray | None:
    """Solve ``A X = B`` with ``A`` SPD (upper triangle), overwriting both; None when the
    factorisation fails or the result is not finite."""
    potrf, potrs = lapack.get_lapack_funcs(("potrf", "potrs"), (A,))
    c, info = potrf(A, lower=0, overwrite_a=1, clean=0)
    if info != 0:
        return None
    X, info = potrs(c, B, lower=0, overwrite_b=1)
    if info != 0 or not np.isfinite(X).all():
        return None
    return X


def _eigh_solve64(A64: np.ndarray, B64: np.ndarray) -> np.ndarray:
    """Symmetric (pseudo-)solve in float64 by eigendecomposition; eigenvalues at or below the
    rounding level ``n * eps * max|w|`` are treated as zero (pseudo-inverse on that subspace)."""
    w, V = scipy.linalg.eigh(A64, lower=False, driver="evd", overwrite_a=True, check_finite=False)
    tol = A64.shape[0] * np.finfo(np.float64).eps * max(float(np.abs(w).max(initial=0.0)), np.finfo(float).tiny)
    inv = np.zeros_like(w)
    keep = w > tol
    inv[keep] = 1.0 / w[keep]
    return V @ (inv[:, None] * (V.T @ B64))


def _ridge_system(H: np.ndarray, T: np.ndarray, lam: float, dual: bool) -> tuple[np.ndarray, np.ndarray]:
    """``(I/lam + H^T H, H^T T)`` (primal) or ``(I/lam + H H^T, T)`` (dual), the matrix
    Fortran-ordered with its upper triangle valid, the right-hand side Fortran-ordered."""
    A = gram(H, dual=dual)
    A.flat[:: A.shape[0] + 1] += A.dtype.type(1.0 / lam)
    if dual:
        B = np.array(T, order="F", copy=True)
    else:
        # (T^T H)^T: C-order (q x L) result, i.e. the F-order (L x q) matrix H^T T, no copy.
        B = (T.T @ H).T
    return A, B


def solve_ridge(
    H: np.ndarray,
    T: np.ndarray,
    lam: float | None,
    *,
    form: str = "auto",
    rcond_min: float | None = None,
    check_finite: bool = True,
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

    ``check_finite=False`` skips the NaN/inf scan of the inputs (callers that validated them);
    the result is always checked.
    """
    if H.ndim != 2 or T.ndim != 2 or H.shape[0] != T.shape[0]:
        raise ValueError(f"H {H.shape} and T {T.shape} must be 2-D with the same number of rows")
    if H.dtype != T.dtype:
        raise ValueError(f"H and T must share a dtype, got {H.dtype} and {T.dtype}")
    if check_finite and (not np.isfinite(H).all() or not np.isfinite(T).all()):
        raise ValueError("H or T contains NaN or infinity")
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
    if form == "auto":
        dual = N < L
    elif form in ("primal", "dual"):
        dual = form == "dual"
    else:
        raise ValueError(f"form must be 'auto', 'primal' or 'dual', got {form!r}")
    rmin = _default_rcond_min(dtype) if rcond_min is None else float(rcond_min)

    A, B = _ridge_system(H, T, lam, dual)
    # exact spectrum of A lies in [1/lam, ||H||^2 + 1/lam]: cond(A) <= 1 + lam ||H||_2^2
    rcond = min(1.0, 1.0 / (lam * _sym_upper_norm2(A)))
    info = SolveInfo(path="dual" if dual else "primal", rcond=rcond)
    X = _chol_solve(A, B) if rcond >= rmin else None
    del A, B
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
        X, info.fallback = _ridge_fallback64(H, T, lam, dual)
    beta = (H.T @ X) if dual else X
    beta = np.asfortranarray(beta, dtype=dtype)
    _require_finite(beta, "ridge solution")
    return beta, info


def _ridge_fallback64(H: np.ndarray, T: np.ndarray, lam: float, dual: bool) -> tuple[np.ndarray, str]:
    """The ridge system rebuilt in float64: Cholesky while cond <= 1/(100 eps64), else (or if it
    fails) the eigendecomposition pseudo-solve."""
    H64 = H if H.dtype == np.float64 else H.astype(np.float64)
    T64 = T if T.dtype == np.float64 else T.astype(np.float64)
    A, B = _ridge_system(H64, T64, lam, dual)
    if H.dtype != np.float64:
        rcond = min(1.0, 1.0 / (lam * _sym_upper_norm2(A)))
        if rcond >= _default_rcond_min(np.dtype(np.float64)):
            X = _chol_solve(A.copy(order="F"), B.copy(order="F"))
            if X is not None:
                return X, "float64-cholesky"
    return _eigh_solve64(A, B), "float64-eigh"


def _require_finite(X: np.ndarray, what: str) -> None:
    if not np.isfinite(X).all():
        raise np.linalg.LinAlgError(f"{what} is not finite even after the robust fallback")


# --------------------------------------------------------------------------------------------
# polar factor / orthogonal Procrustes (eq. 13)


def _power_norm2(A: np.ndarray, iters: int = 30) -> float:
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
        if abs(s_new - s) <= 1e-3 * s_new:
            return s_new
        s = s_new
    return s


def _polar_svd(M: np.ndarray) -> np.ndarray:
    try:
        U, _s, Vt = scipy.linalg.svd(M, full_matrices=False, lapack_driver="gesdd", check_finite=False)
    except np.linalg.LinAlgError:
        U, _s, Vt = scipy.linalg.svd(M, full_matrices=False, lapack_driver="gesvd", check_finite=False)
    return np.asfortranarray(U @ Vt)


def _polar_newton(
    M: np.ndarray, max_iter: int, ns_switch: float, trace: list[float] | None = None
) -> tuple[np.ndarray | None, Any]:
    """Scaled Newton iteration ``X <- (z X + X^{-T}/z)/2`` (Higham 1986) with the Byers-Xu (2008)
    scaling sequence, then Newton-Schulz ``X <- X (3I - X^T X)/2`` polishing once the iterate is in
    the quadratic regime. Returns ``(Q, (newton_steps, schulz_steps))``, or ``(None, k)`` when it
    does not converge; ``trace`` (if given) receives ``-kappa_estimate`` and each step's relative
    change."""
    n = M.shape[0]
    dtype = M.dtype
    eps = float(np.finfo(dtype).eps)
    # target deviation of the singular values from 1: the rounding level of an n x n product
    tol = 10.0 * np.sqrt(n) * eps
    a = _power_norm2(M)
    if a == 0.0:
        return np.eye(n, dtype=dtype, order="F"), 0
    if not np.isfinite(a):
        return None, 0
    X = np.asfortranarray(M / dtype.type(a))
    getrf, getrs = lapack.get_lapack_funcs(("getrf", "getrs"), (X,))
    scal, axpy = blas.get_blas_funcs(("scal", "axpy"), (X,))
    lu_buf = np.empty((n, n), dtype=dtype, order="F")
    spare: np.ndarray | None = None
    deltas: list[float] = trace if trace is not None else []
    zeta: float | None = None
    zeta_next = 1.0
    shifted = False
    err = np.inf  # predicted deviation of the current iterate's singular values from 1
    k = 0
    while k < max_iter:
        np.copyto(lu_buf, X)
        lu, piv, info = getrf(lu_buf, overwrite_a=1)
        Y = None
        if info == 0:
            if spare is None:
                spare = np.zeros((n, n), dtype=dtype, order="F")
            else:
                spare.fill(0)
            spare.flat[:: n + 1] = 1
            Y, info = getrs(lu, piv, spare, trans=1, overwrite_b=1)  # X^{-T}, in spare's memory
            if Y is not spare:  # (f2py made a copy: keep going with new buffers)
                spare = None
        del lu
        beta = 0.0
        if Y is not None and info == 0 and np.isfinite(Y).all() and zeta is None:
            beta = 1.0 / _power_norm2(Y)  # sigma_min(X) (sigma_max(X) ~ 1 after the scaling)
        if Y is None or info != 0 or not np.isfinite(Y).all() or (zeta is None and not beta > eps * eps):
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
        # Y <- (zeta X + Y / zeta) / 2 and d = ||Y - X|| / ||Y|| without temporaries
        y1, x1 = Y.reshape(-1, order="F"), X.reshape(-1, order="F")
        scal(0.5 / zeta, y1)
        axpy(x1, y1, a=0.5 * zeta)
        axpy(y1, x1, a=-1.0)  # X <- X - Y (X is not needed any more)
        d = float(np.linalg.norm(x1) / np.linalg.norm(y1))
        deltas.append(d)
        spare, X = X, Y  # the old iterate's memory becomes the next identity/solution buffer
        del x1, y1
        k += 1
        err = 0.5 * d * d  # Newton: e_{k+1} ~ e_k^2 / 2 and d_{k+1} ~ e_k
        if d <= ns_switch and abs(zeta - 1.0) < 0.1:
            break
    else:
        return None, k
    del lu_buf, spare
    symm, syrk = blas.get_blas_funcs(("symm", "syrk"), (X,))
    ns = 0
    while err > tol and ns < 4:
        S = syrk(1.0, X, trans=1)  # X^T X (upper triangle)
        P = symm(-0.5, S, X, side=1, lower=0)  # -0.5 X S  (B and C must not alias in BLAS)
        del S
        P += dtype.type(1.5) * X
        X = P
        err = 1.5 * err * err
        ns += 1
    return np.asfortranarray(X), (k, ns)


def polar_factor(
    M: np.ndarray, *, method: str = "auto", max_iter: int = 30, ns_switch: float = 5e-2
) -> tuple[np.ndarray, SolveInfo]:
    """Orthogonal polar factor ``U V^T`` of the square matrix ``M = U S V^T`` (eq. 13).

    ``method="newton"``: scaled Newton iteration (LU: ``?getrf`` + ``?getrs``, ~2.7 n^3 flops per
    step, 6-8 steps for the very ill-conditioned Procrustes matrices of the ELM-AE) with
    Newton-Schulz polishing; ``"svd"``: ``?gesdd`` (``?gesvd`` if it fails); ``"auto"``: SVD below
    ``n = POLAR_SVD_MAX_N``, Newton above. The Newton result is checked (finite, orthogonal on
    random probes) and replaced by the SVD one, with a :class:`NumericalWarning`, if it fails.
    For a rank-deficient ``M`` any orthogonal completion on the null space is a maximiser of
    ``tr(Q^T M)``; which one is returned depends on the method (rounding decides it).
    """
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise ValueError(f"polar_factor needs a square matrix, got {M.shape}")
    if not np.isfinite(M).all():
        raise ValueError("M contains NaN or infinity")
    n = M.shape[0]
    if method == "auto":
        method = "svd" if n < POLAR_SVD_MAX_N else "newton"
    if method == "svd":
        Q = _polar_svd(M)
        _require_finite(Q, "polar factor (SVD)")
        return Q, SolveInfo(path="svd")
    if method != "newton":
        raise ValueError(f"method must be 'auto', 'newton' or 'svd', got {method!r}")
    trace: list[float] = []
    Q, its = _polar_newton(M, max_iter, ns_switch, trace)
    newton, schulz = its if isinstance(its, tuple) else (its, 0)
    if Q is not None and _looks_orthogonal(Q):
        return Q, SolveInfo(path="newton", iterations=newton + schulz,
                            extra={"newton_steps": newton, "newton_schulz_steps": schulz,
                                   "trace": trace})
    warnings.warn(
        f"Newton polar iteration failed (n={n}, {M.dtype}, {its} steps); using an SVD",
        NumericalWarning,
        stacklevel=2,
    )
    Q = _polar_svd(M)
    _require_finite(Q, "polar factor (SVD fallback)")
    return Q, SolveInfo(path="newton", fallback="svd", iterations=newton + schulz,
                        extra={"newton_steps": newton, "newton_schulz_steps": schulz})


def _looks_orthogonal(Q: np.ndarray, probes: int = 3) -> bool:
    if not np.isfinite(Q).all():
        return False
    tol = 1e3 * float(np.finfo(Q.dtype).eps) * np.sqrt(Q.shape[0]) + 1e-6
    x = np.random.default_rng(54321).standard_normal((Q.shape[1], probes)).astype(Q.dtype)
    ratio = np.linalg.norm(Q @ x, axis=0) / np.linalg.norm(x, axis=0)
    ratio_t = np.linalg.norm(Q.T @ x, axis=0) / np.linalg.norm(x, axis=0)
    return bool(np.all(np.abs(ratio - 1) < tol) and np.all(np.abs(ratio_t - 1) < tol))


def procrustes(
    H: np.ndarray, T: np.ndarray, *, method: str = "auto"
) -> tuple[np.ndarray, SolveInfo]:
    """Orthogonal ``beta`` (``L x L``) minimising ``||H beta - T||_F`` (eq. 13): the polar factor
    of ``M = H^T T``. ``H`` and ``T`` must have the same shape."""
    if H.shape != T.shape:
        raise ValueError(f"Procrustes needs H and T of equal shape, got {H.shape} and {T.shape}")
    M = (T.T @ H).T  # F-order H^T T without a transposed copy
    return polar_factor(M, method=method)


# --------------------------------------------------------------------------------------------
# random orthonormal weights


def random_orthonormal(rng: np.random.Generator, m: int, k: int, dtype: Any = np.float32) -> np.ndarray:
    """Haar-distributed ``m x k`` matrix with orthonormal columns (``m >= k``), Fortran order.

    Mathematically the Q factor, with a positive-diagonal R, of an ``m x k`` standard Gaussian
    matrix (Kasun et al. 2013). Two exact ways of drawing it, picked by shape:

    * ``m >= 2k`` (condition number of the Gaussian < 6): Cholesky-QR, ``Q = G R^{-1}`` with
      ``R = chol(G^T G)`` (``?syrk``, ``?potrf``, ``?trsm``): the unique QR with ``R_ii > 0``.
    * otherwise (square-ish, ill-conditioned Gaussians): Stewart (1980): the Householder vectors of
      the QR of a Gaussian are themselves independent Gaussians of decreasing length, so they are
      drawn directly and only ``?orgqr`` is run (no ``?geqrf``); columns are sign-corrected to
      ``R_ii > 0``, giving exactly the Haar distribution.

    The Gaussians are always drawn in float64 (``rng.standard_normal``), so float32 and float64
    models see the same random numbers.
    """
    dtype = float_dtype(dtype)
    if not (m >= k >= 1):
        raise ValueError(f"random_orthonormal needs m >= k >= 1, got {m} x {k}")
    G = np.asfortranarray(rng.standard_normal((k, m)).T, dtype=dtype)  # F-order m x k
    if m >= 2 * k:
        syrk = blas.get_blas_funcs("syrk", (G,))
        potrf = lapack.get_lapack_funcs("potrf", (G,))
        trsm = blas.get_blas_funcs("trsm", (G,))
        C = syrk(1.0, G, trans=1)
        R, info = potrf(C, lower=0, overwrite_a=1, clean=1)
        if info == 0:
            return trsm(1.0, R, G, side=1, lower=0, overwrite_b=1)
        # (never seen for m >= 2k) fall through to the Householder construction
        G = np.asfortranarray(rng.standard_normal((k, m)).T, dtype=dtype)
    tau, sign = _stewart_reflectors(G)
    orgqr = lapack.get_lapack_funcs("orgqr", (G,))
    Q, _work, info = orgqr(G, tau, lwork=max(1, 64 * k), overwrite_a=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"?orgqr failed with info={info}")
    Q *= sign[None, :]
    return Q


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

