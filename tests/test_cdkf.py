"""Tests for paperkit.filters.cdkf (CDKF, SR-CDKF)."""

import math

import numpy as np
import pytest

import paperkit as pk
from oracles import kalman, linear_data as _linear_data
from paperkit.filters import make_filter
from paperkit.filters.cdkf import CDKF, SRCDKF, CovState, SRState
from paperkit.model import StateSpaceModel

NAMES = ("cdkf", "srcdkf")


# --------------------------------------------------------------------------- oracle
def linear_data(R=3, K=60, seed=7):
    return _linear_data(R, K, seed)


@pytest.fixture(scope="module")
def robot_sim():
    m = pk.omni_robot(noise=pk.NoiseParams(q_mode="literal", outlier_prob=0.05))  # the noise these checks were sized for
    return m, pk.simulate(m, 2, runs=4, seed=3)


# --------------------------------------------------------------------------- tests
@pytest.mark.parametrize("name", NAMES)
def test_linear_model_equals_kalman(name):
    """On the linear-Gaussian model the CDKF/SR-CDKF is the exact Kalman filter (x, P, predictions)."""
    m, y, u = linear_data()
    xk, Pk, predk = kalman(m, y, u, horizons=(1, 3))
    res = make_filter(name, m).run(y, u, horizons=(1, 3))
    np.testing.assert_allclose(res.x, xk, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.P, Pk, rtol=0, atol=1e-9)
    for h in (1, 3):
        np.testing.assert_allclose(res.pred[h], predk[h], rtol=0, atol=1e-9)
    assert res.missing[1, 10] and res.resets.sum() == 0


@pytest.mark.parametrize("gate", [False, True])
def test_srcdkf_equals_cdkf_on_robot(robot_sim, gate):
    """SR-CDKF and CDKF agree to 1e-9 on the robot (trajectory 2, outliers) over all 601 steps."""
    m, sim = robot_sim
    a = make_filter("cdkf", m, gate=gate).run(sim.y, sim.u, horizons=(1, 4))
    b = make_filter("srcdkf", m, gate=gate).run(sim.y, sim.u, horizons=(1, 4))
    assert sim.outlier.sum() > 50
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.pred[4], b.pred[4], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a.rejected, b.rejected)
    np.testing.assert_allclose(a.nis, b.nis, rtol=1e-9, atol=1e-9)


def _quadratic_model(a, P0, Q):
    n = len(a)
    H = np.eye(n)[:1]
    return StateSpaceModel(name="quadratic", f=lambda x, u: a * x**2, F=lambda x, u=None: None, H=H,
                           Q=Q, R=np.eye(1), P0=P0, T=1.0)


def test_cd_moments_of_separable_quadratic_are_exact():
    """h²=3: CD mean and covariance of f(x)=a⊙x² (+v) under N(μ, diag σ²) equal the exact moments."""
    a = np.array([0.7, -1.3, 2.0])
    sig = np.array([0.3, 0.5, 0.2])
    mu = np.array([[0.4, -1.0, 2.0], [1.5, 0.2, -0.3]])
    Q = np.diag([0.01, 0.02, 0.03])
    m = _quadratic_model(a, np.diag(sig**2), Q)
    flt = SRCDKF(m)
    st = flt.initialize(mu)
    out = flt.predict(st, np.zeros((2, 1)))
    mean_exact = a * (mu**2 + sig**2)
    var_exact = a**2 * (4 * mu**2 * sig**2 + 2 * sig**4)
    np.testing.assert_allclose(out.x, mean_exact, rtol=0, atol=1e-12)
    P = flt.covariance(out)
    np.testing.assert_allclose(P, var_exact[:, :, None] * np.eye(3) + Q, rtol=0, atol=1e-12)
    # another h keeps the mean exact but not the fourth-moment term of the variance
    out2 = SRCDKF(m, h=2.0).predict(SRCDKF(m, h=2.0).initialize(mu), np.zeros((2, 1)))
    np.testing.assert_allclose(out2.x, mean_exact, rtol=0, atol=1e-12)
    assert not np.allclose(SRCDKF(m).covariance(out2), P, atol=1e-6)


def _rmse1(res, sim):
    e = res.pred[1][:, :-1, :2] - sim.x_true[:, 1:, :2]
    return float(np.sqrt(np.mean(np.sum(e**2, -1))))


@pytest.mark.parametrize("name", NAMES)
def test_gate_rejects_outliers_and_lowers_rmse(robot_sim, name):
    """With the gate most outliers are rejected and the 1-frame position RMSE is lower."""
    m, sim = robot_sim
    off = make_filter(name, m).run(sim.y, sim.u, horizons=(1,))
    on = make_filter(name, m, gate=True).run(sim.y, sim.u, horizons=(1,))
    outl = sim.outlier
    assert on.rejected[outl].mean() > 0.9
    assert on.rejected[~outl].mean() < 0.05
    assert not off.rejected.any()
    assert _rmse1(on, sim) < _rmse1(off, sim)


def test_default_h_is_sqrt3():
    """Default h is √3 (ReBEL demos, Kalmtool) and the time-update centre weight is (3 − 12)/3."""
    f = SRCDKF(pk.omni_robot())
    assert f.options["h"] == math.sqrt(3.0)
    assert math.isclose(f._Wx[0], -3.0)


def test_cdkf_resets_non_pd_covariance(robot_sim):
    """CDKF: a non-PD P resets to P0 for that run only, is counted, and the others are untouched."""
    m, sim = robot_sim
    flt = CDKF(m)
    x = m.x0(sim.y[:2, 0])
    P = np.stack([m.P0 * 4.0, -np.eye(6)])
    st = CovState(x=x, P=P, resets=np.zeros(2, int))
    out = flt.predict(st, np.broadcast_to(sim.u[0], (2, 3)))
    np.testing.assert_array_equal(out.resets, [0, 1])
    ref = flt.predict(CovState(x=x, P=np.stack([m.P0 * 4.0, m.P0]), resets=np.zeros(2, int)),
                      np.broadcast_to(sim.u[0], (2, 3)))
    np.testing.assert_allclose(out.P, ref.P, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(st.P[1], -np.eye(6))       # predict did not mutate its input


@pytest.mark.parametrize("cls", [CDKF, SRCDKF])
def test_predict_and_correct_do_not_mutate(robot_sim, cls):
    """predict/correct return new states and leave their inputs unchanged."""
    m, sim = robot_sim
    flt = cls(m)
    st = flt.initialize(m.x0(sim.y[:, 0]))
    snap = {k: np.copy(v) for k, v in vars(st).items() if v is not None}
    pr = flt.predict(st, np.broadcast_to(sim.u[0], (sim.runs, 3)))
    y_hat, S, aux = flt.moments(pr)
    snap_pr = {k: np.copy(v) for k, v in vars(pr).items() if v is not None}
    flt.correct(pr, sim.y[:, 1], sim.y[:, 1] - y_hat, aux, np.ones(sim.runs, bool))
    for k, v in snap.items():
        np.testing.assert_array_equal(getattr(st, k), v)
    for k, v in snap_pr.items():
        np.testing.assert_array_equal(getattr(pr, k), v)
    assert isinstance(st, CovState if cls is CDKF else SRState)
