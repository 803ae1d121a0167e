"""Tests for paperkit.filters.sigma_points."""

import math

import numpy as np
import pytest
import scipy.linalg
from filterpy.kalman import MerweScaledSigmaPoints

from paperkit.filters.linalg import tria
from paperkit.filters.sigma_points import CentralDifference, ScaledUnscented

PARAMS = [(1.0, 2.0, 0.0), (0.5, 2.0, 1.0), (1e-3, 2.0, 0.0), (1.0, 0.0, 2.0), (0.8, 3.0, -1.0)]


def _random_gaussian(rng, batch, L):
    mean = rng.standard_normal(batch + (L,))
    S = tria(rng.standard_normal(batch + (L, 2 * L)))
    return mean, S


@pytest.mark.parametrize("L", [1, 4, 15])
def test_weights_sum_to_one(L):
    """Mean weights sum to 1 for both point sets."""
    Wm, Wc = ScaledUnscented(0.5, 2.0, 1.0).weights(L)
    assert len(Wm) == len(Wc) == 2 * L + 1
    assert math.isclose(Wm.sum(), 1.0)
    assert math.isclose(CentralDifference().weights(L).sum(), 1.0)


def test_rebel_demo_weights():
    """For α=1, β=2, κ=0: λ=0, Wm0=0, Wc0=2, Wi=1/(2L) and γ=√L."""
    su = ScaledUnscented()
    Wm, Wc = su.weights(15)
    assert Wm[0] == 0.0 and Wc[0] == 2.0
    assert np.allclose(Wm[1:], 1 / 30) and np.allclose(Wc[1:], 1 / 30)
    assert math.isclose(su.gamma(15), math.sqrt(15))
    assert su.num_points(15) == 31


@pytest.mark.parametrize("alpha,beta,kappa", PARAMS)
def test_unscented_points_reproduce_mean_and_covariance(alpha, beta, kappa):
    """Σ Wm X = mean and Σ Wc (X−mean)(X−mean)ᵀ = S Sᵀ (the β term vanishes at the centre)."""
    rng = np.random.default_rng(0)
    su = ScaledUnscented(alpha, beta, kappa)
    mean, S = _random_gaussian(rng, (4, 2), 5)
    X = su.points(mean, S)
    assert X.shape == (4, 2, 11, 5)
    assert np.allclose(X[..., 0, :], mean)
    assert np.allclose(su.mean(X), mean)
    P = su.covariance(X - mean[..., None, :])
    assert np.allclose(P, S @ np.swapaxes(S, -1, -2), atol=1e-9)


def test_points_order_is_centre_plus_minus():
    """Points are [centre, centre + γS[:,i], centre − γS[:,i]] in that order."""
    su = ScaledUnscented(0.5, 2.0, 1.0)
    mean = np.array([1.0, -2.0, 3.0])
    S = np.tril(np.arange(1.0, 10.0).reshape(3, 3))
    X = su.points(mean, S)
    g = su.gamma(3)
    for i in range(3):
        assert np.allclose(X[1 + i], mean + g * S[:, i])
        assert np.allclose(X[4 + i], mean - g * S[:, i])


def test_unscented_transform_of_linear_map_is_exact():
    """Propagating through y = A x + b gives mean A m + b and covariance A P Aᵀ."""
    rng = np.random.default_rng(1)
    su = ScaledUnscented(0.3, 2.0, 0.0)
    mean, S = _random_gaussian(rng, (6,), 4)
    A = rng.standard_normal((3, 4))
    b = rng.standard_normal(3)
    Y = su.points(mean, S) @ A.T + b
    ym = su.mean(Y)
    assert np.allclose(ym, mean @ A.T + b)
    Pyy = su.covariance(Y - ym[..., None, :])
    assert np.allclose(Pyy, A @ S @ np.swapaxes(S, -1, -2) @ A.T, atol=1e-9)
    X = su.points(mean, S)
    Pxy = su.covariance(X - mean[..., None, :], Y - ym[..., None, :])
    assert Pxy.shape == (6, 4, 3)
    assert np.allclose(Pxy, S @ np.swapaxes(S, -1, -2) @ A.T, atol=1e-9)


@pytest.mark.parametrize("alpha,beta,kappa", PARAMS)
def test_matches_filterpy_merwe(alpha, beta, kappa):
    """Weights and points equal FilterPy's MerweScaledSigmaPoints (same centre/+/− order)."""
    rng = np.random.default_rng(2)
    L = 4
    mean, _ = _random_gaussian(rng, (), L)
    B = rng.standard_normal((L, L))
    P = B @ B.T + L * np.eye(L)
    fp = MerweScaledSigmaPoints(L, alpha=alpha, beta=beta, kappa=kappa, sqrt_method=scipy.linalg.cholesky)
    su = ScaledUnscented(alpha, beta, kappa)
    Wm, Wc = su.weights(L)
    assert np.allclose(Wm, fp.Wm) and np.allclose(Wc, fp.Wc)
    X = su.points(mean, np.linalg.cholesky(P))
    assert np.allclose(X, fp.sigma_points(mean, P))


def test_central_difference_weights_and_coefficients():
    """CD weights w0=(h²−L)/h², wi=1/(2h²); c1=1/(2h), c2=√(h²−1)/(2h²)."""
    cd = CentralDifference()
    Wm = cd.weights(12)
    assert math.isclose(Wm[0], -3.0) and np.allclose(Wm[1:], 1 / 6)
    assert math.isclose(cd.c1, 1 / (2 * math.sqrt(3)))
    assert math.isclose(cd.c2, math.sqrt(2) / 6)
    cd2 = CentralDifference(2.0)
    assert math.isclose(cd2.weights(3)[0], 0.25) and math.isclose(cd2.c2, math.sqrt(3) / 8)


@pytest.mark.parametrize("h", [math.sqrt(3), 1.5, 3.0])
def test_central_difference_mean_of_quadratic_is_exact(h):
    """For y = xᵀAx + cᵀx the CD mean is tr(A P) + mᵀAm + cᵀm (Stirling is exact for quadratics)."""
    rng = np.random.default_rng(3)
    cd = CentralDifference(h)
    mean, S = _random_gaussian(rng, (5,), 3)
    A = rng.standard_normal((3, 3))
    c = rng.standard_normal(3)
    X = cd.points(mean, S)
    Y = (np.einsum("...i,ij,...j->...", X, A, X) + X @ c)[..., None]
    P = S @ np.swapaxes(S, -1, -2)
    exact = np.einsum("ij,bji->b", A, P) + np.einsum("bi,ij,bj->b", mean, A, mean) + mean @ c
    assert np.allclose(cd.mean(Y)[..., 0], exact)


def test_central_difference_linear_deviation_factors():
    """For y = A x + b the first-order columns equal A S and the second-order ones vanish."""
    rng = np.random.default_rng(4)
    cd = CentralDifference()
    mean, S = _random_gaussian(rng, (2, 3), 4)
    A = rng.standard_normal((2, 4))
    Y = cd.points(mean, S) @ A.T + 1.0
    Af, Bf = cd.deviation_factors(Y)
    assert Af.shape == Bf.shape == (2, 3, 2, 4)
    assert np.allclose(Af, A @ S)
    assert np.allclose(Bf, 0.0, atol=1e-12)
    assert np.allclose(cd.mean(Y), mean @ A.T + 1.0)


def test_central_difference_second_order_columns_of_quadratic():
    """For a scalar quadratic the second-order columns are c2·2h²·(S_iᵀ A S_i)."""
    rng = np.random.default_rng(5)
    h = math.sqrt(3)
    cd = CentralDifference(h)
    mean, S = _random_gaussian(rng, (), 3)
    A = rng.standard_normal((3, 3))
    A = A + A.T
    Y = np.einsum("...i,ij,...j->...", cd.points(mean, S), A, cd.points(mean, S))[..., None]
    _, Bf = cd.deviation_factors(Y)
    expected = cd.c2 * 2 * h**2 * np.einsum("ji,jk,ki->i", S, A, S)
    assert np.allclose(Bf[0], expected)


@pytest.mark.parametrize(
    "make,name",
    [
        (lambda: ScaledUnscented(alpha=0.0), "alpha"),
        (lambda: ScaledUnscented(alpha=-1.0), "alpha"),
        (lambda: ScaledUnscented(beta=float("nan")), "beta"),
        (lambda: ScaledUnscented(kappa=-3.0).weights(3), "kappa"),
        (lambda: ScaledUnscented().weights(0), "L"),
        (lambda: CentralDifference(h=1.0), "h"),
        (lambda: CentralDifference(h=0.5), "h"),
    ],
)
def test_invalid_parameters_raise_naming_them(make, name):
    """Invalid parameters raise ValueError whose message names the parameter."""
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        make()


def test_points_shape_validation():
    """A factor whose shape does not match the mean raises ValueError; bad point counts too."""
    with pytest.raises(ValueError, match="S must have shape"):
        ScaledUnscented().points(np.zeros(3), np.eye(2))
    with pytest.raises(ValueError, match="Y must have shape"):
        CentralDifference().mean(np.zeros((4, 2)))


@pytest.mark.parametrize("alpha,beta,kappa", PARAMS)
def test_point_set_is_the_augmented_set(alpha, beta, kappa):
    """UnscentedPoints' distinct state parts, index and noise parts rebuild the points of the
    augmented Gaussian N([x; 0; 0], blockdiag(S, N1, N2)) bit for bit; plain, they are its points."""
    rng = np.random.default_rng(3)
    n, d1, d2 = 4, 4, 2
    su = ScaledUnscented(alpha, beta, kappa)
    x, S = _random_gaussian(rng, (3,), n)
    N1 = np.linalg.cholesky(np.diag(rng.uniform(0.5, 2.0, d1)))
    N2 = tria(rng.standard_normal((d2, 2 * d2)))
    pts = su.point_set(n, (N1, N2))
    L = n + d1 + d2
    assert (pts.n, pts.L, pts.gamma) == (n, L, su.gamma(L))
    assert np.array_equal(pts.Wm, su.weights(L)[0]) and np.array_equal(pts.Wc, su.weights(L)[1])
    Z = np.concatenate([pts.state_points(x, S)[..., pts.index, :],
                        np.broadcast_to(pts.noise[0], (3, 2 * L + 1, d1)),
                        np.broadcast_to(pts.noise[1], (3, 2 * L + 1, d2))], axis=-1)
    z = np.concatenate([x, np.zeros((3, d1 + d2))], axis=-1)
    Sz = np.broadcast_to(scipy.linalg.block_diag(np.zeros((n, n)), N1, N2), (3, L, L)).copy()
    Sz[:, :n, :n] = S
    assert np.array_equal(Z, su.points(z, Sz))
    # the weights of the points that share a state part, summed
    for k in range(2 * n + 1):
        assert math.isclose(pts.wm[k], pts.Wm[pts.index == k].sum(), abs_tol=1e-15)
        assert math.isclose(pts.wc[k], pts.Wc[pts.index == k].sum(), abs_tol=1e-15)
    plain = su.point_set(n)
    assert plain.L == n and plain.noise == () and np.array_equal(plain.index, np.arange(2 * n + 1))
    assert np.array_equal(plain.state_points(x, S), su.points(x, S))
    X = plain.state_points(x, S)
    assert np.allclose(plain.mean(X), x)
    assert np.allclose(plain.covariance(X - x[:, None], X - x[:, None]), S @ S.mT, atol=1e-9)
