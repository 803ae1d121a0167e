"""Properties every Gaussian filter (and its IF) must have, checked on all seven at once."""

import numpy as np
import pytest

import paperkit as pk
from paperkit import metrics
from paperkit.params import NoiseParams

GAUSSIAN = pk.filters.registered("gaussian")
MODEL = pk.omni_robot()


@pytest.fixture(scope="module")
def outlier_sim():
    return pk.simulate(MODEL, 4, runs=6, seed=21, noise=NoiseParams(outlier_prob=0.05))


@pytest.mark.parametrize("name", GAUSSIAN)
def test_gate_lowers_position_rmse(name, outlier_sim):
    """With outliers, the position RMSE at 1, 4 and 8 frames is lower with the IF than without."""
    sim = outlier_sim
    plain = pk.make_filter(name, MODEL).run(sim.y, sim.u)
    gated = pk.make_filter(name, MODEL, gate=True).run(sim.y, sim.u)
    for h in (1, 4, 8):
        assert metrics.rmse(gated.pred[h], sim.x_true, h)[0].mean() < metrics.rmse(plain.pred[h], sim.x_true, h)[0].mean()
    assert gated.rejected[sim.outlier].mean() > 0.9


def test_wide_heading_spread_is_not_wrapped():
    """With a heading spread of several radians the sigma-point deviations must not be wrapped: the
    literal UKF, its fast path and the SR-UKF agree, and every filter's innovation covariance is
    the exact H P⁻ Hᵀ + R of its own predicted covariance (h is linear)."""
    import dataclasses
    P0 = MODEL.P0.copy()
    P0[2, 2] = 1.5**2                                   # γσ_θ ≈ 5.8 rad > π
    wide = dataclasses.replace(MODEL, P0=P0)
    sim = pk.simulate(wide, 2, runs=3, seed=2, steps=40)
    fast = pk.make_filter("ukf", wide).run(sim.y, sim.u, horizons=())
    lit = pk.make_filter("ukf", wide, literal=True).run(sim.y, sim.u, horizons=())
    sr = pk.make_filter("srukf", wide).run(sim.y, sim.u, horizons=())
    np.testing.assert_allclose(lit.x, fast.x, atol=1e-9)
    np.testing.assert_allclose(sr.x, fast.x, atol=1e-9)
    for name, opts in (("ukf", {"literal": True}), ("srukf", {}), ("cdkf", {}), ("srcdkf", {}),
                       ("dd2", {"linear_measurement": False}), ("dd1", {"linear_measurement": False})):
        flt = pk.make_filter(name, wide, **opts)
        st = flt.predict(flt.initialize(wide.x0(sim.y[:, 0])), sim.u[0][None].repeat(3, 0))
        y_hat, S, _ = flt.moments(st)
        P = flt.covariance(st)
        np.testing.assert_allclose(S, P[:, :3, :3] + wide.R, rtol=1e-9, atol=1e-12)
