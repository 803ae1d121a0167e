"""Property-based tests (hypothesis): the numerical building blocks on generated inputs.

Every test runs a fixed, derandomized set of examples (no example database), so a CI run is the
same as a local one; ``max_examples`` keeps the whole file within a few seconds.
"""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp
from hypothesis import HealthCheck, given, settings, strategies as st
from hypothesis.extra.numpy import arrays

import paperkit as pk
from paperkit.filters import compiled
from paperkit.filters.linalg import cholupdate, inv_small, tria, wrap_angle
from paperkit.filters.resampling import SCHEMES, resample
from paperkit.generated import omni_robot as gen
from paperkit.params import RobotParams
from paperkit.symbolic.derivation import INPUT, PARAMETER_SYMBOLS, STATE, derive


def fixed(max_examples: int):
    """Deterministic settings: derandomized examples, no database, no deadline (CI machines vary)."""
    return settings(max_examples=max_examples, derandomize=True, database=None, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _floats(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def factor_and_vectors(draw, max_n=6, max_k=4):
    """(S, W): a batch of lower Cholesky factors of P = A Aᵀ + ½I and update vectors W (B, n, k)."""
    B = draw(st.integers(1, 3))
    n = draw(st.integers(1, max_n))
    k = draw(st.integers(1, max_k))
    A = draw(arrays(float, (B, n, n), elements=_floats(-2, 2)))
    W = draw(arrays(float, (B, n, k), elements=_floats(-2, 2)))
    S = np.linalg.cholesky(A @ np.swapaxes(A, -1, -2) + 0.5 * np.eye(n))
    return S, W


def _is_lower_nonneg(S):
    return np.all(np.triu(S, 1) == 0) and np.all(np.diagonal(S, axis1=-2, axis2=-1) >= 0)


# ---- Cholesky update, downdate and triangularization ----------------------------------------------
@fixed(60)
@given(factor_and_vectors(), st.booleans())
def test_cholupdate_update_equals_cholesky_of_the_sum(SW, as_vector):
    """cholupdate(S, W, +1) is the lower Cholesky factor of S Sᵀ + W Wᵀ (np.linalg.cholesky), for one
    vector (the Givens path, also given as a (…, n) vector) or several (the QR path)."""
    S, W = SW
    if as_vector:
        W = W[..., 0]
    Wm = W[..., None] if as_vector else W
    want = np.linalg.cholesky(S @ np.swapaxes(S, -1, -2) + Wm @ np.swapaxes(Wm, -1, -2))
    got, ok = cholupdate(S, W, +1)
    assert ok.all() and _is_lower_nonneg(got)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)


@fixed(60)
@given(factor_and_vectors(), _floats(0.0, 0.9))
def test_cholupdate_downdate_equals_cholesky_of_the_difference(SW, scale):
    """cholupdate(S, W, −1) with W = S V, ‖V‖₂ ≤ 0.9 (so S Sᵀ − W Wᵀ = S (I − V Vᵀ) Sᵀ stays positive
    definite) is np.linalg.cholesky of the difference, and reports success."""
    S, V = SW
    norm = np.linalg.norm(V, ord=2, axis=(-2, -1))
    V = V * (scale / np.maximum(norm, 1e-300))[:, None, None]
    W = S @ V
    want = np.linalg.cholesky(S @ np.swapaxes(S, -1, -2) - W @ np.swapaxes(W, -1, -2))
    got, ok = cholupdate(S, W, -1)
    assert ok.all() and _is_lower_nonneg(got)
    np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-9)


@fixed(40)
@given(factor_and_vectors(max_k=1), _floats(1.05, 3.0))
def test_cholupdate_failed_downdate_returns_the_input(SW, scale):
    """A downdate that would leave an indefinite matrix (W = S v, ‖v‖ > 1) reports ok = False and
    returns S unchanged for that batch element."""
    S, v = SW
    v = v[..., 0]
    nv = np.linalg.norm(v, axis=-1, keepdims=True)
    v = np.where(nv > 1e-3, v / np.maximum(nv, 1e-300), 1.0 / np.sqrt(v.shape[-1])) * scale
    got, ok = cholupdate(S, (S @ v[..., None])[..., 0], -1)
    assert not ok.any()
    np.testing.assert_array_equal(got, S)


@fixed(60)
@given(st.integers(1, 3), st.integers(1, 6), st.integers(0, 8), st.data())
def test_tria_equals_cholesky_of_M_Mt(B, n, extra, data):
    """tria(M) for M (B, n, n + extra) = [A, ½I] is lower triangular with a non-negative diagonal and
    equals np.linalg.cholesky(M Mᵀ)."""
    A = data.draw(arrays(float, (B, n, extra), elements=_floats(-3, 3)))
    M = np.concatenate([A, np.broadcast_to(0.5 * np.eye(n), (B, n, n))], axis=-1)
    S = tria(M)
    assert _is_lower_nonneg(S)
    np.testing.assert_allclose(S, np.linalg.cholesky(M @ np.swapaxes(M, -1, -2)), rtol=1e-10, atol=1e-10)


# ---- angle wrapping -----------------------------------------------------------------------------------
@fixed(300)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_wrap_angle_range_on_any_float(a):
    """wrap_angle(a) lies in (−π, π] for every finite float, is a unchanged where a is already in
    (−π, π], and the compiled kernels' scalar copy (compiled.wrap) gives the same number."""
    r = float(wrap_angle(np.array([a]))[0])
    assert -np.pi < r <= np.pi
    if -np.pi < a <= np.pi:
        assert r == a
    assert compiled.wrap(float(a)) == r


@fixed(300)
@given(_floats(-1e6, 1e6))
def test_wrap_angle_is_congruent_mod_two_pi(a):
    """a − wrap_angle(a) is a whole number of turns, up to the rounding of a + π (|a| ≤ 10⁶)."""
    r = float(wrap_angle(a))
    turns = (a - r) / (2 * np.pi)
    assert abs(turns - round(turns)) * 2 * np.pi <= 8 * np.finfo(float).eps * max(1.0, abs(a))


def test_wrap_angle_boundaries():
    """−π ↦ π, π ↦ π, 3π ↦ π, and −3π ↦ π (the interval is half-open at −π)."""
    got = wrap_angle(np.array([-np.pi, np.pi, 3 * np.pi, -3 * np.pi]))
    np.testing.assert_allclose(got, np.pi, rtol=0, atol=4e-15)
    assert np.all(got > 0)


# ---- the small inverses -------------------------------------------------------------------------------
@fixed(60)
@given(st.integers(1, 40), st.sampled_from([1, 2, 3]), st.data())
def test_small_inverses_equal_lapack(B, p, data):
    """linalg.inv_small (adjugate for p ≤ 3 beyond a handful of matrices, LAPACK
    below) equal np.linalg.inv on diagonally dominant matrices A + 4I, |A_ij| ≤ 1, and M M⁻¹ = I."""
    A = data.draw(arrays(float, (B, p, p), elements=_floats(-1, 1)))
    M = A + 4 * np.eye(p)
    want = np.linalg.inv(M)
    for fn in (inv_small,):
        got = fn(M)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(M @ got, np.broadcast_to(np.eye(p), M.shape), rtol=0, atol=1e-13)


# ---- resampling ---------------------------------------------------------------------------------------
class _Rng:
    """The part of BatchRNG that resampling uses: ``runs`` and ``random(shape)`` of shape (runs, *shape)."""

    def __init__(self, runs, seed):
        self.runs = runs
        self._g = np.random.default_rng(seed)

    def random(self, shape=()):
        return self._g.random((self.runs,) + tuple(np.atleast_1d(shape)))


def _counts(anc, N):
    R = anc.shape[0]
    return np.stack([np.bincount(anc[r], minlength=N) for r in range(R)])


weights = st.lists(st.one_of(st.just(0.0), _floats(1e-6, 1.0)), min_size=1, max_size=25).filter(
    lambda w: sum(w) > 0)


@fixed(80)
@given(weights, st.sampled_from(SCHEMES), st.integers(0, 2**32 - 1))
def test_resampling_offspring_counts(w, scheme, seed):
    """Every scheme returns N sorted ancestors: the offspring counts sum to N, a zero-weight particle
    has none, the residual schemes give at least ⌊N w_i⌋ and systematic ⌊N w_i⌋ or ⌈N w_i⌉."""
    w = np.array(w)[None] / np.sum(w)
    N = w.shape[1]
    anc = resample(np.repeat(w, 3, axis=0), _Rng(3, seed), scheme)
    assert anc.shape == (3, N) and np.all(np.diff(anc, axis=1) >= 0)
    c = _counts(anc, N)
    assert np.all(c.sum(axis=1) == N)
    assert np.all(c[:, w[0] == 0] == 0)
    Nw = N * w
    if scheme.startswith("residual"):
        assert np.all(c >= np.floor(Nw + 1e-9) - 0)
    if scheme == "systematic":
        assert np.all((c >= np.floor(Nw - 1e-9)) & (c <= np.ceil(Nw + 1e-9)))


@fixed(25)
@given(weights, st.sampled_from(SCHEMES))
def test_resampling_is_unbiased(w, scheme):
    """E[c_i] = N w_i: the mean offspring count over M = 2000 independent draws lies within 6 standard
    errors of N w_i, the variance bounded by the multinomial N w_i (1 − w_i) (every scheme here has at
    most that; floored at ¼ so a near-deterministic count does not get a zero tolerance)."""
    w = np.array(w) / np.sum(w)
    N, M = w.size, 2000
    anc = resample(np.broadcast_to(w, (M, N)), _Rng(M, 12345), scheme)
    flat = (anc + N * np.arange(M)[:, None]).ravel()
    mean = np.bincount(flat, minlength=M * N).reshape(M, N).mean(axis=0)
    var = np.maximum(N * w * (1 - w), 0.25)
    assert np.all(np.abs(mean - N * w) <= 6 * np.sqrt(var / M) + 1e-12), (mean, N * w)


# ---- the generated model against sympy ------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _reference():
    """sympy.lambdify of the derivation's f and ∂f/∂x at the default robot parameters."""
    kw = RobotParams().codegen_args()
    d = derive()
    vals = {s: kw[_KW[s.name]] for s in PARAMETER_SYMBOLS}
    args = (list(STATE), list(INPUT))
    return (kw, sp.lambdify(args, d.f.subs(vals), "numpy"), sp.lambdify(args, d.F.subs(vals), "numpy"))


_KW = dict(zip([s.name for s in PARAMETER_SYMBOLS], ["m", "I0", "L", "r", "N", "J0", "K_T", "K_G", "R_a", "b0", "T"]))

states = arrays(float, (3, 6), elements=_floats(-5, 5))
inputs = arrays(float, (3, 3), elements=_floats(-12, 12))


@fixed(40)
@given(states, inputs, _floats(-50, 50))
def test_generated_f_F_and_f_and_F_equal_sympy(x, u, theta):
    """gen.f, gen.F, gen.f_and_F and the robot model's f, F, f_and_F (which the EKF calls) equal the
    lambdified sympy derivation on random states (any heading) and inputs, batched and one by one."""
    x = x.copy()
    x[0, 2] = theta
    kw, ref_f, ref_F = _reference()
    model = pk.omni_robot()
    f_b, F_b = gen.f_and_F(x, u, **kw)
    mf, mF = model.f_and_F(x, u)
    for i in range(x.shape[0]):
        want_f = np.asarray(ref_f(x[i], u[i]), float).reshape(-1)
        want_F = np.asarray(ref_F(x[i], u[i]), float)
        for got_f in (gen.f(x[i], u[i], **kw), f_b[i], mf[i], model.f(x, u)[i]):
            np.testing.assert_allclose(got_f, want_f, rtol=1e-12, atol=1e-12)
        for got_F in (gen.F(x[i], **kw), F_b[i], mF[i], model.F(x, u)[i]):
            np.testing.assert_allclose(got_F, want_F, rtol=1e-12, atol=1e-12)


def test_reference_uses_every_parameter():
    """The sympy reference substitutes every parameter symbol (no free symbol is left in f or F)."""
    kw, _, _ = _reference()
    d = derive()
    vals = {s: kw[_KW[s.name]] for s in PARAMETER_SYMBOLS}
    assert not (d.f.subs(vals).free_symbols | d.F.subs(vals).free_symbols) - set(STATE) - set(INPUT)
