"""Tests of the SPPF's diagnostics (notebook 04 §7): its convergence to the SR-UKF, the effective
sample size, the NIS decomposition and the particle sweep's bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

import paperkit as pk
from paperkit import experiments as ex, study
from paperkit.filters.resampling import normalize_log_weights
from paperkit.params import NoiseParams


def _position_rmse(res, x_true):
    e = res.x[:, 1:, :2] - x_true[:, 1:, :2]
    return np.sqrt(np.mean(np.sum(e ** 2, axis=-1)))


def _excess(N, model, sim, drop_prior=False):
    """(RMSE of the SPPF with N particles) / (RMSE of the SR-UKF) − 1 on ``sim``; ``drop_prior``: the
    transition prior's term of the weight made constant (a broken weight)."""
    ref = _position_rmse(pk.make_filter("srukf", model).run(sim.y, sim.u, horizons=()), sim.x_true)
    flt = pk.make_filter("sppf", model, particles=N, backend="numpy")
    if drop_prior:
        flt._LqinvT = np.zeros_like(flt._LqinvT)     # z = 0: log N(x; f, Q) the same for every particle
    return _position_rmse(flt.run(sim.y, sim.u, horizons=(), rng=1), sim.x_true) / ref - 1


@pytest.mark.parametrize("drop_prior", [False, True])
def test_sppf_approaches_the_srukf_as_particles_grow(drop_prior):
    """On outlier-free data the SPPF's excess RMSE over its SR-UKF shrinks from N = 5 to N = 1000, to
    below 15% and below a quarter of its N = 5 value; with the prior term of the weight dropped the same
    check fails. (Data seeds 3–6 × filter seeds 1–2: excess 0.58–0.77 at N = 5, 0.02–0.07 at N = 1000;
    0.36–0.42 at N = 1000 without the prior term.)"""
    m = pk.omni_robot(noise=NoiseParams(outlier_prob=0.0))
    sim = pk.simulate(m, 2, runs=4, seed=3, steps=60)
    small, large = _excess(5, m, sim, drop_prior), _excess(1000, m, sim, drop_prior)
    converges = large < 0.15 and large < 0.25 * small
    assert converges != drop_prior, (small, large)


def test_weight_statistics_hand_case():
    """N_eff = 1/Σw² and σ of log w: w = (1/2, 1/4, 1/4) gives 8/3 and ln2·σ(1, 2, 2); uniform weights
    give N and 0; one weight of 1 gives 1."""
    logw = np.log([[0.5, 0.25, 0.25], [1 / 3, 1 / 3, 1 / 3], [1.0, 1e-300, 1e-300]])
    neff, sd = ex.weight_statistics(logw)
    np.testing.assert_allclose(neff, [8 / 3, 3.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(sd[:2], [np.log(2) * np.std([1, 2, 2]), 0.0], atol=1e-12)


def test_nis_decomposition_hand_case():
    """ν = ±2 e_i with S = I: NIS 4, C = 4/3 I, tr(S̄⁻¹C) = 4; d = ν/2 with R = I: D = I/3 and
    tr((R + D)⁻¹C) = 3; S_within = I/2 splits S in halves; a frame outside the mask is ignored."""
    p = 3
    nu = np.concatenate([2 * np.eye(p), -2 * np.eye(p), [[1e3, 0, 0]]])[None]      # (1, 7, 3)
    S = np.broadcast_to(np.eye(p), (1, 7, p, p))
    mask = np.array([[True] * 6 + [False]])
    out = ex.nis_decomposition(nu, S, 0.5 * S, nu / 2, np.eye(p), mask)
    assert out["frames"] == 6
    assert out["nis"] == pytest.approx(4.0)
    np.testing.assert_allclose(out["C"], 4 / 3 * np.eye(p))
    np.testing.assert_allclose(out["D"], np.eye(p) / 3)
    np.testing.assert_allclose(out["S_between"], 0.5 * np.eye(p))
    np.testing.assert_allclose(out["claimed"], 0 * np.eye(p), atol=1e-15)
    assert out["nis_mean_S"] == pytest.approx(4.0)
    assert out["nis_actual"] == pytest.approx(3.0)
    with pytest.raises(ValueError, match="mask"):
        ex.nis_decomposition(nu, S, S, nu, np.eye(p), np.zeros_like(mask))


def test_diagnostics_step_the_filter_run_steps():
    """sppf_diagnostics steps the same filter, data and streams as run(): equal estimates and NIS;
    its read-out weights are the normalized likelihood · prior / proposal (every frame resamples, so
    the previous weights are uniform) and N_eff lies in [1, N]."""
    data = ex._sppf_data(study.settings_for("smoke", runs=1, steps=30))
    N = 6
    diag = ex.sppf_diagnostics(data, N, gate=True)
    res = pk.make_filter("sppf", data.model, gate=True, gate_probability=data.settings.gate_probability,
                         particles=N).run(data.y, data.u, horizons=(1,), rng=data.rng())
    np.testing.assert_allclose(diag.x, res.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(diag.nis[:, 1:], res.nis[:, 1:], rtol=1e-8)
    ok = np.isfinite(diag.neff)
    assert ok[:, 1:].mean() > 0.9 and (diag.neff[ok] >= 1 - 1e-9).all() and (diag.neff[ok] <= N + 1e-9).all()
    flt = pk.make_filter("sppf", data.model, particles=N, backend="numpy")
    st = flt.initialize(data.model.x0(data.y[:, 0]), data.rng())
    st = flt.correct(flt.predict(st, data.u[:, 0]), data.y[:, 1], None, None, np.ones(data.y.shape[0], bool))
    pr = st.proposal
    w, _ = normalize_log_weights(pr["loglik"] + pr["logprior"] - pr["logq"])
    np.testing.assert_allclose(np.exp(pr["logw"]), w, rtol=1e-10)


def test_particle_sweep_pairs_each_n_with_the_srukf_on_its_runs(tmp_path, monkeypatch):
    """sweep_runs keeps N · runs · trajectories · frames within the budget (at least one run per
    trajectory); the sweep's rows of an N with fewer runs are the SR-UKF rows of those same runs; a
    rerun loads every run from the cache (computes nothing) and gives the same numbers."""
    assert ex.sweep_runs(10, 5, 2, 100, 10 * 2 * 100 * 3) == 3
    assert ex.sweep_runs(10, 5, 2, 100, 1) == 1 and ex.sweep_runs(1, 5, 2, 100, 10 ** 9) == 5
    data = ex._sppf_data(study.settings_for("smoke", runs=2, steps=25))
    K = data.y.shape[1]
    sw = ex.sppf_particle_sweep(data, (2, 40), budget=2 * 2 * 2 * (K - 1), gates=(True,), horizons=(1,),
                                cache=tmp_path, jobs=1)
    assert len(sw.rows[2]) == 4 and len(sw.rows[40]) == 2
    monkeypatch.setattr(ex, "_sweep_run", lambda *a: pytest.fail("a cached sweep run was computed again"))
    again = ex.sppf_particle_sweep(data, (2, 40), budget=2 * 2 * 2 * (K - 1), gates=(True,), horizons=(1,),
                                   cache=tmp_path, jobs=1)
    for N in (2, 40):
        np.testing.assert_array_equal(again.rmse[True, N][1], sw.rmse[True, N][1])
    sub = data.first(1)
    np.testing.assert_array_equal(sub.y, data.y[sw.rows[40]])
    ref = pk.make_filter("srukf", sub.model, gate=True, gate_probability=data.settings.gate_probability).run(
        sub.y, sub.u, horizons=(1,))
    from paperkit import metrics
    np.testing.assert_allclose(metrics.rmse(ref.pred[1], sub.x_true, 1)[0], sw.limit[True][1][sw.rows[40]], rtol=1e-12)


def test_bad_arguments_are_refused_before_any_computation():
    """An unknown profile, a bad particle count, list or budget raise ValueErrors naming the parameter."""
    with pytest.raises(ValueError, match="profile='nope'"):
        ex.sppf_data("nope")
    data = ex._sppf_data(study.settings_for("smoke", runs=1, steps=10))
    with pytest.raises(ValueError, match="particles=0"):
        ex.sppf_diagnostics(data, 0)
    with pytest.raises(ValueError, match="particles="):
        ex.sppf_particle_sweep(data, (5, 2.5), budget=100)
    with pytest.raises(ValueError, match="budget=0"):
        ex.sppf_particle_sweep(data, (5,), budget=0)


def test_particles_table_pairs_each_n_with_the_srukf_rows_it_ran_on():
    """sppf_particles_table: the SR-UKF row per IF setting, then one row per N; the excess column is the
    mean ± CI of the per-run difference on that N's rows (not of the SR-UKF on all runs), in mm."""
    from paperkit.presentation import tables_filters as tf
    lim = {1: np.array([0.010, 0.020, 0.030, 0.040])}
    sw = ex.ParticleSweep(particles=(5,), gates=(True,), horizons=(1,), rows={5: np.array([0, 2])},
                          rmse={(True, 5): {1: np.array([0.015, 0.035])}}, nis={(True, 5): 4.0},
                          inliers_rejected={(True, 5): 0.01}, limit={True: lim}, limit_nis={True: 2.0})
    rows = tf.sppf_particles_table(sw)
    assert [r["filter"] for r in rows] == ["SR-UKF (limit)", "SPPF"]
    assert rows[1]["runs"] == 2 and rows[0]["runs"] == 4
    assert rows[1]["SPPF − SR-UKF 1 [mm]"].startswith("5.0000 ± 0")      # differences 5 and 5 mm: no spread
    assert rows[1]["pos 1 [mm]"].startswith("25.0000 ±")
    assert rows[1]["inliers rejected %"] == pytest.approx(1.0)
