"""The unscented kernels (paperkit.filters.compiled_unscented) beyond the study's defaults, which
tests/test_compiled.py covers: the other forms and weights (additive points, a negative centre
weight), the SPPF's options and its blocks of draws, the failure branches step by step against the
NumPy methods, and what stays on NumPy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import paperkit as pk
from paperkit.filters import compiled
from paperkit.filters.ukf import UKFState
from paperkit.params import NoiseParams
from paperkit.rng import BatchRNG, spawn_streams

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")

MODEL = pk.omni_robot()


@pytest.fixture(scope="module")
def data():
    """3 runs, 120 steps, 5% outliers, NaN frames."""
    sim = pk.simulate(MODEL, 3, runs=3, seed=21, steps=120, noise=NoiseParams(outlier_prob=0.05))
    y = sim.y.copy()
    y[:, 30:32] = np.nan
    y[1, 70] = np.nan
    return sim, y


def _close(a, b, what, tol=1e-10):
    a, b = np.asarray(a, float), np.asarray(b, float)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f"{what}: NaN pattern")
    scale = np.nanmax(np.abs(a)) or 1.0
    err = np.nanmax(np.abs(a - b)) / scale if a.size else 0.0
    assert err <= tol, f"{what}: relative difference {err:.2e}"


def _both(name, model, y, u, horizons=(1, 3), rng=None, **opts):
    out = {}
    for backend in ("numpy", "numba"):
        flt = pk.make_filter(name, model, backend=backend, **opts)
        assert flt.backend == backend
        out[backend] = flt.run(y, u, horizons=horizons, rng=rng() if rng else None)
    return out["numpy"], out["numba"]


def _equal(a, b):
    _close(a.x, b.x, "x")
    _close(a.P, b.P, "P")
    for h in a.pred:
        _close(a.pred[h], b.pred[h], f"pred[{h}]")
    _close(a.nis, b.nis, "nis")
    np.testing.assert_array_equal(a.rejected, b.rejected)
    np.testing.assert_array_equal(a.resets, b.resets)


GAUSS_OPTIONS = [dict(augmented=False), dict(alpha=0.5), dict(alpha=0.5, augmented=False),
                 dict(alpha=0.3, beta=0.0, kappa=1.0), dict(beta=0.0)]


@pytest.mark.parametrize("gate", [False, True])
@pytest.mark.parametrize("opts", GAUSS_OPTIONS, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()))
@pytest.mark.parametrize("name", ["ukf", "srukf"])
def test_other_forms_equal_numpy(data, name, opts, gate):
    """The additive form, a negative centre weight (α = 0.5: Wc0 = −0.25, so the SR-UKF downdates
    S⁻ and Sy) and Wc0 = 0 (no rank-one term) equal the NumPy filter, gated or not."""
    sim, y = data
    a, b = _both(name, MODEL, y, sim.u, gate=gate, **opts)
    _equal(a, b)


SPPF_OPTIONS = [dict(particles=1), dict(particles=7, carry="mean"), dict(particles=5, predict_noise=False),
                dict(particles=5, floor=False), dict(particles=10, resample_threshold=0.5), dict(particles=5, alpha=0.5)]


@pytest.mark.parametrize("gate", [False, True])
@pytest.mark.parametrize("opts", SPPF_OPTIONS, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()))
def test_sppf_options_equal_numpy(data, opts, gate):
    """The SPPF kernel with other particle counts, carry='mean', noise-free horizons, no floors, a
    resampling threshold below 1 and a negative centre weight equals the NumPy filter on the same
    draws."""
    sim, y = data
    rng = lambda: BatchRNG([spawn_streams(9, r) for r in range(sim.runs)])   # noqa: E731
    a, b = _both("sppf", MODEL, y, sim.u, horizons=(1, 2, 5), rng=rng, gate=gate, **opts)
    _equal(a, b)


@pytest.mark.parametrize("name,opts", [("sppf", dict(particles=4)), ("gmsppf", dict(particles=30, components=2)),
                                       ("gmsppf", dict(particles=30, components=2, em="weighted"))],
                         ids=["sppf", "gmsppf", "gmsppf-weighted"])
def test_particle_kernels_draw_the_streams_numbers(data, name, opts, monkeypatch):
    """The SPPF and GMSPPF kernels draw the BatchRNG's numbers themselves (compiled_random) or have
    them served from Python in blocks of 1, 7 or all steps (compiled_particle.GENERATE = False): the
    runs are the same bit for bit, and the streams continue identically after every one of them (a
    chunk of 1000 makes the buffers refill inside the kernel's steps, between one call's numbers
    and the next's)."""
    from paperkit.filters import compiled_particle
    from paperkit.filters import compiled_unscented as cu
    sim, y = data
    runs, rngs = [], []
    per_step = opts["particles"] * 4
    for generate, steps in ((True, None), (False, None), (False, 7), (False, 1)):
        monkeypatch.setattr(compiled_particle, "GENERATE", generate)
        if steps:
            monkeypatch.setattr(cu, "_DRAW_BLOCK", sim.runs * per_step * steps)
        flt = pk.make_filter(name, MODEL, gate=True, **opts)
        flt.backend = "numba"
        rngs.append(BatchRNG([spawn_streams(2, r) for r in range(sim.runs)], chunk=1000))
        runs.append(flt.run(y[:, :60], sim.u[:60], horizons=(1, 3), rng=rngs[-1]))
    for r in runs[1:]:
        np.testing.assert_array_equal(r.x, runs[0].x)
        np.testing.assert_array_equal(r.P, runs[0].P)
        np.testing.assert_array_equal(r.pred[3], runs[0].pred[3])
    for _ in range(2):
        normals = [g.standard_normal((700,)) for g in rngs]
        uniforms = [g.random((300,)) for g in rngs]
        for other in normals[1:]:
            np.testing.assert_array_equal(other, normals[0])
        for other in uniforms[1:]:
            np.testing.assert_array_equal(other, uniforms[0])


def test_without_covariance_and_horizons(data):
    """store_covariance=False gives P None and the same x; no horizons gives no predictions."""
    sim, y = data
    for name in ("ukf", "srukf"):
        a = pk.make_filter(name, MODEL, backend="numba").run(y, sim.u, horizons=())
        b = pk.make_filter(name, MODEL, backend="numba").run(y, sim.u, horizons=(2,), store_covariance=False)
        assert a.pred == {} and b.P is None
        np.testing.assert_array_equal(a.x, b.x)


def test_what_stays_on_numpy():
    """literal=True, another resampling scheme than the SPPF's default and a model whose f was
    replaced run on NumPy; backend='numba' says why."""
    for name in ("ukf", "srukf", "sppf"):
        assert pk.make_filter(name, MODEL).backend == "numba"
    assert pk.make_filter("sppf", MODEL, resampling="systematic").backend == "numpy"
    with pytest.raises(ValueError, match="resamples with 'residual'"):
        pk.make_filter("sppf", MODEL, resampling="systematic", backend="numba")
    assert pk.make_filter("ukf", MODEL, literal=True).backend == "numpy"
    with pytest.raises(ValueError, match="fast path"):
        pk.make_filter("ukf", MODEL, literal=True, backend="numba")
    wild = dataclasses.replace(MODEL, f=lambda x, u: MODEL.f(x, u) + 0.05 * np.sin(40 * x))
    for name in ("ekf", "ukf", "srukf", "sppf"):
        assert pk.make_filter(name, wild).backend == "numpy"
        with pytest.raises(ValueError, match="not the generated robot code"):
            pk.make_filter(name, wild, backend="numba")
    # other Q, R, P0 and robot parameters are read by the kernels: they stay compiled
    assert pk.make_filter("ukf", dataclasses.replace(MODEL, Q=MODEL.Q * 2)).backend == "numba"


# ----------------------------------------------------------------------------- failure branches
def _ukf_consts(flt):
    return (compiled.model_params(flt.model), float(flt.points.gamma), np.array(flt.points.wm, float),
            np.array(flt.points.wc, float))


@pytest.mark.parametrize("aug", [True, False])
def test_ukf_time_update_reset_branch(aug):
    """A non-PD P makes the kernel's time update use chol(P0) and report it, as UKF.predict does."""
    from paperkit.filters import compiled_unscented as cu
    flt = pk.make_filter("ukf", MODEL, augmented=aug)
    n = 6
    x = np.array([0.1, -0.3, 0.4, 0.2, 0.1, -0.5])
    u = np.array([0.5, -1.0, 2.0])
    p, gamma, wm, wc = (compiled.model_params(MODEL), float(flt.points.gamma), np.array(flt.points.wm, float),
                        np.array(flt.points.wc, float))
    for P, fails in ((-np.eye(n), True), (np.full((n, n), np.nan), True), (MODEL.P0 * 3, False)):
        ref = flt.predict(UKFState(x=x[None], P=P[None], resets=np.zeros(1, int)), u[None])
        xm, Pm = np.empty(n), np.empty((n, n))
        failed = cu._ukf_time(x.copy(), P.copy(), u, p, gamma, wm, wc, MODEL.Q, flt._S0, np.empty((n, n)),
                              np.empty((wm.size, n)), xm, Pm, False)
        assert failed == fails == bool(ref.resets[0])
        _close(ref.x[0], xm, "x⁻")
        _close(ref.P[0], Pm, "P⁻")


@pytest.mark.parametrize("aug", [True, False])
def test_srukf_pieces_and_failure_branches(data, aug):
    """The kernel's SR-UKF pieces (compact time and measurement updates, the literal measurement of
    the augmented points, the posterior downdate) equal SRUKF._time/_measurement/_update, including
    a failed S⁻ downdate (S⁻ = S0), a failed Sy downdate (the outer-point factor kept) and a failed
    posterior downdate (S = S0), each reported."""
    from paperkit.filters import compiled_unscented as cu
    sim, y = data
    n = 6
    seen = set()
    for alpha, beta in ((1.0, 2.0), (0.5, 2.0), (1.0, -40.0), (1.0, 0.0)):
        flt = pk.make_filter("srukf", MODEL, augmented=aug, alpha=alpha, beta=beta)
        sc, wm, Wm, Wc, idx, Voff, Noff, Sq, Sr, S0 = cu.sr_constants(flt)
        p = compiled.model_params(MODEL)
        Lw, Bw, Lc, Bc = cu._sr_scratch(sc, n, 3)
        x = MODEL.x0(sim.y[0, 0]) + np.array([0.0, 0.0, 0.0, 0.3, -0.2, 1.0])
        for S in (flt._S0, flt._S0 * 30.0, np.diag([1e-3, 1e-3, 2.0, 1e-3, 1e-3, 3.0])):
            u = sim.u[5]
            xm_r, Sm_r, X_r, dX_r, f1 = flt._time(x[None], S[None], u[None])
            xm, Sm, Xs = np.empty((1, n)), np.empty((1, n, n)), np.empty((1, 2 * n + 1, n))
            failed = cu.sr_time(x[None].copy(), S[None].copy(), 0, u, p, sc, wm, Sq, S0, Xs,
                                Lw, Bw, np.empty(n), xm, Sm, 0, False)
            assert failed == bool(f1[0])
            seen.add(("time", failed))
            _close(xm_r[0], xm[0], "x⁻")
            _close(Sm_r[0], Sm[0], "S⁻")
            ym_r, Sy_r, Pxy_r, f2 = flt._measurement(X_r, dX_r)
            ym, Sy, Pxy = np.empty((1, 3)), np.empty((1, 3, 3)), np.empty((1, n, 3))
            if failed and aug:        # S⁻ = S0 while the points stay: the literal points
                fsy = cu.sr_moments_literal(Xs, 0, sc, Wm, Wc, idx, Voff, Noff, Sr, ym, Sy, Pxy, 0)
                assert fsy == bool(f2[0])
            else:
                cu.sr_moments(xm, Sm, 0, Sr, Lc, Bc, ym, Sy, Pxy, 0)
                assert not f2[0]
            _close(ym_r[0], ym[0], "ŷ")
            _close(Sy_r[0], Sy[0], "Sy")
            _close(Pxy_r[0], Pxy[0], "Pxy")
            nu = flt._nu(sim.y[0, 6], ym_r)
            for shrink in (1.0, 1e-3):
                xp_r, Sp_r, f3 = flt._update(xm_r, Sm_r * shrink, Pxy_r, Sy_r, nu)
                xp, Sp = np.empty((1, n)), np.empty((1, n, n))
                fup = cu.sr_update(xm, Sm * shrink, Pxy, Sy, 0, nu[0], S0, np.empty(3), np.empty((n, 3)),
                                   np.empty((n, 3)), np.empty(n), np.empty((n, n)), xp, Sp, 0)
                assert fup == bool(f3[0])
                seen.add(("update", fup))
                _close(xp_r[0], xp[0], "x")
                _close(Sp_r[0], Sp[0], "S")
        if aug:
            # the literal Sy downdate only fails by rounding on the robot's points: far-off centre
            # points force it
            rng = np.random.default_rng(1)
            Xs = 0.01 * rng.normal(size=(1, 2 * n + 1, n))
            Xs[0, 0] += 5.0
            X = Xs[0][idx] + Voff
            dX = X - Wm @ X
            ym_r, Sy_r, Pxy_r, f2 = flt._measurement(X[None], dX[None])
            ym, Sy, Pxy = np.empty((1, 3)), np.empty((1, 3, 3)), np.empty((1, n, 3))
            fsy = cu.sr_moments_literal(Xs, 0, sc, Wm, Wc, idx, Voff, Noff, Sr, ym, Sy, Pxy, 0)
            assert fsy == bool(f2[0])
            seen.add(("Sy", fsy))
            _close(Sy_r[0], Sy[0], "Sy (outer-point factor)")
            _close(Pxy_r[0], Pxy[0], "Pxy")
    whats = ("time", "update", "Sy") if aug else ("time", "update")
    assert seen == {(what, flag) for what in whats for flag in (True, False)}


def test_tria_equals_linalg_tria():
    """The Householder LQ (and its form for [L B] with a lower-triangular L) equals linalg.tria
    (a QR), zero rows and columns included."""
    from paperkit.filters import compiled_unscented as cu
    from paperkit.filters import linalg
    rng = np.random.default_rng(5)
    for n, m in ((3, 3), (3, 30), (6, 30), (6, 19)):
        for M in (rng.normal(size=(n, m)), np.vstack([np.zeros((1, m)), rng.normal(size=(n - 1, m))]),
                  np.hstack([np.zeros((n, 1)), rng.normal(size=(n, m - 1))])):
            S = np.empty((n, n))
            cu.tria_rows(M.copy(), S)
            np.testing.assert_allclose(S, linalg.tria(M), rtol=1e-12, atol=1e-14)
            if m > n:
                L = np.tril(M[:, :n])
                full = np.hstack([L, M[:, n:]])
                cu.tria_lb(L, M[:, n:].copy())
                np.testing.assert_allclose(L, linalg.tria(full), rtol=1e-12, atol=1e-14)


# ----------------------------------------------------------------------------- GMSPPF
def _gmm_points(seed=0, N=120):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(1, N, 6)) * [0.002, 0.002, 0.006, 0.06, 0.06, 0.06] + [1.0, 2.0, 0.3, 0.0, 0.0, 0.0]
    X[:, : N // 3] += [0.004, -0.003, 0.01, 0.1, 0.0, -0.1]
    return X


@pytest.mark.parametrize("floor", [1e-99, None])
def test_gmm_fit1_equals_gmm_fit(floor):
    """The kernel's EM of one run equals gmm.gmm_fit: from the k-means start, warm-started, with
    particle weights, with and without ReBEL's floors, and the mixture log density."""
    from paperkit.filters import compiled_unscented as cu
    from paperkit.filters import gmm
    X = _gmm_points()
    N, n, G = X.shape[1], 6, 3
    XT = np.ascontiguousarray(X[0].T)
    fl = floor or 0.0
    a, m, S = gmm.gmm_fit(X, G=G, tol=1e-3, max_iter=10, check_cov=True, floor=floor)
    out = np.empty(G), np.empty((G, n)), np.empty((G, n, n))
    cu.gmm_fit1(XT, np.empty(N), False, G, np.empty(G), np.empty((G, n)), np.empty((G, n, n)), False, 1e-3, 10, True,
                fl, *out)
    for ref, got in zip((a, m, S), out):
        _close(ref[0], got, "k-means + EM", tol=1e-12)
    w = np.random.default_rng(1).random((1, N))
    for weights in (None, w):
        ref = gmm.gmm_fit(X, G=G, weights=weights, init=(a, m, S), tol=1e-6, max_iter=10, check_cov=True, floor=floor)
        cu.gmm_fit1(XT, w[0].copy(), weights is not None, G, a[0].copy(), m[0].copy(), S[0].copy(), True, 1e-6, 10,
                    True, fl, *out)
        for r_, got in zip(ref, out):
            _close(r_[0], got, "warm-started EM", tol=1e-12)
    lp = np.empty(N)
    cu._gmm_logpdf(XT, a[0].copy(), m[0].copy(), S[0].copy(), fl, np.empty((n, n)), np.empty((G, N)), np.empty((G, N)),
                   np.empty((G, N)),
                   np.empty(N), np.empty(N), np.empty(N), lp)
    _close(gmm.gmm_logpdf(X, a, m, S, floor=floor)[0], lp, "log density", tol=1e-13)


@pytest.mark.parametrize("floor", [1e-99, 0.0])
@pytest.mark.parametrize("alpha", [(0.5, 0.25, 0.25), (0.2, 0.3, 0.6)])
def test_gmm_fit_known_equals_gmm_fit1(floor, alpha):
    """EM given the warm start's mixture terms at the points it was computed on (the GMSPPF's refit of its
    weighed particles, resampled: XrT = XT[:, src]) gives gmm_fit1's numbers bit for bit: when the
    weights are already normalized (every term gathered: alpha sums to 1 exactly) and when they are not
    (the component densities gathered, the rest recomputed); terms of another start are not used."""
    from paperkit.filters import compiled_unscented as cu
    from paperkit.filters import gmm
    X = _gmm_points(seed=2, N=90)
    N, n, G = X.shape[1], 6, 3
    XT = np.ascontiguousarray(X[0].T)
    _, m, S = gmm.gmm_fit(X, G=G, tol=1e-3, max_iter=10, check_cov=True, floor=1e-99)
    a0, m0, S0 = np.array(alpha), m[0].copy(), S[0].copy()
    lcomp, lc, e = (np.empty((G, N)) for _ in range(3))
    mm, s, f = (np.empty(N) for _ in range(3))
    cu._gmm_logpdf(XT, a0, m0, S0, floor, np.empty((n, n)), lcomp, lc, e, mm, s, f, np.empty(N))
    src = np.random.default_rng(5).integers(0, N, N)
    XrT = np.ascontiguousarray(XT[:, src])
    w = np.random.default_rng(6).random(N)

    def fit(known, src_, weighted, start=(a0, m0, S0)):
        out = np.empty(G), np.empty((G, n)), np.empty((G, n, n))
        pts = XrT if src_ is src else XT
        args = (pts, w.copy(), weighted, G, *(v.copy() for v in start), True, 1e-6, 10, True, floor, *out)
        if known:
            cu.gmm_fit_known(*args, True, src_, lcomp, e, mm, s, f)
        else:
            cu.gmm_fit1(*args)
        return out

    for weighted, src_ in ((False, src), (True, np.arange(N))):
        ref = fit(False, src_, weighted)
        for r_, got in zip(ref, fit(True, src_, weighted)):
            np.testing.assert_array_equal(got, r_, err_msg=f"weighted={weighted}")
    # a singular incoming factor: EM starts that component from the pooled factor instead, so the
    # terms of the given start (infinite there) are not EM's and must not be used
    S0[1, 2, 2] = 0.0
    cu._gmm_logpdf(XT, a0, m0, S0, floor, np.empty((n, n)), lcomp, lc, e, mm, s, f, np.empty(N))
    ref = fit(False, src, False)
    for r_, got in zip(ref, fit(True, src, False)):
        np.testing.assert_array_equal(got, r_, err_msg="a start EM replaces")


def test_gmsppf_kernel_is_the_default(monkeypatch):
    """'auto' runs the GMSPPF kernel with and without the IF and with any number of particles (where its
    runs part from NumPy's, NumPy's part as much from themselves: the next test); NumPy for a resampler
    the kernel does not have, with the reason under backend='numba'."""
    from paperkit.filters import compiled_unscented as cu
    monkeypatch.delenv("PAPERKIT_BACKEND", raising=False)
    for kw in (dict(gate=True), dict(), dict(particles=100), dict(gate=True, particles=20, components=2)):
        assert pk.make_filter("gmsppf", MODEL, **kw).backend == "numba", kw
    assert pk.make_filter("gmsppf", MODEL, backend="numba").backend == "numba"
    assert pk.make_filter("gmsppf", MODEL, resampling="systematic").backend == "numpy"
    assert cu.gmsppf_unavailable(pk.make_filter("gmsppf", MODEL, resampling="systematic")).startswith("the kernel resamples")
    with pytest.raises(ValueError, match="the kernel resamples with 'residual'"):
        pk.make_filter("gmsppf", MODEL, resampling="systematic", backend="numba")


@pytest.fixture(scope="module")
def late_outliers():
    """3 runs, 120 steps, 2% outliers, the first of each run late (steps 49, 79, 46: 10 in all)."""
    sim = pk.simulate(MODEL, 3, runs=3, seed=23, steps=120, noise=NoiseParams(outlier_prob=0.02))
    first = [int(np.argmax(o)) for o in sim.outlier]
    assert first == [49, 79, 46], first
    return sim, first


@pytest.mark.parametrize("case", ["no IF, 600 particles", "IF, 100 particles"])
def test_gmsppf_parts_from_numpy_only_as_numpy_parts_from_itself(late_outliers, case):
    """Why the kernel is the default although its runs do not always equal NumPy's to 1e-10
    (GMSPPF_ROUNDING). On the same draws, without the IF the kernel equals NumPy to 1e-10 (x, P, the
    horizons, the NIS) in each run until its first outlier is accepted, and parts after it; and NumPy's
    own run, on measurements moved by one ulp (x (1 + 2^-52)), parts from NumPy's as far. With 100
    particles for 3 components (a singular refit, with the IF) both part too. Would fail if the kernel
    parted well before NumPy parts from itself, or before an outlier (a bug, not rounding), or if NumPy
    stopped parting from itself (then the kernel's parting would be its own)."""
    sim, first = late_outliers
    kw = dict() if case.startswith("no IF") else dict(gate=True, particles=100)
    res = {}
    rng = lambda: BatchRNG([spawn_streams(6, r) for r in range(3)])
    for backend, scale in (("numpy", 1.0), ("numba", 1.0), ("ulp", 1 + 2.0 ** -52)):
        flt = pk.make_filter("gmsppf", MODEL, backend="numpy", **kw)
        flt.backend = "numba" if backend == "numba" else "numpy"
        res[backend] = flt.run(sim.y * scale, sim.u, horizons=(1, 4), rng=rng())
    a, b, c = res["numba"].x, res["numpy"].x, res["ulp"].x
    scale = 1 + np.abs(np.nan_to_num(b)).max(axis=-1)

    def parts(z):          # the first step at which each run is 1e-9 apart from NumPy's (120: never)
        apart = np.abs(np.nan_to_num(z - b, nan=1.0)).max(axis=-1) > 1e-9 * scale
        return np.where(apart.any(axis=1), apart.argmax(axis=1), 120)
    kernel, itself = parts(a), parts(c)
    if case.startswith("no IF"):
        for r, k in enumerate(first):
            for what in ("x", "P", "nis"):
                _close(getattr(res["numba"], what)[r, :k], getattr(res["numpy"], what)[r, :k], f"run {r} {what}")
            for h in (1, 4):
                _close(res["numba"].pred[h][r, :k - h], res["numpy"].pred[h][r, :k - h], f"run {r} pred[{h}]")
        assert np.all(kernel >= first), (kernel, first)
    assert (itself < 120).any(), f"NumPy no longer parts from itself: GMSPPF_ROUNDING is stale ({itself})"
    # the kernel parts where NumPy parts from itself (the same ill-conditioned step), never well before
    assert (kernel < 120).any() and np.all(kernel >= itself - 10), (kernel, itself)
    size = lambda z: np.abs(np.nan_to_num(z - b, nan=np.inf)).max()
    assert size(a) < 10 * size(c), (size(a), size(c))


@pytest.mark.parametrize("opts", [dict(particles=600), dict(particles=100, components=1),
                                  dict(particles=600, em="weighted", floor=False)],
                         ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()))
def test_gmsppf_kernel_equals_numpy_without_singular_refits(data, opts):
    """Gated (no outlier is accepted, so the resampled particles do not collapse onto a few copies)
    and with the paper's 600 particles (or one component) the GMSPPF kernel equals the NumPy filter
    on the same draws, horizons and NaN frames included. (With 150 particles a refit meets a
    singular component within 40 steps on this data, and the runs part.)"""
    sim, y = data
    res = {}
    for backend in ("numpy", "numba"):
        flt = pk.make_filter("gmsppf", MODEL, gate=True, **opts)
        flt.backend = backend
        res[backend] = flt.run(y[:2, :80], sim.u[:80], horizons=(1, 3),
                               rng=BatchRNG([spawn_streams(6, r) for r in range(2)]))
    _equal(res["numpy"], res["numba"])


def test_log_floor_is_logaddexp():
    """The kernels' log(e^x + 1e-99) equals np.logaddexp(x, log 1e-99) to the ulp across the range a
    log density takes, the short cut for x far above the floor included (where it returns x itself),
    and near zero, at the floor, below it, and at ±inf and NaN."""
    from paperkit.filters import compiled_unscented as cu
    rng = np.random.default_rng(0)
    lf = np.log(1e-99)
    x = np.concatenate([rng.uniform(-300, 60, 4000), rng.uniform(-1e-2, 1e-2, 500), lf + rng.uniform(-50, 50, 500),
                        lf + 45 + rng.uniform(-1e-6, 1e-6, 100), [0.0, -0.0, 1e-3, -1e-3, lf, np.inf, -np.inf, np.nan]])
    got = np.array([cu._log_floor(v) for v in x])
    with np.errstate(invalid="ignore"):                                  # NumPy's own warning at inf, NaN
        ref = np.logaddexp(x, lf)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    ok = np.isfinite(ref)
    np.testing.assert_array_equal(got[~ok], ref[~ok])                    # ±inf, NaN where NumPy's are
    assert np.all((got[ok] == ref[ok]) | (np.abs(got[ok] - ref[ok]) <= 2 * np.spacing(np.abs(ref[ok])))), \
        x[ok][got[ok] != ref[ok]][:5]
    far = (x - lf > 45) & (np.abs(x) >= 1e-3)
    np.testing.assert_array_equal(got[far], x[far])


def test_n6_specializations_equal_their_generic_twins():
    """The kernels run only the omni robot (n = 6), so of each pair below the n = 6 specialization is the
    path every filter takes and its generic twin (any n) runs nowhere else: on the same inputs they
    agree bit for bit where the specialization keeps the twin's order of operations (the UKF's time
    update moments, _mean_cov6 / _mean_cov, with and without the covariance; a mixture sample,
    _draw6 / _draw, which reads only the factor's lower triangle), and to 1e-13 where it reassociates
    its sums (the weighted mass and sums, the weighted covariance, the component log densities)."""
    from paperkit.filters import compiled_unscented as cu
    rng = np.random.default_rng(11)
    n, npts, N, G = 6, 13, 600, 3
    wm = np.r_[-2.0, np.full(npts - 1, 3.0 / (npts - 1))]          # a UKF's weights: W0 < 0
    wc = wm + np.r_[0.4, np.zeros(npts - 1)]
    Xs = rng.normal(size=(npts, n)) * [3, 3, 2, 1, 1, 4] + [10, -5, 1, 0, 0, 0]
    A = rng.normal(size=(n, n))
    Q = A @ A.T * 1e-3
    for mean_only in (False, True):
        got = {}
        for fn in (cu._mean_cov6, cu._mean_cov):
            X, xo, Po = Xs.copy(), np.full(n, np.nan), np.full((n, n), np.nan)
            fn(X, wm, wc, Q, xo, Po, mean_only)
            got[fn] = (X, xo, Po)
        for a, b in zip(got[cu._mean_cov6], got[cu._mean_cov]):
            np.testing.assert_array_equal(a, b)
    Spr = rng.normal(size=(G, n, n))                  # the upper triangles are garbage: never read
    mp = rng.normal(size=(G, n))
    ns = rng.normal(size=7 + 50 * n)
    drawn = {fn: np.full((n, 50), np.nan) for fn in (cu._draw6, cu._draw)}
    for fn, XT in drawn.items():
        for i in range(50):
            fn(ns, 7 + i * n, Spr, i % G, mp, XT, i)
    np.testing.assert_array_equal(drawn[cu._draw6], drawn[cu._draw])
    np.testing.assert_allclose(drawn[cu._draw][:, 4], np.tril(Spr[1]) @ ns[7 + 4 * n:7 + 5 * n] + mp[1], rtol=1e-14)

    XT = rng.normal(size=(n, N)) * 2 + 1
    wr = rng.random(size=(G, N))
    mu = rng.normal(size=(G, n))
    Sinv = np.tril(rng.normal(size=(n, n))) + 3 * np.eye(n)
    for g in range(G):
        sums = {fn: np.zeros((G, n)) for fn in (cu._wsums6, cu._wsums_n)}
        mass = {fn: fn(XT, wr, g, out) for fn, out in sums.items()}
        assert mass[cu._wsums6] == pytest.approx(mass[cu._wsums_n], rel=1e-13)
        np.testing.assert_allclose(sums[cu._wsums6], sums[cu._wsums_n], rtol=1e-13)
        P6, Pn = np.full((n, n), np.nan), np.full((n, n), np.nan)
        cu._wcov6(XT, wr[g], *mu[g], 1.7, P6)
        cu._wcov_n(XT, wr, g, mu, 1.7, Pn)
        np.testing.assert_allclose(P6, Pn, rtol=1e-13, atol=1e-13 * np.abs(Pn).max())
        l6, ln = np.full(N, np.nan), np.full(N, np.nan)
        cu._comp_logpdf6(XT, mu, g, Sinv, 0.3, l6)
        cu._comp_logpdf_n(XT, mu, g, Sinv, 0.3, ln)
        np.testing.assert_allclose(l6, ln, rtol=1e-13)
