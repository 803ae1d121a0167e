r"""Compiled kernels of the central-difference family: CDKF and SR-CDKF (:mod:`.cdkf`), DD1 and DD2
(:mod:`.divided_difference`).

Each kernel is the NumPy filter's step written for ONE run, inside the loops over time and runs:
the points of a lower (or, Kalmtool's DD convention, upper) factor, f at the 2n+1 state points
(the additive noise enters its points without f, as in the NumPy filters), the first- and
second-order columns, their triangularization (:func:`.compiled_linalg.tria_into`, Householder),
the gain by two triangular solves, the gate, NaN frames, the resets of non-finite factors (and, for
the CDKF, of a covariance Cholesky cannot factor) and the h-frame predictions as the NumPy filters
form them (the full time update iterated; DD1: f iterated on the mean). Numbers equal the NumPy
filters to rounding (``tests/test_compiled.py``).
"""

from __future__ import annotations

import math

import numpy as np

from ..generated import omni_robot_scalar as gen
from .compiled import _jit, cp1, cp2, f_rows_inplace, mmT, wrap
from .compiled_linalg import cholesky, tria_into
from .compiled_random import jit_inline

__all__ = ["cd_run", "dd_run", "run_cd", "run_dd"]

#: f on one point, inlined (see compiled_particle.f_into); the parameters come as a tuple
f_into = jit_inline(gen.f_into)


@jit_inline
def _finite(S):
    n, m = S.shape
    for i in range(n):
        for j in range(m):
            if not math.isfinite(S[i, j]):
                return False
    return True


@jit_inline
def _outer(S, P, sym):
    """P = S Sᵀ, symmetrized ((P + Pᵀ)/2) if sym."""
    mmT(S, S, P)
    if sym:
        n = S.shape[0]
        for i in range(n):
            for j in range(i + 1, n):
                v = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = v
                P[j, i] = v


@jit_inline
def _keep_factor(Sn, S, S0):
    """S = Sn, or S0 if Sn is not finite (linalg.reset_nonfinite); returns the resets (0 or 1)."""
    if _finite(Sn):
        cp2(Sn, S)
        return 0
    cp2(S0, S)
    return 1


@jit_inline
def _innovation(yk, yh, Sy, nu, t):
    """(whether the frame has a measurement, d²): ν = y − ŷ (heading wrapped), d² = νᵀ(Sy Syᵀ)⁻¹ν."""
    p = yk.shape[0]
    for a in range(p):
        if not math.isfinite(yk[a]):
            return False, np.nan
        nu[a] = yk[a] - yh[a]
    nu[2] = wrap(nu[2])
    d2 = 0.0
    for a in range(p):                           # ‖Sy⁻¹ν‖²
        s = nu[a]
        for k in range(a):
            s -= Sy[a, k] * t[k]
        t[a] = s / Sy[a, a]
        d2 += t[a] * t[a]
    return True, d2


@jit_inline
def _record_ahead(pred, hs, r, k, j, xa):
    """pred[i, r, k] = xa for the horizons hs[i] == j."""
    for ih in range(hs.shape[0]):
        if hs[ih] == j:
            cp1(xa, pred[ih, r, k])


@jit_inline
def _points_f(x, S, h, u, p, F):
    """F[0] = f(x), F[1 + j] = f(x + h S[:, j]), F[1 + n + j] = f(x − h S[:, j]): the points are
    written into F and f is applied there in place, in one call (the model's subexpressions of the
    parameters and the input computed once, not per point)."""
    n = x.shape[0]
    for i in range(n):
        xi = x[i]
        F[0, i] = xi
        for j in range(n):
            F[1 + j, i] = xi + h * S[i, j]
            F[1 + n + j, i] = xi + -(h * S[i, j])
    f_rows_inplace(F, u, p)


@_jit(refcount=False)
def _tri(M, upper, L, So):
    """So = the factor of M Mᵀ in the filter's convention: lower (tria), or upper as Kalmtool's triag
    (divided_difference._triag_upper: tria of the rows reversed, both axes reversed), for which M
    holds its rows in reverse order already; M is overwritten, L is scratch."""
    n = So.shape[0]
    if upper:
        tria_into(M, L)
        for i in range(n):
            for j in range(n):
                So[i, j] = L[n - 1 - i, n - 1 - j]
    else:
        tria_into(M, So)


@_jit(refcount=False)
def _posterior(x, S, nu, G, Syx, rest, upper, M, L, xo, So):
    """xo = x⁻ + Kν and So = tri([S⁻ − K Syx, K rest]) with Syx the first n columns of ``Syx``
    (the measurement update of both families, before the guard: cdkf._measurement_update with
    rest = [C_w, D], divided_difference.correct); M, L are scratch."""
    n = x.shape[0]
    p = nu.shape[0]
    nr = rest.shape[1]
    for i in range(n):
        ri = n - 1 - i if upper else i
        s = 0.0
        for a in range(p):
            s += G[i, a] * nu[a]
        xo[i] = x[i] + s
        for l in range(n):
            s = 0.0
            for a in range(p):
                s += G[i, a] * Syx[a, l]
            M[ri, l] = S[i, l] - s
        for l in range(nr):
            s = 0.0
            for a in range(p):
                s += G[i, a] * rest[a, l]
            M[ri, n + l] = s
    _tri(M, upper, L, So)


@_jit(refcount=False)
def _cd_time_update(x, S, u, p, h, w0, wi, c1, c2, hSvT, F, M, xo, So, mean_only):
    """CDKF time update (cdkf._time_update): xo, So = x̂⁻, S⁻ from x, S (lower), or xo alone if
    mean_only (the last h-frame step, whose factor nothing uses); M is scratch."""
    n = x.shape[0]
    _points_f(x, S, h, u, p, F)
    # augmented set (ReBEL order): X0 = F0, X⁺ = (F[1..n], F0 + h Sv), X⁻ = (F[n+1..2n], F0 − h Sv)
    for i in range(n):
        f0 = F[0, i]
        s = w0 * f0
        for l in range(n):
            s += wi * F[1 + l, i]
        for l in range(n):
            s += wi * (f0 + hSvT[l, i])
        for l in range(n):
            s += wi * F[1 + n + l, i]
        for l in range(n):
            s += wi * (f0 - hSvT[l, i])
        xo[i] = s
        if mean_only:
            continue
        for l in range(2 * n):
            if l < n:
                xp, xm = F[1 + l, i], F[1 + n + l, i]
            else:
                xp, xm = f0 + hSvT[l - n, i], f0 - hSvT[l - n, i]
            M[i, l] = c1 * (xp - xm)
            M[i, 2 * n + l] = c2 * (xp + xm - 2.0 * f0)
    if not mean_only:
        tria_into(M, So)


@_jit(refcount=False)
def _cd_moments(x, S, h, wi, c1, c2, hSwT, yh, C, rest, CD, Sy):
    """CDKF measurement moments (cdkf._measurement_moments) for h(x) = x[:p]: ŷ, the first-order
    columns C (p, n + p), rest = [C_w, D] (the noise part of C and the second-order columns D,
    which enter the posterior factor as K·rest) and Sy = tria([C D]) (CD is scratch)."""
    n = x.shape[0]
    p = yh.shape[0]
    Ly = n + p
    for a in range(p):
        y0 = x[a]
        s = 0.0
        for l in range(Ly):                    # the deviations Yᵢ − Y₀ in point order: +, then −
            s += ((x[a] + h * S[a, l]) - y0) if l < n else ((y0 + hSwT[l - n, a]) - y0)
        for l in range(Ly):
            s += ((x[a] + -(h * S[a, l])) - y0) if l < n else ((y0 - hSwT[l - n, a]) - y0)
        yh[a] = y0 + wi * s
        for l in range(Ly):
            if l < n:
                dp = (x[a] + h * S[a, l]) - y0
                dm = (x[a] + -(h * S[a, l])) - y0
            else:
                dp = (y0 + hSwT[l - n, a]) - y0
                dm = (y0 - hSwT[l - n, a]) - y0
            C[a, l] = c1 * (dp - dm)
            CD[a, l] = C[a, l]
            CD[a, Ly + l] = c2 * (dp + dm)
            if l >= n:
                rest[a, l - n] = C[a, l]
            rest[a, p + l] = CD[a, Ly + l]
    tria_into(CD, Sy)


@jit_inline
def _gain(S, C, Sy, G, t, b, z):
    """G = S Cxᵀ (Sy Syᵀ)⁻¹ (Cx: the first n columns of C), row by row by two triangular solves."""
    n = S.shape[0]
    p = Sy.shape[0]
    for i in range(n):
        for a in range(p):
            s = 0.0
            for k in range(n):
                s += S[i, k] * C[a, k]
            b[a] = s
        for a in range(p):                       # Sy t = b
            s = b[a]
            for k in range(a):
                s -= Sy[a, k] * t[k]
            t[a] = s / Sy[a, a]
        for a in range(p - 1, -1, -1):           # Syᵀ z = t
            s = t[a]
            for k in range(a + 1, p):
                s -= Sy[k, a] * z[k]
            z[a] = s / Sy[a, a]
        for a in range(p):
            G[i, a] = z[a]


@_jit
def cd_run(y, u, x0, P0, S0, hSvT, hSwT, h, p, sqrt_form, gate, tau, hs, xs, Ps, store_P, pred, rejected,
           nis, resets):
    """The CDKF (sqrt_form False: P carried, factored by Cholesky at each time update, reset to P0
    where that fails) or the SR-CDKF (S carried) on every run: y (R, K, p), u (R, K, m), x0 (R, n),
    S0 = chol(P0), hSvT = h chol(Q)ᵀ, hSwT = h chol(R)ᵀ; writes xs, Ps (if store_P), pred, rejected,
    nis, resets."""
    pm = y.shape[2]
    n = x0.shape[1]
    Lx = 2 * n
    Ly = n + pm
    _cd_loops(y, u, x0, P0, S0, hSvT, hSwT, h, p, sqrt_form, gate, tau, hs, xs, Ps, store_P, pred, rejected, nis,
              resets, np.empty(n), np.empty(n), np.empty((n, n)), np.empty((n, n)), np.empty((n, n)),
              np.empty((2 * n + 1, n)), np.empty((n, 2 * Lx)), np.empty((n, n + pm + Ly)), np.empty(pm),
              np.empty((pm, Ly)), np.empty((pm, pm + Ly)), np.empty((n, n)), np.empty((pm, 2 * Ly)),
              np.empty((pm, pm)), np.empty((n, pm)), np.empty(pm), np.empty(pm), np.empty(pm), np.empty(pm),
              np.empty(n), np.empty((n, n)), np.empty((n, n)), np.empty(n), np.empty((n, n)), np.empty((n, n)))


@_jit(refcount=False)
def _cd_loops(y, u, x0, P0, S0, hSvT, hSwT, h, p, sqrt_form, gate, tau, hs, xs, Ps, store_P, pred, rejected, nis,
              resets, x, xn, S, Sn, P, F, M, Mu, yh, C, rest, L, CD, Sy, G, nu, t, b, z, xa, Sa, Pa, x1, S1, P1):
    """cd_run's loops over runs and time, on the scratch arrays it allocates."""
    R, K, pm = y.shape
    n = x0.shape[1]
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
    h2 = h * h
    Lx = 2 * n
    w0 = (h2 - Lx) / h2
    wi = 0.5 / h2
    c1 = 1.0 / (2.0 * h)
    c2 = math.sqrt(h2 - 1.0) / (2.0 * h2)
    Ly = n + pm
    for r in range(R):
        cp1(x0[r], x)
        if sqrt_form:
            cp2(S0, S)
        else:
            cp2(P0, P)
        res = 0
        have1 = False
        res1 = 0
        for k in range(K):
            if k:
                # time update (the first h-frame step of step k − 1 is the same computation, bit for bit)
                if have1:
                    cp1(x1, x)
                    cp2(S1, S)
                    if not sqrt_form:
                        cp2(P1, P)
                    res += res1
                else:
                    if not sqrt_form:
                        if not (_finite(P) and cholesky(P, S)):        # cholesky_or_reset
                            cp2(S0, S)
                            res += 1
                    _cd_time_update(x, S, u[r, k - 1], p, h, w0, wi, c1, c2, hSvT, F, M, xn, Sn, False)
                    cp1(xn, x)
                    res += _keep_factor(Sn, S, S0)
                    if not sqrt_form:
                        _outer(S, P, True)
                # measurement update
                _cd_moments(x, S, h, wi, c1, c2, hSwT, yh, C, rest, CD, Sy)
                have, d2 = _innovation(y[r, k], yh, Sy, nu, t)
                if have:
                    nis[r, k] = d2
                    if gate and not d2 <= tau:
                        rejected[r, k] = True
                    else:
                        _gain(S, C, Sy, G, t, b, z)
                        _posterior(x, S, nu, G, C, rest, False, Mu, L, xn, Sn)
                        cp1(xn, x)
                        res += _keep_factor(Sn, S, S0)
                        if not sqrt_form:
                            _outer(S, P, True)
            # record
            cp1(x, xs[r, k])
            if store_P:
                if sqrt_form:
                    _outer(S, Ps[r, k], False)
                else:
                    cp2(P, Ps[r, k])
            if H:
                nh = min(k + H, K - 1) - k
                cp1(x, xa)
                if sqrt_form:
                    cp2(S, Sa)
                else:
                    cp2(P, Pa)
                have1 = False
                for j in range(1, nh + 1):
                    r1 = 0
                    if not sqrt_form and not (_finite(Pa) and cholesky(Pa, Sa)):
                        cp2(S0, Sa)
                        r1 = 1
                    last = j == nh and j > 1        # the first step is the next prior: in full
                    _cd_time_update(xa, Sa, u[r, k + j - 1], p, h, w0, wi, c1, c2, hSvT, F, M, xn, Sn, last)
                    cp1(xn, xa)
                    if not last:
                        r1 += _keep_factor(Sn, Sa, S0)
                        if not sqrt_form:
                            _outer(Sa, Pa, True)
                    if j == 1:
                        cp1(xa, x1)
                        cp2(Sa, S1)
                        if not sqrt_form:
                            cp2(Pa, P1)
                        res1 = r1
                        have1 = True
                    _record_ahead(pred, hs, r, k, j, xa)
        resets[r] = res


@_jit(refcount=False)
def _dd_time_update(x, S, u, p, h, h2, c1, c2, Sv, second, upper, F, M, L, xo, So, mean_only):
    """DD1/DD2 time update (divided_difference.predict): xo = x̄, So = S̄ (before the guard), or xo
    alone if mean_only (DD2's last h-frame step, whose factor nothing uses)."""
    n = x.shape[0]
    _points_f(x, S, h, u, p, F)
    a0 = (h2 - n - n) / h2
    for i in range(n):
        ri = n - 1 - i if upper else i
        f0 = F[0, i]
        sm = 0.0
        for j in range(n):
            fp, fm = F[1 + j, i], F[1 + n + j, i]
            M[ri, j] = c1 * (fp - fm)
            M[ri, n + j] = Sv[i, j]
            if second:
                M[ri, 2 * n + j] = c2 * (fp + fm - 2.0 * f0)
                sm += fp + fm
        xo[i] = a0 * f0 + sm / (2 * h2) + n * (2.0 * f0) / (2 * h2) if second else f0
    if not mean_only:
        _tri(M, upper, L, So)


@_jit(refcount=False)
def _dd_moments(x, S, h, h2, c1, c2, Sw, second, linear, yh, Syx, CD, Sy):
    """DD1/DD2 measurement moments (divided_difference.moments) for h(x) = x[:p]: ŷ, the first-order
    columns Syx (p, n) and CD = [Syx, Sw, (DD2, not linear: Syx2)], Sy = tria(CD) (lower); CD's
    columns from n on (the rest, which enter as K·rest) are copied back to CD[:, n:] afterwards."""
    n = x.shape[0]
    p = yh.shape[0]
    for a in range(p):
        y0 = x[a]
        if linear:                              # H S̄x and Hx̄: the exact divided differences
            yh[a] = y0
            for j in range(n):
                Syx[a, j] = S[a, j]
        else:
            sm = 0.0
            for j in range(n):
                dp = (x[a] + h * S[a, j]) - y0
                dm = (x[a] - h * S[a, j]) - y0
                Syx[a, j] = c1 * (dp - dm)
                if second:
                    CD[a, n + p + j] = c2 * (dp + dm)
                    sm += dp + dm
            yh[a] = y0 + sm / (2 * h2) if second else y0
        for j in range(n):
            CD[a, j] = Syx[a, j]
        for j in range(p):
            CD[a, n + j] = Sw[a, j]


@_jit
def dd_run(y, u, x0, S0, Sv, Sw, h, p, second, upper, linear, gate, tau, hs, xs, Ps, store_P, pred,
           rejected, nis, resets):
    """DD1 (second False) or DD2 on every run, Kalmtool's conventions (upper factors if ``upper``;
    ``linear``: H S̄x as the measurement's divided differences): y (R, K, p), u (R, K, m),
    x0 (R, n), S0 the factor of P0 in that convention, Sv = chol(Q), Sw = chol(R); writes xs, Ps (if
    store_P), pred, rejected, nis, resets."""
    pm = y.shape[2]
    n = x0.shape[1]
    nrest = pm + (n if second and not linear else 0)
    mcols = 3 * n if second else 2 * n         # (a conditional inside a call of > 30 arguments: numba refuses it)
    _dd_loops(y, u, x0, S0, Sv, Sw, h, p, second, upper, linear, gate, tau, hs, xs, Ps, store_P, pred, rejected, nis,
              resets, np.empty(n), np.empty(n), np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty(n),
              np.empty((2 * n + 1, n)), np.empty((n, mcols)), np.empty((n, n + nrest)), np.empty(pm),
              np.empty((pm, n)), np.empty((pm, n + nrest)), np.empty((pm, nrest)), np.empty((pm, pm)),
              np.empty((n, pm)), np.empty(pm), np.empty(pm), np.empty(pm), np.empty(pm), np.empty(n),
              np.empty((n, n)), np.empty(n), np.empty((n, n)))


@_jit(refcount=False)
def _dd_loops(y, u, x0, S0, Sv, Sw, h, p, second, upper, linear, gate, tau, hs, xs, Ps, store_P, pred, rejected, nis,
              resets, x, xn, S, Sn, L, tmp, F, M, Mu, yh, Syx, CD, rest, Sy, G, nu, t, b, z, xa, Sa, x1, S1):
    """dd_run's loops over runs and time, on the scratch arrays it allocates."""
    R, K, pm = y.shape
    n = x0.shape[1]
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
    h2 = h * h
    c1 = 1.0 / (2.0 * h)
    c2 = math.sqrt(h2 - 1.0) / (2.0 * h2)
    nrest = pm + (n if second and not linear else 0)
    for r in range(R):
        cp1(x0[r], x)
        cp2(S0, S)
        res = 0
        have1 = False
        res1 = 0
        for k in range(K):
            if k:
                if have1:                       # bit for bit the computation below
                    cp1(x1, x)
                    cp2(S1, S)
                    res += res1
                else:
                    _dd_time_update(x, S, u[r, k - 1], p, h, h2, c1, c2, Sv, second, upper, F, M, L, xn, Sn,
                                    False)
                    cp1(xn, x)
                    res += _keep_factor(Sn, S, S0)
                _dd_moments(x, S, h, h2, c1, c2, Sw, second, linear, yh, Syx, CD, Sy)
                for a in range(pm):
                    for l in range(nrest):
                        rest[a, l] = CD[a, n + l]
                tria_into(CD, Sy)
                have, d2 = _innovation(y[r, k], yh, Sy, nu, t)
                if have:
                    nis[r, k] = d2
                    if gate and not d2 <= tau:
                        rejected[r, k] = True
                    else:
                        _gain(S, Syx, Sy, G, t, b, z)
                        _posterior(x, S, nu, G, Syx, rest, upper, Mu, L, xn, Sn)
                        cp1(xn, x)
                        res += _keep_factor(Sn, S, S0)
            # record
            cp1(x, xs[r, k])
            if store_P:
                _outer(S, Ps[r, k], False)
            if H:
                nh = min(k + H, K - 1) - k
                cp1(x, xa)
                cp2(S, Sa)
                have1 = False
                for j in range(1, nh + 1):
                    if second:                  # the full time update iterated
                        last = j == nh and j > 1        # the first step is the next prior: in full
                        _dd_time_update(xa, Sa, u[r, k + j - 1], p, h, h2, c1, c2, Sv, second, upper, F, M,
                                        L, xn, Sn, last)
                        cp1(xn, xa)
                        if not last:
                            r1 = _keep_factor(Sn, Sa, S0)
                            if j == 1:
                                cp1(xa, x1)
                                cp2(Sa, S1)
                                res1 = r1
                                have1 = True
                    else:                       # DD1: f iterated on the mean
                        f_into(xa, u[r, k + j - 1], p, tmp)
                        cp1(tmp, xa)
                    _record_ahead(pred, hs, r, k, j, xa)
        resets[r] = res


def run_cd(flt, y, u, horizons, x0, store_covariance):
    """_run_compiled of the CDKF and the SR-CDKF (:class:`.cdkf.SRCDKF` carries the factor)."""
    from . import compiled
    from .cdkf import SRCDKF
    m = flt.model
    hs, xs, Ps, pred, rejected, nis, resets, tau = compiled.kernel_outputs(flt, y, horizons, store_covariance)
    cd_run(np.ascontiguousarray(y), np.ascontiguousarray(u), np.ascontiguousarray(x0), np.ascontiguousarray(m.P0),
           np.ascontiguousarray(flt._S0), np.ascontiguousarray(flt._hSvT), np.ascontiguousarray(flt._hSwT),
           float(flt._cd.h),
           tuple(compiled.model_params(m).tolist()), isinstance(flt, SRCDKF), flt.gate,
           tau, hs, xs, Ps, store_covariance, pred, rejected, nis, resets)
    return compiled.kernel_result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)


def run_dd(flt, y, u, horizons, x0, store_covariance):
    """_run_compiled of DD1 and DD2."""
    from . import compiled
    m = flt.model
    hs, xs, Ps, pred, rejected, nis, resets, tau = compiled.kernel_outputs(flt, y, horizons, store_covariance)
    dd_run(np.ascontiguousarray(y), np.ascontiguousarray(u), np.ascontiguousarray(x0), np.ascontiguousarray(flt._S0),
           np.ascontiguousarray(flt._Sv), np.ascontiguousarray(flt._Sw), float(flt._h),
           tuple(compiled.model_params(m).tolist()), bool(flt.second_order), flt.options["factor"] == "upper",
           bool(flt.options["linear_measurement"]), flt.gate, tau, hs, xs, Ps, store_covariance, pred, rejected, nis,
           resets)
    return compiled.kernel_result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)
