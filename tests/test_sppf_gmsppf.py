"""Tests of the sigma-point particle filter (SPPF) and the Gaussian-mixture SPPF (GMSPPF)."""

from __future__ import annotations

import numpy as np
import pytest

import paperkit as pk
from paperkit.params import NoiseParams
from paperkit.rng import BatchRNG, spawn_streams


def _clean(steps=120, runs=4, seed=3, trajectory=2):
    m = pk.omni_robot(noise=NoiseParams(outlier_prob=0.0))
    return m, pk.simulate(m, trajectory, runs=runs, seed=seed, steps=steps)


def test_sppf_one_particle_proposal_is_its_srukf():
    """SPPF, N = 1, carry='mean', no resampling: the proposal means and gate moments equal an SR-UKF's."""
    m, sim = _clean(steps=60, runs=3)
    R = 3
    flt = pk.make_filter("sppf", m, particles=1, carry="mean", resample_threshold=1e-6)
    ref_f = pk.make_filter("srukf", m)
    ref = ref_f.run(sim.y, sim.u, horizons=())
    st = flt.initialize(m.x0(sim.y[:, 0]), BatchRNG([spawn_streams(2, r) for r in range(R)]))
    rs = ref_f.initialize(m.x0(sim.y[:, 0]))
    for k in range(1, sim.y.shape[1]):
        u = np.broadcast_to(sim.u[k - 1], (R, 3))
        st = flt.predict(st, u)
        rs = ref_f.predict(rs, u)
        y_hat, S, aux = flt.moments(st)
        y_ref, S_ref, _ = ref_f.moments(rs)
        np.testing.assert_allclose(y_hat, y_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(S, S_ref, rtol=1e-10, atol=1e-16)
        st = flt.correct(st, sim.y[:, k], None, aux, np.ones(R, bool))
        rs = ref_f.correct(rs, sim.y[:, k], None, None, np.ones(R, bool))
        np.testing.assert_allclose(st.m[:, 0], ref.x[:, k], rtol=0, atol=1e-9)
    # the default (ReBEL) carries the sampled point: then the SR-UKF mean is not reproduced
    st2 = pk.make_filter("sppf", m, particles=1).run(sim.y, sim.u, horizons=(), rng=2)
    assert not np.allclose(st2.x[:, 1:], ref.x[:, 1:], atol=1e-6)


def test_gmsppf_one_component_tracks_like_the_srukf():
    """GMSPPF with G = 1 on outlier-free data: position RMSE within 2.5% of the SR-UKF's."""
    m, sim = _clean(steps=120, runs=6)
    rmse = {}
    for name, kw in (("gmsppf", dict(components=1, particles=300)), ("srukf", {})):
        res = pk.make_filter(name, m, **kw).run(sim.y, sim.u, horizons=(), rng=1)
        e = res.x[:, 1:, :2] - sim.x_true[:, 1:, :2]
        rmse[name] = np.sqrt(np.mean(np.sum(e ** 2, axis=-1)))
    # one component is the SR-UKF posterior re-estimated from 300 importance-weighted particles: over
    # data seeds 1-6 x filter seeds 1-3 the ratio lies in 0.995-1.009 (Monte Carlo noise of ~0.5%),
    # so 2.5% leaves room for other streams and still fails a filter that does not follow its SR-UKF
    assert abs(rmse["gmsppf"] / rmse["srukf"] - 1) < 0.025, rmse


def test_gmsppf_weighted_em_tracks_too():
    """GMSPPF with the paper's weighted EM (no resampling) also tracks clean data like the SR-UKF."""
    m, sim = _clean(steps=80, runs=4)
    res = pk.make_filter("gmsppf", m, components=2, particles=200, em="weighted").run(
        sim.y, sim.u, horizons=(), rng=1)
    ref = pk.make_filter("srukf", m).run(sim.y, sim.u, horizons=())
    e = [np.sqrt(np.mean(np.sum((r.x[:, 1:, :2] - sim.x_true[:, 1:, :2]) ** 2, -1))) for r in (res, ref)]
    assert e[0] < 1.3 * e[1], e


@pytest.mark.parametrize("name, kw", [("sppf", dict(particles=5)), ("gmsppf", dict(particles=60))])
def test_horizon_predictions_iterate_time_updates_and_leave_the_filter_unchanged(name, kw):
    """h-step means equal h SR-UKF time updates of the recorded state; horizons do not change x.
    The oracle steps the NumPy filter, so the GMSPPF runs on NumPy: with 60 particles its EM refits
    meet singular components, and the kernel's run parts from NumPy's at rounding level (see
    compiled_unscented.GMSPPF_ROUNDING); its horizons are checked against NumPy's where the
    two agree (tests/test_compiled_unscented.py)."""
    m = pk.omni_robot()
    sim = pk.simulate(m, 2, runs=2, seed=8, steps=14)
    flt = pk.make_filter(name, m, gate=True, **kw, **({"backend": "numpy"} if name == "gmsppf" else {}))
    streams = [spawn_streams(9, r) for r in range(2)]
    a = flt.run(sim.y, sim.u, horizons=(1, 3), rng=BatchRNG(streams))
    b = flt.run(sim.y, sim.u, horizons=(), rng=BatchRNG(streams))
    np.testing.assert_array_equal(a.x, b.x)            # the reused first prediction is the same
    # oracle: step the filter by hand and iterate ukf.time_update on every particle / component
    st = flt.initialize(m.x0(sim.y[:, 0]), BatchRNG(streams))
    R, K = 2, sim.y.shape[1]
    for k in range(K - 3):
        x, S, w = (st.x, st.S, st.w) if name == "sppf" else (st.mu, st.S, st.alpha)
        n = x.shape[-1]
        xf, Sf = x.reshape(-1, n), S.reshape(-1, n, n)
        for h in range(1, 4):
            uf = np.repeat(np.broadcast_to(sim.u[k + h - 1], (R, 3)), x.shape[1], axis=0)
            xf, Sf = flt.ukf.time_update(xf, Sf, uf)
            if h in (1, 3):
                ref = np.einsum("rn,rni->ri", w, xf.reshape(x.shape))
                np.testing.assert_allclose(a.pred[h][:, k], ref, rtol=1e-12, atol=1e-9)
        u = np.broadcast_to(sim.u[k], (R, 3))
        st = flt.predict(st, u)
        _, _, aux = flt.moments(st)
        st = flt.correct(st, sim.y[:, k + 1], None, aux, ~a.rejected[:, k + 1])


@pytest.mark.parametrize("gate", [False, True])
@pytest.mark.parametrize("name, kw", [("gmsppf", dict(particles=100, em="weighted", floor=False))])
def test_stress_weighted_em_without_floors(name, kw, gate):
    """30% outliers and NaN frames with the paper's weighted EM and no 1e-99 floors (the contract
    tests stress the defaults): no exception, no NaN in any estimate."""
    m = pk.omni_robot(noise=NoiseParams(outlier_prob=0.3))
    sim = pk.simulate(m, 5, runs=10, seed=6, steps=60)
    y = sim.y.copy()
    y[::2, 20:23] = np.nan
    res = pk.make_filter(name, m, gate=gate, **kw).run(y, sim.u, horizons=(1, 4), rng=3)
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.P))
    assert np.all(np.isfinite(res.pred[4][:, :-4]))
    if gate:
        assert res.rejected.sum() > 0


def test_gate_rejection_keeps_weights_and_grows_the_factors():
    """A rejected measurement leaves SPPF weights as they were and grows every particle's factor."""
    m, sim = _clean(steps=10, runs=2)
    flt = pk.make_filter("sppf", m, particles=6, resample_threshold=1e-6)
    st = flt.initialize(m.x0(sim.y[:, 0]), BatchRNG([spawn_streams(1, r) for r in range(2)]))
    for k in range(1, 6):
        st = flt.correct(flt.predict(st, np.broadcast_to(sim.u[k - 1], (2, 3))), sim.y[:, k], None, None,
                         np.ones(2, bool))
    pred = flt.predict(st, np.broadcast_to(sim.u[5], (2, 3)))
    new = flt.correct(pred, sim.y[:, 6], None, None, np.zeros(2, bool))
    np.testing.assert_array_equal(new.w, st.w)
    tr = lambda S: np.trace(S @ np.swapaxes(S, -1, -2), axis1=-2, axis2=-1)   # noqa: E731
    assert np.all(tr(new.S) > tr(st.S))


def test_more_components_than_particles_raises():
    """components > particles is refused, naming both (each option's own range is a contract test)."""
    with pytest.raises(ValueError, match="gmsppf: option components=7 is not allowed: expected at most particles=5"):
        pk.make_filter("gmsppf", pk.omni_robot(), components=7, particles=5)


def test_bank_filters_share_the_srukf_bank_and_keep_their_facts():
    """SPPF and GMSPPF are SR-UKF banks; each still states its own registry facts and options."""
    from paperkit.filters.bank import SRUKFBank
    for cls in (pk.filters.SPPF, pk.filters.GMSPPF):
        assert issubclass(cls, SRUKFBank)
        for attr in ("name", "label", "family", "stream", "study_options", "cost", "OPTIONS"):
            assert attr in vars(cls), (cls.__name__, attr)
    assert not hasattr(SRUKFBank, "stream") or SRUKFBank.stream is None
