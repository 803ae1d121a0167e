"""Tests of the SIR particle filter (paperkit.filters.particle.PF)."""

from __future__ import annotations

import numpy as np
import pytest

import paperkit as pk
from paperkit.params import NoiseParams
from paperkit.rng import BatchRNG, spawn_streams


def simulate_linear(model, R, K, seed):
    """Trajectories and measurements of the linear-Gaussian model (R runs, K steps)."""
    g = np.random.default_rng(seed)
    A, B = model.info["A"], model.info["B"]
    u = 0.5 * np.sin(0.3 * np.arange(K))[:, None] * np.array([1.0, -0.5])
    Lq, Lr, L0 = (np.linalg.cholesky(M) for M in (model.Q, model.R, model.P0))
    x = np.zeros((R, K, 4))
    x[:, 0] = g.standard_normal((R, 4)) @ L0.T
    for k in range(1, K):
        x[:, k] = x[:, k - 1] @ A.T + u[k - 1] @ B.T + g.standard_normal((R, 4)) @ Lq.T
    y = x @ model.H.T + g.standard_normal((R, K, 2)) @ Lr.T
    return y, u


def kalman(model, y, u, x0):
    """Exact Kalman filter means (R, K, n), initialized at (x0, P0) like the filters."""
    A, B, H, Q, Rm = model.info["A"], model.info["B"], model.H, model.Q, model.R
    R, K, _ = y.shape
    x = x0.copy()
    P = np.broadcast_to(model.P0, (R, 4, 4)).copy()
    out = np.empty((R, K, 4))
    out[:, 0] = x
    for k in range(1, K):
        x = x @ A.T + u[k - 1] @ B.T
        P = A @ P @ A.T + Q
        S = H @ P @ H.T + Rm
        G = P @ H.T @ np.linalg.inv(S)
        x = x + np.einsum("rij,rj->ri", G, y[:, k] - x @ H.T)
        P = P - G @ H @ P
        out[:, k] = x
    return out


def test_pf_converges_to_kalman_at_rate_one_over_sqrt_n():
    """On a linear-Gaussian model the PF error against the exact KF shrinks by ≈2 from N to 4N."""
    m = pk.linear_gaussian_model()
    R, K = 150, 25
    y, u = simulate_linear(m, R, K, seed=3)
    x0 = m.x0(y[:, 0])
    ref = kalman(m, y, u, x0)
    rms = []
    for N in (100, 400, 1600):
        res = pk.make_filter("pf", m, particles=N).run(y, u, horizons=(), rng=11, x0=x0)
        err = res.x[:, 5:] - ref[:, 5:]                   # after the broad-prior transient
        rms.append(np.sqrt(np.mean(err ** 2)))
    ratios = np.array(rms[:-1]) / np.array(rms[1:])
    # the 1/√N law gives 2; over 6 data/rng seeds the ratios ranged 1.75–2.31 with 150 runs, and a
    # biased filter (error plateau) would give ratios near 1
    assert np.all((ratios > 1.5) & (ratios < 2.7)), (rms, ratios)


def _drive(flt, ys, us, rng):
    """Run initialize/predict/correct by hand; return the state after each step."""
    st = flt.initialize(flt.model.x0(ys[:, 0]), rng)
    states = [st]
    for k in range(1, ys.shape[1]):
        st = flt.predict(st, us[:, k - 1])
        st = flt.correct(st, ys[:, k], None, None, np.ones(ys.shape[0], bool))
        states.append(st)
    return states


@pytest.mark.parametrize("floor", [True, False])
def test_floor_makes_a_far_outlier_leave_the_weights_unchanged(floor):
    """floor=True: an outlier metres away leaves the normalized weights as they were; floor=False moves them."""
    m = pk.omni_robot(noise=NoiseParams(outlier_prob=0.0))
    sim = pk.simulate(m, 2, runs=4, seed=5, steps=12)
    y = sim.y.copy()
    y[:, -1, :2] += 2.0                                   # 2 m away: ~400 σ
    flt = pk.make_filter("pf", m, particles=300, resample_threshold=1e-6, floor=floor)   # never resample
    states = _drive(flt, y, np.broadcast_to(sim.u, (4,) + sim.u.shape), BatchRNG(
        [spawn_streams(1, r) for r in range(4)]))
    before, after = states[-2].w, states[-1].w
    assert np.all(np.std(before, axis=1) > 0)            # weights are not trivially uniform
    if floor:
        np.testing.assert_allclose(after, before, rtol=1e-12, atol=0)
    else:
        assert np.max(np.abs(after - before) / before.max(axis=1, keepdims=True)) > 0.1


def test_same_seed_same_numbers_and_batch_equals_single_runs():
    """A fixed seed reproduces the run; a batch of R runs equals R single runs (stream per run)."""
    m = pk.omni_robot()
    sim = pk.simulate(m, 2, runs=3, seed=2, steps=40)
    flt = pk.make_filter("pf", m, particles=200, resample_threshold=0.7)
    streams = [spawn_streams(9, r) for r in range(3)]
    a = flt.run(sim.y, sim.u, horizons=(1, 4), rng=BatchRNG(streams))
    b = flt.run(sim.y, sim.u, horizons=(1, 4), rng=BatchRNG(streams))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.pred[4], b.pred[4])
    for r in range(3):
        s = flt.run(sim.y[r:r + 1], sim.u, horizons=(1, 4), rng=BatchRNG([streams[r]]))
        np.testing.assert_allclose(s.x[0], a.x[r], rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.pred[4][0], a.pred[4][r], rtol=0, atol=1e-12, equal_nan=True)
    c = flt.run(sim.y, sim.u, horizons=(1, 4), rng=BatchRNG([spawn_streams(10, r) for r in range(3)]))
    assert not np.allclose(c.x[:, 1:], a.x[:, 1:])        # another seed, other numbers


def test_noise_free_horizons_do_not_change_filtering():
    """predict_noise=False: horizon predictions leave the filtered numbers as without horizons."""
    m = pk.omni_robot()
    sim = pk.simulate(m, 2, runs=2, seed=1, steps=30)
    flt = pk.make_filter("pf", m, particles=100, predict_noise=False)
    a = flt.run(sim.y, sim.u, horizons=(), rng=4)
    b = flt.run(sim.y, sim.u, horizons=(1, 8), rng=4)
    np.testing.assert_array_equal(a.x, b.x)
    # the 1-frame prediction is the weighted mean of the noise-free propagated cloud: it is f of
    # the mean only for a linear f, but it must lie close to the next estimate (4 mm here)
    err = np.linalg.norm(b.pred[1][:, :-1, :2] - b.x[:, 1:, :2], axis=-1)
    assert np.median(err) < 0.05


def test_weighted_covariance_matches_numpy():
    """covariance(state) is the weighted covariance of the cloud (checked against np.cov)."""
    m = pk.omni_robot()
    flt = pk.make_filter("pf", m, particles=50, resample_threshold=1e-6)
    sim = pk.simulate(m, 2, runs=2, seed=1, steps=6)
    st = _drive(flt, sim.y, np.broadcast_to(sim.u, (2,) + sim.u.shape), BatchRNG(
        [spawn_streams(3, r) for r in range(2)]))[-1]
    P = flt.covariance(st)
    for r in range(2):
        ref = np.cov(st.particles[r].T, aweights=st.w[r], bias=True)
        np.testing.assert_allclose(P[r], ref, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(flt.mean(st)[r], np.average(st.particles[r], axis=0, weights=st.w[r]))


def test_pf_moments_match_the_cloud():
    """moments() gives the weighted mean of h(x_i) and its covariance plus R (no HQHᵀ)."""
    m = pk.omni_robot()
    flt = pk.make_filter("pf", m, particles=80, gate=True)
    sim = pk.simulate(m, 2, runs=2, seed=1, steps=3)
    st = flt.predict(flt.initialize(m.x0(sim.y[:, 0]), BatchRNG([spawn_streams(3, r) for r in range(2)])),
                     np.broadcast_to(sim.u[0], (2, 3)))
    y_hat, S, _ = flt.moments(st)
    Y = st.particles @ m.H.T
    for r in range(2):
        np.testing.assert_allclose(y_hat[r], Y[r].mean(0))
        np.testing.assert_allclose(S[r], np.cov(Y[r].T, bias=True) + m.R, rtol=1e-9)


@pytest.mark.parametrize("gate", [False, True])
@pytest.mark.parametrize("q_mode", ["literal", "rate_T2"])
def test_stress_outliers_and_missing_frames(gate, q_mode):
    """30% outliers and NaN frames over many seeds: no exception and no NaN in any estimate."""
    m = pk.omni_robot(noise=NoiseParams(outlier_prob=0.3, q_mode=q_mode))
    sim = pk.simulate(m, 3, runs=24, seed=8, steps=80)
    y = sim.y.copy()
    y[::3, 10:14] = np.nan
    y[1, 40] = np.nan
    res = pk.make_filter("pf", m, gate=gate, particles=100).run(y, sim.u, horizons=(1, 4), rng=5)
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.P))
    assert np.all(np.isfinite(res.pred[4][:, :-4]))
    assert res.missing.sum() == 8 * 4 + 1
    if q_mode == "rate_T2":
        # the floor (and the gate) keep the PF on track despite 30% far outliers. (With the literal
        # Q, 2 m/s velocity noise per step, the SIR cloud collapses to a few particles at every
        # update and drifts away even on clean data: sample impoverishment, not a crash.)
        err = np.linalg.norm(res.x[:, 1:, :2] - sim.x_true[:, 1:, :2], axis=-1)
        assert np.sqrt(np.mean(err ** 2)) < 0.03


@pytest.mark.parametrize("opt, value", [("particles", 0), ("particles", 2.5), ("resample_threshold", 0.0),
                                        ("resample_threshold", 1.5), ("resampling", "bogus"),
                                        ("floor", "yes"), ("predict_noise", 1)])
def test_bad_options_raise(opt, value):
    """Out-of-range options raise ValueError naming the option."""
    with pytest.raises(ValueError, match=opt):
        pk.make_filter("pf", pk.omni_robot(), **{opt: value})


@pytest.mark.parametrize("floor", [True, False])
def test_fused_correction_equals_the_textbook_update(floor):
    """correct() equals log-weights + log(ℓ + 1e-99), log-sum-exp normalization and resample() + gather."""
    from paperkit.filters.particle import GaussianLikelihood, apply_floor, gather, normalized
    from paperkit.filters.resampling import effective_sample_size, resample
    m = pk.omni_robot(noise=NoiseParams(outlier_prob=0.0))
    sim = pk.simulate(m, 2, runs=5, seed=4, steps=8)
    flt = pk.make_filter("pf", m, particles=120, resample_threshold=0.5, floor=floor)
    seeds = [spawn_streams(6, r) for r in range(5)]
    st = _drive(flt, sim.y[:, :-1], np.broadcast_to(sim.u, (5,) + sim.u.shape), BatchRNG(seeds))[-1]
    st = flt.predict(st, np.broadcast_to(sim.u[-2], (5, 3)))
    y = sim.y[:, -1].copy()
    y[1, :2] += 3.0                                       # far outlier in run 1
    accept = np.array([True, True, False, True, True])
    st.rng = BatchRNG(seeds)
    new = flt.correct(st, y, None, None, accept)
    logl = apply_floor(GaussianLikelihood(m)(y, st.particles), floor)
    logw, w = normalized(np.where(accept[:, None], st.logw + logl, st.logw), st.logw, st.w, accept)
    idx = resample(w, BatchRNG(seeds), "residual")
    mask = accept & (effective_sample_size(w) < 0.5 * 120 * (1 - 1e-9))
    assert mask.any() and not mask.all()
    X = gather(st.particles, np.where(mask[:, None], idx, np.arange(120)))
    np.testing.assert_array_equal(new.particles, X)
    np.testing.assert_allclose(new.w, np.where(mask[:, None], 1 / 120, w), rtol=1e-12, atol=1e-300)
    keep = ~mask
    np.testing.assert_allclose(new.logw[keep], logw[keep], rtol=1e-12)


def test_transition_with_out_gives_the_same_numbers():
    """A model whose f writes into ``out=`` (the generated robot f) gives exactly the PF's numbers without it."""
    from dataclasses import replace as dc_replace
    from functools import partial
    from paperkit.generated import omni_robot as gen
    m = pk.omni_robot()
    f_out = partial(gen.f, **m.robot.codegen_args())
    m_out = dc_replace(m, f=lambda x, u, out=None: f_out(x, u, out=out))
    sim = pk.simulate(m, 2, runs=3, seed=6, steps=30)
    a = pk.make_filter("pf", m, particles=100).run(sim.y, sim.u, horizons=(1, 4), rng=2)
    b = pk.make_filter("pf", m_out, particles=100).run(sim.y, sim.u, horizons=(1, 4), rng=2)
    assert pk.make_filter("pf", m_out)._f_out and not pk.make_filter("pf", m)._f_out
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.pred[4], b.pred[4])
