r"""Compiled kernels (numba) of the unscented family: UKF, SR-UKF, and the SPPF (a bank of SR-UKFs).

The design is that of :mod:`paperkit.filters.compiled`: each kernel is the filter's step for ONE
run, written as plain loops on small arrays, inside the loops over runs (outer) and time (inner);
the NumPy classes stay the tested reference and a compiled run equals them to rounding
(``tests/test_compiled.py``). What each kernel computes, in the NumPy code's terms:

* **UKF** (:class:`~paperkit.filters.ukf.UKF`, its default fast path, either form): the 2n+1
  distinct state points x, x ± γ S[:, i] (S = chol(P), a failed factorization resets to P0 and is
  counted) through f with the aggregated weights, P⁻ = Σ Wc dX dXᵀ + Q; the exact linear
  measurement update (ŷ = H x⁻, P_xy = P⁻Hᵀ, P_yy = H P⁻Hᵀ + R).
* **SR-UKF** (:class:`~paperkit.filters.ukf.SRUKF`): S⁻ by QR of the square-root columns of the
  points and a rank-one update or downdate with the centre column (Wc0 of either sign), S_y by QR,
  K = (P_xy / S_yᵀ) / S_y and the posterior factor S⁻ downdated by the columns of K S_y; a failed
  S⁻ or posterior downdate resets S to chol(P0), a failed S_y downdate keeps the outer-point
  factor; both are counted as in the NumPy filter. The columns of ReBEL's 31 augmented points are
  merged where they repeat (the compact form, see the SR-UKF section below).
* **SPPF** (:class:`~paperkit.filters.sppf.SPPF`): one SR-UKF per particle, the proposal sample,
  the three log densities with ReBEL's floors, residual resampling (stratified remainder), the
  bank-moment gate. Its random numbers are drawn in Python, per block of steps, by the very calls
  the NumPy filter makes on the same :class:`~paperkit.rng.BatchRNG` (same shapes, same order), and
  handed to the kernel, so both backends consume the same stream.

The h-frame predictions are those of the NumPy ``run()``: from each posterior, the filter's own
time update iterated h times (the UKF's and SR-UKF's full predict, the SPPF's bank of SR-UKF time
updates or the noise-free f, and the weighted mean); the first of these time updates is the next
step's prediction, which the kernels reuse.

The triangularization ``tria`` is a Householder LQ on the rows of M (no Q is formed, nothing is
allocated): the same factor as linalg.tria's QR to rounding.

Performance notes. The helpers take whole arrays and an index (``xb, i`` for ``xb[i]``) and copy
through small scratch arrays instead of passing array views: in numba each view costs an atomic
reference-count increment and decrement, which took a fifth of the SPPF's time.
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import _jit, f_into, inv3, wrap
from .compiled_linalg import cholesky, cholupdate

__all__ = ["ukf_run", "srukf_run", "sppf_block", "run_ukf", "run_srukf", "run_sppf",
           "ukf_unavailable", "srukf_unavailable", "sppf_unavailable"]

_LOG2PI = math.log(2.0 * math.pi)
_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI
_LOG_FLOOR = math.log(1e-99)
_LOGE2 = math.log(2.0)


# --------------------------------------------------------------------------------------- helpers
@_jit
def tria_rows(A, S):
    """S = lower factor (non-negative diagonal) of A Aᵀ for A (n, m), m ≥ n, by Householder
    reflections from the right (A = L Q); A is overwritten. linalg.tria to rounding."""
    n, m = A.shape
    for i in range(n):
        s = 0.0
        for c in range(i + 1, m):
            s += A[i, c] * A[i, c]
        a0 = A[i, i]
        if s > 0.0:
            nrm = math.sqrt(a0 * a0 + s)
            beta = -nrm if a0 >= 0.0 else nrm
            tau = (beta - a0) / beta
            sc = 1.0 / (a0 - beta)
            for c in range(i + 1, m):
                A[i, c] *= sc                      # v = [1, A[i, i+1:]]
            for j in range(i + 1, n):
                t = A[j, i]
                for c in range(i + 1, m):
                    t += A[j, c] * A[i, c]
                t *= tau
                A[j, i] -= t
                for c in range(i + 1, m):
                    A[j, c] -= t * A[i, c]
            A[i, i] = beta
        if A[i, i] < 0.0:                          # column i of L is final: make its pivot ≥ 0
            for j in range(i, n):
                A[j, i] = -A[j, i]
    for j in range(n):
        for i in range(n):
            S[j, i] = A[j, i] if i <= j else 0.0


@_jit
def tria_lb(L, B):
    """In place: L = lower factor (non-negative diagonal) of L Lᵀ + B Bᵀ for a lower-triangular
    L (n, n) and B (n, q), i.e. tria([L B]), by the reflections of tria_rows, which in row i touch
    column i of L and the columns of B only (the rest of row i is zero). B is overwritten."""
    n, q = B.shape
    for i in range(n):
        s = 0.0
        for c in range(q):
            s += B[i, c] * B[i, c]
        a0 = L[i, i]
        if s > 0.0:
            nrm = math.sqrt(a0 * a0 + s)
            beta = -nrm if a0 >= 0.0 else nrm
            tau = (beta - a0) / beta
            sc = 1.0 / (a0 - beta)
            for c in range(q):
                B[i, c] *= sc
            for j in range(i + 1, n):
                t = 0.0
                for c in range(q):
                    t += B[j, c] * B[i, c]
                t = (t + L[j, i]) * tau
                L[j, i] -= t
                for c in range(q):
                    B[j, c] -= t * B[i, c]
            L[i, i] = beta
        if L[i, i] < 0.0:
            for j in range(i, n):
                L[j, i] = -L[j, i]
        for j in range(i + 1, n):
            L[i, j] = 0.0


@_jit
def _finite2(A):
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if not math.isfinite(A[i, j]):
                return False
    return True


@_jit
def _finite1(v):
    for i in range(v.shape[0]):
        if not math.isfinite(v[i]):
            return False
    return True


@_jit
def _update1(S, v, sign):
    """linalg.cholupdate of one vector v (consumed): False where it fails (a non-finite input, or a
    downdate that would not be positive definite); S then holds garbage."""
    if not (_finite2(S) and _finite1(v)):
        return False
    return cholupdate(S, v, sign)


@_jit
def _points_f(xb, i, Sb, si, uu, p, gamma, pt, fo, Xs, o):
    """Xs[o, j] = f(point j, uu) for the 2n+1 points x, x ± γ S[:, l] (ReBEL order) of x = xb[i],
    S = Sb[si]."""
    n = xb.shape[1]
    for a in range(n):
        pt[a] = xb[i, a]
    f_into(pt, uu, p, fo)
    for a in range(n):
        Xs[o, 0, a] = fo[a]
    for l in range(n):
        for a in range(n):
            pt[a] = xb[i, a] + gamma * Sb[si, a, l]
        f_into(pt, uu, p, fo)
        for a in range(n):
            Xs[o, 1 + l, a] = fo[a]
        for a in range(n):
            pt[a] = xb[i, a] + (-gamma) * Sb[si, a, l]
        f_into(pt, uu, p, fo)
        for a in range(n):
            Xs[o, 1 + n + l, a] = fo[a]


@_jit
def _load(src, r, k, dst):
    """dst = src[r, k] (a 3-D array's row, without a view)."""
    for a in range(dst.shape[0]):
        dst[a] = src[r, k, a]


@_jit
def _cp1(src, i, dst, o):
    """dst[o] = src[i] for banks of vectors."""
    for a in range(src.shape[1]):
        dst[o, a] = src[i, a]


@_jit
def _cp2(src, i, dst, o):
    """dst[o] = src[i] for banks of matrices."""
    for a in range(src.shape[1]):
        for b in range(src.shape[2]):
            dst[o, a, b] = src[i, a, b]


@_jit
def _log_floor(x):
    """np.logaddexp(x, log 1e-99), skipping log1p(e) where it cannot change x (e < half an ulp)."""
    t = x - _LOG_FLOOR
    if t > 0.0:
        e = math.exp(-t)
        if e < 5e-17 * abs(x):
            return x
        return x + math.log1p(e)
    return _logaddexp(x, _LOG_FLOOR)


@_jit
def _logaddexp(x, y):
    """np.logaddexp for two floats (the same branches)."""
    if x == y:
        return x + _LOGE2
    t = x - y
    if t > 0.0:
        return x + math.log1p(math.exp(-t))
    if t <= 0.0:
        return y + math.log1p(math.exp(t))
    return t


@_jit
def _inv3_quad(S, nu):
    """νᵀ S⁻¹ ν for a 3×3 S by its adjugate (the EKF kernel's inverse)."""
    a00, a01, a02 = S[0, 0], S[0, 1], S[0, 2]
    a10, a11, a12 = S[1, 0], S[1, 1], S[1, 2]
    a20, a21, a22 = S[2, 0], S[2, 1], S[2, 2]
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    i00 = c00 / det
    i10 = c01 / det
    i20 = c02 / det
    i01 = (a02 * a21 - a01 * a22) / det
    i11 = (a00 * a22 - a02 * a20) / det
    i21 = (a01 * a20 - a00 * a21) / det
    i02 = (a01 * a12 - a02 * a11) / det
    i12 = (a02 * a10 - a00 * a12) / det
    i22 = (a00 * a11 - a01 * a10) / det
    n0, n1, n2 = nu[0], nu[1], nu[2]
    return (n0 * (i00 * n0 + i01 * n1 + i02 * n2) + n1 * (i10 * n0 + i11 * n1 + i12 * n2)
            + n2 * (i20 * n0 + i21 * n1 + i22 * n2))


# --------------------------------------------------------------------------------------- UKF
@_jit
def _ukf_time(xv, P, uu, p, gamma, wm, wc, Q, S0, Sv, pt, fo, Xs, xo, Po, mean_only):
    """The UKF fast-path time update of x = xv[0] (xv a (1, n) view) and P: xo, Po (unless
    mean_only); returns True when chol(P) failed and S = chol(P0) was used. Sv (1, n, n) and
    Xs (1, 2n+1, n) are scratch."""
    n = xv.shape[1]
    S = Sv[0]
    failed = not cholesky(P, S)
    if not failed:
        failed = not _finite2(S)
    if failed:
        S[:, :] = S0
    _points_f(xv, 0, Sv, 0, uu, p, gamma, pt, fo, Xs, 0)
    npts = wm.shape[0]
    for a in range(n):
        s = 0.0
        for j in range(npts):
            s += wm[j] * Xs[0, j, a]
        xo[a] = s
    if mean_only:
        return failed
    for j in range(npts):
        for a in range(n):
            Xs[0, j, a] -= xo[a]
    for a in range(n):
        for b in range(a + 1):
            s = 0.0
            for j in range(npts):
                s += wc[j] * Xs[0, j, a] * Xs[0, j, b]
            s += Q[a, b]
            Po[a, b] = s
            Po[b, a] = s
    return failed


@_jit
def ukf_run(y, u, x0, P0, S0, Q, Rm, p, gamma, wm, wc, gate, tau, hs, xs, Ps, pred, rejected, nis,
            resets, store_P):
    """The UKF (fast path) on every run: y (R, K, 3), u (R, K, 3), x0 (R, n); writes xs, Ps (if
    store_P), pred (len(hs), R, K, n) where k + h < K, rejected, nis, resets (R,)."""
    R, K, _ = y.shape
    n = x0.shape[1]
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
    npts = wm.shape[0]
    x = np.empty(n)
    xv = x.reshape((1, n))
    P = np.empty((n, n))
    xm = np.empty(n)
    Pm = np.empty((n, n))
    Sv = np.empty((1, n, n))
    pt = np.empty(n)
    fo = np.empty(n)
    uu = np.empty(u.shape[2])
    Xs = np.empty((1, npts, n))
    xa = np.empty(n)
    xav = xa.reshape((1, n))
    Pa = np.empty((n, n))
    xb = np.empty(n)
    xbv = xb.reshape((1, n))
    Pb = np.empty((n, n))
    Sy = np.empty((3, 3))
    Si = np.empty((3, 3))
    G = np.empty((n, 3))
    nu = np.empty(3)
    for r in range(R):
        for a in range(n):
            x[a] = x0[r, a]
        P[:, :] = P0
        nres = 0
        failed = False
        for k in range(K):
            if k > 0:
                # the prior of step k was computed at the end of step k − 1
                x[:] = xm
                P[:, :] = Pm
                if failed:
                    nres += 1
                y0, y1, y2 = y[r, k, 0], y[r, k, 1], y[r, k, 2]
                if math.isfinite(y0) and math.isfinite(y1) and math.isfinite(y2):
                    nu[0] = y0 - x[0]
                    nu[1] = y1 - x[1]
                    nu[2] = wrap(y2 - x[2])
                    for a in range(3):
                        for b in range(3):
                            Sy[a, b] = P[a, b] + Rm[a, b]
                    inv3(Sy, Si)
                    d2 = 0.0
                    for a in range(3):
                        for b in range(3):
                            d2 += nu[a] * Si[a, b] * nu[b]
                    nis[r, k] = d2
                    if gate and not d2 <= tau:
                        rejected[r, k] = True
                    else:
                        # K = P Hᵀ S⁻¹, x += K ν, P −= K H P, symmetrized
                        for a in range(n):
                            for b in range(3):
                                G[a, b] = P[a, 0] * Si[0, b] + P[a, 1] * Si[1, b] + P[a, 2] * Si[2, b]
                        for a in range(n):
                            x[a] += G[a, 0] * nu[0] + G[a, 1] * nu[1] + G[a, 2] * nu[2]
                        for a in range(n):
                            for b in range(n):
                                Pm[a, b] = P[a, b] - (G[a, 0] * P[0, b] + G[a, 1] * P[1, b] + G[a, 2] * P[2, b])
                        for a in range(n):
                            for b in range(a, n):
                                s = 0.5 * (Pm[a, b] + Pm[b, a])
                                P[a, b] = s
                                P[b, a] = s
            for a in range(n):
                xs[r, k, a] = x[a]
            if store_P:
                for a in range(n):
                    for b in range(n):
                        Ps[r, k, a, b] = P[a, b]
            if k == K - 1:
                break
            # the time update to step k + 1: the next prior and the first h-frame prediction
            _load(u, r, k, uu)
            failed = _ukf_time(xv, P, uu, p, gamma, wm, wc, Q, S0, Sv, pt, fo, Xs, xm, Pm, False)
            if H:
                for i in range(hs.shape[0]):
                    if hs[i] == 1:
                        for a in range(n):
                            pred[i, r, k, a] = xm[a]
                if H > 1 and k + 2 <= K - 1:
                    xa[:] = xm
                    Pa[:, :] = Pm
                    for j in range(2, H + 1):
                        if k + j > K - 1:
                            break
                        _load(u, r, k + j - 1, uu)
                        _ukf_time(xav, Pa, uu, p, gamma, wm, wc, Q, S0, Sv, pt, fo, Xs, xb, Pb, j == H)
                        xa[:] = xb
                        Pa[:, :] = Pb
                        for i in range(hs.shape[0]):
                            if hs[i] == j:
                                for a in range(n):
                                    pred[i, r, k, a] = xa[a]
        resets[r] = nres


# --------------------------------------------------------------------------------------- SR-UKF
# The constants of an SR-UKF (sr_constants): sc = (γ, √Wi, Wc0, √|Wc0|, sign0, augmented, c₀,
# c_q, √|c₀|), wm the weights aggregated on the 2n+1 state points (as UKF._wm), and for the
# augmented form's literal points (its fallback after a reset) Wm, Wc, idx, Voff, Noff.
#
# Compact time update. With additive noise the 2L+1 points share the 2n+1 state points Xs_j, so
# with d_j = Xs_j − x⁻ the columns of ReBEL's M = √Wi dX₁… come in groups whose M Mᵀ adds up
# exactly: the state points (√Wi d_j, j ≥ 1), the ± process-noise pairs (2 Wi γ² Sq Sqᵀ =
# c_q² Sq Sqᵀ) and the centre (Wi (2n + 2p) d₀d₀ᵀ, measurement-noise points included), and the
# rank-one term Wc0 d₀d₀ᵀ joins the centre: S⁻ = tria([c_q Sq, √Wi d₁…d₂ₙ, √c₀ d₀]) with
# c₀ = Wc0 + (2n + 2p) Wi (the aggregated centre weight) when c₀ > 0, else tria of the other
# columns downdated by √|c₀| d₀ (a failure resets, as the NumPy downdate does). The additive form
# is the same with c_q = 1 and c₀ = Wc0. The same factor as SRUKF._time to rounding, from a QR of
# 6 × 19 (whose lower-triangular block c_q Sq it does not fill) instead of 6 × 30.
#
# Compact measurement update. h is linear (the first three states), so the points' moments are
# exact: ŷ = x⁻[:3], P_yy = S⁻[:3] S⁻[:3]ᵀ + R, so Sy = tria([Sr, S⁻[:3]]), and
# P_xy = S⁻ S⁻[:3]ᵀ. This needs S⁻ to be the factor of the points' covariance, which fails only
# after an augmented-form reset (S⁻ = S0 while the points stay); then the literal points are used
# (the additive form redraws its points from S0, so it stays exact).


@_jit
def sr_time(xb, Sb, i, uu, p, sc, wm, Sq, S0, pt, fo, Xs, Lw, Bw, v, xm, Sm, o, mean_only):
    """The SR-UKF time update of (xb[i], Sb[i]) (compact form, see above): xm[o], Sm[o] and the
    propagated state points Xs[o] (2n+1, n), Xs[o, 0] = f(x, u). Returns True when S⁻ failed
    (Sm[o] = S0 then). Lw (n, n), Bw (n, 2n + [c₀ > 0]) scratch. mean_only: Xs and xm only."""
    n = xb.shape[1]
    gamma, sqrtWi, Wc0, c0, cq, sqrtc0 = sc[0], sc[1], sc[2], sc[6], sc[7], sc[8]
    _points_f(xb, i, Sb, i, uu, p, gamma, pt, fo, Xs, o)
    npts = 2 * n + 1
    for a in range(n):
        s = 0.0
        for j in range(npts):
            s += wm[j] * Xs[o, j, a]
        xm[o, a] = s
    if mean_only:
        return False
    for a in range(n):
        xa = xm[o, a]
        for j in range(1, npts):
            Bw[a, j - 1] = sqrtWi * (Xs[o, j, a] - xa)
        if c0 > 0.0:
            Bw[a, 2 * n] = sqrtc0 * (Xs[o, 0, a] - xa)
        for b in range(n):
            Lw[a, b] = cq * Sq[a, b]
    tria_lb(Lw, Bw)
    failed = False
    if c0 < 0.0:
        for a in range(n):
            v[a] = sqrtc0 * (Xs[o, 0, a] - xm[o, a])
        failed = not _update1(Lw, v, -1)
    elif Wc0 != 0.0:
        failed = not _finite2(Lw)          # the NumPy rank-one update refuses non-finite factors
    if failed:
        for a in range(n):
            for b in range(n):
                Sm[o, a, b] = S0[a, b]
    else:
        for a in range(n):
            for b in range(n):
                Sm[o, a, b] = Lw[a, b]
    return failed


@_jit
def sr_moments(xm, Sm, i, Sr, Lc, Bc, ym, Sy, Pxy, o):
    """ŷ, Sy, Pxy of the prior (xm[i], Sm[i]) in the compact form (see above) into ym[o], Sy[o],
    Pxy[o]. Lc (p, p), Bc (p, n) scratch."""
    n = xm.shape[1]
    p = ym.shape[1]
    for b in range(p):
        ym[o, b] = xm[i, b]
        for k in range(n):
            Bc[b, k] = Sm[i, b, k]
        for k in range(p):
            Lc[b, k] = Sr[b, k]
    tria_lb(Lc, Bc)
    for a in range(p):
        for b in range(p):
            Sy[o, a, b] = Lc[a, b]
    for a in range(n):
        for b in range(p):
            s = 0.0
            for k in range(min(a, b) + 1):
                s += Sm[i, a, k] * Sm[i, b, k]
            Pxy[o, a, b] = s


@_jit
def sr_measurement(X, dX, sc, Wm, Wc, Noff, Sr, B, ym, dY, Sy, Sy_keep, v, Pxy):
    """ŷ, Sy, Pxy of the literal points X, dX (SRUKF._measurement, h = the first 3 states); returns
    True when the Sy update failed (Sy = the outer-point factor then)."""
    P, n = X.shape
    p = ym.shape[0]
    sqrtWi, Wc0, sqrtWc0, sign0, aug = sc[1], sc[2], sc[3], sc[4], sc[5] != 0.0
    for b in range(p):
        s = 0.0
        for j in range(P):
            s += Wm[j] * (X[j, b] + Noff[j, b])
        ym[b] = s
    for j in range(P):
        for b in range(p):
            dY[j, b] = (X[j, b] + Noff[j, b]) - ym[b]
    for b in range(p):
        for j in range(1, P):
            B[b, j - 1] = sqrtWi * dY[j, b]
        if not aug:
            for k in range(p):
                B[b, P - 1 + k] = Sr[b, k]
    tria_rows(B, Sy)
    failed = False
    if Wc0 != 0.0:
        Sy_keep[:, :] = Sy
        for b in range(p):
            v[b] = sqrtWc0 * dY[0, b]
        if not _update1(Sy, v, sign0):
            failed = True
            Sy[:, :] = Sy_keep
    for a in range(n):
        for b in range(p):
            s = 0.0
            for j in range(P):
                s += Wc[j] * dX[j, a] * dY[j, b]
            Pxy[a, b] = s
    return failed


@_jit
def sr_moments_literal(Xs, i, sc, Wm, Wc, idx, Voff, Noff, Sr, ym, Sy, Pxy, o):
    """The augmented form's literal measurement moments (after a reset of S⁻): the points
    X_j = Xs[i, idx_j] + Voff_j (SRUKF._propagate) through SRUKF._measurement. Rare: allocates."""
    P = Wm.shape[0]
    n = Xs.shape[2]
    p = ym.shape[1]
    X = np.empty((P, n))
    dX = np.empty((P, n))
    for j in range(P):
        for a in range(n):
            X[j, a] = Xs[i, idx[j], a] + Voff[j, a]
    for a in range(n):
        s = 0.0
        for j in range(P):
            s += Wm[j] * X[j, a]
        for j in range(P):
            dX[j, a] = X[j, a] - s
    y1 = np.empty(p)
    S1 = np.empty((p, p))
    C1 = np.empty((n, p))
    failed = sr_measurement(X, dX, sc, Wm, Wc, Noff, Sr, np.empty((p, P - 1)), y1, np.empty((P, p)), S1,
                            np.empty((p, p)), np.empty(p), C1)
    ym[o] = y1
    Sy[o] = S1
    Pxy[o] = C1
    return failed


@_jit
def sr_update(xm, Sm, Pxy, Sy, i, nu, S0, T, Kg, U, v, Lw, xp, Sp, o):
    """Posterior (xp[o], Sp[o]) from the prior xm[i], Sm[i] with Pxy[i], Sy[i] and the innovation nu
    (ukf.SRUKF._update); returns True when the downdate failed (Sp[o] = S0 then; xp[o] is the
    updated mean regardless)."""
    n = xm.shape[1]
    p = nu.shape[0]
    # K = Pxy (Sy Syᵀ)⁻¹: per row a of Pxy, solve Sy t = Pxy[a], then Syᵀ k = t
    for a in range(n):
        for l in range(p):
            s = Pxy[i, a, l]
            for k in range(l):
                s -= Sy[i, l, k] * T[k]
            T[l] = s / Sy[i, l, l]
        for l in range(p - 1, -1, -1):
            s = T[l]
            for k in range(l + 1, p):
                s -= Sy[i, k, l] * Kg[a, k]
            Kg[a, l] = s / Sy[i, l, l]
    for a in range(n):
        s = 0.0
        for l in range(p):
            s += Kg[a, l] * nu[l]
        xp[o, a] = xm[i, a] + s
    # U = K Sy, and S⁻ downdated by each column of U in turn
    for a in range(n):
        for k in range(p):
            s = 0.0
            for l in range(k, p):
                s += Kg[a, l] * Sy[i, l, k]
            U[a, k] = s
    for a in range(n):
        for b in range(n):
            Lw[a, b] = Sm[i, a, b]
    ok = _finite2(Lw) and _finite2(U)
    if ok:
        for k in range(p):
            for a in range(n):
                v[a] = U[a, k]
            if not cholupdate(Lw, v, -1):
                ok = False
                break
    src = Lw if ok else S0
    for a in range(n):
        for b in range(n):
            Sp[o, a, b] = src[a, b]
    return not ok


@_jit
def _maha_lower(Sy, i, nu, z):
    """νᵀ (Sy[i] Sy[i]ᵀ)⁻¹ ν by forward substitution."""
    p = nu.shape[0]
    d2 = 0.0
    for l in range(p):
        s = nu[l]
        for k in range(l):
            s -= Sy[i, l, k] * z[k]
        z[l] = s / Sy[i, l, l]
        d2 += z[l] * z[l]
    return d2


@_jit
def _sr_scratch(sc, n, p):
    """Scratch of sr_time (Lw, Bw) and sr_moments (Lc, Bc)."""
    return (np.empty((n, n)), np.empty((n, 2 * n + (1 if sc[6] > 0.0 else 0))), np.empty((p, p)),
            np.empty((p, n)))


@_jit
def srukf_run(y, u, x0, p, sc, wm, Wm, Wc, idx, Voff, Noff, Sq, Sr, S0, gate, tau, hs, xs, Ps, pred,
              rejected, nis, resets, store_P):
    """The SR-UKF on every run (shapes as ukf_run)."""
    R, K, _ = y.shape
    n = x0.shape[1]
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
    aug = sc[5] != 0.0
    Lw, Bw, Lc, Bc = _sr_scratch(sc, n, 3)
    X1 = np.empty((1, n))          # the state (x, S), the prior, the posterior: banks of one
    S1 = np.empty((1, n, n))
    xm = np.empty((1, n))
    Sm = np.empty((1, n, n))
    Xs = np.empty((1, 2 * n + 1, n))
    xp = np.empty((1, n))
    Sp = np.empty((1, n, n))
    XA = np.empty((1, n))          # the h-frame predictions: input and output, never the same array
    SA = np.empty((1, n, n))       # (passing one array as both made LLVM crash at interpreter exit)
    XB = np.empty((1, n))
    SB = np.empty((1, n, n))
    XsA = np.empty((1, 2 * n + 1, n))
    pt = np.empty(n)
    fo = np.empty(n)
    uu = np.empty(u.shape[2])
    v = np.empty(n)
    ym = np.empty((1, 3))
    Sy = np.empty((1, 3, 3))
    Pxy = np.empty((1, n, 3))
    T = np.empty(3)
    Kg = np.empty((n, 3))
    U = np.empty((n, 3))
    nu = np.empty(3)
    for r in range(R):
        for a in range(n):
            X1[0, a] = x0[r, a]
        S1[0] = S0
        nres = 0
        failed = False
        for k in range(K):
            if k > 0:
                _cp1(xm, 0, X1, 0)
                _cp2(Sm, 0, S1, 0)
                if failed:
                    nres += 1
                y0, y1, y2 = y[r, k, 0], y[r, k, 1], y[r, k, 2]
                if math.isfinite(y0) and math.isfinite(y1) and math.isfinite(y2):
                    fsy = False
                    if failed and aug:
                        fsy = sr_moments_literal(Xs, 0, sc, Wm, Wc, idx, Voff, Noff, Sr, ym, Sy, Pxy, 0)
                    else:
                        sr_moments(xm, Sm, 0, Sr, Lc, Bc, ym, Sy, Pxy, 0)
                    nu[0] = y0 - ym[0, 0]
                    nu[1] = y1 - ym[0, 1]
                    nu[2] = wrap(y2 - ym[0, 2])
                    d2 = _maha_lower(Sy, 0, nu, T)
                    nis[r, k] = d2
                    if gate and not d2 <= tau:
                        rejected[r, k] = True
                    else:
                        fup = sr_update(xm, Sm, Pxy, Sy, 0, nu, S0, T, Kg, U, v, Lw, xp, Sp, 0)
                        if fup or fsy:
                            nres += 1
                        _cp1(xp, 0, X1, 0)
                        _cp2(Sp, 0, S1, 0)
            for a in range(n):
                xs[r, k, a] = X1[0, a]
            if store_P:
                for a in range(n):
                    for b in range(n):
                        s = 0.0
                        for c in range(min(a, b) + 1):
                            s += S1[0, a, c] * S1[0, b, c]
                        Ps[r, k, a, b] = s
            if k == K - 1:
                break
            _load(u, r, k, uu)
            failed = sr_time(X1, S1, 0, uu, p, sc, wm, Sq, S0, pt, fo, Xs, Lw, Bw, v, xm, Sm, 0, False)
            if H:
                for i in range(hs.shape[0]):
                    if hs[i] == 1:
                        for a in range(n):
                            pred[i, r, k, a] = xm[0, a]
                if H > 1 and k + 2 <= K - 1:
                    _cp1(xm, 0, XA, 0)
                    _cp2(Sm, 0, SA, 0)
                    for j in range(2, H + 1):
                        if k + j > K - 1:
                            break
                        _load(u, r, k + j - 1, uu)
                        sr_time(XA, SA, 0, uu, p, sc, wm, Sq, S0, pt, fo, XsA, Lw, Bw, v, XB, SB, 0, j == H)
                        _cp1(XB, 0, XA, 0)
                        _cp2(SB, 0, SA, 0)
                        for i in range(hs.shape[0]):
                            if hs[i] == j:
                                for a in range(n):
                                    pred[i, r, k, a] = XA[0, a]
        resets[r] = nres


# --------------------------------------------------------------------------------------- SPPF
@_jit
def _residual_ancestors(w, U, Nw, c, counts, anc):
    """resampling.resample(w, ·, 'residual') of one run with its N uniforms U: ⌊N w_i⌋ copies, the
    remainder stratified over the residual weights; anc (N,) sorted ancestors."""
    N = w.shape[0]
    t = 0.0
    for i in range(N):
        t += w[i]
    t2 = 0.0
    for i in range(N):
        Nw[i] = w[i] / t                       # _check_weights
        t2 += Nw[i]
    n_res = N
    for i in range(N):
        wi = Nw[i] / t2                        # ancestors_flat renormalizes
        a = N * wi
        b = math.floor(a)
        counts[i] = int(b)
        n_res -= counts[i]
        Nw[i] = a - b                          # the residual
    if n_res > 0:
        s = 0.0
        for i in range(N):
            s += Nw[i]
            c[i] = s
        last = c[N - 1]
        if not last > 0.0:
            last = 1.0
        Fprev = 0
        for i in range(N):
            a = n_res * (c[i] / last)
            kk = int(a)
            F = kk
            if kk < n_res and U[kk] < a - kk:
                F += 1
            counts[i] += F - Fprev
            Fprev = F
    j = 0
    for i in range(N):
        for _ in range(counts[i]):
            anc[j] = i
            j += 1


@_jit
def sppf_block(k0, k1, y, u, p, sc, wm, Wm, Wc, idx, Voff, Noff, Sq, Sr, S0, P0, LinvT, lconst, LqinvT, qconst,
               floor, carry_mean, thr, predict_noise, gate, tau, hs, eps, U, Xb, Sb, logw, w, resets, xs, Ps,
               pred, rejected, nis, store_P):
    """Steps k0 … k1−1 of the SPPF on every run; the bank (Xb (R, N, n), Sb (R, N, n, n), logw, w,
    resets) carries the state from one block to the next. eps (R, B, N, n) and U (R, B, N) are the
    normals and uniforms of step k at k − k0 (drawn in Python, as SPPF.correct draws them)."""
    R, K, _ = y.shape
    N, n = Xb.shape[1], Xb.shape[2]
    p_ = 3
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
    aug = sc[5] != 0.0
    Lw, Bw, Lc, Bc = _sr_scratch(sc, n, p_)
    logN = math.log(N)
    # the bank's prior (the SR-UKF time update of every particle); XsP[i, 0] = f(x_i, u)
    xm = np.empty((N, n))
    Sm = np.empty((N, n, n))
    XsP = np.empty((N, 2 * n + 1, n))
    tfail = np.zeros(N, np.bool_)
    # measurement moments, the proposal, the samples
    ym = np.empty((N, p_))
    Sy = np.empty((N, p_, p_))
    Pxy = np.empty((N, n, p_))
    fsy = np.zeros(N, np.bool_)
    mp = np.empty((N, n))
    Spr = np.empty((N, n, n))
    xsm = np.empty((N, n))
    lw = np.empty(N)
    wn = np.empty(N)
    # h-frame predictions of one particle: input and output (never the same array, see srukf_run)
    XA = np.empty((1, n))
    SA = np.empty((1, n, n))
    XB = np.empty((1, n))
    SB = np.empty((1, n, n))
    XsA = np.empty((1, 2 * n + 1, n))
    acc = np.empty((H + 1, n))
    # scratch
    pt = np.empty(n)
    fo = np.empty(n)
    uu = np.empty(u.shape[2])
    v = np.empty(n)
    T = np.empty(p_)
    Kg = np.empty((n, p_))
    U3 = np.empty((n, p_))
    nu = np.empty(p_)
    yh = np.empty(p_)
    Smix = np.empty((p_, p_))
    d = np.empty(n)
    est = np.empty(n)
    Pe = np.empty((n, n))
    Nw = np.empty(N)
    cdf = np.empty(N)
    counts = np.empty(N, np.int64)
    anc = np.empty(N, np.int64)
    for r in range(R):
        X = Xb[r]
        S = Sb[r]
        lwr = logw[r]
        wr = w[r]
        nres = resets[r]
        ready = False
        for k in range(k0, k1):
            jb = k - k0
            if k == 0:
                for a in range(n):
                    est[a] = X[0, a]
                Pe[:, :] = P0
            else:
                if not ready:
                    _load(u, r, k - 1, uu)
                    for i in range(N):
                        tfail[i] = sr_time(X, S, i, uu, p, sc, wm, Sq, S0, pt, fo, XsP, Lw, Bw, v, xm, Sm, i, False)
                for i in range(N):
                    if tfail[i]:
                        nres += 1
                y0, y1, y2 = y[r, k, 0], y[r, k, 1], y[r, k, 2]
                accept = False
                if math.isfinite(y0) and math.isfinite(y1) and math.isfinite(y2):
                    # every particle's predicted measurement; the moment-matched mixture gates
                    for i in range(N):
                        fsy[i] = False
                        if tfail[i] and aug:
                            fsy[i] = sr_moments_literal(XsP, i, sc, Wm, Wc, idx, Voff, Noff, Sr, ym, Sy, Pxy, i)
                        else:
                            sr_moments(xm, Sm, i, Sr, Lc, Bc, ym, Sy, Pxy, i)
                    for b in range(p_):
                        s = 0.0
                        for i in range(N):
                            s += wr[i] * ym[i, b]
                        yh[b] = s
                    for a in range(p_):
                        for b in range(a + 1):
                            s = 0.0
                            t = 0.0
                            for i in range(N):
                                s += wr[i] * (ym[i, a] - yh[a]) * (ym[i, b] - yh[b])
                                q = 0.0
                                for c in range(b + 1):
                                    q += Sy[i, a, c] * Sy[i, b, c]
                                t += wr[i] * q
                            Smix[a, b] = s + t
                            Smix[b, a] = s + t
                    nu[0] = y0 - yh[0]
                    nu[1] = y1 - yh[1]
                    nu[2] = wrap(y2 - yh[2])
                    d2 = _inv3_quad(Smix, nu)
                    nis[r, k] = d2
                    if gate and not d2 <= tau:
                        rejected[r, k] = True
                    else:
                        accept = True
                if accept:
                    # each particle's SR-UKF measurement update: the proposal N(m_i, S_i S_iᵀ)
                    for i in range(N):
                        nu[0] = y0 - ym[i, 0]
                        nu[1] = y1 - ym[i, 1]
                        nu[2] = wrap(y2 - ym[i, 2])
                        fup = sr_update(xm, Sm, Pxy, Sy, i, nu, S0, T, Kg, U3, v, Lw, mp, Spr, i)
                        if fup or fsy[i]:
                            nres += 1
                    # sample, weigh (likelihood × transition prior / proposal, floored), normalize
                    mx = -np.inf
                    has_nan = False
                    for i in range(N):
                        for a in range(n):
                            s = 0.0
                            for c in range(a + 1):
                                s += Spr[i, a, c] * eps[r, jb, i, c]
                            xsm[i, a] = mp[i, a] + s
                        d[0] = y0 - xsm[i, 0]
                        d[1] = y1 - xsm[i, 1]
                        d[2] = y2 - xsm[i, 2]
                        d[2] -= _TWO_PI * np.rint(d[2] * _INV_TWO_PI)
                        q = 0.0
                        for c in range(p_):
                            s = 0.0
                            for b in range(p_):
                                s += d[b] * LinvT[b, c]
                            q += s * s
                        loglik = lconst - 0.5 * q
                        for a in range(n):
                            d[a] = xsm[i, a] - XsP[i, 0, a]
                        q = 0.0
                        for c in range(n):
                            s = 0.0
                            for a in range(n):
                                s += d[a] * LqinvT[a, c]
                            q += s * s
                        logprior = qconst - 0.5 * q
                        q = 0.0
                        pd = 1.0
                        for a in range(n):
                            e = eps[r, jb, i, a]
                            q += e * e
                            pd *= abs(Spr[i, a, a])
                        if 0.0 < pd < np.inf:
                            ld = math.log(pd)
                        else:                                # under- or overflow: the sum of logs
                            ld = 0.0
                            for a in range(n):
                                ld += math.log(abs(Spr[i, a, a]))
                        logq = -0.5 * q - ld - 0.5 * n * _LOG2PI
                        if floor:
                            loglik = _log_floor(loglik)
                            logprior = _log_floor(logprior)
                            logq = _log_floor(logq)
                        lw[i] = lwr[i] + loglik + logprior - logq
                        if math.isnan(lw[i]):
                            has_nan = True
                        elif lw[i] > mx:
                            mx = lw[i]
                    if has_nan:
                        mx = np.nan
                    dead = not math.isfinite(mx)
                    if dead:
                        mx = 0.0
                    s = 0.0
                    for i in range(N):
                        wn[i] = 1.0 if dead else math.exp(lw[i] - mx)
                        s += wn[i]
                    dlog = -np.inf if dead else mx + math.log(s)
                    ok = math.isfinite(dlog)
                    for i in range(N):
                        wr[i] = wn[i] / s
                        lwr[i] = lw[i] - dlog if ok else -logN
                    # the estimate: the weighted samples, before resampling
                    for a in range(n):
                        s = 0.0
                        for i in range(N):
                            s += wr[i] * xsm[i, a]
                        est[a] = s
                    if store_P:
                        for a in range(n):
                            for b in range(a + 1):
                                s = 0.0
                                for i in range(N):
                                    s += wr[i] * (xsm[i, a] - est[a]) * (xsm[i, b] - est[b])
                                Pe[a, b] = s
                                Pe[b, a] = s
                    # carry (x, S) on, resampled where N_eff < threshold·N
                    Xc = mp if carry_mean else xsm
                    q = 0.0
                    for i in range(N):
                        q += wr[i] * wr[i]
                    if 1.0 / q < thr * N * (1.0 - 1e-9):
                        _residual_ancestors(wr, U[r, jb], Nw, cdf, counts, anc)
                        for i in range(N):
                            _cp1(Xc, anc[i], X, i)
                            _cp2(Spr, anc[i], S, i)
                            lwr[i] = -logN
                            wr[i] = 1.0 / N
                    else:
                        for i in range(N):
                            _cp1(Xc, i, X, i)
                            _cp2(Spr, i, S, i)
                else:
                    # predict only: the time-updated bank, its weights, the mixture's moments
                    for i in range(N):
                        _cp1(xm, i, X, i)
                        _cp2(Sm, i, S, i)
                    for a in range(n):
                        s = 0.0
                        for i in range(N):
                            s += wr[i] * xm[i, a]
                        est[a] = s
                    if store_P:
                        for a in range(n):
                            for b in range(a + 1):
                                s = 0.0
                                t = 0.0
                                for i in range(N):
                                    s += wr[i] * (xm[i, a] - est[a]) * (xm[i, b] - est[b])
                                    q = 0.0
                                    for c in range(b + 1):
                                        q += Sm[i, a, c] * Sm[i, b, c]
                                    t += wr[i] * q
                                Pe[a, b] = s + t
                                Pe[b, a] = s + t
            for a in range(n):
                xs[r, k, a] = est[a]
            if store_P:
                for a in range(n):
                    for b in range(n):
                        Ps[r, k, a, b] = Pe[a, b]
            ready = False
            if k == K - 1 or (k + 1 >= k1 and not (H and predict_noise)):
                continue
            # the next prior (the bank's time update with u_k): the next step's predict and the
            # first step of the h-frame predictions
            _load(u, r, k, uu)
            for i in range(N):
                tfail[i] = sr_time(X, S, i, uu, p, sc, wm, Sq, S0, pt, fo, XsP, Lw, Bw, v, xm, Sm, i, False)
            ready = k + 1 < k1
            if not H:
                continue
            acc[:, :] = 0.0
            for i in range(N):
                wi = wr[i]
                if predict_noise:
                    for a in range(n):
                        acc[1, a] += wi * xm[i, a]
                    _cp1(xm, i, XA, 0)
                    _cp2(Sm, i, SA, 0)
                else:
                    for a in range(n):
                        acc[1, a] += wi * XsP[i, 0, a]
                        XA[0, a] = XsP[i, 0, a]
                for j in range(2, H + 1):
                    if k + j > K - 1:
                        break
                    _load(u, r, k + j - 1, uu)
                    if predict_noise:
                        sr_time(XA, SA, 0, uu, p, sc, wm, Sq, S0, pt, fo, XsA, Lw, Bw, v, XB, SB, 0, j == H)
                        _cp1(XB, 0, XA, 0)
                        _cp2(SB, 0, SA, 0)
                    else:
                        for a in range(n):
                            pt[a] = XA[0, a]
                        f_into(pt, uu, p, fo)
                        for a in range(n):
                            XA[0, a] = fo[a]
                    for a in range(n):
                        acc[j, a] += wi * XA[0, a]
            for i in range(hs.shape[0]):
                if k + hs[i] <= K - 1:
                    for a in range(n):
                        pred[i, r, k, a] = acc[hs[i], a]
        resets[r] = nres


# --------------------------------------------------------------------------------------- Python side
def _common(flt, y, horizons, store_covariance):
    m = flt.model
    R, K, _ = y.shape
    hs = np.array(horizons, dtype=np.int64)
    xs = np.empty((R, K, m.n))
    Ps = np.empty((R, K, m.n, m.n)) if store_covariance else np.empty((0, 0, 0, 0))
    pred = np.full((len(hs), R, K, m.n), np.nan)
    rejected = np.zeros((R, K), bool)
    nis = np.full((R, K), np.nan)
    resets = np.zeros(R, np.int64)
    tau = np.inf if flt.threshold is None else float(flt.threshold)
    return hs, xs, Ps, pred, rejected, nis, resets, tau


def _result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance):
    return (xs, Ps if store_covariance else None, {h: pred[i] for i, h in enumerate(horizons)},
            rejected, nis, resets.astype(int))


def ukf_unavailable(flt):
    from . import compiled
    if flt.options["literal"]:
        return "the kernel runs the fast path (literal=False), which equals the literal points to rounding"
    return compiled.supports_model(flt.model)


def srukf_unavailable(flt):
    from . import compiled
    return compiled.supports_model(flt.model)


def run_ukf(flt, y, u, horizons, x0, store_covariance):
    from . import compiled
    m = flt.model
    hs, xs, Ps, pred, rejected, nis, resets, tau = _common(flt, y, horizons, store_covariance)
    ukf_run(y, np.ascontiguousarray(u), x0, m.P0, flt._S0, m.Q, m.R, compiled.model_params(m),
            float(flt._gamma), np.ascontiguousarray(flt._wm, dtype=float), np.ascontiguousarray(flt._wc, dtype=float),
            flt.gate, tau, hs, xs, Ps, pred, rejected, nis, resets, store_covariance)
    return _result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)


def sr_constants(flt):
    """(sc, wm, Wm, Wc, idx, Voff, Noff, Sq, Sr, S0) of an SR-UKF instance (see the SR-UKF section)."""
    m = flt.model
    n, p = m.n, m.p
    P = 2 * flt._L + 1
    if flt._aug:
        idx, Voff, Noff = flt._idx.astype(np.int64), flt._Voff, flt._Noff
        c0 = float(np.bincount(flt._idx, weights=flt._Wc)[0])
        cq = math.sqrt(2.0 * flt._Wi) * flt._gamma
    else:
        idx, Voff, Noff = np.arange(P, dtype=np.int64), np.zeros((P, n)), np.zeros((P, p))
        c0, cq = flt._Wc0, 1.0
    wm = np.bincount(idx, weights=flt._Wm, minlength=2 * n + 1)[:2 * n + 1] if flt._aug else np.array(flt._Wm)
    sc = np.array([flt._gamma, flt._sqrtWi, flt._Wc0, flt._sqrtWc0, float(flt._sign0), 1.0 if flt._aug else 0.0,
                   c0, cq, math.sqrt(abs(c0))])
    f = lambda a: np.array(a, dtype=float, order="C")       # noqa: E731 (writeable C copies: one signature)
    return (sc, f(wm), f(flt._Wm), f(flt._Wc), idx, f(Voff), f(Noff), f(flt._Sq), f(flt._Sr), f(flt._S0))


def run_srukf(flt, y, u, horizons, x0, store_covariance):
    from . import compiled
    hs, xs, Ps, pred, rejected, nis, resets, tau = _common(flt, y, horizons, store_covariance)
    srukf_run(y, np.ascontiguousarray(u), x0, compiled.model_params(flt.model), *sr_constants(flt), flt.gate, tau,
              hs, xs, Ps, pred, rejected, nis, resets, store_covariance)
    return _result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)


# --------------------------------------------------------------------------------------- SPPF (Python)
def sppf_unavailable(flt):
    from . import compiled
    if flt.options["resampling"] != "residual":
        return f"the kernel resamples with 'residual' (the default), not {flt.options['resampling']!r}"
    return compiled.supports_model(flt.model)


#: numbers per block of pre-drawn normals (R × steps × N × n): bounds the memory of the draws
_DRAW_BLOCK = 1 << 20


def run_sppf(flt, y, u, horizons, x0, rng, store_covariance):
    from . import compiled
    m = flt.model
    R, K, _ = y.shape
    N, n = flt.N, m.n
    hs, xs, Ps, pred, rejected, nis, resets, tau = _common(flt, y, horizons, store_covariance)
    c = sr_constants(flt.ukf)
    S0 = c[-1]
    X = np.broadcast_to(x0[:, None, :], (R, N, n)).copy()
    S = np.broadcast_to(S0, (R, N, n, n)).copy()
    logw = np.full((R, N), -np.log(N))
    w = np.full((R, N), 1.0 / N)
    u = np.ascontiguousarray(u)
    lik = flt._lik
    opts = flt.options
    B = int(max(1, min(K, _DRAW_BLOCK // (R * N * (n + 1)))))
    eps = np.empty((R, B, N, n))
    U = np.empty((R, B, N))
    p = compiled.model_params(m)
    for k0 in range(0, K, B):
        k1 = min(K, k0 + B)
        for k in range(max(k0, 1), k1):           # SPPF.correct: ε (N, n), then the resampler's N uniforms
            eps[:, k - k0] = rng.standard_normal((N, n))
            U[:, k - k0] = rng.random((N,))
        sppf_block(k0, k1, y, u, p, *c, m.P0,
                   np.ascontiguousarray(lik.Linv_T), float(lik.const), np.ascontiguousarray(flt._LqinvT),
                   float(flt._qconst), bool(opts["floor"]), opts["carry"] == "mean",
                   float(opts["resample_threshold"]), bool(opts["predict_noise"]), flt.gate, tau, hs, eps, U,
                   X, S, logw, w, resets, xs, Ps, pred, rejected, nis, store_covariance)
    return _result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)
