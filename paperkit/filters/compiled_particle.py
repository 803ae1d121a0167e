r"""Compiled kernel of the SIR particle filter (:class:`paperkit.filters.particle.PF`).

The kernel runs the PF's steps on ONE run at a time, particle by particle: the time update
:math:`x^{(i)} = f(x^{(i)}, u) + v^{(i)}`, the moment-matched predictive distribution of every
measured frame (its NIS, and the Improbability Filter when gated), the floored likelihood and the
weights normalized as the NumPy filter does, resampling by any scheme of :mod:`.resampling` when
:math:`N_{eff} <` threshold·N, the weighted mean and covariance, and the h-frame predictions
that propagate the cloud (with process noise when ``predict_noise``).

**Random numbers.** The NumPy filter draws from a :class:`paperkit.rng.BatchRNG`, whose per-run
generators refill their normal and uniform buffers at moments that are part of the stream's
definition; the kernel must consume exactly the same draws in the same order (initialize's normals,
then per step the time update's normals, the resampler's uniforms — drawn at every step, resampled
or not —, and the horizon predictions' normals: :func:`plan`). It draws them itself
(:mod:`.compiled_random`: NumPy's PCG64 and ziggurat, and the BatchRNG's buffers replayed), since
NumPy's ``standard_normal`` alone costs more than the rest of a compiled step. Where the
generators are not PCG64 (or ``GENERATE`` is False) the same calls are made from Python instead,
a block of steps at a time (:meth:`BatchRNG.draws`), and the numbers handed to the kernel. Either
way the results agree with the NumPy filter to rounding, and the BatchRNG ends where the NumPy
filter leaves it (``tests/test_compiled.py``).

**Numerics.** The cloud is component-major (n, N) per run, as in the NumPy filter. The sums that
decide the resampling (the weights' normalizer, N_eff, the resampler's renormalization) use NumPy's
pairwise summation (:func:`.compiled_linalg.pairwise_sum`), so they are bit-equal to the
reference; the weighted means and covariances are SIMD sums (the reference's are BLAS products).
"""

from __future__ import annotations

import math
import types

import numpy as np

from ..generated import omni_robot_scalar as gen
from . import compiled
from .compiled import _jit, inv3, kernel_outputs, kernel_result, logaddexp, quad3, wrap
from .compiled_linalg import pairwise_sum, weighted_mean, weighted_moments
from .compiled_random import TABLES, jit_inline, streams, unserved
from .compiled_random import take_or_serve as _take

__all__ = ["SCHEMES", "plan", "pf_block", "pf_ahead", "run", "advance", "ahead", "draw_blocks", "exp_poly", "log_poly",
           "sin_poly", "cos_poly"]

#: resampling schemes the kernel implements (code passed to the kernel = position here)
SCHEMES = ("residual", "stratified", "systematic", "multinomial", "residual_multinomial")

#: True: the kernel draws the BatchRNG's numbers itself (compiled_random), when its generators are
#: PCG64; False: they are served from Python (BatchRNG.draws), BLOCK_DRAWS (runs × numbers) per call
GENERATE = TABLES
BLOCK_DRAWS = 1 << 17

_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI

#: f on one particle, inlined into the particle loops (a call would update the reference counts of
#: its array arguments, atomically, per particle); the kernel passes the parameters as a tuple, so
#: their subexpressions are computed once per loop rather than per particle
f_into = jit_inline(gen.f_into)

# sin and cos as polynomials on x − kπ/2 (Cody–Waite reduction with π/2 in three parts, P1 and P2
# of 33 bits so that k·P1, k·P2 are exact for |k| < 2²⁰; Taylor to x¹⁷/x¹⁸ on |r| ≤ π/4, whose
# remainder is < 1e-19): within 2 ulp of the correctly rounded values for |x| < TRIG_LIMIT, and
# branch-free, so a loop over particles that calls them vectorizes (libm's do not: no vector
# library). Points beyond TRIG_LIMIT (or not finite) are recomputed with libm's.
TRIG_LIMIT = 1e5
_TWO_OVER_PI = 0.6366197723675814
_P1, _P2, _P3 = 1.5707963267341256, 6.077100506303966e-11, 2.0222662487959506e-21
_S = tuple((-1) ** i / math.factorial(2 * i + 1) for i in range(1, 9))
_C = tuple((-1) ** i / math.factorial(2 * i) for i in range(2, 10))


@jit_inline
def _trig_parts(x):
    """(sin r, cos r, quadrant) for x = kπ/2 + r."""
    k = np.rint(x * _TWO_OVER_PI)
    r = ((x - k * _P1) - k * _P2) - k * _P3
    z = r * r
    s = _S[6] + z * _S[7]
    c = _C[6] + z * _C[7]
    for j in range(5, -1, -1):
        s = _S[j] + z * s
        c = _C[j] + z * c
    return r + r * z * s, (1.0 - 0.5 * z) + z * z * c, np.int64(k) & 3


@jit_inline
def sin_poly(x):
    """sin(x) for |x| < TRIG_LIMIT, vectorizable (see above)."""
    s, c, q = _trig_parts(x)
    v = c if q & 1 else s
    return -v if q & 2 else v


@jit_inline
def cos_poly(x):
    """cos(x) for |x| < TRIG_LIMIT, vectorizable (see above)."""
    s, c, q = _trig_parts(x)
    v = s if q & 1 else c
    return -v if (q + 1) & 2 else v


# exp as 2^k · exp(r), r = x − k ln 2 (Cody–Waite, ln 2 in two parts whose first has 21 trailing
# zero bits, so k·LN2_HI is exact), exp(r) by Taylor to r¹³ on |r| ≤ ln 2 / 2 (remainder < 5e-18)
# and 2^k applied as two powers of two built from their bits (k down to −1075 stays exact until
# the result is subnormal): within 2 ulp of the correctly rounded value, exp(0) = 1 exactly, 0
# below −745.2, inf above 709.8, NaN kept; branch-free, so a loop that calls it vectorizes (libm's
# exp does not, and took a third of the GMSPPF kernel's time).
_LOG2E = 1.4426950408889634
_LN2_HI, _LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10
_E = tuple(1.0 / math.factorial(j) for j in range(14))

if compiled.AVAILABLE:
    from llvmlite import ir
    from numba import types as nbtypes
    from numba.extending import intrinsic

    @intrinsic
    def _pow2(typingctx, k):
        """2.0**k for an int64 −1022 ≤ k ≤ 1023, from its exponent bits."""
        def codegen(context, builder, signature, args):
            bits = builder.shl(builder.add(args[0], ir.Constant(ir.IntType(64), 1023)),
                               ir.Constant(ir.IntType(64), 52))
            return builder.bitcast(bits, ir.DoubleType())
        return nbtypes.float64(nbtypes.int64), codegen

    @intrinsic
    def _as_int(typingctx, x):
        """The bits of a float64 as an int64."""
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], ir.IntType(64))
        return nbtypes.int64(nbtypes.float64), codegen

    @intrinsic
    def _as_float(typingctx, i):
        """The float64 whose bits are the int64 i."""
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], ir.DoubleType())
        return nbtypes.float64(nbtypes.int64), codegen
else:                                  # pragma: no cover - the kernels need numba
    def _pow2(k):
        return math.ldexp(1.0, int(k))

    def _as_int(x):
        return int(np.float64(x).view(np.int64))

    def _as_float(i):
        return float(np.int64(i).view(np.float64))


@jit_inline
def exp_poly(x):
    """exp(x), vectorizable (see above)."""
    xc = min(max(x, -746.0), 710.0)
    k = np.rint(xc * _LOG2E)
    r = (xc - k * _LN2_HI) - k * _LN2_LO
    p = _E[12] + r * _E[13]
    p = _E[11] + r * p
    p = _E[10] + r * p
    p = _E[9] + r * p
    p = _E[8] + r * p
    p = _E[7] + r * p
    p = _E[6] + r * p
    p = _E[5] + r * p
    p = _E[4] + r * p
    p = _E[3] + r * p
    p = _E[2] + r * p
    p = 1.0 + r * p
    p = 1.0 + r * p
    ki = np.int64(k)
    k1 = ki >> 1
    v = p * _pow2(k1) * _pow2(ki - k1)
    return v if x == x else x


# log as k ln 2 + log(1 + f), 1 + f the significand in [√½, √2) (from the bits; a subnormal x is
# scaled by 2⁵² first), log(1 + f) = f − (f²/2 − s (f²/2 + R)) with s = f / (2 + f) and
# R = Σ_j 2 s^(2j) / (2j + 1), j = 1 … 10 (fdlibm's form: f is exact and carries the result; the
# series' remainder is < 1e-18 of it): within 1 ulp of libm's, −inf at 0, NaN below 0 and at NaN,
# inf at inf; branch-free like exp_poly.
_SQRT2 = 1.4142135623730951
_L = tuple(2.0 / (2 * j + 1) for j in range(11))
_MANT = 0x000FFFFFFFFFFFFF
_ONE_BITS = 0x3FF0000000000000


@jit_inline
def log_poly(x):
    """log(x), vectorizable (see above)."""
    sub = x < 2.2250738585072014e-308
    xs = x * 4503599627370496.0 if sub else x
    b = _as_int(xs)
    k = ((b >> 52) & 0x7FF) - (1075 if sub else 1023)
    m = _as_float((b & _MANT) | _ONE_BITS)
    big = m > _SQRT2
    m = m * 0.5 if big else m
    k = k + 1 if big else k
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    R = _L[9] + z * _L[10]
    R = _L[8] + z * R
    R = _L[7] + z * R
    R = _L[6] + z * R
    R = _L[5] + z * R
    R = _L[4] + z * R
    R = _L[3] + z * R
    R = _L[2] + z * R
    R = _L[1] + z * R
    R = z * R
    hfsq = 0.5 * f * f
    dk = float(k)
    v = dk * _LN2_HI - ((hfsq - (s * (hfsq + R) + dk * _LN2_LO)) - f)
    if x == 0.0:
        v = -np.inf
    if not x >= 0.0:
        v = np.nan
    if x == np.inf:
        v = x
    return v


def _with_poly_trig(fn):
    """The generated function ``fn`` with its sin and cos bound to sin_poly and cos_poly."""
    names = dict(fn.__globals__, sin=sin_poly, cos=cos_poly)
    return types.FunctionType(fn.__code__, names, fn.__name__, fn.__defaults__, fn.__closure__)


#: f on the columns of a cloud (n, N) in one vectorized loop; only after _f_cloud's fix-up (heading)
_f_cols = jit_inline(_with_poly_trig(gen.f_cols_into))


@_jit(refcount=False)
def _f_cloud(X, u, p, x, tmp, out):
    """out[:, i] = f(X[:, i], u) for the cloud (n, N), vectorized; the particles whose heading the
    polynomial sin/cos do not cover are recomputed with libm's. A function of its own, called once per
    cloud: inlined into a large kernel (pf_block) its loop compiled scalar, a third of the speed."""
    n, N = X.shape
    _f_cols(X, u, p, out)
    for i in range(N):
        if not abs(X[2, i]) < TRIG_LIMIT:
            for j in range(n):
                x[j] = X[j, i]
            f_into(x, u, p, tmp)
            for j in range(n):
                out[j, i] = tmp[j]


def plan(k0, k1, N, n, K, H, predict_noise, scheme):
    """The BatchRNG calls of the PF's steps k0 … k1−1 as ``(kind, count)`` (0 normals, 1 uniforms)."""
    calls = []
    nu = 1 if scheme == "systematic" else N
    for k in range(k0, k1):
        calls.append((0, N * n))                  # initialize (k = 0) or the time update
        if k:
            calls.append((1, nu))                 # the resampler, at every step
        if H and predict_noise:
            calls.extend([(0, N * n)] * (min(k + H, K - 1) - k))
    return calls


@_jit(refcount=False)
def _propagate(X, u, p, LqT, qdiag, ns, off, x, tmp, out):
    """out[:, i] = f(X[:, i], u) + the noise of the normals ε = ns[off + i·n + j] (ε @ chol(Q)ᵀ;
    ε_j σ_j when Q is diagonal), as PF._propagate; the cloud is component-major (n, N)."""
    n, N = X.shape
    _f_cloud(X, u, p, x, tmp, out)
    if qdiag:
        for j in range(n):
            sj = LqT[j, j]
            for i in range(N):
                out[j, i] += sj * ns[off + i * n + j]
    else:
        for i in range(N):
            o = off + i * n
            for j in range(n):
                s = 0.0
                for q in range(n):
                    s += ns[o + q] * LqT[q, j]
                out[j, i] += s


@jit_inline
def _add_drawn(C, us, uo, m, counts):
    """counts[i] += #{j < m : C[i−1] ≤ us[uo + j] < C[i]}: the ancestors of m i.i.d. positions in the
    cumulative weights C (resampling._merge_ancestors: #{i : C_i ≤ u}, found by bisection)."""
    N = C.shape[0]
    for j in range(m):
        v = us[uo + j]
        lo, hi = 0, N
        while lo < hi:
            mid = (lo + hi) >> 1
            if C[mid] <= v:
                lo = mid + 1
            else:
                hi = mid
        if lo < N:
            counts[lo] += 1


@jit_inline
def _move_ahead(src, uj, p, LqT, qdiag, predict_noise, gen, ns, npos, nend, nN, chunk, sr, x, tmp, dst):
    """dst = the cloud src one frame ahead with the input uj: f plus the process noise of the next N·n
    normals with ``predict_noise`` (drawn or served, :func:`_take`), else f alone; returns (npos, nend)."""
    if predict_noise:
        on, npos, nend = _take(gen, ns, npos, nend, nN, chunk, sr, True)
        _propagate(src, uj, p, LqT, qdiag, ns, on, x, tmp, dst)
    else:
        _f_cloud(src, uj, p, x, tmp, dst)
    return npos, nend


@_jit(refcount=False)
def _counts(w, us, uo, scheme, counts, c):
    """Offspring counts of resampling.ancestors_flat (SCHEMES[scheme]) for the normalized weights w
    (renormalized here, as there) and the uniforms us[uo:]."""
    N = w.shape[0]
    tot = pairwise_sum(w, 0, N)
    if scheme == 0 or scheme == 4:                    # residual: stratified or multinomial remainder
        m = N
        for i in range(N):
            nw = N * (w[i] if tot == 1.0 else w[i] / tot)     # (w / 1.0 is w: skip the division)
            b = np.floor(nw)
            counts[i] = int(b)
            c[i] = nw - b
            m -= counts[i]
        if m > 0:
            acc = 0.0
            for i in range(N):
                acc += c[i]
                c[i] = acc
            last = c[N - 1] if c[N - 1] > 0 else 1.0
            if scheme == 4:
                for i in range(N):
                    c[i] = c[i] / last
                _add_drawn(c, us, uo, m, counts)
                return
            F0 = 0
            mf = float(m)
            for i in range(N):
                a = mf * (c[i] / last)
                k = int(a)
                F = k
                if k < m and us[uo + k] < a - k:
                    F += 1
                counts[i] += F - F0
                F0 = F
    else:
        acc = 0.0
        for i in range(N):
            acc += w[i] if tot == 1.0 else w[i] / tot
            c[i] = acc
        last = c[N - 1] if c[N - 1] > 0 else 1.0
        if scheme == 3:                               # multinomial: N i.i.d. positions
            for i in range(N):
                c[i] = c[i] / last
                counts[i] = 0
            _add_drawn(c, us, uo, N, counts)
            return
        F0 = 0
        for i in range(N):
            a = N * (c[i] / last)
            if scheme == 1:                           # stratified
                k = int(a)
                F = k
                if k < N and us[uo + k] < a - k:
                    F += 1
            else:                                     # systematic: ⌈N C_i − U⌉ clipped to [0, N]
                F = int(min(max(np.ceil(a - us[uo]), 0.0), float(N)))
            counts[i] = F - F0
            F0 = F


@_jit
def pf_block(k0, k1, y, u, x0, p, L0T, LqT, qdiag, Linv, lconst, floor, log_floor, thr, scheme, gate, tau,
             Rm, hs, predict_noise, gen, st, nleft, uleft, chunk, nb, noff, ub, uoff, X, logw, w, xs, Ps,
             store_P, pred, rejected, nis):
    """Steps k0 … k1−1 of the PF on every run (k = 0: initialize from x0 (R, n)). The cloud X
    (R, n, N) (component-major, as the NumPy PF), its log-weights and weights (R, N) carry the state
    between blocks. The random numbers: with ``gen``, drawn here from the runs' PCG64 states st
    (R, 4) and buffers whose unserved numbers are nleft, uleft (R, ·) (BatchRNG.export_pcg64;
    returns the buffers' unserved numbers afterwards, st updated); else served from Python,
    nb[r, noff:] and ub[r, uoff:] in :func:`plan` order (returns empty arrays). Writes xs (R, K, n),
    Ps (R, K, n, n) if store_P, pred (len(hs), R, K, n), rejected and nis (R, K)."""
    R, K, _ = y.shape
    n, N = X.shape[1], X.shape[2]
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
    logN = math.log(N)
    invN = 1.0 / N
    nN = N * n
    nU = 1 if scheme == 2 else N
    x = np.empty(n)
    tmp = np.empty(n)
    m = np.empty(n)
    D = np.empty((n, N))
    Xc0 = np.empty((n, N))
    Xc1 = np.empty((n, N))
    Xa = np.empty((n, N))
    Xb = np.empty((n, N))
    logl = np.empty(N)
    e = np.empty(N)
    ww = np.empty(N)
    c = np.empty(N)
    counts = np.empty(N, np.int64)
    anc = np.empty(N, np.int64)
    S = np.empty((3, 3))
    Si = np.empty((3, 3))
    nu = np.empty(3)
    P = np.empty((n, n))
    L00, L01, L02 = Linv[0, 0], Linv[0, 1], Linv[0, 2]
    L10, L11, L12 = Linv[1, 0], Linv[1, 1], Linv[1, 2]
    L20, L21, L22 = Linv[2, 0], Linv[2, 1], Linv[2, 2]
    n00, n01, n02 = L00 != 0.0, L01 != 0.0, L02 != 0.0
    n10, n11, n12 = L10 != 0.0, L11 != 0.0, L12 != 0.0
    n20, n21, n22 = L20 != 0.0, L21 != 0.0, L22 != 0.0
    nbuf = np.empty(max(nleft.shape[1], nN - 1 + max(chunk, nN)) if gen else 0)
    ubuf = np.empty(max(uleft.shape[1], nU - 1 + max(chunk, nU)) if gen else 0)
    nout = np.empty((0, 0))
    uout = np.empty((0, 0))
    for r in range(R):
        Xr = Xc0                       # the cloud, in one of two buffers (no update in place)
        Xr[:, :] = X[r]
        lw = logw[r]
        wr = w[r]
        ns, us, sr, npos, nend, upos, uend = streams(gen, r, st, nleft, uleft, nbuf, ubuf, nb, noff, ub, uoff)
        for k in range(k0, k1):
            if k == 0:
                on, npos, nend = _take(gen, ns, npos, nend, nN, chunk, sr, True)
                for i in range(N):
                    o = on + i * n
                    for j in range(n):
                        s = 0.0
                        for q in range(n):
                            s += ns[o + q] * L0T[q, j]
                        Xr[j, i] = x0[r, j] + s
                lw[:] = -logN
                wr[:] = invN
            else:
                # time update
                on, npos, nend = _take(gen, ns, npos, nend, nN, chunk, sr, True)
                Xo = Xc1 if Xr is Xc0 else Xc0
                _propagate(Xr, u[r, k - 1], p, LqT, qdiag, ns, on, x, tmp, Xo)
                Xr = Xo
                uo, upos, uend = _take(gen, us, upos, uend, nU, chunk, sr, False)   # drawn at every step
                yk = y[r, k]
                have = math.isfinite(yk[0]) and math.isfinite(yk[1]) and math.isfinite(yk[2])
                accept = have
                if have:
                    # the NIS (and the gate's d²): y_hat = Σ w h(x), S = Σ w (h − y_hat)(h − y_hat)ᵀ + R,
                    # ν wrapped, d² = νᵀS⁻¹ν
                    weighted_moments(Xr, wr, 3, m, S, D)
                    for a in range(3):
                        for b in range(3):
                            S[a, b] += Rm[a, b]
                        nu[a] = yk[a] - m[a]
                    nu[2] = wrap(nu[2])
                    inv3(S, Si)
                    d2 = quad3(Si, nu)
                    nis[r, k] = d2
                    if gate and not d2 <= tau:
                        accept = False
                        rejected[r, k] = True
                if accept:
                    # log N(wrap(y − Hx); 0, R) as PF._log_likelihood, shifted and normalized as correct()
                    cmax = -np.inf
                    y0, y1, y2 = yk[0], yk[1], yk[2]
                    for i in range(N):
                        d0 = y0 - Xr[0, i]
                        d1 = y1 - Xr[1, i]
                        d2 = y2 - Xr[2, i]
                        d2 -= _TWO_PI * np.rint(d2 * _INV_TWO_PI)
                        # z = L⁻¹ d over the nonzero entries (0 + t = t: the sums NumPy forms)
                        z0 = 0.0
                        z1 = 0.0
                        z2 = 0.0
                        if n00:
                            z0 += L00 * d0
                        if n01:
                            z0 += L01 * d1
                        if n02:
                            z0 += L02 * d2
                        if n10:
                            z1 += L10 * d0
                        if n11:
                            z1 += L11 * d1
                        if n12:
                            z1 += L12 * d2
                        if n20:
                            z2 += L20 * d0
                        if n21:
                            z2 += L21 * d1
                        if n22:
                            z2 += L22 * d2
                        q = z0 * z0
                        q += z1 * z1
                        q += z2 * z2
                        q *= -0.5
                        q += lconst
                        logl[i] = q
                    for i in range(N):                    # the shift, apart, so that the loop above vectorizes
                        ai = lw[i] + logl[i]
                        if floor:
                            bi = lw[i] + log_floor
                            if not ai >= bi:
                                ai = bi if ai == ai else ai       # np.maximum: NaN wins
                        if ai > cmax or ai != ai:
                            cmax = ai if cmax == cmax else cmax   # max: NaN wins
                    if not math.isfinite(cmax):
                        cmax = 0.0
                    if floor:                             # branch-free loops of exp_poly: they vectorize
                        for i in range(N):
                            e[i] = exp_poly(lw[i] + logl[i] - cmax) + exp_poly(lw[i] + log_floor - cmax)
                    else:
                        for i in range(N):
                            e[i] = exp_poly(lw[i] + logl[i] - cmax)
                    s = pairwise_sum(e, 0, N)
                    alive = s > 0
                    for i in range(N):
                        wi = e[i] / s if alive else invN
                        e[i] = wi                         # the new weights, in e until kept
                        ww[i] = wi * wi
                    neff = 1.0 / pairwise_sum(ww, 0, N)
                    if neff < thr:
                        _counts(e, us, uo, scheme, counts, c)
                        j = 0
                        for i in range(N):                # ancestors in order (np.repeat)
                            for t in range(counts[i]):
                                anc[j] = i
                                j += 1
                        Xo = Xc1 if Xr is Xc0 else Xc0
                        for a in range(n):
                            for j in range(N):
                                Xo[a, j] = Xr[a, anc[j]]
                        Xr = Xo
                        lw[:] = -logN
                        wr[:] = invN
                    else:
                        dlog = cmax + math.log(s if alive else 1.0)
                        for i in range(N):
                            if alive:
                                li = logl[i]
                                if floor:
                                    li = logaddexp(li, log_floor)
                                lw[i] = lw[i] + li - dlog
                            else:
                                lw[i] = -logN
                            wr[i] = e[i]
            # record: the weighted mean and covariance, then the h-frame predictions
            if store_P:
                weighted_moments(Xr, wr, n, m, P, D)
                Ps[r, k] = P
            else:
                weighted_mean(Xr, wr, n, m)
            xs[r, k] = m
            if H:
                nh = min(k + H, K - 1) - k
                src = Xr
                for jh in range(1, nh + 1):
                    dst = Xa if jh % 2 == 1 else Xb
                    npos, nend = _move_ahead(src, u[r, k + jh - 1], p, LqT, qdiag, predict_noise, gen, ns, npos, nend,
                                             nN, chunk, sr, x, tmp, dst)
                    src = dst
                    for ih in range(hs.shape[0]):
                        if hs[ih] == jh:
                            weighted_mean(dst, wr, n, m)
                            pred[ih, r, k] = m
        X[r] = Xr
        if gen:
            nout, uout = unserved(r, R, ns, npos, nend, us, upos, uend, nout, uout)
    return nout, uout


def draw_blocks(rng, K, per_step, plan, block_draws):
    """The draws of a sampling kernel's run over K steps: ``[(k0, k1, own, streams, served)]``. One
    item, steps 0 … K, with the runs' PCG64 streams (BatchRNG.export_pcg64) when the kernel draws the
    numbers itself (GENERATE and PCG64 generators); else blocks of steps of about ``block_draws``
    numbers per run (``per_step`` per step) whose numbers BatchRNG.draws serves, ``plan(k0, k1)`` in
    order. The caller passes ``own, *streams, *served[0], *served[1]`` to the kernel and, with
    ``own``, hands the unserved numbers it returns back to ``rng.import_pcg64``."""
    streams = rng.export_pcg64() if GENERATE else None
    none = np.empty((1, 0))
    if streams is not None:
        yield 0, K, True, streams, ((none, 0), (none, 0))
        return
    st = (np.zeros((1, 4), np.uint64), none, none, 0)
    block = int(max(1, min(K, block_draws // (rng.runs * per_step))))
    for k0 in range(0, K, block):
        k1 = min(K, k0 + block)
        served = rng.draws(plan(k0, k1))
        yield k0, k1, False, st, served
        del served                                # the buffers may refill in place


def run(flt, y, u, horizons, x0, rng, store_covariance):
    """PF._run_compiled: the whole run of the PF ``flt`` (its options and precomputed factors) in the
    kernel; ``(x, P or None, pred, rejected, nis, resets)``."""
    m = flt.model
    R, K, _ = y.shape
    N, n = flt.N, m.n
    H = max(horizons) if horizons else 0
    noise, scheme = bool(flt.options["predict_noise"]), flt.options["resampling"]
    hs, xs, Ps, pred, rejected, nis, resets, tau = kernel_outputs(flt, y, horizons, store_covariance)
    X, logw, w = np.empty((R, n, N)), np.empty((R, N)), np.empty((R, N))
    y, u, x0 = np.ascontiguousarray(y), np.ascontiguousarray(u), np.ascontiguousarray(x0)
    fixed = _fixed(flt, x0, hs, tau)
    out = (X, logw, w, xs, Ps, store_covariance, pred, rejected, nis)
    per_step = N * n * (1 + (H if noise else 0)) + N
    for k0, k1, own, (st, nleft, uleft, chunk), ((nb, noff), (ub, uoff)) in draw_blocks(
            rng, K, per_step, lambda k0, k1: plan(k0, k1, N, n, K, H, noise, scheme), BLOCK_DRAWS):
        left = pf_block(k0, k1, y, u, *fixed, own, st, nleft, uleft, chunk, nb, noff, ub, uoff, *out)
        if own:
            rng.import_pcg64(st, *left)
    return kernel_result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)


# ---------------------------------------------------------------------------------- a tracker's frames
@_jit
def pf_ahead(X, w, ua, p, LqT, qdiag, predict_noise, st, nleft, uleft, chunk, out):
    """The means of the clouds X (R, n, N) (weights w (R, N)) moved 1 … H frames ahead with the inputs
    ua (H, R, m), into out (H, R, n): PF.predict_mean_ahead, the process noise (with ``predict_noise``)
    drawn from the runs' PCG64 streams st and buffers nleft, uleft (R, ·) as pf_block draws it;
    returns the buffers' unserved numbers."""
    R, n, N = X.shape
    H = ua.shape[0]
    nN = N * n
    x = np.empty(n)
    tmp = np.empty(n)
    m = np.empty(n)
    Xa = np.empty((n, N))
    Xb = np.empty((n, N))
    nbuf = np.empty(max(nleft.shape[1], nN - 1 + max(chunk, nN)))
    ubuf = np.empty(max(uleft.shape[1], 1))
    none = np.empty((1, 0))
    nout = np.empty((0, 0))
    uout = np.empty((0, 0))
    for r in range(R):
        ns, us, sr, npos, nend, upos, uend = streams(True, r, st, nleft, uleft, nbuf, ubuf, none, 0, none, 0)
        Xa[:, :] = X[r]
        src = Xa
        for j in range(H):
            dst = Xb if src is Xa else Xa
            npos, nend = _move_ahead(src, ua[j, r], p, LqT, qdiag, predict_noise, True, ns, npos, nend, nN, chunk, sr,
                                     x, tmp, dst)
            src = dst
            weighted_mean(dst, w[r], n, m)
            out[j, r] = m
        nout, uout = unserved(r, R, ns, npos, nend, us, upos, uend, nout, uout)
    return nout, uout


def _model_args(flt):
    """The robot's parameters, chol(Q)ᵀ and whether Q is diagonal: how the kernels move a cloud."""
    return tuple(flt._params().tolist()), np.ascontiguousarray(flt._LqT), flt._q_diag is not None


def _fixed(flt, x0, hs, tau):
    """pf_block's constant arguments for the PF ``flt`` (see :func:`run`)."""
    from .particle import LOG_FLOOR
    p, LqT, qdiag = _model_args(flt)
    return (x0, p, np.ascontiguousarray(flt._L0T), LqT, qdiag, np.ascontiguousarray(flt._lik.Linv_T.T),
            float(flt._lik.const), bool(flt.options["floor"]), LOG_FLOOR,
            flt.options["resample_threshold"] * flt.N * (1.0 - 1e-9), SCHEMES.index(flt.options["resampling"]),
            flt.gate, tau, np.ascontiguousarray(flt.model.R), hs, bool(flt.options["predict_noise"]))


def _streams(rng):
    """``rng.export_pcg64()`` for a kernel that draws the runs' numbers itself, or None (GENERATE off,
    or generators other than PCG64): then the NumPy frame runs."""
    return rng.export_pcg64() if GENERATE else None


def _cloud(st):
    """The particles of a ParticleState as the kernels' clouds (R, n, N), C-contiguous."""
    from .particle import _components
    return np.ascontiguousarray(_components(st.particles).transpose(1, 0, 2))


def advance(flt, st, y, u, have):
    """PF._advance of a tracker's frame in the kernel (one step of pf_block on a two-frame window: the
    time update with u (R, m), the gate and the update with y (R, p), the rows ``have`` marks False
    not seen); ``(state, accept, d2)`` as the NumPy frame (d2 NaN where a row is not seen, where
    NumPy's is meaningless), or None when the runs' generators are not PCG64 (the kernel draws their
    streams itself) and the NumPy frame must run."""
    from .particle import _particles
    streams_ = _streams(st.rng)
    if streams_ is None:
        return None
    s, nleft, uleft, chunk = streams_
    R, N, n = st.particles.shape
    yw = np.full((R, 2, 3), np.nan)
    yw[:, 1] = compiled.frame_y(y, have)
    uw = np.zeros((R, 2, u.shape[1]))
    uw[:, 0] = u
    X = _cloud(st)
    logw, w = st.logw.copy(), st.w.copy()
    hs, xs, Ps, pred, rejected, nis, _, tau = kernel_outputs(flt, yw, (), False)
    none = np.empty((1, 0))
    left = pf_block(1, 2, yw, uw, *_fixed(flt, np.zeros((R, n)), hs, tau), True, s, nleft, uleft, chunk,
                    none, 0, none, 0, X, logw, w, xs, Ps, False, pred, rejected, nis)
    st.rng.import_pcg64(s, *left)
    measured = np.isfinite(yw[:, 1]).all(axis=1)
    Xc = np.ascontiguousarray(X.transpose(1, 0, 2))                               # (n, R, N)
    state = type(st)(particles=_particles(Xc), logw=logw, w=w, rng=st.rng, resets=st.resets)
    return state, measured & ~rejected[:, 1], nis[:, 1]


def ahead(flt, st, inputs):
    """PF.predict_mean_ahead in the kernel (:func:`pf_ahead`): ``[x̂ (R, n)]`` per input of ``inputs``
    (each (R, m)), or None when the runs' generators are not PCG64."""
    if not inputs:
        return []
    R, N, n = st.particles.shape
    noise = bool(flt.options["predict_noise"])
    if noise:
        streams_ = _streams(st.rng)
        if streams_ is None:
            return None
        s, nleft, uleft, chunk = streams_
    else:                                       # nothing drawn: the streams stay where they are
        s, nleft, uleft, chunk = np.zeros((R, 4), np.uint64), np.empty((R, 0)), np.empty((R, 0)), 0
    out = np.empty((len(inputs), R, n))
    left = pf_ahead(_cloud(st), np.ascontiguousarray(st.w), np.ascontiguousarray(np.stack(inputs), dtype=float),
                    *_model_args(flt), noise, s, nleft, uleft, chunk, out)
    if noise:
        st.rng.import_pcg64(s, *left)
    return list(out)
