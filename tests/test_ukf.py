"""Tests for paperkit.filters.ukf (UKF and SR-UKF, augmented and additive forms)."""

import dataclasses

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

import paperkit as pk
from oracles import linear_data
from paperkit.filters.linalg import wrap_angle
from paperkit.filters.ukf import SRUKF, UKF
from paperkit.params import NoiseParams

FORMS = [("ukf", True), ("ukf", False), ("srukf", True), ("srukf", False)]


# --------------------------------------------------------------------------- oracles and data
def _linear_data(R=3, K=60, seed=1):
    """Model, inputs (K, 2) and measurements (R, K, 2) of the linear-Gaussian model, no frame missing."""
    m, y, u = linear_data(R, K, seed, missing=False)
    return m, u, y


def _exact_kf(m, u, y, horizons):
    """Textbook Kalman filter, one run at a time, with h-step mean predictions."""
    A, B, H, Q, Rm = m.info["A"], m.info["B"], m.H, m.Q, m.R
    R, K, _ = y.shape
    xs, Ps = np.zeros((R, K, 4)), np.zeros((R, K, 4, 4))
    pred = {h: np.full((R, K, 4), np.nan) for h in horizons}
    for r in range(R):
        x = np.linalg.lstsq(H, y[r, 0], rcond=None)[0]
        P = m.P0.copy()
        for k in range(K):
            if k:
                x = A @ x + B @ u[k - 1]
                P = A @ P @ A.T + Q
                S = H @ P @ H.T + Rm
                G = P @ H.T @ np.linalg.inv(S)
                x = x + G @ (y[r, k] - H @ x)
                P = P - G @ S @ G.T
            xs[r, k], Ps[r, k] = x, P
            for h in horizons:
                if k + h < K:
                    z = x
                    for j in range(k, k + h):
                        z = A @ z + B @ u[j]
                    pred[h][r, k] = z
    return xs, Ps, pred


@pytest.fixture(scope="module")
def robot():
    return pk.omni_robot()


@pytest.fixture(scope="module")
def sim(robot):
    # outlier rate pinned (not the package default) so the data surely contain outliers
    s = pk.simulate(robot, 2, runs=3, seed=0, noise=dataclasses.replace(robot.noise, outlier_prob=0.05))
    assert s.outlier[:, 1:].sum() > 20
    return s


def _rel(a, b):
    """Largest deviation relative to the largest magnitude of b."""
    return np.nanmax(np.abs(a - b)) / np.nanmax(np.abs(b))


# --------------------------------------------------------------------------- linear oracle
@pytest.mark.parametrize("name,aug", FORMS)
def test_equals_exact_kalman_filter_on_linear_model(name, aug):
    """On the linear-Gaussian model every form equals the exact Kalman filter (x, P, predictions)."""
    m, u, y = _linear_data()
    horizons = (1, 3, 7)
    res = pk.make_filter(name, m, augmented=aug).run(y, u, horizons=horizons)
    xs, Ps, pred = _exact_kf(m, u, y, horizons)
    assert np.abs(res.x - xs).max() < 1e-9
    assert np.abs(res.P - Ps).max() < 1e-9
    for h in horizons:
        assert np.array_equal(np.isnan(res.pred[h]), np.isnan(pred[h]))
        assert np.nanmax(np.abs(res.pred[h] - pred[h])) < 1e-9


def test_linear_model_with_negative_centre_weight():
    """With α = 0.5 (Wc0 < 0) the UKF and SR-UKF still equal the exact Kalman filter."""
    m, u, y = _linear_data(R=2, K=40, seed=3)
    xs, Ps, _ = _exact_kf(m, u, y, ())
    for name in ("ukf", "srukf"):
        for aug in (True, False):
            flt = pk.make_filter(name, m, augmented=aug, alpha=0.5)
            assert flt.points.Wc[0] < 0
            res = flt.run(y, u, horizons=())
            assert np.abs(res.x - xs).max() < 1e-9 and np.abs(res.P - Ps).max() < 1e-9


# --------------------------------------------------------------------------- SR-UKF = UKF
@pytest.mark.parametrize("aug", [True, False])
@pytest.mark.parametrize("alpha,gate", [(1.0, True), (1.0, False), (0.5, True)])
def test_srukf_equals_ukf_on_robot(robot, sim, aug, gate, alpha):
    """SR-UKF equals the UKF on the robot (outliers present) in x, P and gating, Wc0 > 0 and < 0."""
    kw = dict(augmented=aug, alpha=alpha, gate=gate)
    hz = (2,) if gate else ()                       # horizon predictions checked in half the cases
    a = pk.make_filter("ukf", robot, **kw).run(sim.y, sim.u, horizons=hz)
    b = pk.make_filter("srukf", robot, **kw).run(sim.y, sim.u, horizons=hz)
    assert (pk.make_filter("ukf", robot, **kw).points.Wc[0] < 0) == (alpha == 0.5)
    assert np.array_equal(a.rejected, b.rejected)
    assert a.resets.sum() == b.resets.sum() == 0
    assert _rel(b.x, a.x) < 1e-9
    assert _rel(b.P, a.P) < 1e-9
    for h in hz:
        assert _rel(b.pred[h], a.pred[h]) < 1e-9


@pytest.mark.parametrize("aug", [True, False])
@pytest.mark.parametrize("alpha", [1.0, 0.5])
def test_fast_path_equals_literal_points(robot, sim, aug, alpha):
    """The UKF's fast path (aggregated weights, exact linear-h update) equals the literal points."""
    runs = []
    for literal in (True, False):
        flt = pk.make_filter("ukf", robot, augmented=aug, alpha=alpha, gate=True, literal=literal)
        runs.append(flt.run(sim.y, sim.u, horizons=(4,)))
    a, b = runs
    assert np.array_equal(a.rejected, b.rejected)
    assert _rel(b.x, a.x) < 1e-11 and _rel(b.P, a.P) < 1e-11 and _rel(b.pred[4], a.pred[4]) < 1e-11
    assert np.nanmax(np.abs(a.nis - b.nis)) < 1e-8


def test_augmented_and_additive_differ_on_robot(robot, sim):
    """The two forms are different algorithms on the nonlinear robot (the option has an effect)."""
    a = pk.make_filter("ukf", robot, augmented=True).run(sim.y[:1], sim.u, horizons=())
    b = pk.make_filter("ukf", robot, augmented=False).run(sim.y[:1], sim.u, horizons=())
    assert _rel(a.P, b.P) > 1e-6


# --------------------------------------------------------------------------- FilterPy
@pytest.mark.parametrize("literal", [True, False])
@pytest.mark.parametrize("alpha,beta,kappa", [(1.0, 2.0, 0.0), (0.5, 2.0, 1.0)])
def test_additive_ukf_equals_filterpy(robot, alpha, beta, kappa, literal):
    """The additive UKF (literal and fast path) equals FilterPy's UnscentedKalmanFilter on robot data."""
    s = pk.simulate(robot, 2, runs=1, seed=5, noise=NoiseParams(outlier_prob=0.0))
    n, p = robot.n, robot.p
    flt = pk.make_filter("ukf", robot, augmented=False, alpha=alpha, beta=beta, kappa=kappa, literal=literal)
    res = flt.run(s.y, s.u, horizons=())

    def residual_z(a, b):
        d = np.subtract(a, b)
        d[2] = wrap_angle(d[2])
        return d

    fp = UnscentedKalmanFilter(n, p, robot.T, hx=lambda x: robot.H @ x, fx=lambda x, dt, u: robot.f(x, u),
                               points=MerweScaledSigmaPoints(n, alpha, beta, kappa), residual_z=residual_z)
    fp.x = robot.x0(s.y[0, 0]).copy()
    fp.P = robot.P0.copy()
    fp.Q, fp.R = robot.Q.copy(), robot.R.copy()
    xs = [fp.x.copy()]
    Ps = [fp.P.copy()]
    for k in range(1, s.steps):
        fp.predict(u=s.u[k - 1])
        fp.update(s.y[0, k])
        xs.append(fp.x.copy())
        Ps.append(fp.P.copy())
    xs, Ps = np.array(xs), np.array(Ps)
    assert np.abs(res.x[0] - xs).max() < 1e-9
    assert _rel(res.P[0], Ps) < 1e-9


# --------------------------------------------------------------------------- batch
@pytest.mark.parametrize("name,aug", [f for f in FORMS if not f[1]])
def test_batch_equals_single_runs_additive_form(robot, sim, name, aug):
    """The additive form (augmented=False): a batch of R runs gives the numbers of R single runs (the
    contract tests check the default, augmented form)."""
    flt = pk.make_filter(name, robot, augmented=aug, gate=True)
    y, u = sim.y[:, :250], sim.u[:250]               # the first outliers are well inside
    assert sim.outlier[:, :250].any()
    res = flt.run(y, u, horizons=(2,))
    for r in range(sim.runs):
        one = flt.run(y[r:r + 1], u, horizons=(2,))
        assert np.abs(one.x[0] - res.x[r]).max() <= 1e-12
        assert np.abs(one.P[0] - res.P[r]).max() <= 1e-12
        assert np.nanmax(np.abs(one.pred[2][0] - res.pred[2][r])) <= 1e-12
        assert np.array_equal(one.rejected[0], res.rejected[r])


@pytest.mark.parametrize("aug", [True, False])
def test_srukf_step_api_any_batch_shape(robot, sim, aug):
    """SRUKF.step on a (2, 3) batch equals the flattened batch and the filter's own first step."""
    flt = SRUKF(robot, augmented=aug)
    x0 = robot.x0(sim.y[:, 0])
    st = flt.initialize(x0)
    xb = np.stack([x0, x0 + 0.01])                                  # (2, 3, n)
    Sb = np.broadcast_to(st.S, (2,) + st.S.shape)
    yb = np.stack([sim.y[:, 1], sim.y[:, 1]])
    xp, Sp, info = flt.step(xb, Sb, yb, sim.u[0])
    xf, Sf, _ = flt.step(xb.reshape(6, -1), Sb.reshape(6, 6, 6), yb.reshape(6, 3), sim.u[0])
    assert xp.shape == (2, 3, 6) and Sp.shape == (2, 3, 6, 6) and info.Sy.shape == (2, 3, 3, 3)
    assert np.abs(xp.reshape(6, -1) - xf).max() <= 1e-12 and np.abs(Sp.reshape(6, 6, 6) - Sf).max() <= 1e-12
    res = flt.run(sim.y[:, :2], sim.u[:2], horizons=())
    assert np.abs(xp[0] - res.x[:, 1]).max() < 1e-12
    assert np.abs(Sp[0] @ np.swapaxes(Sp[0], -1, -2) - res.P[:, 1]).max() < 1e-15
    # info: x⁻ and S⁻ equal the time update, and Sy Syᵀ the UKF's innovation covariance
    xm, Sm = flt.time_update(xb, Sb, sim.u[0])
    assert np.array_equal(xm, info.x_pred) and np.array_equal(Sm, info.S_pred)
    ukf = UKF(robot, augmented=aug)
    pst = ukf.predict(ukf.initialize(x0), np.broadcast_to(sim.u[0], (3, 3)))
    y_hat, Pyy, _ = ukf.moments(pst)
    assert _rel(info.Sy[0] @ np.swapaxes(info.Sy[0], -1, -2), Pyy) < 1e-12
    assert _rel(info.S_pred[0] @ np.swapaxes(info.S_pred[0], -1, -2), pst.P) < 1e-12
    assert np.abs(info.nu[0] - wrap_angle(sim.y[:, 1] - y_hat)).max() < 1e-12
    assert np.all(info.resets == 0)


# --------------------------------------------------------------------------- gate, resets
@pytest.mark.parametrize("name", ["ukf", "srukf"])
def test_gate_rejects_outliers(robot, sim, name):
    """With the Improbability Filter most outlier frames are rejected and few clean frames."""
    res = pk.make_filter(name, robot, gate=True).run(sim.y, sim.u, horizons=())
    out = sim.outlier[:, 1:]
    rej = res.rejected[:, 1:]
    assert rej[out].mean() > 0.9
    assert rej[~out].mean() < 0.02
    assert not np.isnan(res.x).any()


def test_ukf_cholesky_failure_resets_that_run_only(robot):
    """A non-PD covariance in one run is reset to P0 and counted; the other run is untouched."""
    flt = UKF(robot, augmented=True)
    x0 = np.zeros((2, 6))
    st = flt.initialize(x0)
    bad = st.P.copy()
    bad[1] = -np.eye(6)
    u = np.full((2, 3), 0.5)
    out = flt.predict(dataclasses.replace(st, P=bad), u)
    ref = flt.predict(st, u)
    assert out.resets.tolist() == [0, 1]
    assert np.array_equal(out.x, ref.x) and np.array_equal(out.P, ref.P)
    # the additive form factors P⁻ again for its new points: that reset is counted too
    add = UKF(robot, augmented=False)
    st = add.initialize(x0)
    out = add.predict(dataclasses.replace(st, P=np.where(np.arange(2)[:, None, None] == 0, st.P, np.nan)), u)
    assert out.resets.tolist() == [0, 1] and np.isfinite(out.P).all() and np.isfinite(out.x).all()


@pytest.mark.parametrize("aug", [True, False])
def test_srukf_failed_downdate_resets_to_chol_p0(robot, sim, aug):
    """A failed measurement downdate resets S to chol(P0) for that run and counts it."""
    flt = SRUKF(robot, augmented=aug)
    st = flt.predict(flt.initialize(robot.x0(sim.y[:2, 0])), np.broadcast_to(sim.u[0], (2, 3)))
    y_hat, Pyy, aux = flt.moments(st)
    nu = wrap_angle(sim.y[:2, 1] - y_hat)
    shrunk = st.S.copy()
    shrunk[1] *= 1e-3                                   # S⁻ too small for the K Sy downdate
    out = flt.correct(dataclasses.replace(st, S=shrunk), sim.y[:2, 1], nu, aux, np.ones(2, bool))
    ref = flt.correct(st, sim.y[:2, 1], nu, aux, np.ones(2, bool))
    assert out.resets.tolist() == [0, 1]
    assert np.array_equal(out.S[1], np.linalg.cholesky(robot.P0))
    assert np.array_equal(out.S[0], ref.S[0]) and np.array_equal(out.x, ref.x)
    # a rejected measurement leaves the state and the count alone
    out = flt.correct(dataclasses.replace(st, S=shrunk), sim.y[:2, 1], nu, aux, np.zeros(2, bool))
    assert out.resets.tolist() == [0, 0] and np.array_equal(out.S, shrunk)


@pytest.mark.parametrize("name,aug", FORMS)
def test_negative_centre_weight_resets_instead_of_failing(robot, sim, name, aug):
    """With Wc0 = β = −5 on a wiggly f and tiny Q, non-PD events are reset and counted, never NaN."""
    wild = dataclasses.replace(robot, f=lambda x, u: robot.f(x, u) + 0.05 * np.sin(40 * x), Q=robot.Q * 1e-6)
    res = pk.make_filter(name, wild, beta=-5.0, augmented=aug).run(sim.y[:2, :200], sim.u[:200], horizons=(4,))
    assert np.isfinite(res.x).all() and np.isfinite(res.P).all() and np.isfinite(res.pred[4][:, :-4]).all()
    assert np.all(res.resets > 0)


# --------------------------------------------------------------------------- options
@pytest.mark.parametrize("name", ["ukf", "srukf"])
@pytest.mark.parametrize("opts,word", [(dict(kappa=-6.0, augmented=False), "kappa=-6.0"),
                                       (dict(kappa=-16.0), "kappa=-16.0")])
def test_kappa_needs_L_plus_kappa_positive(robot, name, opts, word):
    """κ must keep L + κ > 0 for the form chosen (L = 6 additive, 15 augmented); each option's own
    range is a contract test."""
    with pytest.raises(ValueError, match=word):
        pk.make_filter(name, robot, **opts)


def test_defaults_and_weights(robot):
    """Defaults α=1, β=2, κ=0, augmented: L = 15, 31 points, Wm0 = 0, Wc0 = 2; additive L = 6."""
    flt = pk.make_filter("ukf", robot)
    assert flt.options == dict(alpha=1.0, beta=2.0, kappa=0.0, augmented=True, literal=False)
    pts = flt.points
    assert pts.L == 15 and pts.Wm.size == 31 and pts.Wm[0] == 0 and pts.Wc[0] == 2.0
    assert pk.make_filter("srukf", robot, augmented=False).points.L == 6
    assert pk.make_filter("ukf", robot, kappa=-10.0).points.L == 15     # L + κ = 5 > 0 is fine
