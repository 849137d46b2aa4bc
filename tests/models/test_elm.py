"""Numerical core of the ELM checked against independent truth (small float64 problems)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmdelm.models import (
    ELMAEStack,
    ELMAutoEncoder,
    RidgeReadout,
    NumericalWarning,
    gram,
    layer_rng,
    polar_factor,
    procrustes,
    random_hidden_weights,
    random_orthonormal,
    reuse_random_weights,
    ridge_system,
    solve_ridge,
)
from mmdelm.models import autoencoder as la_ae
from mmdelm.models.linalg import activation as la_act
from mmdelm.models.linalg import orthonormal as la_orth
from mmdelm.models.linalg import polar as la_polar
from mmdelm.models.linalg import reflectors as la_refl
from mmdelm.models.linalg import ridge as la_ridge
from mmdelm.models.linalg import threads as la_threads
from mmdelm.models.linalg.activation import sigmoid_
from mmdelm.models.linalg.polar import polar_target


def _problem(N, L, q=3, seed=0, dtype=np.float64):
    rng = np.random.default_rng(seed)
    H = rng.random((N, L)).astype(dtype)
    T = rng.standard_normal((N, q)).astype(dtype)
    return H, T


def _ridge_truth_primal(H, T, lam):
    L = H.shape[1]
    return np.linalg.solve(np.eye(L) / lam + H.T @ H, H.T @ T)


# ---------------------------------------------------------------------------------------------
# regularised least squares: eqs. (6), (7), (8)


@pytest.mark.parametrize("lam", [1e-2, 1.0, 37.0])
def test_primal_equals_normal_equations(lam):
    H, T = _problem(80, 25)
    beta, info = solve_ridge(H, T, lam)
    assert info.path == "primal" and info.fallback is None
    np.testing.assert_allclose(beta, _ridge_truth_primal(H, T, lam), rtol=1e-9, atol=1e-11)


def test_dual_equals_normal_equations():
    H, T = _problem(20, 70)
    lam = 3.0
    beta, info = solve_ridge(H, T, lam)
    assert info.path == "dual"
    truth = H.T @ np.linalg.solve(np.eye(20) / lam + H @ H.T, T)  # eq. (8) with the corrected inverse
    np.testing.assert_allclose(beta, truth, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(beta, _ridge_truth_primal(H, T, lam), rtol=1e-8, atol=1e-10)


@settings(max_examples=20, deadline=None)
@given(N=st.integers(3, 40), L=st.integers(3, 40), lam=st.floats(1e-3, 1e3), seed=st.integers(0, 10**6))
def test_primal_and_dual_forms_agree(N, L, lam, seed):
    H, T = _problem(N, L, q=2, seed=seed)
    bp, ip = solve_ridge(H, T, lam, form="primal")
    bd, idl = solve_ridge(H, T, lam, form="dual")
    assert ip.path == "primal" and idl.path == "dual"
    scale = max(1.0, float(np.abs(bp).max()))
    np.testing.assert_allclose(bp, bd, rtol=1e-7, atol=1e-9 * scale)


@pytest.mark.parametrize("shape", [(60, 15), (15, 60)])
@pytest.mark.parametrize("lam", [None, np.inf])
def test_moore_penrose_path_equals_pinv(shape, lam):
    H, T = _problem(*shape)
    beta, info = solve_ridge(H, T, lam)
    assert info.path == "pinv"
    np.testing.assert_allclose(beta, np.linalg.pinv(H) @ T, rtol=1e-8, atol=1e-10)


def test_float32_path_close_to_float64():
    H, T = _problem(200, 50)
    b64, _ = solve_ridge(H, T, 1.0)
    b32, _ = solve_ridge(H.astype(np.float32), T.astype(np.float32), 1.0)
    assert b32.dtype == np.float32
    np.testing.assert_allclose(b32, b64, rtol=0, atol=2e-3 * np.abs(b64).max())


def test_gram_is_syrk_upper_triangle():
    H, _ = _problem(30, 12)
    G = gram(H)
    np.testing.assert_allclose(np.triu(G), np.triu(H.T @ H), rtol=1e-12)
    K = gram(H, dual=True)
    np.testing.assert_allclose(np.triu(K), np.triu(H @ H.T), rtol=1e-12)
    Gf = gram(np.asfortranarray(H))
    np.testing.assert_allclose(np.triu(Gf), np.triu(H.T @ H), rtol=1e-12)


def test_ill_conditioned_gram_falls_back_with_warning_float32():
    rng = np.random.default_rng(1)
    H0 = rng.random((50, 10)).astype(np.float32)
    H = np.hstack([H0, H0, H0])  # rank 10 of 30: singular Gram
    T = rng.standard_normal((50, 2)).astype(np.float32)
    with pytest.warns(NumericalWarning, match="float64"):
        beta, info = solve_ridge(H, T, 1e12)
    assert info.fallback is not None
    assert beta.dtype == np.float32 and np.isfinite(beta).all()
    # the answer is the (nearly) minimum-norm least-squares solution of the float64 problem
    ref = np.linalg.pinv(H.astype(np.float64)) @ T.astype(np.float64)
    np.testing.assert_allclose(H @ beta, H.astype(np.float64) @ ref, atol=1e-3)


def test_hopeless_condition_uses_eigh_fallback_float64():
    rng = np.random.default_rng(2)
    H0 = rng.random((40, 8))
    H = np.hstack([H0, H0])
    T = rng.standard_normal((40, 3))
    with pytest.warns(NumericalWarning):
        beta, info = solve_ridge(H, T, 1e30)
    assert info.fallback == "float64-eigh"
    assert np.isfinite(beta).all()
    np.testing.assert_allclose(beta, np.linalg.pinv(H) @ T, rtol=1e-6, atol=1e-8)


def test_failed_cholesky_triggers_fallback(monkeypatch):
    H, T = _problem(60, 20)
    real = la_ridge._chol_solve
    calls = []

    def failing(A, B):
        calls.append(A.dtype)
        if len(calls) == 1:
            return None  # the fast path "fails"
        return real(A, B)

    monkeypatch.setattr(la_ridge, "_chol_solve", failing)
    with pytest.warns(NumericalWarning, match="Cholesky factorisation failed"):
        beta, info = solve_ridge(H, T, 1.0)
    assert info.fallback is not None
    np.testing.assert_allclose(beta, _ridge_truth_primal(H, T, 1.0), rtol=1e-8)


def test_nonfinite_result_raises_instead_of_returning_nan(monkeypatch):
    H, T = _problem(30, 10)
    monkeypatch.setattr(la_ridge, "_chol_solve", lambda A, B: None)
    monkeypatch.setattr(la_ridge, "_eigh_solve64", lambda w, V, shift, B: np.full((V.shape[0], B.shape[1]), np.nan))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        with pytest.raises(np.linalg.LinAlgError):
            solve_ridge(H, T, 1.0)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("q", [1, 2, la_ridge._TRSV_MAX_Q, la_ridge._TRSV_MAX_Q + 1, 9])  # ?trsv and ?potrs paths
def test_chol_solve_equals_the_dense_solve_for_any_number_of_right_hand_sides(dtype, q):
    rng = np.random.default_rng(q)
    H = rng.standard_normal((120, 40)).astype(dtype)
    A = H.T @ H + np.eye(40, dtype=dtype)  # cond ~ 15
    B = rng.standard_normal((40, q)).astype(dtype)
    ref = np.linalg.solve(A.astype(np.float64), B.astype(np.float64))
    X = la_ridge._chol_solve(np.asfortranarray(np.triu(A)), B.copy(order="F"))  # reads the upper triangle
    assert X.shape == (40, q) and X.dtype == dtype
    np.testing.assert_allclose(X, ref, rtol=0, atol=1e3 * np.finfo(dtype).eps * np.abs(ref).max())
    assert la_ridge._chol_solve(np.zeros((40, 40), dtype=dtype, order="F"), B.copy(order="F")) is None  # not SPD
    B[0, -1] = np.inf
    assert la_ridge._chol_solve(np.asfortranarray(np.triu(A)), B.copy(order="F")) is None  # not finite


@pytest.mark.parametrize("shape", [(60, 20), (20, 60)])  # primal and dual
def test_a_shared_ridge_system_gives_each_lambda_bit_for_bit(shape):
    # one Gram for a lambda grid (the fast path, the float64 Cholesky and the eigh fallbacks)
    rng = np.random.default_rng(3)
    H0 = rng.random((shape[0], shape[1] // 2)).astype(np.float32)
    H = np.hstack([H0, H0 + 1e-3 * rng.random(H0.shape, dtype=np.float32)])  # nearly rank-deficient
    T = rng.standard_normal((shape[0], 3)).astype(np.float32)
    system = ridge_system(H, T)
    gram0, rhs0 = system.gram.copy(), system.rhs.copy()
    fallbacks = set()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        for lam in (1.0, 1e4, 1e9, 1e30):
            alone, info = solve_ridge(H, T, lam)
            shared, info_shared = solve_ridge(H, T, lam, system=system)
            np.testing.assert_array_equal(shared, alone)
            assert info_shared.fallback == info.fallback and info_shared.rcond == info.rcond
            fallbacks.add(info.fallback)
    assert fallbacks == {None, "float64-cholesky", "float64-eigh"}  # every path was exercised
    np.testing.assert_array_equal(system.gram, gram0)
    np.testing.assert_array_equal(system.rhs, rhs0)


def test_a_ridge_system_of_other_inputs_is_refused():
    H, T = _problem(30, 10)
    system = ridge_system(H, T)
    with pytest.raises(ValueError, match="not computed from"):
        solve_ridge(H.copy(), T, 1.0, system=system)
    with pytest.raises(ValueError, match="not computed from"):
        solve_ridge(H, T, 1.0, form="dual", system=system)


def test_solve_ridge_rejects_bad_input():
    H, T = _problem(10, 4)
    with pytest.raises(ValueError):
        solve_ridge(H, T[:5], 1.0)
    with pytest.raises(ValueError):
        solve_ridge(H, T, -1.0)
    Hn = H.copy()
    Hn[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        solve_ridge(Hn, T, 1.0)
    with pytest.raises(ValueError):
        solve_ridge(H, T, 1.0, form="sideways")


# ---------------------------------------------------------------------------------------------
# orthogonal Procrustes / polar factor: eq. (13)


def _random_orthogonal(rng, n):
    Q, R = np.linalg.qr(rng.standard_normal((n, n)))
    return Q * np.sign(np.diag(R))


@pytest.mark.parametrize("method", ["newton", "svd", "auto"])
def test_procrustes_is_orthogonal_optimal_and_matches_svd(method):
    rng = np.random.default_rng(3)
    N, L = 90, 25
    H = rng.random((N, L))
    T = H @ _random_orthogonal(rng, L) + 0.3 * rng.standard_normal((N, L))
    beta, info = procrustes(H, T, method=method)
    np.testing.assert_allclose(beta.T @ beta, np.eye(L), atol=1e-12)
    U, _s, Vt = np.linalg.svd(H.T @ T)  # eq. (13), computed independently
    np.testing.assert_allclose(beta, U @ Vt, atol=1e-10)
    best = np.linalg.norm(H @ beta - T)
    for _ in range(200):
        assert np.linalg.norm(H @ _random_orthogonal(rng, L) - T) >= best


def test_polar_newton_float32_matches_svd_objective_on_ill_conditioned_matrix():
    rng = np.random.default_rng(4)
    n = 300
    U = _random_orthogonal(rng, n)
    V = _random_orthogonal(rng, n)
    s = np.logspace(0, -9, n)  # condition 1e9: numerically singular in float32
    M = (U * s) @ V.T
    Q, info = polar_factor(M.astype(np.float32), method="newton")
    assert info.path == "newton" and info.fallback is None
    Q64 = Q.astype(np.float64)
    target = polar_target(n, np.float32)  # 2e-5: the iteration stops there (the SVD gets 2e-7)
    assert np.abs(Q64.T @ Q64 - np.eye(n)).max() < 2 * target
    assert abs(s.sum() - np.sum(Q64 * M)) <= 1e-5 * s.sum()  # the trace objective within float32 rounding


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_polar_of_rank_deficient_matrix(dtype):
    rng = np.random.default_rng(5)
    n = 280
    M = rng.standard_normal((n, n))
    M[:, :40] = 0.0  # exactly rank deficient
    M[:15] = 0.0
    Q, info = polar_factor(M.astype(dtype), method="newton")
    Q64 = Q.astype(np.float64)
    tol = 1e-12 if dtype == np.float64 else 1e-5
    assert np.abs(Q64.T @ Q64 - np.eye(n)).max() < 10 * tol
    nuclear = np.linalg.svd(M, compute_uv=False).sum()
    assert abs(nuclear - np.sum(Q64 * M)) <= tol * nuclear * 10


def test_polar_zero_matrix_and_bad_input():
    Q, _ = polar_factor(np.zeros((300, 300)), method="newton")
    np.testing.assert_array_equal(Q, np.eye(300))
    with pytest.raises(ValueError):
        polar_factor(np.zeros((3, 4)))
    with pytest.raises(ValueError):
        polar_factor(np.full((3, 3), np.nan))


def test_newton_failure_falls_back_to_svd(monkeypatch):
    rng = np.random.default_rng(6)
    M = rng.standard_normal((300, 300))
    monkeypatch.setattr(la_polar, "_polar_newton", lambda M, max_iter, ns, trace=None: (None, 3))
    with pytest.warns(NumericalWarning, match="SVD"):
        Q, info = polar_factor(M, method="newton")
    assert info.fallback == "svd"
    U, _s, Vt = np.linalg.svd(M)
    np.testing.assert_allclose(Q, U @ Vt, atol=1e-10)


# ---------------------------------------------------------------------------------------------
# random orthonormal weights


@pytest.mark.parametrize("shape", [(40, 40), (60, 25), (100, 20), (33, 1)])
def test_random_orthonormal_columns_and_determinism(shape):
    m, k = shape
    Q = random_orthonormal(np.random.default_rng(7), m, k, np.float64)
    assert Q.shape == (m, k)
    np.testing.assert_allclose(Q.T @ Q, np.eye(k), atol=1e-12)
    Q2 = random_orthonormal(np.random.default_rng(7), m, k, np.float64)
    np.testing.assert_array_equal(Q, Q2)
    Q32 = random_orthonormal(np.random.default_rng(7), m, k, np.float32)
    assert Q32.dtype == np.float32
    np.testing.assert_allclose(Q32, Q, atol=1e-5)  # same random numbers in both dtypes


def test_random_orthonormal_is_haar_like():
    # first column of a Haar matrix is uniform on the sphere: E[q_1^2] = 1/m, E[q_11] = 0
    m = 6
    qs = np.array([random_orthonormal(np.random.default_rng(s), m, m, np.float64)[:, 0] for s in range(3000)])
    np.testing.assert_allclose((qs**2).mean(axis=0), 1 / m, atol=0.02)
    np.testing.assert_allclose(qs.mean(axis=0), 0.0, atol=0.05)


@pytest.mark.parametrize("d,L", [(30, 12), (12, 30), (20, 20)])
def test_ae_random_weights_orthonormal_rows_or_columns(d, L):
    A, b = random_hidden_weights(np.random.default_rng(0), d, L, weights="orthogonal", bias="unit",
                                 scale=1.0, dtype=np.dtype(np.float64))
    assert A.shape == (d, L)
    if L <= d:
        np.testing.assert_allclose(A.T @ A, np.eye(L), atol=1e-12)  # orthonormal columns
    else:
        np.testing.assert_allclose(A @ A.T, np.eye(d), atol=1e-12)  # orthonormal rows (transpose)
    assert abs(np.linalg.norm(b) - 1) < 1e-12


# ---------------------------------------------------------------------------------------------
# ELM-AE layer against a hand computation of Algorithm 1's inner loop


def _sigmoid(z):
    return 1.0 / (1.0 + np.exp(-z))


def test_ae_ridge_layer_matches_algorithm_1():
    rng = np.random.default_rng(8)
    X = rng.standard_normal((70, 12))
    ae = ELMAutoEncoder(n_hidden=30, lam=2.0, random_state=11, name="rgb", layer_index=1, dtype="float64")
    out = ae.fit_transform(X)
    A, b = random_hidden_weights(layer_rng(11, "rgb", 1), 12, 30, weights="orthogonal", bias="unit",
                                 scale=1.0, dtype=np.dtype(np.float64))
    H = _sigmoid(X @ A + b)
    beta = np.linalg.solve(np.eye(30) / 2.0 + H.T @ H, H.T @ X)  # eq. (7), T = X
    np.testing.assert_allclose(ae.W_, beta.T, rtol=1e-8, atol=1e-10)  # eq. (14)
    np.testing.assert_allclose(out, _sigmoid(X @ beta.T + b), rtol=1e-10)  # "Update"
    np.testing.assert_array_equal(ae.transform(X), out)
    assert ae.solver_ == "ridge"


def test_ae_procrustes_layer_matches_svd_solution():
    rng = np.random.default_rng(9)
    X = rng.random((80, 20))
    ae = ELMAutoEncoder(n_hidden=20, random_state=3, dtype="float64")
    out = ae.fit_transform(X)
    assert ae.solver_ == "procrustes"
    A, b = random_hidden_weights(layer_rng(3, "input", 0), 20, 20, weights="orthogonal", bias="unit",
                                 scale=1.0, dtype=np.dtype(np.float64))
    H = _sigmoid(X @ A + b)
    U, _s, Vt = np.linalg.svd(H.T @ X)
    beta = U @ Vt
    np.testing.assert_allclose(ae.W_, beta.T, atol=1e-10)
    np.testing.assert_allclose(out, _sigmoid(X @ beta.T + b), atol=1e-10)


def test_ae_update_without_bias():
    rng = np.random.default_rng(10)
    X = rng.standard_normal((40, 6))
    ae = ELMAutoEncoder(n_hidden=9, random_state=0, update_bias=False, dtype="float64")
    out = ae.fit_transform(X)
    np.testing.assert_allclose(out, _sigmoid(X @ ae.W_), rtol=1e-12)


def test_sigmoid_in_place_is_stable():
    z = np.array([-1000.0, -5.0, 0.0, 5.0, 1000.0], dtype=np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = sigmoid_(z)
    assert out is z
    ref = np.array([0.0, 1.0 / (1.0 + np.exp(5.0)), 0.5, 1.0 / (1.0 + np.exp(-5.0)), 1.0])
    np.testing.assert_allclose(out, ref, atol=1e-7)


# ---------------------------------------------------------------------------------------------
# fast kernels against their plain definitions


def _sigmoid_ref(Z, b=None):
    """``0.5 tanh((Z + b) / 2) + 0.5`` as whole-array expressions: the kernel's operations in its
    order, without blocks, threads or in-place passes."""
    half = Z.dtype.type(0.5)
    return np.tanh((Z if b is None else Z + b) * half) * half + half


@pytest.mark.parametrize("threads", [1, 3])
@pytest.mark.parametrize("shape", [(7,), (5, 3), (1100, 700), (3000, 90)])
def test_bias_sigmoid_blocked_threaded_equals_plain_passes(monkeypatch, threads, shape):
    monkeypatch.setattr(la_threads, "n_threads", lambda: threads)
    rng = np.random.default_rng(11)
    Z = (4 * rng.standard_normal(shape)).astype(np.float32)
    b = rng.standard_normal(shape[-1]).astype(np.float32) if len(shape) == 2 else None
    for layout in (Z, np.asfortranarray(Z)):
        work = layout.copy(order="K")
        out = la_act.bias_sigmoid_(work, b)
        assert out is work
        np.testing.assert_array_equal(out, _sigmoid_ref(Z, b))  # bit for bit, any blocking
    view = Z[:, ::2] if Z.ndim == 2 else Z[::2]
    ref = _sigmoid_ref(view)
    np.testing.assert_array_equal(la_act.bias_sigmoid_(view, None), ref)  # non-contiguous


def test_standard_normal_is_deterministic_thread_independent_and_dtype_free(monkeypatch):
    count = 2 * la_orth._RNG_CHUNK + 12345
    draws = {}
    for threads in (1, 2, 5):
        monkeypatch.setattr(la_threads, "n_threads", lambda t=threads: t)
        draws[threads] = la_orth.standard_normal(np.random.default_rng(3), count, np.float64)
    np.testing.assert_array_equal(draws[1], draws[2])
    np.testing.assert_array_equal(draws[1], draws[5])
    z32 = la_orth.standard_normal(np.random.default_rng(3), count, np.float32)
    np.testing.assert_array_equal(z32, draws[1].astype(np.float32))
    z = draws[1]
    assert abs(z.mean()) < 5 / np.sqrt(count) and abs(z.var() - 1) < 5 * np.sqrt(2 / count)
    rng = np.random.default_rng(3)
    assert not np.array_equal(la_orth.standard_normal(rng, 100), la_orth.standard_normal(rng, 100))  # new numbers


@pytest.mark.parametrize("cast_block", [la_orth._RNG_CAST_BLOCK, 1000])  # (1000 does not divide a chunk)
def test_standard_normal_chunks_are_unbroken_draws_of_the_spawned_streams(monkeypatch, cast_block):
    monkeypatch.setattr(la_orth, "_RNG_CAST_BLOCK", cast_block)
    count = 2 * la_orth._RNG_CHUNK + 12345
    children = np.random.default_rng(4).spawn(3)
    ref = np.concatenate([c.standard_normal(min(la_orth._RNG_CHUNK, count - i * la_orth._RNG_CHUNK))
                          for i, c in enumerate(children)])
    np.testing.assert_array_equal(la_orth.standard_normal(np.random.default_rng(4), count, np.float64), ref)
    np.testing.assert_array_equal(la_orth.standard_normal(np.random.default_rng(4), count, np.float32),
                                  ref.astype(np.float32))


@pytest.mark.parametrize("m,k,nb", [(300, 300, 64), (300, 200, 64), (301, 301, 512), (9, 4, 2), (5, 5, 1)])
def test_blocked_householder_accumulation_equals_orgqr(m, k, nb):
    from scipy.linalg import lapack

    G = np.asfortranarray(np.random.default_rng(12).standard_normal((k, m)).T)
    tau, _sign = la_orth._stewart_reflectors(G)
    Q_lapack, _work, info = lapack.dorgqr(G.copy(order="F"), tau)
    assert info == 0
    np.testing.assert_allclose(la_refl.householder_q(G, tau, nb), Q_lapack, atol=1e-13)


def test_stewart_orthonormal_matrix_is_haar():
    # for Haar Q (n x n), the trace is approximately N(0, 1); E[Q_11^2] = 1/n; det = +-1 equally
    n = 5
    Qs = [random_orthonormal(np.random.default_rng(s), n, n, np.float64) for s in range(4000)]
    tr = np.array([np.trace(Q) for Q in Qs])
    assert abs(tr.mean()) < 0.06 and abs(tr.var() - 1) < 0.1
    det = np.array([np.linalg.det(Q) for Q in Qs])
    np.testing.assert_allclose(np.abs(det), 1, atol=1e-12)
    assert abs(np.mean(det > 0) - 0.5) < 0.04


def test_lu_inverse_from_factors():
    rng = np.random.default_rng(13)
    X = np.asfortranarray(rng.standard_normal((120, 120)))
    Z, pinv = la_polar._lu_inverse(X, np.empty_like(X, order="F"), np.empty_like(X, order="F"))
    np.testing.assert_allclose(Z[:, pinv], np.linalg.inv(X), rtol=1e-10, atol=1e-12)
    S = X.copy(order="F")
    S[:, 7] = 0.0  # exactly singular: U has a zero pivot
    assert la_polar._lu_inverse(S, np.empty_like(S, order="F"), np.empty_like(S, order="F"))[0] is None


def _dominant_case(n, k, gap, seed, dtype):
    rng = np.random.default_rng(seed)
    U, V = _random_orthogonal(rng, n), _random_orthogonal(rng, n)
    s = np.concatenate([gap * np.linspace(3, 1, k), np.logspace(0, -3, n - k)])
    return ((U * s) @ V.T).astype(dtype), s


@pytest.mark.parametrize("k", [1, 7])
def test_polar_deflates_a_dominant_subspace_and_matches_svd(k):
    M, s = _dominant_case(300, k, 1e4, 14, np.float64)
    Q, info = polar_factor(M, method="newton")
    assert info.extra["deflated"] == k and info.fallback is None
    U, _s, Vt = np.linalg.svd(M)
    np.testing.assert_allclose(Q, U @ Vt, atol=1e-9)
    np.testing.assert_allclose(Q.T @ Q, np.eye(300), atol=1e-12)
    plain, plain_info = la_polar._polar_newton(M, 30, 5e-2)
    assert plain_info[0] > info.extra["newton_steps"]  # the split saves Newton steps


def test_polar_deflation_float32_objective():
    M, s = _dominant_case(400, 3, 1e5, 15, np.float64)
    Q, info = polar_factor(M.astype(np.float32), method="newton")
    assert info.extra["deflated"] == 3
    Q64 = Q.astype(np.float64)
    assert np.abs(Q64.T @ Q64 - np.eye(400)).max() < 1e-4
    assert s.sum() - np.sum(Q64 * M) <= 1e-5 * s.sum()


def test_polar_deflation_refused_when_the_split_is_not_clean(monkeypatch):
    M, _s = _dominant_case(300, 2, 1e4, 16, np.float64)
    real = la_polar._dominant_subspace

    def rough(M, p, iters=3):
        Up, sp, Vp = real(M, p, iters)
        rng = np.random.default_rng(0)
        return Up + 1e-3 * rng.standard_normal(Up.shape), sp, Vp  # a poor left subspace
    monkeypatch.setattr(la_polar, "_dominant_subspace", rough)
    Q, info = polar_factor(M, method="newton")
    assert info.extra["deflated"] == 0  # fell back to the plain iteration
    U, _s, Vt = np.linalg.svd(M)
    np.testing.assert_allclose(Q, U @ Vt, atol=1e-9)


def test_procrustes_may_use_its_own_matrix_and_still_matches_svd():
    M, _s = _dominant_case(300, 3, 1e4, 19, np.float64)
    Q_keep, info_keep = polar_factor(M.copy(order="F"), method="newton")
    scratch = M.copy(order="F")
    Q_over, info_over = polar_factor(scratch, method="newton", overwrite_m=True)
    assert info_over.extra["deflated"] == info_keep.extra["deflated"] == 3
    np.testing.assert_allclose(Q_over, Q_keep, atol=1e-12)
    U, _s2, Vt = np.linalg.svd(M)
    np.testing.assert_allclose(Q_over, U @ Vt, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# lambda-free work shared along a lambda grid; random weights reused across folds


def test_a_layer_fitted_from_another_lambdas_start_equals_its_own_fit():
    X = np.random.default_rng(4).standard_normal((50, 12)).astype(np.float32)
    start = ELMAutoEncoder(n_hidden=8, lam=1.0, random_state=3).start(X)
    H0 = start.H.copy()
    for lam in (1.0, 1e3, 1e9):
        own = ELMAutoEncoder(n_hidden=8, lam=lam, random_state=3)
        ref = own.fit_transform(X)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NumericalWarning)
            shared = ELMAutoEncoder(n_hidden=8, lam=lam, random_state=3)
            code = shared.fit_start(start)
        np.testing.assert_array_equal(code, ref)
        np.testing.assert_array_equal(shared.W_, own.W_)
    np.testing.assert_array_equal(start.H, H0)  # left unchanged for the next lambda
    with pytest.raises(ValueError, match="other parameters"):
        ELMAutoEncoder(n_hidden=8, lam=1.0, random_state=4).fit_start(start)


def test_reused_random_weights_give_the_same_model_and_respect_the_memory_bound():
    X = np.random.default_rng(5).standard_normal((40, 10)).astype(np.float32)
    ref = ELMAEStack((16, 16), random_state=1).fit_transform(X)
    with reuse_random_weights():
        first = ELMAEStack((16, 16), random_state=1).fit_transform(X)
        again = ELMAEStack((16, 16), random_state=1).fit_transform(X[::-1].copy())  # other data, same weights
        kept = dict(la_ae._WEIGHTS)
    np.testing.assert_array_equal(first, ref)
    np.testing.assert_array_equal(again, ELMAEStack((16, 16), random_state=1).fit_transform(X[::-1].copy()))
    assert len(kept) == 2 and all(not A.flags.writeable for A, _ in kept.values())
    assert la_ae._WEIGHTS is None  # off outside the block
    with reuse_random_weights(max_bytes=10 * 16 * 4 + 16 * 4):  # room for the first layer's (A, b) only
        ELMAEStack((16, 16), random_state=1).fit_transform(X)
        assert [key[2] for key in la_ae._WEIGHTS] == [0]


def test_a_readout_path_equals_separate_fits_bit_for_bit():
    rng = np.random.default_rng(6)
    H0 = rng.random((80, 10)).astype(np.float32)
    H = np.hstack([H0, H0 + 1e-4 * rng.random(H0.shape, dtype=np.float32)])
    y = (H0[:, 0] > 0.5).astype(int)
    lams = [1.0, 1e6, 1e20, None]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        template = RidgeReadout(lam=1.0)
        path = template.fit_path(H, y, lams)
        assert not hasattr(template, "classes_")  # the template itself stays unfitted
        for lam, fitted in zip(lams, path):
            alone = RidgeReadout(lam=lam).fit(H, y)
            assert fitted.lam == lam and fitted.solve_info_.fallback == alone.solve_info_.fallback
            np.testing.assert_array_equal(fitted.coef_, alone.coef_)
    assert {r.solve_info_.fallback for r in path} >= {None, "float64-eigh"}
