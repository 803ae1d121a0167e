"""Tests for paperkit.filters.linalg (batched helpers)."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from paperkit.filters import linalg as la


def _rand_lower(rng, batch, n):
    """Random lower factors with a positive diagonal."""
    return la.tria(rng.standard_normal(batch + (n, 2 * n)))


def _outer(S):
    return S @ np.swapaxes(S, -1, -2)


# --------------------------------------------------------------------------- angles
def test_wrap_angle_range_and_special_values():
    """wrap_angle maps into (−π, π], sends −π and 3π to +π and is idempotent."""
    rng = np.random.default_rng(0)
    a = rng.uniform(-50, 50, size=10_000)
    w = la.wrap_angle(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))
    assert la.wrap_angle(-np.pi) == np.pi
    assert la.wrap_angle(np.pi) == np.pi
    assert np.isclose(la.wrap_angle(3 * np.pi), np.pi)
    assert la.wrap_angle(3 * np.pi) > 0
    assert np.array_equal(la.wrap_angle(w), w)


def test_wrap_components_only_touches_idx():
    """wrap_components wraps the given components, copies, and leaves the others unchanged."""
    v = np.array([[7.0, 7.0, -7.0], [0.5, 4.0, 10.0]])
    out = la.wrap_components(v, [1])
    assert np.array_equal(out[:, [0, 2]], v[:, [0, 2]])
    assert np.allclose(out[:, 1], la.wrap_angle(v[:, 1]))
    assert v[0, 1] == 7.0  # input not modified
    assert np.array_equal(la.wrap_components(v, []), v)
    with pytest.raises(ValueError, match="idx"):
        la.wrap_components(v, [3])


def test_symmetrize():
    """symmetrize returns the symmetric part on the last two axes."""
    rng = np.random.default_rng(1)
    P = rng.standard_normal((4, 3, 3))
    Ps = la.symmetrize(P)
    assert np.allclose(Ps, np.swapaxes(Ps, -1, -2))
    assert np.allclose(Ps, (P + np.swapaxes(P, -1, -2)) / 2)


# --------------------------------------------------------------------------- tria
def test_tria_reproduces_MMt_lower_nonneg_diag():
    """tria gives a lower-triangular S with diag ≥ 0 and S Sᵀ = M Mᵀ on a batch."""
    rng = np.random.default_rng(2)
    M = rng.standard_normal((5, 7, 6, 13))
    S = la.tria(M)
    assert S.shape == (5, 7, 6, 6)
    assert np.allclose(_outer(S), _outer(M), atol=1e-12, rtol=0)
    assert np.array_equal(S, np.tril(S))
    assert np.all(np.diagonal(S, axis1=-2, axis2=-1) >= 0)


def test_tria_square_input_and_bad_shape():
    """tria accepts m = n and raises ValueError for m < n."""
    rng = np.random.default_rng(3)
    M = rng.standard_normal((3, 4, 4))
    assert np.allclose(_outer(la.tria(M)), _outer(M), atol=1e-12)
    with pytest.raises(ValueError, match="m >= n"):
        la.tria(rng.standard_normal((4, 3)))


# --------------------------------------------------------------------------- cholupdate
@pytest.mark.parametrize("k", [None, 1, 3])
def test_cholupdate_update_matches_cholesky(k):
    """Rank-k update equals cholesky(S Sᵀ + W Wᵀ) and is lower with diag ≥ 0."""
    rng = np.random.default_rng(4)
    S = _rand_lower(rng, (8, 3), 6)
    W = rng.standard_normal((8, 3, 6) if k is None else (8, 3, 6, k))
    Wm = W[..., None] if k is None else W
    S_new, ok = la.cholupdate(S, W, +1)
    assert ok.shape == (8, 3) and ok.all()
    assert np.allclose(S_new, np.linalg.cholesky(_outer(S) + _outer(Wm)), atol=1e-10)
    assert np.array_equal(S_new, np.tril(S_new))


@pytest.mark.parametrize("k", [None, 2])
def test_cholupdate_downdate_matches_cholesky(k):
    """Rank-k downdate equals cholesky(S Sᵀ − W Wᵀ) when the result is PD."""
    rng = np.random.default_rng(5)
    S = _rand_lower(rng, (10,), 5)
    W = 0.2 * rng.standard_normal((10, 5) if k is None else (10, 5, k))
    Wm = W[..., None] if k is None else W
    target = _outer(S) - _outer(Wm)
    assert np.all(np.linalg.eigvalsh(target) > 0)
    S_new, ok = la.cholupdate(S, W, -1)
    assert ok.all()
    assert np.allclose(S_new, np.linalg.cholesky(target), atol=1e-10)


def test_cholupdate_update_via_givens_equals_tria_path(monkeypatch):
    """The Givens path and the QR path of a multi-vector update agree."""
    rng = np.random.default_rng(6)
    S = _rand_lower(rng, (7,), 4)
    W = rng.standard_normal((7, 4, 3))
    a, _ = la.cholupdate(S, W, +1)
    monkeypatch.setattr(la, "_GIVENS_MAX_K", 100)
    b, _ = la.cholupdate(S, W, +1)
    assert np.allclose(a, b, atol=1e-12)


def test_cholupdate_failed_downdate_flags_exactly_those():
    """A non-PD downdate sets ok=False only there, returns S unchanged there, and is right elsewhere."""
    rng = np.random.default_rng(7)
    S = _rand_lower(rng, (6,), 4)
    W = 0.1 * rng.standard_normal((6, 4))
    bad = np.array([False, True, False, False, True, False])
    # w = 1.5·S[:, 0] makes S Sᵀ − w wᵀ indefinite
    W[bad] = 1.5 * S[bad, :, 0]
    S_new, ok = la.cholupdate(S, W, -1)
    assert np.array_equal(ok, ~bad)
    assert np.array_equal(S_new[bad], S[bad])
    good = ~bad
    target = _outer(S[good]) - W[good, :, None] @ W[good, None, :]
    assert np.allclose(S_new[good], np.linalg.cholesky(target), atol=1e-10)


def _sequential_rank1(S, W, sign):
    """Reference: one vector after the other, column by column (the textbook rank-one loop)."""
    S = S.copy()
    W = W.copy()
    n = S.shape[-1]
    for i in range(W.shape[-1]):
        w = W[..., i].copy()
        for j in range(n):
            d, x = S[..., j, j].copy(), w[..., j].copy()
            r = np.hypot(d, x) if sign > 0 else np.sqrt((d - x) * (d + x))
            c, s = (d / r)[..., None], (x / r)[..., None]
            col, wr = S[..., j + 1:, j].copy(), w[..., j + 1:].copy()
            S[..., j, j] = r
            S[..., j + 1:, j] = c * col + s * wr if sign > 0 else c * col - s * wr
            w[..., j + 1:] = c * wr - s * col
    return S


@pytest.mark.parametrize("n,k,sign", [(6, 1, 1), (6, 1, -1), (6, 3, -1), (3, 4, -1), (1, 2, -1)])
def test_cholupdate_wavefront_equals_sequential_rotations_bitwise(n, k, sign):
    """The staged (wavefront) rotations give bit-for-bit the sequential rank-one loop's factor."""
    rng = np.random.default_rng(9)
    S = _rand_lower(rng, (40,), n)
    W = S @ ((0.4 / np.sqrt(n * k) if sign < 0 else 1.0) * rng.standard_normal((40, n, k)))
    S_new, ok = la.cholupdate(S, W, sign)
    assert ok.all()
    assert np.array_equal(S_new, _sequential_rank1(S, W, sign))


def test_cholupdate_negative_diagonal_input_and_bad_sign():
    """A factor with a negative diagonal is accepted; sign must be ±1."""
    rng = np.random.default_rng(8)
    S = _rand_lower(rng, (3,), 3)
    w = rng.standard_normal((3, 3))
    S_neg = S * np.array([-1.0, 1.0, -1.0])  # flip columns 0 and 2
    S_new, ok = la.cholupdate(S_neg, w, +1)
    assert ok.all()
    assert np.allclose(S_new, np.linalg.cholesky(_outer(S) + w[..., None] * w[:, None, :]), atol=1e-10)
    with pytest.raises(ValueError, match="sign"):
        la.cholupdate(S, w, 2)


# --------------------------------------------------------------------------- cholesky_or_reset
def test_cholesky_or_reset_mixed_batch():
    """Failed mask is exact for non-PD and NaN matrices; fallback is used only there."""
    rng = np.random.default_rng(9)
    n = 4
    P = _outer(_rand_lower(rng, (7,), n))
    P[1] = np.diag([1.0, 1.0, -1e-3, 1.0])  # indefinite
    P[3] = np.zeros((n, n))                 # PSD but singular -> not PD
    P[5, 2, 2] = np.nan
    expected = np.zeros(7, bool)
    expected[[1, 3, 5]] = True
    F = 7.0 * np.eye(n)
    S, failed = la.cholesky_or_reset(P, F)
    assert np.array_equal(failed, expected)
    assert np.array_equal(S[expected], np.broadcast_to(F, (3, n, n)))
    assert np.allclose(S[~expected], np.linalg.cholesky(P[~expected]), atol=1e-12)


def test_cholesky_or_reset_fast_path_and_batched_fallback():
    """All-PD input returns numpy's Cholesky; a batched fallback is picked per element."""
    rng = np.random.default_rng(10)
    P = _outer(_rand_lower(rng, (2, 3), 3))
    S, failed = la.cholesky_or_reset(P, np.eye(3))
    assert not failed.any() and np.array_equal(S, np.linalg.cholesky(P))
    P[1, 2] = -np.eye(3)
    F = np.arange(6.0).reshape(2, 3, 1, 1) * np.eye(3)
    S, failed = la.cholesky_or_reset(P, F)
    assert failed[1, 2] and failed.sum() == 1
    assert np.array_equal(S[1, 2], 5.0 * np.eye(3))


# --------------------------------------------------------------------------- solves and densities
def test_triangular_solves():
    """solve_lower, solve_upper, chol_solve and right_chol_solve invert what they should."""
    rng = np.random.default_rng(11)
    S = _rand_lower(rng, (9,), 5)
    B = rng.standard_normal((9, 5, 2))
    assert np.allclose(S @ la.solve_lower(S, B), B)
    U = np.swapaxes(S, -1, -2)
    assert np.allclose(U @ la.solve_upper(U, B), B)
    assert np.allclose(_outer(S) @ la.chol_solve(S, B), B)
    Pxy = rng.standard_normal((9, 3, 5))
    K = la.right_chol_solve(Pxy, S)
    assert np.allclose(K @ _outer(S), Pxy)
    with pytest.raises(ValueError, match="B must have shape"):
        la.solve_lower(S, rng.standard_normal((9, 5)))


def test_mahalanobis_sq_matches_inverse_formula():
    """mahalanobis_sq equals νᵀ P⁻¹ ν for both P and its factor."""
    rng = np.random.default_rng(12)
    S = _rand_lower(rng, (6,), 3)
    P = _outer(S)
    nu = rng.standard_normal((6, 3))
    ref = np.einsum("bi,bij,bj->b", nu, np.linalg.inv(P), nu)
    assert np.allclose(la.mahalanobis_sq(nu, P), ref, rtol=1e-10)
    assert np.allclose(la.mahalanobis_sq(nu, S, factor=True), ref, rtol=1e-10)


def test_gaussian_logpdf_matches_scipy_with_broadcasting():
    """gaussian_logpdf equals scipy's multivariate_normal.logpdf, for (R,N,n) d with (R,1,n,n) and (n,n) S."""
    rng = np.random.default_rng(13)
    R, N, n = 3, 50, 3
    S = _rand_lower(rng, (R, 1), n)
    S = S * np.array([1.0, -1.0, 1.0])  # a negative diagonal must be harmless
    d = rng.standard_normal((R, N, n))
    out = la.gaussian_logpdf(d, S)
    assert out.shape == (R, N)
    for r in range(R):
        ref = multivariate_normal(np.zeros(n), _outer(S[r, 0])).logpdf(d[r])
        assert np.allclose(out[r], ref, rtol=1e-12, atol=1e-12)
    S0 = S[0, 0]
    ref = multivariate_normal(np.zeros(n), _outer(S0)).logpdf(d.reshape(-1, n)).reshape(R, N)
    assert np.allclose(la.gaussian_logpdf(d, S0), ref, rtol=1e-12, atol=1e-12)
