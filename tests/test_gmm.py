"""Tests for paperkit.filters.gmm."""

import itertools

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from paperkit.filters.gmm import component_logpdf, gmm_fit, gmm_logpdf, gmm_sample
from paperkit.rng import BatchRNG


def _random_mixture(R, G, n, seed, spread=12.0, scale=1.0):
    """R well-separated mixtures: means on a scaled simplex-like layout, random SPD covariances."""
    g = np.random.default_rng(seed)
    alpha = g.dirichlet(np.full(G, 4.0), size=R) * 0.7 + 0.3 / G
    base = np.eye(G, n) * spread * np.sqrt(2.0)                # mutually ~spread*2 apart
    mu = scale * (base[None] + g.normal(0, 1.0, (R, G, n)))
    A = g.normal(0, 0.4, (R, G, n, n))
    P = A @ np.swapaxes(A, -1, -2) + 0.6 * np.eye(n)
    return alpha, mu, scale * np.linalg.cholesky(P)


def _match(mu_hat, mu):
    """Permutation of the fitted components (per run) that best matches the true means."""
    R, G, _ = mu.shape
    perms = np.array(list(itertools.permutations(range(G))))
    cost = np.array([[np.sum((mu_hat[r, p] - mu[r]) ** 2) for p in perms] for r in range(R)])
    return perms[np.argmin(cost, axis=1)]


def _is_pd_factor(S):
    d = np.abs(np.diagonal(S, axis1=-2, axis2=-1))
    P = S @ np.swapaxes(S, -1, -2)
    return np.all(np.isfinite(S)) and np.all(d > 0) and np.all(np.linalg.eigvalsh(P) > 0)


@pytest.mark.parametrize("n", [2, 6])
def test_em_recovers_known_mixture(n):
    """EM recovers 3-component mixtures (4 runs, different mixtures): means within 5 SE, weights within 0.05."""
    R, G, N = 4, 3, 2000
    alpha, mu, S = _random_mixture(R, G, n, seed=n)
    X, _ = gmm_sample(alpha, mu, S, BatchRNG(range(R)), N)
    a_hat, m_hat, S_hat = gmm_fit(X, G)
    perm = _match(m_hat, mu)
    rows = np.arange(R)[:, None]
    a_hat, m_hat, S_hat = a_hat[rows, perm], m_hat[rows, perm], S_hat[rows, perm]
    P = S @ np.swapaxes(S, -1, -2)
    se = np.sqrt(np.diagonal(P, axis1=-2, axis2=-1) / (N * alpha[..., None]))
    assert np.all(np.abs(m_hat - mu) < 5 * se), np.abs(m_hat - mu) / se
    assert np.all(np.abs(a_hat - alpha) < 0.05)
    P_hat = S_hat @ np.swapaxes(S_hat, -1, -2)
    assert np.allclose(P_hat, P, rtol=0, atol=0.35 * np.max(np.abs(P)))
    assert np.all(np.triu(S_hat, 1) == 0)


def test_em_recovers_mm_scale_mixture():
    """EM works at the robot's scale (std 1e-3, densities ~1e10): means recovered, output finite."""
    R, G, n, N = 3, 3, 6, 2000
    alpha, mu, S = _random_mixture(R, G, n, seed=7, scale=1e-3)
    mu = mu + 2.5                                                # far from the origin, like positions in m
    X, _ = gmm_sample(alpha, mu, S, BatchRNG(range(R)), N)
    a_hat, m_hat, S_hat = gmm_fit(X, G)
    perm = _match(m_hat, mu)
    m_hat = m_hat[np.arange(R)[:, None], perm]
    se = np.sqrt(np.diagonal(S @ np.swapaxes(S, -1, -2), axis1=-2, axis2=-1) / (N * alpha[..., None]))
    assert np.all(np.abs(m_hat - mu) < 5 * se)
    assert _is_pd_factor(S_hat)


def test_batch_fit_equals_single_fits():
    """Fitting R runs at once equals fitting each run alone (runs converge independently)."""
    R, G, n, N = 3, 3, 2, 500
    alpha, mu, S = _random_mixture(R, G, n, seed=1, spread=3.0)
    X, _ = gmm_sample(alpha, mu, S, BatchRNG(range(R)), N)
    batch = gmm_fit(X, G, max_iter=30)
    for r in range(R):
        single = gmm_fit(X[r:r + 1], G, max_iter=30)
        for b, s in zip(batch, single):
            assert np.allclose(b[r], s[0], rtol=1e-10, atol=1e-12)


def test_collapsed_component_is_reset():
    """A cluster of identical particles (as after resampling) gives no NaN and a finite PD factor."""
    R, G, n = 2, 3, 3
    g = np.random.default_rng(5)
    X = np.concatenate([g.normal(0, 1, (R, 250, n)),
                        np.broadcast_to(np.array([20.0, 0, 0]), (R, 100, n)),   # 100 copies
                        g.normal(0, 1, (R, 250, n)) + np.array([0, 20.0, 0])], axis=1)
    for check_cov in (True, False):
        a, m, S = gmm_fit(X, G, check_cov=check_cov)
        assert np.all(np.isfinite(a)) and np.all(np.isfinite(m)) and _is_pd_factor(S)
    # warm start: the collapsed component is reset to exactly its incoming factor
    init_S = np.broadcast_to(np.linalg.cholesky(np.diag([1.0, 2.0, 3.0])), (R, G, n, n)).copy()
    init = (np.full((R, G), 1 / 3), np.array([[0, 0, 0], [20.0, 0, 0], [0, 20.0, 0]])[None].repeat(R, 0), init_S)
    a, m, S = gmm_fit(X, init=init)
    assert _is_pd_factor(S)
    assert np.array_equal(S[:, 1], init_S[:, 1])
    assert np.allclose(m[:, 1], [20.0, 0, 0]) and np.allclose(a[:, 1], 100 / 600, atol=1e-6)


def test_all_particles_identical():
    """All particles identical (pooled covariance singular): still a finite positive-definite fit."""
    X = np.broadcast_to(np.array([1.0, -2.0, 0.5]), (2, 50, 3)).copy()
    a, m, S = gmm_fit(X, 2)
    assert np.all(np.isfinite(a)) and np.allclose(a.sum(axis=1), 1) and _is_pd_factor(S)
    assert np.allclose(m, [1.0, -2.0, 0.5])


def test_weighted_em_uniform_equals_unweighted():
    """Weighted EM with uniform weights gives the unweighted EM result."""
    R, G, n, N = 2, 3, 2, 800
    alpha, mu, S = _random_mixture(R, G, n, seed=3, spread=4.0)
    X, _ = gmm_sample(alpha, mu, S, BatchRNG(range(R)), N)
    plain = gmm_fit(X, G, tol=1e-8, max_iter=20)
    weighted = gmm_fit(X, G, weights=np.full((R, N), 7.0), tol=1e-8, max_iter=20)
    for p, w in zip(plain, weighted):
        assert np.allclose(p, w, rtol=1e-9, atol=1e-12)


def test_weighted_em_ignores_zero_weight_cluster():
    """Weighted EM with one cluster's particles at zero weight fits the remaining clusters."""
    R, G, n, N = 2, 3, 2, 3000
    alpha, mu, S = _random_mixture(R, G, n, seed=4)
    X, labels = gmm_sample(alpha, mu, S, BatchRNG(range(R)), N)
    w = (labels != 2).astype(float)
    a_hat, m_hat, _ = gmm_fit(X, 2, weights=w)
    perm = _match(m_hat, mu[:, :2])
    m_hat = m_hat[np.arange(R)[:, None], perm]
    a_hat = a_hat[np.arange(R)[:, None], perm]
    se = np.sqrt(np.diagonal(S @ np.swapaxes(S, -1, -2), axis1=-2, axis2=-1)[:, :2] / (N * alpha[:, :2, None]))
    assert np.all(np.abs(m_hat - mu[:, :2]) < 5 * se)
    assert np.allclose(a_hat, alpha[:, :2] / alpha[:, :2].sum(axis=1, keepdims=True), atol=0.05)


def test_stop_rule_returns_measured_model():
    """With a huge tol, EM stops after the second E-step and returns the first M-step's model."""
    R, G, n, N = 2, 2, 2, 300
    alpha, mu, S = _random_mixture(R, G, n, seed=9, spread=3.0)
    X, _ = gmm_sample(alpha, mu, S, BatchRNG(range(R)), N)
    one = gmm_fit(X, G, max_iter=1)
    stopped = gmm_fit(X, G, tol=1e6, max_iter=10)
    more = gmm_fit(X, G, tol=1e-12, max_iter=10)
    for a, b in zip(one, stopped):
        assert np.array_equal(a, b)
    assert not np.allclose(one[1], more[1])


def test_logpdf_matches_scipy():
    """gmm_logpdf and component_logpdf equal explicit scipy.stats.multivariate_normal sums (also at mm scale)."""
    for scale in (1.0, 1e-3):
        R, G, n, N = 2, 3, 4, 50
        alpha, mu, S = _random_mixture(R, G, n, seed=2, spread=2.0, scale=scale)
        X = mu[:, :1] + scale * np.random.default_rng(0).normal(0, 2, (R, N, n))
        lc = component_logpdf(X, mu, S)
        lp = gmm_logpdf(X, alpha, mu, S)
        for r in range(R):
            ref = np.stack([multivariate_normal(mu[r, g], S[r, g] @ S[r, g].T).logpdf(X[r])
                            for g in range(G)], axis=-1)
            assert np.allclose(lc[r], ref, rtol=1e-10, atol=1e-8)
            assert np.allclose(lp[r], np.log(np.exp(ref) @ alpha[r]), rtol=1e-10, atol=1e-8)
        lpf = gmm_logpdf(X, alpha, mu, S, floor=1e-99)
        assert np.allclose(lpf, np.log(np.einsum("rng,rg->rn", np.exp(lc) + 1e-99, alpha)))
    # far away: plain log density stays finite, the floored one sits at log(1e-99)
    far = mu[:, :1] + 1e6
    assert np.all(np.isfinite(gmm_logpdf(far, alpha, mu, S)))
    assert np.allclose(gmm_logpdf(far, alpha, mu, S, floor=1e-99), np.log(1e-99))


def test_sample_moments_match_mixture():
    """gmm_sample's empirical mean, covariance and label frequencies match the mixture's."""
    R, G, n, N = 2, 3, 3, 200_000
    alpha, mu, S = _random_mixture(R, G, n, seed=6, spread=3.0)
    alpha[1] = [0.5, 0.0, 0.5]                                  # a zero-weight component
    X, labels = gmm_sample(alpha, mu, S, BatchRNG([1, 2]), N)
    assert X.shape == (R, N, n) and labels.shape == (R, N)
    P = S @ np.swapaxes(S, -1, -2)
    mean = np.einsum("rg,rgd->rd", alpha, mu)
    dm = mu - mean[:, None]
    cov = np.einsum("rg,rgij->rij", alpha, P + dm[..., :, None] * dm[..., None, :])
    sd = np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1))
    assert np.all(np.abs(X.mean(axis=1) - mean) < 5 * sd / np.sqrt(N))
    emp = np.stack([np.cov(X[r].T) for r in range(R)])
    assert np.allclose(emp, cov, rtol=0, atol=0.03 * np.max(np.abs(cov)))
    freq = (labels[..., None] == np.arange(G)).mean(axis=1)
    assert np.allclose(freq, alpha, atol=5 * np.sqrt(0.25 / N))
    assert not np.any(labels[1] == 1)


def test_bad_arguments():
    """Bad G, tol, max_iter, floor, shapes and init raise ValueError naming the argument."""
    X = np.random.default_rng(0).normal(size=(2, 30, 2))
    for kwargs, name in [(dict(G=0), "G"), (dict(G=None), "G"), (dict(G=2.5), "G"), (dict(G=31), "G"),
                         (dict(G=2, tol=0), "tol"), (dict(G=2, tol=-1e-3), "tol"),
                         (dict(G=2, max_iter=0), "max_iter"), (dict(G=2, floor=-1.0), "floor"),
                         (dict(G=2, weights=np.ones((2, 29))), "weights"),
                         (dict(G=2, weights=-np.ones((2, 30))), "weights")]:
        with pytest.raises(ValueError, match=name):
            gmm_fit(X, **kwargs)
    with pytest.raises(ValueError, match="X"):
        gmm_fit(X[0], 2)
    alpha, mu, S = _random_mixture(2, 2, 2, seed=0)
    with pytest.raises(ValueError, match="G"):
        gmm_fit(X, 3, init=(alpha, mu, S))
    with pytest.raises(ValueError, match="mu"):
        gmm_fit(X, init=(alpha, mu[..., :1], S))
    with pytest.raises(ValueError, match="S"):
        gmm_logpdf(X, alpha, mu, S[..., :1])
    with pytest.raises(ValueError, match="N"):
        gmm_sample(alpha, mu, S, BatchRNG([0, 1]), 0)
