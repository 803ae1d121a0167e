"""The automatic gate (gate_threshold='auto') and the robust updates (robust_update) of the Gaussian filters."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import paperkit as pk
from paperkit import beyond_gate, filters, study
from paperkit.filters import gating
from paperkit.params import NoiseParams

MODEL = pk.omni_robot()
GAUSSIAN = filters.registered("gaussian")
PARTICLE = filters.registered("particle")


@pytest.fixture(scope="module")
def sim_outliers():
    """10 runs, 301 steps, 5% court-wide relocations."""
    return pk.simulate(MODEL, 2, runs=10, seed=21, steps=301, noise=NoiseParams(outlier_prob=0.05))


@pytest.fixture(scope="module")
def sim_clean():
    """10 runs, 301 steps, no outliers."""
    return pk.simulate(MODEL, 3, runs=10, seed=22, steps=301, noise=NoiseParams(outlier_prob=0.0))


def test_auto_gate_rejection_rate_inside_binomial_bounds(sim_outliers):
    """With relocations at a known rate p, the automatic gate (told nothing about p) rejects a fraction of
    the frames inside the 99.9% binomial bounds of Bin(n, p)/n, and rejects nearly every outlier and
    nearly no inlier; it would catch a gate that learned a τ too high (outliers kept) or too low."""
    p = sim_outliers.noise.outlier_prob
    res = pk.make_filter("ekf", MODEL, gate=True, gate_threshold="auto").run(sim_outliers.y, sim_outliers.u)
    rej, out = res.rejected[:, 1:], sim_outliers.outlier[:, 1:]
    n = rej.size
    lo, hi = stats.binom.ppf([0.0005, 0.9995], n, p) / n
    assert lo <= rej.mean() <= hi, (lo, rej.mean(), hi)
    assert rej[out].mean() > 0.99 and rej[~out].mean() < 0.002
    assert res.threshold is None and res.thresholds.shape == rej.shape[:1] + (sim_outliers.steps,)
    assert np.all(np.isfinite(res.thresholds[:, 1:]))


def test_auto_gate_rejects_no_more_inliers_than_the_default_quantile(sim_clean):
    """Without outliers the automatic gate rejects no more measurements than the fixed 99.9% quantile:
    a learned τ that collapsed towards the inliers' bulk would reject many."""
    y, u = sim_clean.y, sim_clean.u
    auto = pk.make_filter("ekf", MODEL, gate=True, gate_threshold="auto").run(y, u)
    fixed = pk.make_filter("ekf", MODEL, gate=True).run(y, u)
    assert auto.rejected.sum() <= fixed.rejected.sum()
    # and the learned τ stays above the bulk of the inliers' d² (its 99th percentile)
    assert np.nanmin(auto.thresholds) > np.nanpercentile(fixed.nis, 99)


def test_auto_threshold_is_where_the_posterior_is_one_half():
    """τ(π, s, κ) of eq. AUTO is the d² at which AutoGate.posterior crosses 1/2 (a sign or factor slip in
    either would move it)."""
    g = gating.AutoGate(4, 3)
    g.n_out[:] = [1.0, 5.0, 30.0, 2.0]
    g.t_out[:] = [60.0, 900.0, 1e5, 15.0]
    g.t_in[:] = g.n_in * 3 * np.array([1.0, 0.7, 1.3, 0.5])
    tau = g.threshold()
    np.testing.assert_allclose(g.posterior(tau), 0.5, atol=1e-9)
    assert np.all(g.posterior(tau * 1.01) > 0.5) and np.all(g.posterior(tau * 0.99) < 0.5)


def test_huber_update_equals_the_standard_update_when_no_measurement_is_far():
    """With every d² ≤ c² the Huber weight is 1, so the Huber filter equals the plain filter exactly; with a
    relocation the estimates differ (the weight acts). The measurements have a fifth of the filters' σ_w,
    so no innovation is far."""
    quiet = pk.simulate(MODEL, 3, runs=2, seed=23, steps=80,
                        noise=NoiseParams(sigma_w=(0.001, 0.001, 0.004), outlier_prob=0.0))
    y, u = quiet.y, quiet.u
    for name in GAUSSIAN:
        plain = pk.make_filter(name, MODEL, backend="numpy").run(y, u)
        assert np.nanmax(plain.nis) < gating.huber_constant(3) ** 2
        hub = pk.make_filter(name, MODEL, robust_update="huber").run(y, u)
        np.testing.assert_array_equal(hub.x, plain.x, err_msg=name)
    far = y.copy()
    far[:, 40, :2] += 1.0
    a = pk.make_filter("ekf", MODEL, backend="numpy").run(far, u)
    b = pk.make_filter("ekf", MODEL, robust_update="huber").run(far, u)
    assert np.abs(a.x[:, 40, :2] - b.x[:, 40, :2]).max() > 0.1


def test_student_update_tends_to_the_standard_update_as_dof_grows(sim_clean):
    """Student-t with ν → ∞ is Gaussian noise: the weights tend to 1 and the update to the Kalman update."""
    y, u = sim_clean.y[:2, :60], sim_clean.u[:60]
    for name in GAUSSIAN:
        plain = pk.make_filter(name, MODEL, backend="numpy").run(y, u)
        st = pk.make_filter(name, MODEL, robust_update="student-t", robust_dof=1e9).run(y, u)
        np.testing.assert_allclose(st.x, plain.x, rtol=0, atol=1e-8, err_msg=name)


def test_robust_r_scale_is_the_update_with_r_over_w(sim_clean):
    """moments(state, r_scale=λ) of every Gaussian filter gives the update of a model whose R is λR: the same
    posterior as the plain filter built on that model (checked for one step with λ = 3)."""
    import dataclasses
    y = sim_clean.y[:2, :2]
    lam = 3.0
    big = dataclasses.replace(MODEL, R=lam * MODEL.R)
    for name in GAUSSIAN:
        f, g = pk.make_filter(name, MODEL), pk.make_filter(name, big)
        st = f.predict(f.initialize(MODEL.x0(y[:, 0])), sim_clean.u[:2, 0] if sim_clean.u.ndim == 3 else
                       np.broadcast_to(sim_clean.u[0], (2, MODEL.m)))
        yh, S, aux = f.moments(st, r_scale=np.full(2, lam))
        yh2, S2, aux2 = g.moments(st)
        np.testing.assert_allclose(S, S2, rtol=1e-10, atol=1e-14, err_msg=name)
        nu = y[:, 1] - yh
        a = f.correct(st, y[:, 1], nu, aux, np.ones(2, bool))
        b = g.correct(st, y[:, 1], nu, aux2, np.ones(2, bool))
        np.testing.assert_allclose(f.mean(a), g.mean(b), rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(f.covariance(a), g.covariance(b), rtol=1e-9, atol=1e-14, err_msg=name)


@pytest.mark.parametrize("name", GAUSSIAN)
def test_every_gaussian_filter_runs_with_both_options(name, sim_outliers):
    """Every Gaussian filter runs with the automatic gate and with each robust update, on NumPy, with finite
    estimates; the gate rejects the relocations and the Student-t update keeps the error near the gated one."""
    y, u, x = sim_outliers.y[:3, :120], sim_outliers.u[:120], sim_outliers.x_true[:3, :120]
    fixed = pk.make_filter(name, MODEL, gate=True).run(y, u, horizons=())
    auto_f = pk.make_filter(name, MODEL, gate=True, gate_threshold="auto")
    assert auto_f.backend == "numpy"
    auto = auto_f.run(y, u, horizons=())
    out = sim_outliers.outlier[:3, 1:120]
    assert auto.rejected[:, 1:][out].all()
    err = lambda r: float(np.sqrt(np.mean(np.sum((r.x[..., :2] - x[..., :2]) ** 2, -1))))   # noqa: E731
    runs = {}
    for kind in gating.ROBUST_UPDATES[1:]:
        flt = pk.make_filter(name, MODEL, robust_update=kind)
        assert flt.backend == "numpy"
        runs[kind] = flt.run(y, u, horizons=())
        assert np.isfinite(runs[kind].x).all(), kind
    assert err(runs["student-t"]) < 1.5 * err(fixed)


def test_robust_update_combines_with_the_gate(sim_outliers):
    """With gate=True the robust update applies to the frames the gate accepts: the relocations are still
    rejected, and the estimates differ from the plain gated filter's (the weights act on the inliers)."""
    y, u = sim_outliers.y[:3, :120], sim_outliers.u[:120]
    plain = pk.make_filter("ukf", MODEL, gate=True, backend="numpy").run(y, u)
    both = pk.make_filter("ukf", MODEL, gate=True, robust_update="student-t").run(y, u)
    np.testing.assert_array_equal(both.rejected[sim_outliers.outlier[:3, :120]], True)
    assert not np.allclose(both.x, plain.x, rtol=0, atol=1e-9)


def test_option_checks():
    """Bad values of the new options raise ValueError naming the option and what is allowed, before any run."""
    with pytest.raises(ValueError, match="gate_threshold='auto' is not allowed: expected None when gate=False"):
        pk.make_filter("ekf", MODEL, gate_threshold="auto")
    with pytest.raises(ValueError, match="gate_threshold.*'auto'"):
        pk.make_filter("ekf", MODEL, gate=True, gate_threshold="automatic")
    with pytest.raises(ValueError, match="gate_probability"):
        pk.make_filter("ekf", MODEL, gate=True, gate_threshold="auto", gate_probability=0.99)
    with pytest.raises(ValueError, match="robust_update='tukey' is not allowed"):
        pk.make_filter("ukf", MODEL, robust_update="tukey")
    with pytest.raises(ValueError, match="robust_dof=-1 is not allowed"):
        pk.make_filter("ukf", MODEL, robust_update="student-t", robust_dof=-1)
    with pytest.raises(ValueError, match="robust_dof=3 is not allowed"):
        pk.make_filter("ukf", MODEL, robust_update="huber", robust_dof=3)
    for name in PARTICLE:
        with pytest.raises(ValueError, match=f"{name}: robust_update='huber' is not allowed"):
            pk.make_filter(name, MODEL, robust_update="huber", particles=10) if "particles" in \
                filters.filter_class(name).OPTIONS else pk.make_filter(name, MODEL, robust_update="huber")
    with pytest.raises(ValueError, match="numba"):
        pk.make_filter("ekf", MODEL, gate=True, gate_threshold="auto", backend="numba")
    flt = pk.make_filter("ekf", MODEL, gate=True, gate_threshold="auto")
    st = flt.initialize(np.zeros((1, 6)))
    with pytest.raises(ValueError, match="gate_state is required"):
        flt.advance(st, np.zeros((1, 3)), np.zeros((1, 3)))


def test_defaults_unchanged(sim_outliers):
    """The default gate (fixed 99.9% quantile) still runs compiled where it did, with τ = 16.27 and no
    per-frame thresholds; the NumPy path of the fixed gate gives the same numbers as before the hooks (the
    robust update is off)."""
    f = pk.make_filter("ekf", MODEL, gate=True)
    assert f.backend == "numba" and f.robust_update is None and not f.auto_gate
    r = f.run(sim_outliers.y[:2], sim_outliers.u)
    assert r.thresholds is None and round(r.threshold, 2) == 16.27
    n = pk.make_filter("ekf", MODEL, gate=True, backend="numpy").run(sim_outliers.y[:2], sim_outliers.u)
    np.testing.assert_allclose(n.x, r.x, rtol=0, atol=1e-9)


def test_wilson_interval_contains_the_proportion():
    """The Wilson interval brackets k/n, stays in [0, 1] and shrinks with n."""
    lo, hi = beyond_gate.wilson(3, 10)
    assert 0 <= lo < 0.3 < hi <= 1
    lo2, hi2 = beyond_gate.wilson(300, 1000)
    assert hi2 - lo2 < hi - lo
    assert beyond_gate.wilson(0, 50)[0] == pytest.approx(0.0, abs=1e-12)


def test_gate_study_small_run_and_bad_input(tmp_path):
    """The gate study runs every configuration on the data of one (model, rate); against relocations the
    automatic gate matches the best fixed quantile; an unknown outlier model or profile raises ValueError
    naming it before anything runs."""
    gs = beyond_gate.run_gate_study("smoke", models=("uniform",), rates=(0.3,), cache=tmp_path)
    assert len(gs.cells) == len(gs.gates) and gs.gates[0] == "none" and "auto" in gs.gates
    v = gs.verdict("uniform", 0.3)
    assert v["matches"] and v["auto"].outliers_rejected > 0.99
    assert np.isnan(gs.cells[("uniform", 0.3, "student-t")].outliers_rejected)
    with pytest.raises(ValueError, match="'ring' is not allowed"):
        beyond_gate.run_gate_study("smoke", models=("ring",), cache=tmp_path)
    with pytest.raises(ValueError, match="profile='huge' is not allowed"):
        beyond_gate.run_gate_study("huge")


def test_gate_study_cells_are_run_cell_through_the_cache(tmp_path, monkeypatch):
    """The gate study's cells, computed as engine tasks and stored in the cache, are run_cell's own
    (every field), and a rerun loads them without running a filter."""
    gs = beyond_gate.run_gate_study("smoke", models=("local 0.03 m",), rates=(0.3,), cache=tmp_path, jobs=1)
    s = beyond_gate.gate_settings("smoke", "local 0.03 m", 0.3)
    data = study.stacked_data(s)
    for g in gs.gates:
        want = beyond_gate.run_cell(s, g, "ekf", data, "local 0.03 m")
        got = gs.cells[("local 0.03 m", 0.3, g)]
        for f in ("model", "rate", "gate", "outliers", "inliers", "backend"):
            assert getattr(got, f) == getattr(want, f), f
        np.testing.assert_equal([got.out_rejected, got.in_rejected], [want.out_rejected, want.in_rejected])
        np.testing.assert_array_equal(got.lockouts, want.lockouts)
        assert (got.tau is None) == (want.tau is None) and (g == "auto") == (got.tau is not None)
        if got.tau is not None:
            np.testing.assert_array_equal(got.tau, want.tau)
        for h in s.horizons:
            np.testing.assert_array_equal(got.pos[h], want.pos[h])
    monkeypatch.setattr(beyond_gate, "run_cell", lambda *a, **k: pytest.fail("recomputed a cached cell"))
    again = beyond_gate.run_gate_study("smoke", models=("local 0.03 m",), rates=(0.3,), cache=tmp_path)
    np.testing.assert_array_equal(again.cells[("local 0.03 m", 0.3, "auto")].pos[1],
                                  gs.cells[("local 0.03 m", 0.3, "auto")].pos[1])
