"""Independent checks: metrics, moments and the gate against hand-computed cases or other libraries.

Each test computes what it expects without the code it checks (by hand, with explicit loops, or
with scipy), so a wrong horizon alignment, a missing 1/√n, a dropped mixture term or a shifted gate
boundary fails here even where the filters' own cross-checks agree with each other.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import stats

import paperkit as pk
from paperkit import metrics
from paperkit.filters import REGISTRY
from paperkit.filters.bank import SRUKFBank, mixture_moments
from paperkit.filters.ukf import SRUKFState
from paperkit.rng import BatchRNG, spawn_streams

TWO_PI = 2 * math.pi


# ---- metrics.rmse: the horizon alignment and the heading wrap -------------------------------------
def _rmse_case():
    """Two runs, K = 6 steps, horizon h = 2, with prediction errors set by hand.

    The truth moves 1 m in x and 2 m in y per step, so comparing pred[k] with any frame other than
    k + h adds a whole step of displacement to every error. Run 0's heading truth at k + h = 3 is
    3.1 rad and its prediction −3.1 rad: the raw difference −6.2 wraps to 2π − 6.2 ≈ 0.083 rad.
    """
    K, h = 6, 2
    truth = np.zeros((2, K, 3))
    truth[..., 0] = np.arange(K)
    truth[..., 1] = 2.0 * np.arange(K)
    truth[0, 3, 2] = 3.1
    dpos = {0: [(3.0, 4.0), (0.0, 1.0), (6.0, 8.0), (0.0, 0.0)],        # norms 5, 1, 10, 0
            1: [(1.0, 0.0), (1.0, 0.0), (1.0, 0.0), (1.0, 0.0)]}        # norms 1, 1, 1, 1
    dth = {0: [0.1, -6.2, -0.2, 0.0], 1: [0.0, 0.0, 0.0, 0.3]}
    pred = np.full((2, K, 3), np.nan)          # as Filter.run: NaN past the end of the data
    for r in (0, 1):
        for k in range(K - h):
            pred[r, k, :2] = truth[r, k + h, :2] + dpos[r][k]
            pred[r, k, 2] = truth[r, k + h, 2] + dth[r][k]
    want_pos = [math.sqrt((25 + 1 + 100 + 0) / 4), 1.0]
    want_head = [math.sqrt((0.1**2 + (TWO_PI - 6.2) ** 2 + 0.2**2) / 4), math.sqrt(0.3**2 / 4)]
    return pred, truth, h, want_pos, want_head


def test_rmse_hand_case_horizon_alignment_and_heading_wrap():
    """metrics.rmse compares the prediction made at k with the truth at k + h (not k + h ± 1), skips
    the h NaN predictions past the end, wraps the heading error (−6.2 rad ↦ 2π − 6.2) and returns
    one RMSE per run: position √(126/4) and 1 m, heading as computed by hand."""
    pred, truth, h, want_pos, want_head = _rmse_case()
    pos, head = metrics.rmse(pred, truth, h)
    assert pos.shape == head.shape == (2,)
    np.testing.assert_allclose(pos, want_pos, rtol=1e-12)
    np.testing.assert_allclose(head, want_head, rtol=1e-12)


def test_prediction_errors_hand_case():
    """metrics.prediction_errors returns K − h per-step errors: the position norms 5, 1, 10, 0 and
    the wrapped heading errors of run 0 of the hand case."""
    pred, truth, h, _, _ = _rmse_case()
    e_pos, e_th = metrics.prediction_errors(pred, truth, h)
    assert e_pos.shape == (2, 4)
    np.testing.assert_allclose(e_pos[0], [5, 1, 10, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(e_th[0], [0.1, TWO_PI - 6.2, -0.2, 0.0], rtol=0, atol=1e-12)


def test_rmse_horizon_zero_is_the_filtering_error():
    """Horizon 0 compares pred[k] with truth[k] over all K steps (no shift, nothing dropped)."""
    truth = np.zeros((1, 3, 3))
    pred = truth.copy()
    pred[0, :, 0] = [3.0, 0.0, 0.0]
    pos, head = metrics.rmse(pred, truth, 0)
    np.testing.assert_allclose(pos, [math.sqrt(9 / 3)])
    np.testing.assert_allclose(head, [0.0])


@pytest.mark.parametrize("horizon", [-1, 6, 7])
def test_rmse_rejects_a_horizon_outside_the_data(horizon):
    """A horizon below 0 or ≥ K (no prediction could be compared) raises ValueError naming [0, K − 1]."""
    pred, truth, _, _, _ = _rmse_case()
    with pytest.raises(ValueError, match=r"horizon=-?\d+: expected an integer in \[0, 5\]"):
        metrics.rmse(pred, truth, horizon)


# ---- metrics.mean_ci against scipy -------------------------------------------------------------
@pytest.mark.parametrize("n", [2, 5, 30])
@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
def test_mean_ci_equals_scipy_t_interval(n, confidence):
    """The (mean, half-width) of metrics.mean_ci equal the centre and half the length of
    scipy.stats.t.interval(confidence, n − 1, loc=mean, scale=s/√n) over axis 0 and over axis 1."""
    rng = np.random.default_rng(n)
    v = rng.normal(2.0, 3.0, size=(n, 4))
    for axis in (0, 1):
        vv = v if axis == 0 else v.T
        mean, half = metrics.mean_ci(vv, confidence, axis=axis)
        for j in range(4):
            col = v[:, j]
            lo, hi = stats.t.interval(confidence, n - 1, loc=col.mean(), scale=stats.sem(col))
            assert mean[j] == pytest.approx((lo + hi) / 2, rel=1e-12)
            assert half[j] == pytest.approx((hi - lo) / 2, rel=1e-12)


def test_mean_ci_hand_case_and_single_value():
    """Values 1, 2, 3: mean 2, s = 1, half-width t_0.975,2 · 1/√3 = 4.302653 / 1.732051 = 2.484138;
    one value has no interval (NaN)."""
    mean, half = metrics.mean_ci([1.0, 2.0, 3.0])
    assert mean == 2.0 and half == pytest.approx(2.484138, abs=1e-6)
    m1, h1 = metrics.mean_ci([[5.0, 6.0]])
    np.testing.assert_array_equal(m1, [5.0, 6.0])
    assert np.isnan(h1).all()


# ---- NEES, NIS and the χ² bounds on hand cases -----------------------------------------------------
def test_nees_hand_case_with_wrapped_heading():
    """e = (1, 2, −0.2) with P = diag(1, 4, 0.04) gives 1 + 1 + 1 = 3: the heading error of
    (π − 0.1) − (−π + 0.1) wraps to −0.2. A correlated P = [[2, 1], [1, 2]] with e = (1, 1) gives
    eᵀP⁻¹e = 2/3; ``components`` selects the sub-state first."""
    x_true = np.array([[[0.0, 0.0, -math.pi + 0.1]]])
    x_est = np.array([[[1.0, 2.0, math.pi - 0.1]]])
    P = np.diag([1.0, 4.0, 0.04])[None, None]
    np.testing.assert_allclose(metrics.nees(x_est, P, x_true), [[3.0]], rtol=1e-12)
    x_est2 = np.array([[[1.0, 1.0, 5.0]]])
    P2 = np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 1e-6]])[None, None]
    got = metrics.nees(x_est2, P2, np.zeros((1, 1, 3)), angles=(), components=(0, 1))
    np.testing.assert_allclose(got, [[2.0 / 3.0]], rtol=1e-12)


def test_nees_ignores_angle_indices_beyond_the_state():
    """The default angles=(2,) does not apply to a 2-state estimate (nothing to wrap, no IndexError)."""
    got = metrics.nees(np.array([[[1.0, 2.0]]]), np.eye(2)[None, None], np.zeros((1, 1, 2)))
    np.testing.assert_allclose(got, [[5.0]])


def test_nis_hand_case_on_the_linear_model():
    """FilterResult.nis at k = 1 of the linear model: x0 = (y0, 0, 0), P0 = diag(r², r², 1, 1), u = 0,
    so ŷ = y0 and S = (2r² + T² + q²T⁴/4 + 10⁻⁶) I. With ν = (0.3, 0.4), NIS = 0.25 / s."""
    m = pk.linear_gaussian_model(T=0.1, q=0.5, r=0.2)
    y = np.array([[[1.0, -2.0], [1.3, -1.6]]])
    s = 2 * 0.2**2 + 0.1**2 + 0.5**2 * 0.1**4 / 4 + 1e-6
    for name in ("ekf", "ukf", "cdkf"):
        res = pk.make_filter(name, m).run(y, np.zeros((2, 2)), horizons=())
        assert np.isnan(res.nis[0, 0])
        assert res.nis[0, 1] == pytest.approx(0.25 / s, rel=1e-9), name


def test_chi2_bounds_table_values():
    """Bounds of the run-average of R χ²_dof variables are χ²_(R·dof) quantiles / R; table values:
    χ²_3 (2.5%, 97.5%) = (0.2158, 9.348); χ²_20 = (9.591, 34.170), so dof 2, 10 runs: (0.9591, 3.4170)."""
    lo, hi = metrics.chi2_bounds(3, 1)
    assert (lo, hi) == (pytest.approx(0.2158, abs=1e-4), pytest.approx(9.348, abs=1e-3))
    lo, hi = metrics.chi2_bounds(2, 10)
    assert (lo, hi) == (pytest.approx(0.9591, abs=1e-4), pytest.approx(3.4170, abs=1e-4))


def test_consistency_hand_case():
    """Run-averaged values 1, 3, 10 (the NaN skipped) against the χ²_6/2 bounds (0.62, 7.22): two of
    three inside; the mean is 14/3."""
    v = np.array([[1.0, 3.0, 10.0], [1.0, np.nan, 10.0]])
    c = metrics.consistency(v, dof=3)
    assert c["lower"] == pytest.approx(stats.chi2.ppf(0.025, 6) / 2)
    assert c["upper"] == pytest.approx(stats.chi2.ppf(0.975, 6) / 2) and c["dof"] == 3
    assert c["inside"] == pytest.approx(2 / 3) and c["mean"] == pytest.approx(14 / 3)


def test_consistency_bounds_are_inclusive_and_follow_the_confidence():
    """A run-average exactly at either bound counts as inside; a step with no finite value is left out
    of the fraction; confidence=0.9 gives the 5%/95% quantiles; all-NaN values give NaN."""
    lo, hi = metrics.chi2_bounds(2, 1, 0.9)
    assert (lo, hi) == (pytest.approx(stats.chi2.ppf(0.05, 2)), pytest.approx(stats.chi2.ppf(0.95, 2)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)          # nanmean of an all-NaN column
        c = metrics.consistency(np.array([[lo, hi, np.nan, 100.0]]), dof=2, confidence=0.9)
        assert (c["lower"], c["upper"]) == (lo, hi)
        assert c["inside"] == pytest.approx(2 / 3)
        assert math.isnan(metrics.consistency(np.full((2, 3), np.nan), dof=2)["inside"])


# ---- the SPPF and GMSPPF bank moments with several particles / components ---------------------------
def _reference_bank(flt, x_prev, S_prev, w, u):
    """The moment-matched predictive measurement density of a weighted bank, one member at a time:
    each member's own SR-UKF time update and moments, then ŷ = Σ w_i ŷ_i and
    S = Σ w_i (S_i + (ŷ_i − ŷ)(ŷ_i − ŷ)ᵀ), with explicit loops. Also returns the share of tr S that
    the spread of the member means ŷ_i makes up (zero for one member, or for identical ones)."""
    R, M, n = x_prev.shape
    p = flt.model.p
    y_hat, S, within = np.zeros((R, p)), np.zeros((R, p, p)), np.zeros((R, p, p))
    for r in range(R):
        ys, Ss = [], []
        for i in range(M):
            one = flt.ukf.predict(SRUKFState(x=x_prev[r, i][None], S=S_prev[r, i][None],
                                             resets=np.zeros(1, int)), u[r][None])
            yi, Si, _ = flt.ukf.moments(one)
            ys.append(yi[0])
            Ss.append(Si[0])
        ybar = sum(w[r, i] * ys[i] for i in range(M))
        y_hat[r] = ybar
        S[r] = sum(w[r, i] * (Ss[i] + np.outer(ys[i] - ybar, ys[i] - ybar)) for i in range(M))
        within[r] = sum(w[r, i] * Ss[i] for i in range(M))
    spread = 1 - np.trace(within, axis1=-2, axis2=-1) / np.trace(S, axis1=-2, axis2=-1)
    return y_hat, S, spread


def _check_bank(name, members, steps, seed, check_from=1, **options):
    """Step a bank filter by hand on robot data; at every predict compare flt.moments with
    :func:`_reference_bank` of the members (points, factors, weights) of the state before it."""
    m = pk.omni_robot()
    sim = pk.simulate(m, 2, runs=2, seed=3, steps=8)
    R = 2
    flt = pk.make_filter(name, m, **options)
    st = flt.initialize(m.x0(sim.y[:, 0]), BatchRNG([spawn_streams(seed, r) for r in range(R)]))
    for k in range(1, steps + 1):
        u = np.broadcast_to(sim.u[k - 1], (R, 3))
        x_prev, S_prev, w = members(st)
        st = flt.predict(st, u)
        y_hat, S, aux = flt.moments(st)
        y_ref, S_ref, spread = _reference_bank(flt, x_prev, S_prev, w, u)
        np.testing.assert_allclose(y_hat, y_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(S, S_ref, rtol=1e-9, atol=1e-15)
        if k >= check_from:                    # the case is one where the spread term matters
            assert np.all(spread > 1e-3) and np.ptp(w, axis=1).min() > 1e-3, (spread, w)
        st = flt.correct(st, sim.y[:, k], None, aux, np.ones(R, bool))


def test_sppf_bank_moments_several_particles():
    """SPPF with 6 particles of unequal weight (no resampling, so the sampled points differ): the gate's
    ŷ and S (SPPF.moments, bank_moments) equal the explicit weighted mixture of every particle's own
    SR-UKF moments, including the covariance of the particle means ŷ_i (a few % of S here)."""
    _check_bank("sppf", lambda st: (st.x, st.S, st.w), steps=5, seed=4, check_from=3,
                particles=6, resample_threshold=1e-9)


def test_gmsppf_bank_moments_several_components():
    """GMSPPF with 3 components (EM-fitted, unequal weights and means): GMSPPF.moments equals the
    explicit α-weighted mixture of every component's SR-UKF moments plus the spread of the ŷ_g."""
    _check_bank("gmsppf", lambda st: (st.mu, st.S, st.alpha), steps=3, seed=6, components=3, particles=200)


def test_mixture_moments_explicit():
    """mixture_moments(w, μ, C) = (Σ w_i μ_i, Σ w_i (C_i + (μ_i − μ̄)(μ_i − μ̄)ᵀ)) on random inputs,
    computed with loops; the mean spread is a large part of the covariance here."""
    rng = np.random.default_rng(11)
    R, M, d = 3, 5, 3
    w = rng.random((R, M))
    w /= w.sum(axis=1, keepdims=True)
    mu = rng.normal(0, 2, (R, M, d))
    A = rng.normal(size=(R, M, d, d))
    C = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(d)
    mean, cov = mixture_moments(w, mu, C)
    for r in range(R):
        mb = sum(w[r, i] * mu[r, i] for i in range(M))
        cb = sum(w[r, i] * (C[r, i] + np.outer(mu[r, i] - mb, mu[r, i] - mb)) for i in range(M))
        np.testing.assert_allclose(mean[r], mb, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cov[r], cb, rtol=1e-12, atol=1e-12)


def test_bank_moments_is_the_mixture_of_the_inner_moments():
    """SRUKFBank.moments on a stand-in bank with given ŷ_i, S_y,i and weights (no filter): the
    moment-matched mixture."""
    rng = np.random.default_rng(5)
    R, M, p = 2, 4, 3
    ym = rng.normal(size=(R * M, p))
    Sy = np.tril(rng.normal(size=(R * M, p, p))) + 2 * np.eye(p)
    w = rng.random((R, M))
    w /= w.sum(axis=1, keepdims=True)

    class Bank:
        def _inner_moments(self, st):
            return ym, (None, Sy, None)

        def _members(self, st):
            return None, None, w

    y_hat, S, aux = SRUKFBank.moments(Bank(), None)
    assert aux[0] is ym
    for r in range(R):
        ys = ym.reshape(R, M, p)[r]
        Cs = (Sy @ np.swapaxes(Sy, -1, -2)).reshape(R, M, p, p)[r]
        yb = w[r] @ ys
        Sb = sum(w[r, i] * (Cs[i] + np.outer(ys[i] - yb, ys[i] - yb)) for i in range(M))
        np.testing.assert_allclose(y_hat[r], yb, rtol=1e-12)
        np.testing.assert_allclose(S[r], Sb, rtol=1e-12)


# ---- the gate boundary: d² = τ is accepted ------------------------------------------------------------
@pytest.mark.parametrize("kw", [dict(gate_threshold=0.0), dict(gate_threshold=-1.0), dict(gate_threshold=np.inf),
                                dict(gate_threshold=np.nan), dict(gate_probability=0.0),
                                dict(gate_probability=1.0), dict(gate_probability=1.5)])
def test_gate_options_at_their_boundaries_raise(kw):
    """τ must be a finite number > 0 (τ = 0 rejects everything) and the probability lie in the open
    interval (0, 1) (1 would give τ = ∞): the boundary values themselves raise ValueError."""
    with pytest.raises(ValueError, match=next(iter(kw))):
        pk.make_filter("ekf", pk.omni_robot(), gate=True, **kw)


def test_gate_options_just_inside_are_allowed():
    """The smallest positive τ and probabilities just inside (0, 1) are accepted."""
    m = pk.omni_robot()
    assert pk.make_filter("ekf", m, gate=True, gate_threshold=5e-324).threshold == 5e-324
    for prob in (1e-9, 1 - 1e-9):
        assert np.isfinite(pk.make_filter("ekf", m, gate=True, gate_probability=prob).threshold)


def _boundary_runs(name, y, u, tau):
    kw = {"particles": 50} if name in ("pf", "gmsppf") else {"particles": 3} if name == "sppf" else {}
    flt = pk.make_filter(name, pk.omni_robot(), gate=True, gate_threshold=tau, **kw)
    return flt.run(y, u, horizons=(), rng=7)


@pytest.mark.parametrize("name", list(REGISTRY))
@pytest.mark.parametrize("missing", [False, True], ids=["all-measured", "one-run-missing"])
def test_run_loop_accepts_a_measurement_exactly_at_the_threshold(name, missing):
    """Filter.run gates with d² ≤ τ: with τ set (gate_threshold=) to the d² that the filter itself
    computes for run 0 at k = 1, that measurement is accepted; with τ one float lower it is rejected.
    Both branches of the loop: every run measured, and another run with a missing frame."""
    sim = pk.simulate(pk.omni_robot(), 2, runs=2, seed=5, steps=3)
    y = sim.y.copy()
    if missing:
        y[1, 1] = np.nan
    probe = _boundary_runs(name, y, sim.u, 1e300)               # the same path, nothing rejected
    d2 = probe.nis[0, 1]
    assert np.isfinite(d2) and not probe.rejected.any()
    at = _boundary_runs(name, y, sim.u, float(d2))
    assert at.nis[0, 1] == d2                                   # the same number, bit for bit
    assert not at.rejected[0, 1]
    below = _boundary_runs(name, y, sim.u, float(np.nextafter(d2, 0)))
    assert below.rejected[0, 1]
    if missing:
        assert not at.rejected[1, 1] and not below.rejected[1, 1] and at.missing[1, 1]


# ---- the filter contract's options and the run loop's inputs (what mutation testing found unpinned) ----
def test_gate_is_off_by_default_and_tau_follows_the_options():
    """No gate unless asked; τ is None then. gate_threshold or gate_probability without gate=True
    raise (a τ that is never used would be reported as if it were); with the gate they set τ, and
    gate=True alone gives the χ²_3 99.9% quantile, 16.27."""
    m = pk.omni_robot()
    plain = pk.make_filter("ekf", m)
    assert plain.gate is False and plain.threshold is None
    for kw in (dict(gate_threshold=9.0), dict(gate_probability=0.99)):
        with pytest.raises(ValueError, match=f"{next(iter(kw))}=.* gate=False"):
            pk.make_filter("ekf", m, **kw)
    assert pk.make_filter("ekf", m, gate=True, gate_threshold=9.0).threshold == 9.0
    p = pk.make_filter("ekf", m, gate=True, gate_probability=0.99)
    assert p.threshold == pytest.approx(stats.chi2.ppf(0.99, 3))
    assert pk.make_filter("ekf", m, gate=True).threshold == pytest.approx(16.2662, abs=1e-4)


def test_unknown_and_failing_options_raise_naming_them():
    """An unknown option names the allowed ones; a value whose check itself raises (an array where a
    string is expected) is rejected like any value the check refuses."""
    m = pk.omni_robot()
    with pytest.raises(ValueError, match=r"ekf: unknown option 'bogus'; allowed options: jacobian, gate, "
                                         r"gate_threshold, gate_probability$"):
        pk.make_filter("ekf", m, bogus=1)
    with pytest.raises(ValueError, match=r"ekf: option jacobian=.* is not allowed: expected 'full' or 'A'"):
        pk.make_filter("ekf", m, jacobian=np.array(["full", "A"]))
    with pytest.raises(TypeError, match="model: expected a paperkit StateSpaceModel, got dict"):
        pk.make_filter("ekf", {})


def test_run_input_checks_name_the_problem():
    """Filter.run: one run may be given as (K, p); wrong shapes, fewer than 2 steps, a horizon outside
    [1, K − 1] and a NaN first measurement raise ValueError saying which."""
    m = pk.omni_robot()
    sim = pk.simulate(m, 2, runs=1, seed=1, steps=5)
    flt = pk.make_filter("ekf", m)
    np.testing.assert_array_equal(flt.run(sim.y[0], sim.u, horizons=(1,)).x, flt.run(sim.y, sim.u, horizons=(1,)).x)
    cases = [
        (dict(y=sim.y[..., :2]), r"y: expected shape \(steps, 3\) or \(runs, steps, 3\), got \(1, 5, 2\)"),
        (dict(y=sim.y[:, :1], u=sim.u[:1]), "y: need at least 2 steps, got 1"),
        (dict(u=sim.u[:4]), r"u: expected shape \(5, 3\) or \(1, 5, 3\), got \(4, 3\)"),
        (dict(horizons=(5,)), r"horizons=\(5,\) is not allowed: expected an integer in \[1, 4\]"),
        (dict(horizons=(0, 2)), r"horizons=\(0, 2\) is not allowed: expected an integer in \[1, 4\]"),
    ]
    for kw, msg in cases:
        args = dict(y=sim.y, u=sim.u, horizons=(1,)) | kw
        with pytest.raises(ValueError, match=msg):
            flt.run(args["y"], args["u"], horizons=args["horizons"])
    y = sim.y.copy()
    y[0, 0, 1] = np.nan
    with pytest.raises(ValueError, match="y: the first measurement initializes the filter and must not be NaN"):
        flt.run(y, sim.u, horizons=())
    assert flt.run(sim.y, sim.u, horizons=(4,)).pred[4][0, 1].shape == (6,)        # K − 1 = 4 is allowed


def test_run_uses_the_seed_and_x0_it_is_given():
    """rng= seeds a sampling filter (another seed, other numbers; None is seed 0) and x0= replaces the
    initial estimate from the first measurement. The bookkeeping arrays are boolean."""
    m = pk.omni_robot()
    sim = pk.simulate(m, 2, runs=2, seed=1, steps=6)
    pf = pk.make_filter("pf", m, particles=30)
    a, b, c = (pf.run(sim.y, sim.u, horizons=(), rng=s) for s in (1, 1, 2))
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.allclose(a.x[:, 1:], c.x[:, 1:])
    np.testing.assert_array_equal(pf.run(sim.y, sim.u, horizons=(), rng=None).x,
                                  pf.run(sim.y, sim.u, horizons=(), rng=0).x)
    x0 = np.array([0.1, -0.2, 0.3, 0.0, 0.0, 0.0])
    res = pk.make_filter("ekf", m, gate=True).run(sim.y, sim.u, horizons=(), x0=x0)
    np.testing.assert_array_equal(res.x[:, 0], np.broadcast_to(x0, (2, 6)))
    assert res.rejected.dtype == bool and res.missing.dtype == bool


def test_heading_innovation_of_exactly_minus_pi_is_wrapped_to_plus_pi():
    """With the robot at rest at heading 0, a measured heading of exactly −π gives the innovation −π,
    which the loop wraps to +π (the interval is (−π, π]): the EKF's heading moves up, not down."""
    m = pk.omni_robot()
    y = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, -np.pi]]])
    res = pk.make_filter("ekf", m).run(y, np.zeros((2, 3)), horizons=())
    assert res.x[0, 1, 2] > 0.1


@pytest.mark.parametrize("name", ["pf", "sppf"])
def test_particle_filter_without_gate_only_predicts_a_missing_frame(name):
    """A particle filter without the gate (no moments needed) on data where run 1 misses frame 2: the
    run loop equals stepping the filter by hand, with predict alone at the missing frame."""
    m = pk.omni_robot()
    sim = pk.simulate(m, 2, runs=2, seed=2, steps=5)
    y = sim.y.copy()
    y[1, 2] = np.nan
    kw = {"particles": 40} if name == "pf" else {"particles": 4}
    flt = pk.make_filter(name, m, **kw)
    res = flt.run(y, sim.u, horizons=(), rng=BatchRNG([spawn_streams(3, r) for r in range(2)]))
    assert res.missing[1, 2] and not res.missing[0, 2] and np.isfinite(res.x).all()
    st = flt.initialize(m.x0(y[:, 0]), BatchRNG([spawn_streams(3, r) for r in range(2)]))
    for k in range(1, 5):
        st = flt.predict(st, np.broadcast_to(sim.u[k - 1], (2, 3)))
        have = np.isfinite(y[:, k]).all(axis=-1)
        st = flt.correct(st, np.where(have[:, None], y[:, k], 0.0), None, None, have)
        np.testing.assert_allclose(res.x[:, k], flt.mean(st), rtol=0, atol=1e-12)


def test_seed_streams_are_per_run_and_checked():
    """A seed s means the streams spawn_streams(s, 1, r) of runs r = 0 … R − 1: two runs with the same
    measurements get different particles; a BatchRNG with the wrong number of runs is refused."""
    m = pk.omni_robot()
    sim = pk.simulate(m, 2, runs=1, seed=1, steps=5)
    y = np.repeat(sim.y, 2, axis=0)
    pf = pk.make_filter("pf", m, particles=30)
    a = pf.run(y, sim.u, horizons=(), rng=5)
    b = pf.run(y, sim.u, horizons=(), rng=BatchRNG([spawn_streams(5, 1, r) for r in range(2)]))
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.allclose(a.x[0, 1:], a.x[1, 1:])
    with pytest.raises(ValueError, match="rng: has 3 streams for 2 runs"):
        pf.run(y, sim.u, horizons=(), rng=BatchRNG([spawn_streams(5, 1, r) for r in range(3)]))


@pytest.mark.parametrize("store", [True, False])
def test_vectorized_predictions_over_many_blocks(store):
    """With 600 runs the after-the-loop predictions are computed in blocks of one step each: they equal
    the per-step predictions at every step, the last block included, with or without stored P."""
    m = pk.omni_robot()
    sim = pk.simulate(m, 2, runs=1, seed=4, steps=7)
    rng = np.random.default_rng(0)
    y = sim.y + 0.01 * rng.standard_normal((600,) + sim.y.shape[1:])
    fast = pk.make_filter("ekf", m)
    slow = pk.make_filter("ekf", m)
    slow.ahead_from = None
    a = fast.run(y, sim.u, horizons=(1, 3), store_covariance=store)
    b = slow.run(y, sim.u, horizons=(1, 3))
    for h in (1, 3):
        np.testing.assert_allclose(a.pred[h], b.pred[h], rtol=1e-12, atol=1e-12)
        assert np.isfinite(a.pred[h][:, :-h]).all() and np.isnan(a.pred[h][:, -h:]).all()
