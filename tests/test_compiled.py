"""The compiled kernels equal the NumPy reference, and the backend is chosen as documented.

Every registered filter that has a compiled kernel for the robot model is compared with its NumPy
implementation on the same inputs (and the same random draws): outliers, the gate on and off, NaN
frames and h-frame predictions, to ≤ 1e-10 relative to each array's scale.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import paperkit as pk
from paperkit import filters, study
from paperkit.filters import compiled
from paperkit.generated import omni_robot as gen
from paperkit.generated import omni_robot_scalar as scalar
from paperkit.params import NoiseParams
from paperkit.rng import BatchRNG, spawn_streams
from paperkit.symbolic import codegen

MODEL = pk.omni_robot()
SMOKE = study.settings_for("smoke")
pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")


def _opts(name):
    """The smoke profile's options; the GMSPPF's with one component: its 100 particles for 3 components
    meet singular refits, where its runs part from NumPy's as NumPy's from themselves (tested in
    tests/test_compiled_unscented.py with the paper's 600, compiled_unscented.GMSPPF_ROUNDING)."""
    return {**study.filter_options(name, SMOKE), **({"components": 1} if name == "gmsppf" else {})}


#: every configuration with a kernel, less the GMSPPF without the IF: after an accepted outlier its runs
#: part from NumPy's as NumPy's from themselves, which tests/test_compiled_unscented.py checks instead
COMPILED = [(n, g) for n in filters.registered() for g in (False, True)
            if pk.make_filter(n, MODEL, gate=g, **_opts(n)).compiled_unavailable() is None
            and (n, g) != ("gmsppf", False)]


def test_scalar_code_is_fresh():
    """The committed scalar code equals what the derivation generates now (run `make generate`)."""
    assert codegen.TARGET_SCALAR.read_text() == codegen.generate_scalar_source(), "stale: run `make generate`"


def test_scalar_functions_equal_the_numpy_functions():
    """f_into, F_into, f_and_F_into on single states and f_cols_into on columns equal the batched NumPy
    functions."""
    rng = np.random.default_rng(0)
    kw = MODEL.robot.codegen_args()
    p = compiled.model_params(MODEL)
    X = rng.normal(size=(50, 6)) * [2, 2, 4, 1, 1, 3]
    U = rng.uniform(-6, 6, size=(50, 3))
    f, F = gen.f(X, U, **kw), gen.F(X, **kw)
    for i in range(50):
        out, J, J2, out2 = np.empty(6), np.empty((6, 6)), np.empty((6, 6)), np.empty(6)
        scalar.f_into(X[i], U[i], p, out)
        scalar.F_into(X[i], p, J)
        compiled.f_and_F_into(X[i], U[i], p, out2, J2)
        np.testing.assert_allclose(out, f[i], rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(J, F[i], rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(out2, f[i], rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(J2, F[i], rtol=1e-14, atol=1e-14)
    cols = np.empty((6, 50))
    scalar.f_cols_into(X.T.copy(), U[7], p, cols)
    np.testing.assert_allclose(cols.T, gen.f(X, U[7], **kw), rtol=1e-14, atol=1e-14)


def test_rows_inplace_equals_f_on_each_point():
    """f_rows_inplace (the sigma-point kernels' f on a point set, in place, sin θ and cos θ reused while
    θ repeats, and when θ comes back to the first row's) gives bit for bit f_into's numbers on every
    row: points sharing θ in a run, θ back to the first row's after others (the centre's, reused) and
    to another earlier value, a NaN θ (never equal to itself, so never reused) and the row after it,
    θ = 0.0 then −0.0 (equal as numbers, but sin keeps the sign: the zeros' signs are compared too),
    also with a zero θ in the first row (a −0.0 later must not reuse its sin); compiled and as plain
    Python."""
    rng = np.random.default_rng(3)
    p = compiled.model_params(MODEL)
    X = rng.normal(size=(16, 6)) * [2, 2, 4, 1, 1, 3]
    X[4:7, 2] = X[0, 2]          # a lower factor's later columns leave θ as it is
    X[8, 2] = X[7, 2]
    X[9, 2] = X[3, 2]            # back to an earlier θ, after another
    X[10, 2] = np.nan
    X[11, 2] = np.nan
    X[13:, :] = 0.0              # at rest at the origin: the zeros' signs follow sin θ's
    X[14, [0, 1, 2, 4]] = -0.0
    u = rng.uniform(-6, 6, size=3)
    for pts in (X, np.roll(X, -13, axis=0), np.roll(X, -14, axis=0)):   # first θ 0.0, then −0.0
        want = np.empty_like(pts)
        for i in range(pts.shape[0]):
            scalar.f_into(pts[i], u, p, want[i])
        for fn in (scalar.f_rows_inplace, compiled.f_rows_inplace):
            got = pts.copy()
            fn(got, u, p)
            np.testing.assert_array_equal(got, want)
            np.testing.assert_array_equal(np.signbit(got), np.signbit(want))


def test_wrap_equals_wrap_angle():
    """The kernels' scalar wrap equals linalg.wrap_angle bit for bit, at the edges too."""
    from paperkit.filters.linalg import wrap_angle
    a = np.concatenate([np.linspace(-20, 20, 2001), [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0, -0.0,
                                                     np.nextafter(np.pi, 4), np.nextafter(-np.pi, -4)]])
    np.testing.assert_array_equal(np.array([compiled.wrap(v) for v in a]), wrap_angle(a))


@pytest.fixture(scope="module")
def data():
    """4 runs, 150 steps, 5% outliers, NaN frames (all runs and one run)."""
    sim = pk.simulate(MODEL, 3, runs=4, seed=13, steps=150, noise=NoiseParams(outlier_prob=0.05))
    y = sim.y.copy()
    y[:, 40:43] = np.nan
    y[2, 90] = np.nan
    return sim, y


def _close(a, b, what):
    a, b = np.asarray(a, float), np.asarray(b, float)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f"{what}: NaN pattern")
    if np.isnan(a).all():
        return
    scale = np.nanmax(np.abs(a)) or 1.0
    err = np.nanmax(np.abs(a - b)) / scale if a.size else 0.0
    assert err <= 1e-10, f"{what}: relative difference {err:.2e}"


@pytest.mark.parametrize("name, gate", COMPILED, ids=[f"{n}{'+IF' if g else ''}" for n, g in COMPILED])
def test_compiled_equals_numpy(data, name, gate):
    """Same inputs and draws: x, P, every horizon's predictions, the NIS, rejections and resets agree."""
    sim, y = data
    cls = filters.filter_class(name)
    res = {}
    for backend in ("numpy", "numba"):
        flt = pk.make_filter(name, MODEL, gate=gate, backend=backend, **_opts(name))
        assert flt.backend == backend
        rng = BatchRNG([spawn_streams(4, r) for r in range(sim.runs)]) if cls.uses_rng else None
        res[backend] = flt.run(y, sim.u, horizons=(1, 4, 8), rng=rng)
    a, b = res["numpy"], res["numba"]
    _close(a.x, b.x, "x")
    _close(a.P, b.P, "P")
    for h in (1, 4, 8):
        _close(a.pred[h], b.pred[h], f"pred[{h}]")
    _close(a.nis, b.nis, "nis")
    np.testing.assert_array_equal(a.rejected, b.rejected)
    np.testing.assert_array_equal(a.missing, b.missing)
    np.testing.assert_array_equal(a.resets, b.resets)
    assert (a.rejected.sum() > 0) == gate


def test_backend_choice(monkeypatch):
    """'auto' compiles where a kernel exists and falls back to NumPy where it does not (another model,
    an option the kernel lacks, or PAPERKIT_BACKEND=numpy); 'numba' says why it cannot."""
    assert pk.make_filter("ekf", MODEL).backend == "numba"
    assert pk.make_filter("ekf", MODEL, jacobian="A").backend == "numpy"
    with pytest.raises(ValueError, match="backend='numba' is not available: the kernel uses the full Jacobian"):
        pk.make_filter("ekf", MODEL, jacobian="A", backend="numba")
    lin = pk.linear_gaussian_model()
    assert pk.make_filter("ekf", lin).backend == "numpy"
    with pytest.raises(ValueError, match="no compiled kernel for the model 'linear_gaussian'"):
        pk.make_filter("ekf", lin, backend="numba")
    monkeypatch.setenv("PAPERKIT_BACKEND", "numpy")
    assert pk.make_filter("ekf", MODEL).backend == "numpy"
    assert pk.make_filter("ekf", MODEL, backend="numba").backend == "numba"


def test_stale_kernel_caches_are_dropped(tmp_path):
    """numba checks a cached kernel against its own file only: the caches of the compiled modules and
    the generated code go when any of those sources changes, and stay while none does."""
    (tmp_path / "gen").mkdir()
    src, helper, gen_file = tmp_path / "compiled_a.py", tmp_path / "compiled_b.py", tmp_path / "gen" / "model.py"
    for f in (src, helper, gen_file):
        f.write_text("x = 1\n")
    caches = [tmp_path / "__pycache__" / "compiled_a.kernel-10.py311.nbi", tmp_path / "gen" / "__pycache__" /
              "model.f_into-3.py311.1.nbc"]

    def fill():
        for c in caches:
            c.parent.mkdir(exist_ok=True)
            c.write_text("")

    compiled._drop_stale_caches(tmp_path, gen_file)
    fill()
    compiled._drop_stale_caches(tmp_path, gen_file)
    assert all(c.exists() for c in caches)
    helper.write_text("x = 2\n")
    compiled._drop_stale_caches(tmp_path, gen_file)
    assert not any(c.exists() for c in caches)
    fill()
    gen_file.write_text("x = 3\n")
    compiled._drop_stale_caches(tmp_path, gen_file)
    assert not any(c.exists() for c in caches)


def test_compiled_linalg_equals_the_numpy_helpers():
    """cholesky, cholupdate (both signs, and a failing downdate), tria and the triangular solves on
    single matrices equal linalg's batched versions."""
    from paperkit.filters import compiled_linalg as cl
    from paperkit.filters import linalg
    rng = np.random.default_rng(3)
    for n in (3, 6):
        A = rng.normal(size=(n, n + 2))
        P = A @ A.T + 0.1 * np.eye(n)
        L = np.empty((n, n))
        assert cl.cholesky(P, L)
        np.testing.assert_allclose(L, np.linalg.cholesky(P), rtol=1e-12, atol=1e-13)
        assert not cl.cholesky(-P, L)
        for sign, v in ((1, rng.normal(size=n)), (-1, 0.3 * np.linalg.cholesky(P) @ rng.normal(size=n) / n)):
            S = np.linalg.cholesky(P)
            ref, ok = linalg.cholupdate(S, v, sign)
            S1, v1 = S.copy(), v.copy()
            assert cl.cholupdate(S1, v1, sign) == bool(ok)
            np.testing.assert_allclose(S1, ref, rtol=1e-12, atol=1e-13)
        S1 = np.linalg.cholesky(P)
        assert not cl.cholupdate(S1, 10 * np.sqrt(np.diag(P)) * np.ones(n), -1)
        T = np.empty((n, n))
        cl.tria(A, T)
        np.testing.assert_allclose(T, linalg.tria(A), rtol=1e-12, atol=1e-13)
        b, out = rng.normal(size=n), np.empty(n)
        cl.solve_lower(L, b, out)
        np.testing.assert_allclose(out, np.linalg.solve(np.linalg.cholesky(P), b), rtol=1e-10)
        cl.solve_upper_T(np.linalg.cholesky(P), b, out)
        np.testing.assert_allclose(out, np.linalg.solve(np.linalg.cholesky(P).T, b), rtol=1e-10)
        inv = np.empty((n, n))
        cl.chol_inverse(np.linalg.cholesky(P), inv)
        np.testing.assert_allclose(inv, np.linalg.inv(P), rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------ the PF: options, random numbers
PF_OPTIONS = [dict(floor=False), dict(resample_threshold=0.5), dict(resampling="stratified"),
              dict(resampling="systematic"), dict(resampling="multinomial"), dict(resampling="residual_multinomial"),
              dict(predict_noise=False)]


@pytest.mark.parametrize("opts", PF_OPTIONS, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()))
def test_pf_kernel_options_equal_numpy(data, opts, monkeypatch):
    """The PF kernel with each option equals the NumPy PF (gated, so the IF path is in), whether it
    draws the numbers itself or has them served from Python (then bit for bit the same run); the
    BatchRNG continues identically after either run."""
    from paperkit.filters import compiled_particle
    sim, y = data
    res, rngs = {}, {}
    for key, backend, generate in (("numpy", "numpy", True), ("gen", "numba", True), ("served", "numba", False)):
        monkeypatch.setattr(compiled_particle, "GENERATE", generate)
        flt = pk.make_filter("pf", MODEL, gate=True, backend=backend, particles=60, **opts)
        rngs[key] = BatchRNG([spawn_streams(4, r) for r in range(sim.runs)], chunk=4000)
        res[key] = flt.run(y, sim.u, horizons=(1, 4), rng=rngs[key])
    a = res["numpy"]
    for key in ("gen", "served"):
        b = res[key]
        _close(a.x, b.x, f"{key} x")
        _close(a.P, b.P, f"{key} P")
        _close(a.pred[4], b.pred[4], f"{key} pred[4]")
        _close(a.nis, b.nis, f"{key} nis")
        np.testing.assert_array_equal(a.rejected, b.rejected)
    np.testing.assert_array_equal(res["gen"].x, res["served"].x)
    for _ in range(2):
        normals = [r.standard_normal((2500,)) for r in rngs.values()]
        uniforms = [r.random((1500,)) for r in rngs.values()]
        for other in normals[1:]:
            np.testing.assert_array_equal(normals[0], other)
        for other in uniforms[1:]:
            np.testing.assert_array_equal(uniforms[0], other)


def test_pf_kernel_resamples_with_every_scheme():
    """Every scheme of resampling.SCHEMES has a kernel, so 'auto' compiles the PF whatever its scheme."""
    from paperkit.filters import compiled_particle, resampling
    assert set(compiled_particle.SCHEMES) == set(resampling.SCHEMES)
    for scheme in resampling.SCHEMES:
        assert pk.make_filter("pf", MODEL, resampling=scheme).backend == "numba"


def test_pf_kernel_multinomial_counts_are_numpys_on_ties_and_zero_weights():
    """The kernel's multinomial and residual-multinomial offspring counts equal resampling.resample's on
    weights with zeros (equal cumulative weights) and positions exactly on a cumulative weight."""
    from paperkit.filters import compiled_particle as cp, resampling

    class Fixed:                      # a BatchRNG stand-in serving fixed uniforms
        runs = 1

        def __init__(self, u):
            self.u = np.asarray(u, float)[None, :]

        def random(self, shape):
            return self.u[:, :shape[0]]

    w = np.array([0.25, 0.0, 0.25, 0.0, 0.5])
    cases = [[0.0, 0.25, 0.5, 0.25, 0.999], [0.1, 0.3, 0.6, 0.7, 0.75], [0.5, 0.5, 0.5, 0.5, 0.5]]
    w2 = np.array([0.31, 0.07, 0.0, 0.22, 0.4])
    for ww in (w, w2):
        for u in cases:
            for code, scheme in ((3, "multinomial"), (4, "residual_multinomial")):
                want = np.bincount(resampling.resample(ww[None, :], Fixed(u), scheme)[0], minlength=5)
                counts, c = np.zeros(5, np.int64), np.empty(5)
                cp._counts(ww.copy(), np.asarray(u, float), 0, code, counts, c)
                np.testing.assert_array_equal(counts, want, err_msg=f"{scheme} {ww} {u}")


def test_compiled_random_is_numpys_stream():
    """PCG64 and the ziggurat in compiled code give NumPy's numbers bit for bit (200 000 normals
    reach the ziggurat's rejection and tail branches), and take() replays BatchRNG's buffers."""
    from paperkit.filters import compiled_random as cr
    g = np.random.default_rng(2024)
    st = BatchRNG([2024]).export_pcg64()[0][0].copy()
    buf = np.empty(200_000)
    o, pos, end = cr.take(buf, 0, 0, 150_000, 150_000, st, True)
    want = g.standard_normal(150_000)
    assert (np.abs(want) > cr.ziggurat_nor_r).sum() > 5          # the tail branch was taken
    np.testing.assert_array_equal(buf[o:o + 150_000], want)
    o, pos, end = cr.take(buf, 0, 0, 50_000, 50_000, st, False)
    np.testing.assert_array_equal(buf[o:o + 50_000], g.random(50_000))
    s = g.bit_generator.state["state"]
    assert (int(st[0]) << 64 | int(st[1])) == s["state"] and (int(st[2]) << 64 | int(st[3])) == s["inc"]


def test_batch_rng_draws_equal_the_calls():
    """BatchRNG.draws serves what the calls would, in order, and leaves the streams where they would."""
    rng = np.random.default_rng(5)
    for _ in range(60):
        R, chunk = int(rng.integers(1, 4)), int(rng.integers(5, 200))
        plan = [(int(rng.integers(0, 2)), int(rng.integers(0, 80))) for _ in range(int(rng.integers(1, 30)))]
        a, b = BatchRNG(range(R), chunk=chunk), BatchRNG(range(R), chunk=chunk)
        a.standard_normal((7,)), b.standard_normal((7,))
        ref = [[], []]
        for kind, c in plan:
            ref[kind].append((a.standard_normal((c,)) if kind == 0 else a.random((c,))).copy())
        served = b.draws(plan)
        for kind, (arr, off) in enumerate(served):
            want = np.concatenate(ref[kind], axis=1) if ref[kind] else np.empty((R, 0))
            np.testing.assert_array_equal(arr[:, off:off + want.shape[1]], want)
        del served, arr
        np.testing.assert_array_equal(a.standard_normal((50,)), b.standard_normal((50,)))
        np.testing.assert_array_equal(a.random((50,)), b.random((50,)))


def test_pairwise_sum_and_weighted_moments():
    """pairwise_sum equals np.sum bit for bit (every branch of NumPy's pairwise scheme); the weighted
    moments of points stored as columns equal the NumPy formulas."""
    from paperkit.filters import compiled_linalg as cl
    rng = np.random.default_rng(7)
    for n in (0, 1, 7, 8, 9, 127, 128, 129, 600, 1031, 100_000):
        a = rng.random(n + 3) ** 5
        assert cl.pairwise_sum(a, 3, n) == a[3:].sum()
    X, w = rng.normal(size=(6, 300)), rng.random(300)
    w /= w.sum()
    m, P, D = np.empty(6), np.empty((6, 6)), np.empty((6, 300))
    cl.weighted_moments(X, w, 6, m, P, D)
    np.testing.assert_allclose(m, X @ w, rtol=1e-13)
    np.testing.assert_allclose(P, ((X - m[:, None]) * w) @ (X - m[:, None]).T, rtol=1e-12, atol=1e-15)
    m3 = np.empty(3)
    cl.weighted_mean(X, w, 3, m3)
    np.testing.assert_allclose(m3, m[:3], rtol=1e-14)


def test_tria_into_equals_tria():
    """tria_into (Householder, in place) gives linalg.tria's factor: random, badly scaled, with zero
    columns and a zero row."""
    from paperkit.filters import compiled_linalg as cl
    from paperkit.filters import linalg
    rng = np.random.default_rng(11)
    for n, m in ((6, 24), (3, 18), (6, 21), (6, 12), (6, 6), (1, 3)):
        for t in range(12):
            M = rng.normal(size=(n, m)) * rng.uniform(1e-4, 10, size=(n, 1))
            if t % 4 == 1:
                M[:, -3:] = 0.0
            if t % 4 == 2:
                M[0] = 0.0
            S = np.empty((n, n))
            cl.tria_into(M.copy(), S)
            ref = linalg.tria(M)
            np.testing.assert_allclose(S, ref, rtol=0, atol=1e-13 * np.abs(ref).max())


#: options of the Gaussian kernels beyond the defaults that test_compiled_equals_numpy covers
KERNEL_OPTIONS = [("cdkf", dict(h=1.2)), ("cdkf", dict(h=2.5)), ("srcdkf", dict(h=1.2)), ("srcdkf", dict(h=2.5))] + [
    (name, opts) for name in ("dd1", "dd2")
    for opts in (dict(factor="lower"), dict(linear_measurement=False),
                 dict(linear_measurement=False, factor="lower", h=2.0))]


@pytest.mark.parametrize("name, opts", KERNEL_OPTIONS,
                         ids=[f"{n}-" + ",".join(f"{k}={v}" for k, v in o.items()) for n, o in KERNEL_OPTIONS])
def test_kernel_options_equal_numpy(data, name, opts):
    """Each option of a Gaussian kernel, gated and not: the same numbers as the NumPy filter."""
    sim, y = data
    for gate in (False, True):
        a, b = (pk.make_filter(name, MODEL, gate=gate, backend=be, **opts).run(y, sim.u, horizons=(1, 4, 8))
                for be in ("numpy", "numba"))
        for what in ("x", "P", "nis"):
            _close(getattr(a, what), getattr(b, what), f"{what} (gate={gate})")
        for h in (1, 4, 8):
            _close(a.pred[h], b.pred[h], f"pred[{h}] (gate={gate})")
        np.testing.assert_array_equal(a.rejected, b.rejected)
        np.testing.assert_array_equal(a.resets, b.resets)


def _elementwise(fn):
    """fn applied to every element of a float array in compiled code, as the kernels call it
    (error_model='numpy', as theirs: a division check would not vectorize)."""
    numba = pytest.importorskip("numba")

    @numba.njit(error_model="numpy")
    def apply(x, out):
        for i in range(x.shape[0]):
            out[i] = fn(x[i])

    def call(x):
        out = np.empty_like(x)
        apply(x, out)
        return out
    return call


def test_polynomial_exp():
    """The mixture kernels' vectorizable exp is within 1 ulp of libm's over the whole range (2 ulp is
    its documented bound; 1 is what it reaches), one unit of the last place where the result is
    subnormal, and exact at the points the kernels rely on: exp(0) = 1 (the largest mixture term),
    0 at −inf and below the subnormals, inf above the overflow, NaN kept. A lost term of the
    polynomial fails the first check (the last, r¹³/13!, by 2 ulp; a lower one by far more)."""
    from paperkit.filters import compiled_particle as cp
    rng = np.random.default_rng(9)
    x = np.concatenate([rng.uniform(-745, 709.7, 200_000), rng.uniform(-40, 5, 100_000),
                        rng.uniform(-1e-3, 1e-3, 10_000), np.arange(-1074, 1024) * np.log(2)])

    exp_all = _elementwise(cp.exp_poly)
    got = exp_all(x)
    ref = np.array([math.exp(v) for v in x])
    normal = ref >= np.finfo(float).tiny
    assert np.max(np.abs(got[normal] - ref[normal]) / np.spacing(ref[normal])) <= 1.0
    assert np.max(np.abs(got[~normal] - ref[~normal])) <= 5e-324
    special = np.array([0.0, -0.0, -np.inf, -745.2, -800.0, 709.8, 800.0, np.inf, np.nan])
    np.testing.assert_array_equal(exp_all(special), [1.0, 1.0, 0.0, 0.0, 0.0, np.inf, np.inf, np.inf, np.nan])


def test_polynomial_log():
    """The mixture kernels' vectorizable log is within 1 ulp of libm's from the subnormals to the
    largest float (the sums it takes in the kernels lie in [1, G + 1]), and −inf at 0, NaN below 0
    and at NaN, inf at inf. A lost low-order term of its series fails the first check."""
    from paperkit.filters import compiled_particle as cp
    rng = np.random.default_rng(10)
    x = np.concatenate([np.exp(rng.uniform(-744, 709, 200_000)), rng.uniform(1, 4, 100_000),
                        1 + rng.uniform(-1e-6, 1e-6, 10_000), [5e-324, 1e-310, np.finfo(float).tiny, np.sqrt(2),
                                                               np.finfo(float).max]])

    log_all = _elementwise(cp.log_poly)
    got = log_all(x)
    ref = np.array([math.log(v) for v in x])
    nz = ref != 0.0
    assert np.max(np.abs(got[nz] - ref[nz]) / np.spacing(np.abs(ref[nz]))) <= 1.0
    assert np.all(got[~nz] == 0.0)
    special = np.array([0.0, -0.0, -1.0, -np.inf, np.nan, np.inf])
    np.testing.assert_array_equal(log_all(special), [-np.inf, -np.inf, np.nan, np.nan, np.nan, np.inf])


def test_pf_polynomial_trig():
    """The PF's vectorizable sin/cos are within 3 ulp of libm's where they are used (|x| < TRIG_LIMIT),
    and a cloud beyond it takes libm's: the same numbers as the NumPy PF."""
    from paperkit.filters import compiled_particle as cp
    numba = pytest.importorskip("numba")
    rng = np.random.default_rng(8)
    x = np.concatenate([rng.uniform(-1, 1, 20_000), rng.uniform(-50, 50, 20_000),
                        rng.uniform(-cp.TRIG_LIMIT, cp.TRIG_LIMIT, 20_000), np.arange(-64, 65) * np.pi / 4])
    @numba.njit
    def trig(x, s, c):
        for i in range(x.shape[0]):
            s[i] = cp.sin_poly(x[i])
            c[i] = cp.cos_poly(x[i])

    s, c = np.empty_like(x), np.empty_like(x)
    trig(x, s, c)
    for got, ref in ((s, np.sin(x)), (c, np.cos(x))):
        ulp = np.spacing(np.maximum(np.abs(ref), 1e-300))
        assert np.max(np.abs(got - ref) / ulp) <= 3.0
    sim = pk.simulate(MODEL, 3, runs=2, seed=2, steps=40)
    x0 = MODEL.x0(sim.y[:, 0])
    x0[1, 2] += 2 * cp.TRIG_LIMIT                  # run 1's cloud: libm's sin/cos
    a, b = (pk.make_filter("pf", MODEL, backend=be, particles=50).run(
        sim.y, sim.u, horizons=(2,), x0=x0, rng=BatchRNG([spawn_streams(1, r) for r in range(2)]))
        for be in ("numpy", "numba"))
    for r in range(2):
        _close(a.x[r], b.x[r], f"x run {r}")
        _close(a.pred[2][r], b.pred[2][r], f"pred run {r}")


@pytest.mark.parametrize("name", ["ekf", "dd1"])
@pytest.mark.parametrize("ahead", ["hold", "zero"])
def test_f_iterated_kernel_equals_numpy_on_the_batched_predictions(data, name, ahead):
    """The compiled f iterated (the EKF's and DD1's h-step means, batched over every step at once when
    run() predicts with ahead_inputs other than 'known', states (R, K, n)) gives the NumPy f's
    predictions. Would catch a wrong reshape of the (R, K) batch or of the inputs."""
    sim, y = data
    out = {}
    for backend in ("numpy", "numba"):
        flt = pk.make_filter(name, MODEL, gate=True, **_opts(name))
        flt.backend = backend
        out[backend] = flt.run(y, sim.u, horizons=(1, 4, 8), ahead_inputs=ahead)
    for h in (1, 4, 8):
        np.testing.assert_allclose(out["numba"].pred[h], out["numpy"].pred[h], rtol=1e-12, atol=1e-12, equal_nan=True)
        assert np.isfinite(out["numba"].pred[h]).any()


def test_logaddexp_equals_numpy():
    """The kernels' logaddexp equals np.logaddexp bit for bit, both orders of its arguments: pairs far
    apart (45 and more), near zero, equal pairs, ±inf and NaN."""
    from paperkit.filters import compiled
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-300, 60, 3000), rng.uniform(-2e-3, 2e-3, 500), [0.0, -0.0, 1e-3, np.inf, -np.inf,
                                                                                     np.nan, -228.0]])
    y = np.concatenate([rng.uniform(-300, 60, 3000), np.full(500, np.log(1e-99)), [np.log(1e-99)] * 6 + [-228.0]])
    y[:200] = x[:200] - 45.0 + rng.uniform(-1e-9, 1e-9, 200)      # at the short cut's edge
    for a, b in ((x, y), (y, x)):
        got = np.array([compiled.logaddexp(float(p), float(q)) for p, q in zip(a, b)])
        with np.errstate(invalid="ignore"):                              # NumPy's own warning at inf, NaN
            ref = np.logaddexp(a, b)
        np.testing.assert_array_equal(got.view(np.int64)[~np.isnan(ref)], ref.view(np.int64)[~np.isnan(ref)])
        np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
