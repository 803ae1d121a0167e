"""Tests for paperkit.filters.divided_difference (DD1, DD2)."""

from dataclasses import replace

import numpy as np
import pytest

import paperkit as pk
from oracles import kalman, linear_data as _linear_data
from paperkit.filters import make_filter
from paperkit.filters.base import Filter
from paperkit.filters.divided_difference import DD1, DD2, DDState

NAMES = ("dd1", "dd2")
VARIANTS = [{}, {"linear_measurement": False}, {"factor": "lower"}, {"h": 2.0}]


def linear_data(R=3, K=60, seed=11):
    return _linear_data(R, K, seed)


@pytest.fixture(scope="module")
def robot():
    m = pk.omni_robot(noise=pk.NoiseParams(q_mode="literal", outlier_prob=0.05))  # the noise these checks were sized for
    return m, pk.simulate(m, 2, runs=4, seed=3)


@pytest.fixture(scope="module")
def robot_clean():
    m = pk.omni_robot(noise=pk.NoiseParams(q_mode="literal", outlier_prob=0.05))  # the noise these checks were sized for
    return m, pk.simulate(m, 2, runs=4, seed=5, noise=replace(m.noise, outlier_prob=0.0))


def _max_dev(a, b):
    return max(np.abs(a.x - b.x).max(), np.abs(a.P - b.P).max())


# --------------------------------------------------------------------------- linear oracle
@pytest.mark.parametrize("opts", VARIANTS)
@pytest.mark.parametrize("name", NAMES)
def test_linear_model_equals_kalman(name, opts):
    """On the linear-Gaussian model DD1/DD2 (every option) are the exact Kalman filter."""
    m, y, u = linear_data()
    xk, Pk, predk = kalman(m, y, u, horizons=(1, 3))
    res = make_filter(name, m, **opts).run(y, u, horizons=(1, 3))
    np.testing.assert_allclose(res.x, xk, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.P, Pk, rtol=0, atol=1e-9)
    for h in (1, 3):
        np.testing.assert_allclose(res.pred[h], predk[h], rtol=0, atol=1e-9)


def test_dd1_equals_dd2_on_linear_model():
    """Second-order columns and the mean correction vanish for a linear map: DD1 == DD2."""
    m, y, u = linear_data()
    a = make_filter("dd1", m).run(y, u, horizons=(2,))
    b = make_filter("dd2", m).run(y, u, horizons=(2,))
    assert _max_dev(a, b) < 1e-12
    np.testing.assert_allclose(a.pred[2], b.pred[2], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- robot
def test_dd1_dd2_differ_at_second_order_on_robot(robot):
    """On the robot one DD2−DD1 time-update mean difference is nonzero and scales as ε² with S = εS₀."""
    m, _ = robot
    x = np.array([[0.3, -0.2, 0.8, 1.2, -0.6, 3.0]])
    S_base = np.linalg.cholesky(np.diag([1e-3, 1e-3, 0.05, 0.2, 0.2, 1.0]))
    u = np.array([[2.0, -1.0, 0.5]])
    diffs = []
    for eps in (1.0, 0.5, 0.25):
        st = DDState(x=x, S=eps * S_base[None], resets=np.zeros(1, int))
        diffs.append(np.abs(DD2(m).predict(st, u).x - DD1(m).predict(st, u).x).max())
    assert diffs[0] > 1e-6
    np.testing.assert_allclose(diffs[0] / diffs[1], 4.0, rtol=0.02)
    np.testing.assert_allclose(diffs[1] / diffs[2], 4.0, rtol=0.02)


def _rmse1(res, sim):
    e = res.pred[1][:, :-1, :2] - sim.x_true[:, 1:, :2]
    return float(np.sqrt(np.mean(np.sum(e**2, -1))))


def test_dd1_dd2_and_srcdkf_closeness_on_clean_robot(robot_clean):
    """Without outliers DD2 (Kalmtool upper factor) is within 1e-6 of the SR-CDKF, DD1 further but close."""
    m, sim = robot_clean
    sr = make_filter("srcdkf", m).run(sim.y, sim.u, horizons=(1,))
    d2 = make_filter("dd2", m).run(sim.y, sim.u, horizons=(1,))
    d1 = make_filter("dd1", m).run(sim.y, sim.u, horizons=(1,))
    dev2, dev1 = np.abs(d2.x - sr.x).max(), np.abs(d1.x - sr.x).max()
    assert 1e-12 < dev2 < 1e-6            # differs only through the choice of factor columns
    assert 1e-6 < dev1 < 1e-2             # DD1 lacks the second-order terms
    assert dev1 > 100 * dev2
    assert abs(_rmse1(d2, sim) - _rmse1(sr, sim)) < 1e-6 * _rmse1(sr, sim)
    assert abs(_rmse1(d1, sim) - _rmse1(sr, sim)) < 1e-3 * _rmse1(sr, sim)


@pytest.mark.parametrize("gate", [False, True])
def test_dd2_lower_factor_equals_srcdkf(robot, gate):
    """With the lower (QR/Cholesky) factor DD2 is the SR-CDKF for additive noise, to 1e-9 (outliers, gate on/off)."""
    m, sim = robot
    a = make_filter("dd2", m, gate=gate, factor="lower").run(sim.y, sim.u, horizons=(4,))
    b = make_filter("srcdkf", m, gate=gate).run(sim.y, sim.u, horizons=(4,))
    assert _max_dev(a, b) < 1e-9
    np.testing.assert_allclose(a.pred[4], b.pred[4], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a.rejected, b.rejected)


@pytest.mark.parametrize("name", NAMES)
def test_linear_measurement_flag_is_exact(robot, name):
    """h is linear, so evaluating its divided differences gives the same filter as using H S̄x."""
    m, sim = robot
    a = make_filter(name, m, gate=True).run(sim.y, sim.u, horizons=())
    b = make_filter(name, m, gate=True, linear_measurement=False).run(sim.y, sim.u, horizons=())
    assert _max_dev(a, b) < 1e-9
    np.testing.assert_array_equal(a.rejected, b.rejected)


@pytest.mark.parametrize("name", NAMES)
def test_gate_rejects_outliers_and_lowers_rmse(robot, name):
    """With the gate most outliers are rejected and the 1-frame position RMSE is lower."""
    m, sim = robot
    off = make_filter(name, m).run(sim.y, sim.u, horizons=(1,))
    on = make_filter(name, m, gate=True).run(sim.y, sim.u, horizons=(1,))
    assert on.rejected[sim.outlier].mean() > 0.9
    assert on.rejected[~sim.outlier].mean() < 0.05
    assert _rmse1(on, sim) < _rmse1(off, sim)


def test_dd1_mean_ahead_shortcut_equals_iterated_time_update(robot):
    """DD1's cheap h-step mean (f iterated) equals iterating its full time update."""
    m, sim = robot
    flt = DD1(m)
    st = flt.initialize(m.x0(sim.y[:, 0]))
    inputs = [np.broadcast_to(sim.u[j], (sim.runs, 3)) for j in range(8)]
    fast = flt.predict_mean_ahead(st, inputs)
    slow = Filter.predict_mean_ahead(flt, st, inputs)
    np.testing.assert_allclose(np.stack(fast), np.stack(slow), rtol=0, atol=1e-12)


def test_factor_conventions(robot):
    """factor='upper' keeps an upper-triangular S (Kalmtool triag), 'lower' a lower one; both give S Sᵀ = P."""
    m, sim = robot
    for factor, tri in (("upper", np.triu), ("lower", np.tril)):
        flt = DD2(m, factor=factor)
        st = flt.initialize(m.x0(sim.y[:, 0]))
        np.testing.assert_allclose(flt.covariance(st), np.broadcast_to(m.P0, (sim.runs, 6, 6)), atol=1e-15)
        st = flt.predict(st, np.broadcast_to(sim.u[0], (sim.runs, 3)))
        y_hat, S, aux = flt.moments(st)
        st = flt.correct(st, sim.y[:, 1], sim.y[:, 1] - y_hat, aux, np.ones(sim.runs, bool))
        np.testing.assert_array_equal(st.S, tri(st.S))


# --------------------------------------------------------------------------- options
