"""The orthogonal polar factor and orthogonal Procrustes (paper eq. 13): scaled Newton with a
dominant subspace split off first, Newton-Schulz polishing, an SVD for small matrices and as the
checked fallback (with a :class:`~mmdelm.models.linalg.common.NumericalWarning`)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import scipy.linalg
from scipy.linalg import blas, lapack

from ...profiling import tic, toc
from .. import scratch
from . import threads
from .common import NumericalWarning, SolveInfo, require_finite
from .reflectors import unit_lower, ut_apply, ut_factor

__all__ = ["POLAR_SVD_MAX_N", "polar_factor", "polar_target", "polar_flops", "procrustes"]

#: Polar factors of matrices smaller than this are computed by an SVD under ``method="auto"``.
POLAR_SVD_MAX_N = 256


def _power_norm2(A: np.ndarray, iters: int = 30, rtol: float = 1e-3) -> float:
    """Estimate of ``||A||_2`` (power iteration on ``A^T A`` with a fixed start: deterministic).
    The iterate is renormalised after every product and norms are taken in float64, so huge
    matrices (inverses of nearly singular ones) do not overflow. Not one loop with the ridge
    solve's :func:`~mmdelm.models.linalg.ridge._sym_upper_norm2`, which iterates with one
    ``?symv`` on a stored triangle, normalises in the working dtype (here: in float64, then
    rounded) and stops at another tolerance: a shared loop would change the float32 rounding of
    one of them, hence the models' results."""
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

    parts = threads.parallel(cols, threads.spans(n, threads.n_threads(), tile))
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
        t_lu = tic()
        Z, pinv = _lu_inverse(X, buf1, buf2)  # Z lives in buf2; buf1 holds the LU factors
        toc("polar/lu-inverse", t_lu, 2.0 * n**3)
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
        t_up = tic()
        # the change of the iterate decides the stop, which needs zeta ~ 1 as well: before that
        # (the first steps) it is not computed
        late = abs(zeta - 1.0) < 0.1
        d_num, d_den = _newton_update(buf2, X, buf1, 0.5 * zeta, 0.5 / zeta, diff=late)  # next iterate, in Z's memory
        toc("polar/update", t_up, 0.0)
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
    del buf1, buf2
    symm, syrk = blas.get_blas_funcs(("symm", "syrk"), (X,))
    ns = 0
    t_ns = tic()
    while err > tol and ns < 4:
        S = syrk(1.0, X, beta=0.0, c=scratch.take((n, n), dtype, order="F"), trans=1, overwrite_c=1)  # X^T X (upper)
        # -0.5 X S (B and C must not alias in BLAS)
        P = symm(-0.5, S, X, beta=0.0, c=scratch.take((n, n), dtype, order="F"), side=1, lower=0, overwrite_c=1)
        del S
        P += dtype.type(1.5) * X
        X = P
        err = 1.5 * err * err
        ns += 1
    toc("polar/newton-schulz", t_ns, 3.0 * n**3 * ns)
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
    t0 = tic()
    Q, info = _polar(M, method, max_iter, ns_switch, overwrite_m)
    toc("polar", t0, polar_flops(n, info))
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
    t_split = tic()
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
    Vu, Vv = unit_lower(Vu), unit_lower(Vv)
    Tu, Tv = ut_factor(Vu, tau_u), ut_factor(Vv, tau_v)
    in_place = overwrite and M.flags.f_contiguous
    norm_m = float(np.linalg.norm(M.reshape(-1, order="F")))
    B = M if in_place else np.array(M, order="F")

    def restore() -> None:  # M = Q_u B Q_v^T again (up to rounding) for the caller's fallback
        if in_place:
            ut_apply(Vu, Tu, B, right=False, trans=False)
            ut_apply(Vv, Tv, B, right=True, trans=True)

    ut_apply(Vu, Tu, B, right=False, trans=True)  # Q_u^T M
    ut_apply(Vv, Tv, B, right=True, trans=False)  # Q_u^T M Q_v
    off = np.sqrt(float(np.linalg.norm(B[:k, k:]) ** 2 + np.linalg.norm(B[k:, :k]) ** 2))
    if not off <= DEFLATE_MAX_OFF * eps * norm_m:
        restore()
        return None, None, 0
    B22 = scratch.take((n - k, n - k), dtype, order="F")
    np.copyto(B22, B[k:, k:])
    B11 = B[:k, :k].astype(np.float64)
    toc("polar/split", t_split, 12.0 * n * n * p + 8.0 * n * n * k)
    Q22, its = _polar_newton(B22, max_iter, ns_switch, trace, norm2=float(s[k]),  # ||B22|| ~ sigma_{k+1}
                             overwrite=True)
    if Q22 is None:
        del B22
        restore()
        return None, its, k
    U11, _s, V11t = np.linalg.svd(B11)
    Q = B  # (B's memory, no longer needed) diag(polar(B11), polar(B22))
    Q[:k, k:] = 0
    Q[k:, :k] = 0
    Q[:k, :k] = U11 @ V11t
    Q[k:, k:] = Q22
    del Q22, B22, B
    t_back = tic()
    ut_apply(Vu, Tu, Q, right=False, trans=False)  # Q_u diag(...)
    ut_apply(Vv, Tv, Q, right=True, trans=True)  # ... Q_v^T
    toc("polar/split", t_back, 8.0 * n * n * k)
    return Q, its, k


def _polar(M: np.ndarray, method: str, max_iter: int, ns_switch: float,
           overwrite: bool = False) -> tuple[np.ndarray, SolveInfo]:
    n = M.shape[0]
    if method == "svd":
        Q = _polar_svd(M)
        require_finite(Q, "polar factor (SVD)")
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
    require_finite(Q, "polar factor (SVD fallback)")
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
    t0 = tic()
    M = np.matmul(T.T, H, out=scratch.take((T.shape[1], H.shape[1]), np.result_type(H, T))).T  # F-order H^T T
    toc("gram", t0, 2.0 * H.shape[0] * H.shape[1] * T.shape[1])
    return polar_factor(M, method=method, check_finite=check_finite, overwrite_m=True)  # (M is ours)

