"""The shared run loop's fast paths: they must give what the plain per-step computations give."""

import numpy as np
import pytest

import paperkit as pk
from paperkit.filters.linalg import inv_small, wrap_angle


@pytest.fixture(scope="module")
def data():
    m = pk.omni_robot()
    sim = pk.simulate(m, 2, runs=5, seed=1)
    y = sim.y[:, :160].copy()
    y[1, 40:50] = np.nan              # a gap in one run
    y[:, 90] = np.nan                 # a frame missing in every run
    y[3, 120, 1] += 4.0               # an outlier for the gate
    return m, y, sim.u[:160]


@pytest.mark.parametrize("name", ["ekf", "ukf"])
@pytest.mark.parametrize("gate", [False, True])
def test_predictions_after_the_loop_equal_per_step(data, name, gate):
    """The h-step predictions vectorized over time equal those iterated at every step."""
    m, y, u = data
    fast = pk.make_filter(name, m, gate=gate)
    slow = pk.make_filter(name, m, gate=gate)
    slow.ahead_from = None            # the per-step path of Filter.run
    a = fast.run(y, u, horizons=(1, 3, 8))
    b = slow.run(y, u, horizons=(1, 3, 8))
    for h in (1, 3, 8):
        assert np.array_equal(np.isnan(a.pred[h]), np.isnan(b.pred[h]))
        assert np.isnan(a.pred[h][:, -h:]).all() and np.isfinite(a.pred[h][:, :-h]).all()
        np.testing.assert_allclose(a.pred[h], b.pred[h], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(a.x, b.x)


def test_store_covariance_false(data):
    """store_covariance=False leaves P out and changes nothing else."""
    m, y, u = data
    flt = pk.make_filter("ukf", m, gate=True)
    a = flt.run(y, u, horizons=(4,))
    b = flt.run(y, u, horizons=(4,), store_covariance=False)
    assert b.P is None and a.P.shape == (5, 160, 6, 6)
    for k in ("x", "nis", "rejected", "missing", "resets"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    np.testing.assert_array_equal(a.pred[4], b.pred[4])


def test_missing_and_gate_bookkeeping(data):
    """NaN frames are predict-only (missing, NIS NaN, not rejected); the outlier is rejected."""
    m, y, u = data
    res = pk.make_filter("ekf", m, gate=True).run(y, u, horizons=())
    missing = ~np.isfinite(y).all(axis=-1)
    np.testing.assert_array_equal(res.missing, missing)
    assert np.isnan(res.nis[missing]).all() and np.isfinite(res.nis[:, 1:][~missing[:, 1:]]).all()
    assert not res.rejected[missing].any() and res.rejected[3, 120]
    # over a gap the filter only predicts: the covariance grows
    assert np.trace(res.P[1, 49]) > np.trace(res.P[1, 40]) > np.trace(res.P[1, 39])


def _wrap_by_definition(a):
    """(−π, π]: a itself inside, else the remainder, with −π sent to π (wrap_angle's plain form)."""
    r = np.remainder(a + np.pi, 2 * np.pi) - np.pi
    r = np.where(r <= -np.pi, r + 2 * np.pi, r)
    return np.where((a > -np.pi) & (a <= np.pi), a, r)


def test_wrap_angle_equals_its_definition():
    """wrap_angle's lean form (the loop wraps every innovation with it) gives the plain definition's
    values bit for bit, edge cases included."""
    rng = np.random.default_rng(0)
    edges = [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0, -0.0, 1e-300, 2 * np.pi, -2 * np.pi,
             np.nextafter(np.pi, 4), np.nextafter(-np.pi, -4), np.nextafter(-np.pi, 0)]
    a = np.concatenate([rng.uniform(-50, 50, 20000), edges])
    assert np.array_equal(wrap_angle(a), _wrap_by_definition(a))
    with np.errstate(invalid="ignore"):
        b = np.concatenate([a, [np.nan, np.inf, -np.inf]])
        assert np.array_equal(wrap_angle(b), _wrap_by_definition(b), equal_nan=True)
    assert wrap_angle(np.zeros(0)).shape == (0,)


@pytest.mark.parametrize("shape", [(1,), (30,), (4, 7)])
def test_inverse_matches_lapack(shape):
    """The gathered 3×3 adjugate inverse equals np.linalg.inv to rounding."""
    rng = np.random.default_rng(2)
    A = rng.standard_normal(shape + (3, 5))
    S = A @ A.swapaxes(-1, -2) + 0.1 * np.eye(3)
    S[..., 0, 1] += 0.01                         # not symmetric: the adjugate is transposed right
    np.testing.assert_allclose(inv_small(S), np.linalg.inv(S), rtol=1e-10, atol=1e-12)
