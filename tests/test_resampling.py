"""Tests for paperkit.filters.resampling."""

import numpy as np
import pytest
from scipy.special import logsumexp

from paperkit.filters.resampling import (
    SCHEMES,
    effective_sample_size,
    normalize_log_weights,
    resample,
)
from paperkit.rng import BatchRNG

# Awkward weights: a zero, tiny ones, one with N*w an exact integer, a large one.
W10 = np.array([0.31, 0.005, 0.2, 0.0, 0.1234, 1e-7, 0.1, 0.0616, 0.15, 0.05 - 1e-7])


def _counts(idx, N):
    R = idx.shape[0]
    flat = idx + N * np.arange(R)[:, None]
    return np.bincount(flat.ravel(), minlength=R * N).reshape(R, N)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_unbiased(scheme):
    """Mean offspring count of every particle is N*w_i within 5 standard errors (R = 4000 repetitions)."""
    R, N = 4000, W10.size
    w = np.tile(W10 / W10.sum(), (R, 1))
    c = _counts(resample(w, BatchRNG(range(R), chunk=64), scheme), N)
    target = N * w[0]
    frac = target - np.floor(target)
    # frac*(1-frac) is the smallest variance an unbiased integer count can have
    sd = np.maximum(c.std(axis=0, ddof=1), np.sqrt(frac * (1 - frac)))
    assert np.all(np.abs(c.mean(axis=0) - target) <= 5 * sd / np.sqrt(R) + 1e-9), (c.mean(axis=0), target)


@pytest.mark.parametrize("scheme", ["residual", "residual_multinomial"])
def test_residual_keeps_deterministic_copies(scheme):
    """Residual schemes keep at least floor(N*w_i) copies of every particle, on every row."""
    R, N = 300, 50
    g = np.random.default_rng(3)
    w, _ = normalize_log_weights(3 * g.standard_normal((R, N)))
    c = _counts(resample(w, BatchRNG(range(R), chunk=64), scheme), N)
    assert np.all(c >= np.floor(N * w))
    if scheme == "residual":                # a residual interval shorter than one stratum holds <= 2 points
        assert np.all(c <= np.floor(N * w) + 2)


def test_low_variance_schemes_beat_multinomial():
    """Systematic, stratified and residual have lower summed offspring variance than multinomial."""
    R, N = 4000, W10.size
    w = np.tile(W10 / W10.sum(), (R, 1))
    var = {s: _counts(resample(w, BatchRNG(range(R), chunk=64), s), N).var(axis=0).sum() for s in SCHEMES}
    for s in ("systematic", "stratified", "residual"):
        assert var[s] < 0.8 * var["multinomial"], var


@pytest.mark.parametrize("scheme", SCHEMES)
def test_indices_valid_sorted_and_degenerate(scheme):
    """Indices have shape (R, N), lie in 0..N-1, are sorted, skip zero weights; one-hot weights give N copies."""
    R, N = 64, 37
    g = np.random.default_rng(1)
    w = g.random((R, N)) * (g.random((R, N)) < 0.7)
    w[:, 0] += 1e-3
    w /= w.sum(axis=1, keepdims=True)
    idx = resample(w, BatchRNG(range(R), chunk=64), scheme)
    assert idx.shape == (R, N) and np.issubdtype(idx.dtype, np.integer)
    assert idx.min() >= 0 and idx.max() <= N - 1
    assert np.all(np.diff(idx, axis=1) >= 0)
    assert np.all(np.take_along_axis(w, idx, axis=1) > 0)
    hot = np.zeros((R, N))
    hot[np.arange(R), np.arange(R) % N] = 1.0
    idx = resample(hot, BatchRNG(range(R), chunk=64), scheme)
    assert np.array_equal(idx, np.tile((np.arange(R) % N)[:, None], (1, N)))


@pytest.mark.parametrize("scheme", SCHEMES)
def test_batch_equals_single(scheme):
    """Resampling a batch from BatchRNG(seeds) equals resampling each row alone with BatchRNG([seed])."""
    seeds = [11, 5, 2024, 7, 99]
    R, N = len(seeds), 41
    g = np.random.default_rng(0)
    w, _ = normalize_log_weights(2 * g.standard_normal((R, N)))
    rng = BatchRNG(seeds)
    batch = [resample(w, rng, scheme) for _ in range(3)]       # three successive calls
    for r, s in enumerate(seeds):
        one = BatchRNG([s])
        for k in range(3):
            assert np.array_equal(resample(w[r:r + 1], one, scheme)[0], batch[k][r])


@pytest.mark.parametrize("scheme", SCHEMES)
def test_draw_count_independent_of_weights(scheme):
    """The number of uniforms consumed does not depend on the weights (next draw is the same)."""
    N = 30
    flat = np.full((1, N), 1.0 / N)
    hot = np.eye(1, N)
    a, b = BatchRNG([4]), BatchRNG([4])
    resample(flat, a, scheme)
    resample(hot, b, scheme)
    assert np.array_equal(a.random((5,)), b.random((5,)))


def test_unknown_scheme_and_bad_weights():
    """An unknown scheme raises ValueError naming 'scheme' and the allowed values; bad weights raise too."""
    w = np.full((2, 4), 0.25)
    with pytest.raises(ValueError, match="scheme.*residual.*systematic"):
        resample(w, BatchRNG([0, 1]), scheme="bogus")
    with pytest.raises(ValueError, match="w"):
        resample(np.full(4, 0.25), BatchRNG([0]))
    with pytest.raises(ValueError, match="w"):
        resample(-w, BatchRNG([0, 1]))
    with pytest.raises(ValueError, match="rng"):
        resample(w, BatchRNG([0]))


def test_effective_sample_size():
    """N_eff is N for uniform weights, 1 for one-hot weights and 1/sum(w^2) otherwise."""
    w = np.array([[0.25, 0.25, 0.25, 0.25], [1.0, 0, 0, 0], [0.5, 0.5, 0, 0]])
    assert np.allclose(effective_sample_size(w), [4.0, 1.0, 2.0])


def test_normalize_log_weights_extreme():
    """normalize_log_weights handles -1e5 magnitudes and -inf entries: rows sum to 1, log increment exact."""
    logw = np.array([[-1e5, -1e5 - 1.0, -np.inf, -1e5 + 2.0],
                     [-np.inf, -np.inf, -3e5, -np.inf],
                     [0.0, 0.0, 0.0, 0.0],
                     [-np.inf] * 4])
    w, dlog = normalize_log_weights(logw)
    assert np.all(np.isfinite(w))
    assert np.allclose(w.sum(axis=1), 1.0)
    assert w[0, 2] == 0.0 and np.allclose(w[1], [0, 0, 1, 0])
    assert np.allclose(w[0], np.exp(logw[0] - logsumexp(logw[0])))
    assert np.allclose(dlog[:3], logsumexp(logw[:3], axis=1), rtol=0, atol=1e-9)
    assert np.allclose(w[3], 0.25) and dlog[3] == -np.inf


def test_batch_rng_refill_keeps_live_draws_and_the_stream():
    """BatchRNG: draws still referenced survive a refill, and the numbers follow the refill rule
    (each refill draws max(chunk, count) from the run's one generator, normals and uniforms mixed)."""
    chunk = 10
    rng = BatchRNG([4, 5], chunk=chunk)
    kept = [rng.standard_normal(4).copy()]
    alive = rng.standard_normal(4)                       # a view, alive across the refills below
    snapshot = alive.copy()
    got_n, got_u = [kept[0], alive], []
    for k in range(12):
        got_u.append(rng.random(3).copy())
        got_n.append(rng.standard_normal(4).copy())
    np.testing.assert_array_equal(alive, snapshot)
    for r, seed in enumerate([4, 5]):                    # replay the rule with the bare generator
        g = np.random.default_rng(seed)
        normals, uniforms, want_n, want_u = [], [], [], []
        for kind, count, want in [("n", 4, want_n)] * 2 + [x for _ in range(12) for x in
                                                           (("u", 3, want_u), ("n", 4, want_n))]:
            pool = normals if kind == "n" else uniforms
            if len(pool) < count:
                pool.extend(g.standard_normal(max(chunk, count)) if kind == "n" else g.random(max(chunk, count)))
            want.append(np.array(pool[:count]))
            del pool[:count]
        np.testing.assert_array_equal(np.concatenate([a[r] for a in got_n]), np.concatenate(want_n))
        np.testing.assert_array_equal(np.concatenate([a[r] for a in got_u]), np.concatenate(want_u))
