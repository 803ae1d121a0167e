"""EKF and the Improbability Filter: oracles (exact KF, FilterPy), gate statistics, consistency."""

import dataclasses

import numpy as np
import pytest
from scipy.stats import binom, chi2

import paperkit as pk
from oracles import kalman, linear_data
import paperkit.trajectories
from paperkit import metrics
from paperkit.params import NoiseParams

MODEL = pk.omni_robot()


def test_ekf_equals_kalman_filter_on_linear_model():
    """On a linear-Gaussian model the EKF is the exact Kalman filter (x, P, 3-step prediction)."""
    lg, y, u = linear_data()
    res = pk.make_filter("ekf", lg).run(y, u, horizons=(3,))
    xk, Pk, pred = kalman(lg, y, u, horizons=(3,))
    np.testing.assert_allclose(res.x, xk, atol=1e-10)
    np.testing.assert_allclose(res.P, Pk, atol=1e-10)
    np.testing.assert_allclose(res.pred[3], pred[3], atol=1e-10)
    assert np.isnan(res.pred[3][:, -3:]).all()


def test_ekf_equals_filterpy():
    """The EKF equals FilterPy's ExtendedKalmanFilter on robot data (no outliers) to 1e-9."""
    from filterpy.kalman import ExtendedKalmanFilter
    sim = pk.simulate(MODEL, 5, runs=1, seed=2, noise=NoiseParams(outlier_prob=0.0))
    res = pk.make_filter("ekf", MODEL).run(sim.y, sim.u, horizons=())
    ekf = ExtendedKalmanFilter(dim_x=6, dim_z=3)
    ekf.x = MODEL.x0(sim.y[0, 0]).copy(); ekf.P = MODEL.P0.copy(); ekf.Q = MODEL.Q; ekf.R = MODEL.R
    out = [ekf.x.copy()]
    H = MODEL.H
    for k in range(1, sim.steps):
        ekf.F = MODEL.F(ekf.x, sim.u[k - 1])
        ekf.x = MODEL.f(ekf.x, sim.u[k - 1])
        ekf.P = ekf.F @ ekf.P @ ekf.F.T + ekf.Q
        def resid(a, b):
            d = a - b; d[2] = np.angle(np.exp(1j * d[2])); return d
        ekf.update(sim.y[0, k], HJacobian=lambda x: H, Hx=lambda x: H @ x, residual=resid)
        out.append(ekf.x.copy())
    np.testing.assert_allclose(res.x[0], np.array(out), atol=1e-9)


def test_ekf_A_only_jacobian_option_differs():
    """jacobian='A' (the printed A(θ)) runs and gives a different covariance from the full Jacobian."""
    sim = pk.simulate(MODEL, 2, runs=2, seed=0)
    full = pk.make_filter("ekf", MODEL).run(sim.y, sim.u, horizons=())
    a_only = pk.make_filter("ekf", MODEL, jacobian="A").run(sim.y, sim.u, horizons=())
    assert not np.allclose(full.P, a_only.P)


def consistent_data(R=40, K=200, seed=11):
    """Truth simulated from the filter's own noise model (process noise Q·T², no outliers)."""
    model = pk.omni_robot(noise=NoiseParams(outlier_prob=0.0, q_mode="rate_T2"))
    rng = np.random.default_rng(seed)
    u, xr = pk.trajectories.reference(2, model.robot, K)
    x = np.zeros((R, K, 6))
    x[:, 0] = xr[0] + rng.multivariate_normal(np.zeros(6), model.P0, R)
    for k in range(1, K):
        x[:, k] = model.f(x[:, k - 1], u[k - 1]) + rng.multivariate_normal(np.zeros(6), model.Q, R)
    y = x[..., :3] + rng.multivariate_normal(np.zeros(3), model.R, (R, K))
    y[..., 2] = np.angle(np.exp(1j * y[..., 2]))
    x0 = x[:, 0] + rng.multivariate_normal(np.zeros(6), model.P0, R)
    return model, x, y, u, x0


def test_gate_false_rejection_rate_matches_quantile():
    """On data from the filter's own model the gate rejects ≈ 1 − q (binomial 99.9% bound)."""
    model, x, y, u, x0 = consistent_data(R=60, K=300, seed=5)
    q = 0.99
    res = pk.make_filter("ekf", model, gate=True, gate_probability=q).run(y, u, horizons=(), x0=x0)
    n = res.rejected[:, 1:].size
    lo, hi = binom.interval(0.999, n, 1 - q)
    assert lo <= res.rejected[:, 1:].sum() <= hi
    assert res.threshold == pytest.approx(chi2.ppf(q, 3))


def test_gate_rejects_outliers_and_improves_rmse():
    """With the default outlier model the gate rejects most outliers and lowers the position RMSE."""
    sim = pk.simulate(MODEL, 2, runs=10, seed=6)
    plain = pk.make_filter("ekf", MODEL).run(sim.y, sim.u, horizons=(1, 4))
    gated = pk.make_filter("ekf", MODEL, gate=True).run(sim.y, sim.u, horizons=(1, 4))
    caught = gated.rejected[sim.outlier].mean()
    false = gated.rejected[~sim.outlier].mean()
    assert caught > 0.95 and false < 0.05
    assert not plain.rejected.any()
    for h in (1, 4):
        assert metrics.rmse(gated.pred[h], sim.x_true, h)[0].mean() < metrics.rmse(plain.pred[h], sim.x_true, h)[0].mean()


def test_explicit_threshold_and_bad_values():
    """An explicit threshold is used as given; bad thresholds, names and options raise ValueError."""
    assert pk.make_filter("ekf", MODEL, gate=True, gate_threshold=9.0).threshold == 9.0
    with pytest.raises(ValueError, match="gate_threshold"):
        pk.make_filter("ekf", MODEL, gate=True, gate_threshold=-1.0)
    with pytest.raises(ValueError, match="gate_probability"):
        pk.make_filter("ekf", MODEL, gate=True, gate_probability=1.5)


@pytest.mark.parametrize("name", ["ekf", "ukf"])
def test_nees_and_nis_consistent_without_outliers(name):
    """Without outliers and with the truth simulated from the filter's own noise model, the EKF's and
    the UKF's NEES and NIS stay inside their χ² bounds on most steps."""
    model, x, y, u, x0 = consistent_data()
    res = pk.make_filter(name, model).run(y, u, horizons=(), x0=x0)
    e = metrics.nees(res.x, res.P, x)
    c = metrics.consistency(e[:, 1:], dof=6)
    assert c["inside"] > 0.9, c
    n = metrics.consistency(res.nis[:, 1:], dof=3)
    assert n["inside"] > 0.9, n


def test_bad_run_inputs():
    """Malformed arrays and horizons raise ValueError naming them."""
    sim = pk.simulate(MODEL, 1, runs=1, seed=0)
    flt = pk.make_filter("ekf", MODEL)
    with pytest.raises(ValueError, match="y"):
        flt.run(sim.y[..., :2], sim.u)
    with pytest.raises(ValueError, match="u"):
        flt.run(sim.y, sim.u[:10])
    with pytest.raises(ValueError, match="horizons"):
        flt.run(sim.y, sim.u, horizons=(0,))


def test_nees_detects_an_inconsistent_filter():
    """The NEES check can fail: a filter that believes Q is 100× smaller than it is leaves the bounds."""
    model, x, y, u, x0 = consistent_data()
    wrong = dataclasses.replace(model, Q=model.Q / 100)
    res = pk.make_filter("ekf", wrong).run(y, u, horizons=(), x0=x0)
    c = metrics.consistency(metrics.nees(res.x, res.P, x)[:, 1:], dof=6)
    assert c["inside"] < 0.5 and c["mean"] > c["upper"]
