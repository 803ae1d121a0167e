r"""Compiled kernels (numba) of the unscented family: UKF, SR-UKF, and the SPPF (a bank of SR-UKFs).

The design is that of :mod:`paperkit.filters.compiled`: each kernel is the filter's step for ONE
run, written as plain loops on small arrays, inside the loops over runs (outer) and time (inner);
the NumPy classes stay the tested reference and a compiled run equals them to rounding
(``tests/test_compiled.py``). What each kernel computes, in the NumPy code's terms:

* **UKF** (:class:`~paperkit.filters.ukf.UKF`, its default fast path, either form): the 2n+1
  distinct state points x, x ± γ S[:, i] (S = chol(P), a failed factorization resets to P0 and is
  counted) through f with the aggregated weights, P⁻ = Σ Wc dX dXᵀ + Q; the exact linear
  measurement update (ŷ = H x⁻, P_xy = P⁻Hᵀ, P_yy = H P⁻Hᵀ + R).
* **SR-UKF** (:class:`~paperkit.filters.ukf.SRUKF`): the literal points (31 augmented, or 13 plus
  Q), S⁻ = tria(√Wi dX₁…) then a rank-one update (Wc0 > 0) or downdate (Wc0 < 0) with √|Wc0| dX₀,
  S_y likewise, K = (P_xy / S_yᵀ) / S_y and the posterior factor S⁻ downdated by the columns of
  K S_y; a failed S⁻ or posterior downdate resets S to chol(P0), a failed S_y downdate keeps the
  outer-point factor; both are counted as in the NumPy filter.
* **SPPF** (:class:`~paperkit.filters.sppf.SPPF`): one SR-UKF per particle, the proposal sample,
  the three log densities with ReBEL's floors, residual resampling (stratified remainder), the
  bank-moment gate. Its random numbers are drawn in Python, per block of steps, by the very calls
  the NumPy filter makes on the same :class:`~paperkit.rng.BatchRNG` (same shapes, same order), and
  handed to the kernel, so both backends consume the same stream.

The h-frame predictions are those of the NumPy ``run()``: from each posterior, the filter's own
time update iterated h times (the UKF's and SR-UKF's full predict, the SPPF's bank of SR-UKF time
updates or the noise-free f), and the weighted mean; the first of these time updates is the next
step's prediction, which the kernels reuse.

The triangularization ``tria`` is a Householder LQ on the rows of M (no Q is formed, nothing is
allocated): the same factor as linalg.tria's QR to rounding.
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import _jit, f_into, wrap
from .compiled_linalg import cholesky, cholupdate

__all__ = ["ukf_run", "srukf_run", "run_ukf", "run_srukf", "ukf_unavailable", "srukf_unavailable"]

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
def _state_points_f(x, S, u, p, gamma, pt, Xs):
    """Xs[j] = f(point j, u) for the 2n+1 points x, x + γ S[:, i], x − γ S[:, i] (ReBEL order)."""
    n = x.shape[0]
    f_into(x, u, p, Xs[0])
    for i in range(n):
        for a in range(n):
            pt[a] = x[a] + gamma * S[a, i]
        f_into(pt, u, p, Xs[1 + i])
        for a in range(n):
            pt[a] = x[a] + (-gamma) * S[a, i]
        f_into(pt, u, p, Xs[1 + n + i])


@_jit
def _sym_lower_to_full(P):
    n = P.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s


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


# --------------------------------------------------------------------------------------- UKF
@_jit
def _ukf_time(x, P, u, p, gamma, wm, wc, Q, S0, S, pt, Xs, xm, Pm, mean_only):
    """The UKF fast-path time update from (x, P): xm, Pm (unless mean_only); returns True when
    chol(P) failed and S = chol(P0) was used."""
    n = x.shape[0]
    failed = not cholesky(P, S)
    if not failed:
        failed = not _finite2(S)
    if failed:
        S[:, :] = S0
    _state_points_f(x, S, u, p, gamma, pt, Xs)
    np_ = Xs.shape[0]
    for a in range(n):
        s = 0.0
        for j in range(np_):
            s += wm[j] * Xs[j, a]
        xm[a] = s
    if mean_only:
        return failed
    for j in range(np_):
        for a in range(n):
            Xs[j, a] -= xm[a]
    for a in range(n):
        for b in range(a + 1):
            s = 0.0
            for j in range(np_):
                s += wc[j] * Xs[j, a] * Xs[j, b]
            s += Q[a, b]
            Pm[a, b] = s
            Pm[b, a] = s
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
    P = np.empty((n, n))
    xm = np.empty(n)
    Pm = np.empty((n, n))
    S = np.empty((n, n))
    pt = np.empty(n)
    Xs = np.empty((npts, n))
    xa = np.empty(n)
    Pa = np.empty((n, n))
    xb = np.empty(n)
    Pb = np.empty((n, n))
    Si = np.empty((3, 3))
    Sy = np.empty((3, 3))
    G = np.empty((n, 3))
    nu = np.empty(3)
    for r in range(R):
        x[:] = x0[r]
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
                yk = y[r, k]
                if math.isfinite(yk[0]) and math.isfinite(yk[1]) and math.isfinite(yk[2]):
                    for i in range(3):
                        nu[i] = yk[i] - x[i]
                        for j in range(3):
                            Sy[i, j] = P[i, j] + Rm[i, j]
                    nu[2] = wrap(nu[2])
                    det = 0.0
                    a00, a01, a02 = Sy[0, 0], Sy[0, 1], Sy[0, 2]
                    a10, a11, a12 = Sy[1, 0], Sy[1, 1], Sy[1, 2]
                    a20, a21, a22 = Sy[2, 0], Sy[2, 1], Sy[2, 2]
                    c00 = a11 * a22 - a12 * a21
                    c01 = a12 * a20 - a10 * a22
                    c02 = a10 * a21 - a11 * a20
                    det = a00 * c00 + a01 * c01 + a02 * c02
                    Si[0, 0] = c00 / det
                    Si[1, 0] = c01 / det
                    Si[2, 0] = c02 / det
                    Si[0, 1] = (a02 * a21 - a01 * a22) / det
                    Si[1, 1] = (a00 * a22 - a02 * a20) / det
                    Si[2, 1] = (a01 * a20 - a00 * a21) / det
                    Si[0, 2] = (a01 * a12 - a02 * a11) / det
                    Si[1, 2] = (a02 * a10 - a00 * a12) / det
                    Si[2, 2] = (a00 * a11 - a01 * a10) / det
                    d2 = 0.0
                    for i in range(3):
                        for j in range(3):
                            d2 += nu[i] * Si[i, j] * nu[j]
                    nis[r, k] = d2
                    if gate and not d2 <= tau:
                        rejected[r, k] = True
                    else:
                        # K = P Hᵀ S⁻¹, x += K ν, P −= K H P, symmetrized
                        for i in range(n):
                            for j in range(3):
                                G[i, j] = P[i, 0] * Si[0, j] + P[i, 1] * Si[1, j] + P[i, 2] * Si[2, j]
                        for i in range(n):
                            x[i] += G[i, 0] * nu[0] + G[i, 1] * nu[1] + G[i, 2] * nu[2]
                        for i in range(n):
                            for j in range(n):
                                Pm[i, j] = P[i, j] - (G[i, 0] * P[0, j] + G[i, 1] * P[1, j] + G[i, 2] * P[2, j])
                        _sym_lower_to_full(Pm)
                        P[:, :] = Pm
            xs[r, k] = x
            if store_P:
                Ps[r, k] = P
            if k == K - 1:
                break
            # the time update to step k + 1: the next prior and the first h-frame prediction
            failed = _ukf_time(x, P, u[r, k], p, gamma, wm, wc, Q, S0, S, pt, Xs, xm, Pm, False)
            if H:
                for i in range(hs.shape[0]):
                    if hs[i] == 1:
                        pred[i, r, k, :] = xm
                if H > 1 and k + 2 <= K - 1:
                    xa[:] = xm
                    Pa[:, :] = Pm
                    for j in range(2, H + 1):
                        if k + j > K - 1:
                            break
                        _ukf_time(xa, Pa, u[r, k + j - 1], p, gamma, wm, wc, Q, S0, S, pt, Xs, xb, Pb, j == H)
                        xa[:] = xb
                        Pa[:, :] = Pb
                        for i in range(hs.shape[0]):
                            if hs[i] == j:
                                pred[i, r, k, :] = xa
        resets[r] = nres


# --------------------------------------------------------------------------------------- SR-UKF
@_jit
def sr_time(x, S, u, p, sc, Wm, Wc, idx, Voff, Sq, S0, pt, Xs, A, X, dX, xm, Sm, v, mean_only):
    """The SR-UKF time update (ukf.SRUKF._time) of one mean x and lower factor S: xm, Sm and the
    measurement points X, dX (P, n); Xs[0] = f(x, u). Returns True when the S⁻ update failed
    (Sm = S0 then). With mean_only, only Xs, X and xm are computed.
    sc = (γ, √Wi, Wc0, √|Wc0|, sign0, augmented)."""
    n = x.shape[0]
    gamma, sqrtWi, Wc0, sqrtWc0, sign0, aug = sc[0], sc[1], sc[2], sc[3], sc[4], sc[5] != 0.0
    _state_points_f(x, S, u, p, gamma, pt, Xs)
    P = Wm.shape[0]
    if aug:
        for j in range(P):
            for a in range(n):
                X[j, a] = Xs[idx[j], a] + Voff[j, a]
    else:
        for j in range(P):
            for a in range(n):
                X[j, a] = Xs[j, a]
    for a in range(n):
        s = 0.0
        for j in range(P):
            s += Wm[j] * X[j, a]
        xm[a] = s
    if mean_only:
        return False
    for j in range(P):
        for a in range(n):
            dX[j, a] = X[j, a] - xm[a]
    for a in range(n):
        for j in range(1, P):
            A[a, j - 1] = sqrtWi * dX[j, a]
        if not aug:
            for c in range(n):
                A[a, P - 1 + c] = Sq[a, c]
    tria_rows(A, Sm)
    failed = False
    if Wc0 != 0.0:
        for a in range(n):
            v[a] = sqrtWc0 * dX[0, a]
        if not _update1(Sm, v, sign0):
            failed = True
            Sm[:, :] = S0
    if not aug:                               # additive form: new points from (x⁻, S⁻)
        for a in range(n):
            X[0, a] = xm[a]
        for i in range(n):
            for a in range(n):
                X[1 + i, a] = xm[a] + gamma * Sm[a, i]
                X[1 + n + i, a] = xm[a] + (-gamma) * Sm[a, i]
        for j in range(P):
            for a in range(n):
                dX[j, a] = X[j, a] - xm[a]
    return failed


@_jit
def sr_measurement(X, dX, sc, Wm, Wc, Noff, Sr, B, ym, dY, Sy, Sy_keep, v, Pxy):
    """ŷ, Sy, Pxy of the points X, dX (ukf.SRUKF._measurement, h = the first 3 states); returns True
    when the Sy update failed (Sy = the outer-point factor then)."""
    P, n = X.shape
    p = ym.shape[0]
    sqrtWi, Wc0, sqrtWc0, sign0, aug = sc[1], sc[2], sc[3], sc[4], sc[5] != 0.0
    for b in range(p):
        s = 0.0
        if aug:
            for j in range(P):
                s += Wm[j] * (X[j, b] + Noff[j, b])
        else:
            for j in range(P):
                s += Wm[j] * X[j, b]
        ym[b] = s
    for j in range(P):
        for b in range(p):
            dY[j, b] = (X[j, b] + Noff[j, b] if aug else X[j, b]) - ym[b]
    for b in range(p):
        for j in range(1, P):
            B[b, j - 1] = sqrtWi * dY[j, b]
        if not aug:
            for c in range(p):
                B[b, P - 1 + c] = Sr[b, c]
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
def sr_update(x, Sm, Pxy, Sy, nu, S0, T, Kg, U, v, xp, Sp):
    """Posterior (xp, Sp) from x⁻, S⁻ (ukf.SRUKF._update); returns True when the downdate failed
    (Sp = S0 then; xp is the updated mean regardless)."""
    n = x.shape[0]
    p = nu.shape[0]
    # K = Pxy (Sy Syᵀ)⁻¹: per row a of Pxy, solve Sy t = Pxy[a], then Syᵀ k = t
    for a in range(n):
        for i in range(p):
            s = Pxy[a, i]
            for c in range(i):
                s -= Sy[i, c] * T[c]
            T[i] = s / Sy[i, i]
        for i in range(p - 1, -1, -1):
            s = T[i]
            for c in range(i + 1, p):
                s -= Sy[c, i] * Kg[a, c]
            Kg[a, i] = s / Sy[i, i]
    for a in range(n):
        s = 0.0
        for i in range(p):
            s += Kg[a, i] * nu[i]
        xp[a] = x[a] + s
    # U = K Sy, and S⁻ downdated by each column of U in turn
    for a in range(n):
        for c in range(p):
            s = 0.0
            for i in range(c, p):
                s += Kg[a, i] * Sy[i, c]
            U[a, c] = s
    Sp[:, :] = Sm
    ok = _finite2(Sp) and _finite2(U)
    if ok:
        for c in range(p):
            for a in range(n):
                v[a] = U[a, c]
            if not cholupdate(Sp, v, -1):
                ok = False
                break
    if not ok:
        Sp[:, :] = S0
    return not ok


@_jit
def _maha_lower(Sy, nu, z):
    """νᵀ (Sy Syᵀ)⁻¹ ν by forward substitution."""
    p = nu.shape[0]
    d2 = 0.0
    for i in range(p):
        s = nu[i]
        for c in range(i):
            s -= Sy[i, c] * z[c]
        z[i] = s / Sy[i, i]
        d2 += z[i] * z[i]
    return d2


@_jit
def srukf_run(y, u, x0, S0, p, sc, Wm, Wc, idx, Voff, Noff, Sq, Sr, gate, tau, hs, xs, Ps, pred,
              rejected, nis, resets, store_P):
    """The SR-UKF on every run (shapes as ukf_run)."""
    R, K, _ = y.shape
    n = x0.shape[1]
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
    P = Wm.shape[0]
    aug = sc[5] != 0.0
    ma = P - 1 if aug else P - 1 + n
    mb = P - 1 if aug else P - 1 + 3
    x = np.empty(n)
    S = np.empty((n, n))
    xm = np.empty(n)
    Sm = np.empty((n, n))
    pt = np.empty(n)
    Xs = np.empty((2 * n + 1, n))
    A = np.empty((n, ma))
    B = np.empty((3, mb))
    X = np.empty((P, n))
    dX = np.empty((P, n))
    dY = np.empty((P, 3))
    v = np.empty(n)
    ym = np.empty(3)
    Sy = np.empty((3, 3))
    Sy_keep = np.empty((3, 3))
    Pxy = np.empty((n, 3))
    T = np.empty(3)
    Kg = np.empty((n, 3))
    U = np.empty((n, 3))
    nu = np.empty(3)
    xp = np.empty(n)
    Sp = np.empty((n, n))
    xa = np.empty(n)
    Sa = np.empty((n, n))
    xb = np.empty(n)
    Sb = np.empty((n, n))
    Xa = np.empty((P, n))
    dXa = np.empty((P, n))
    for r in range(R):
        x[:] = x0[r]
        S[:, :] = S0
        nres = 0
        failed = False
        for k in range(K):
            if k > 0:
                x[:] = xm
                S[:, :] = Sm
                if failed:
                    nres += 1
                yk = y[r, k]
                if math.isfinite(yk[0]) and math.isfinite(yk[1]) and math.isfinite(yk[2]):
                    fsy = sr_measurement(X, dX, sc, Wm, Wc, Noff, Sr, B, ym, dY, Sy, Sy_keep, v, Pxy)
                    for i in range(3):
                        nu[i] = yk[i] - ym[i]
                    nu[2] = wrap(nu[2])
                    d2 = _maha_lower(Sy, nu, T)
                    nis[r, k] = d2
                    if gate and not d2 <= tau:
                        rejected[r, k] = True
                    else:
                        fup = sr_update(x, S, Pxy, Sy, nu, S0, T, Kg, U, v, xp, Sp)
                        if fup or fsy:
                            nres += 1
                        x[:] = xp
                        S[:, :] = Sp
            xs[r, k] = x
            if store_P:
                for a in range(n):
                    for b in range(n):
                        s = 0.0
                        for c in range(min(a, b) + 1):
                            s += S[a, c] * S[b, c]
                        Ps[r, k, a, b] = s
            if k == K - 1:
                break
            failed = sr_time(x, S, u[r, k], p, sc, Wm, Wc, idx, Voff, Sq, S0, pt, Xs, A, X, dX, xm, Sm, v,
                             False)
            if H:
                for i in range(hs.shape[0]):
                    if hs[i] == 1:
                        pred[i, r, k, :] = xm
                if H > 1 and k + 2 <= K - 1:
                    xa[:] = xm
                    Sa[:, :] = Sm
                    for j in range(2, H + 1):
                        if k + j > K - 1:
                            break
                        sr_time(xa, Sa, u[r, k + j - 1], p, sc, Wm, Wc, idx, Voff, Sq, S0, pt, Xs, A, Xa, dXa,
                                xb, Sb, v, j == H)
                        xa[:] = xb
                        Sa[:, :] = Sb
                        for i in range(hs.shape[0]):
                            if hs[i] == j:
                                pred[i, r, k, :] = xa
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
            float(flt.points.gamma), np.ascontiguousarray(flt.points.wm, dtype=float), np.ascontiguousarray(flt.points.wc, dtype=float),
            flt.gate, tau, hs, xs, Ps, pred, rejected, nis, resets, store_covariance)
    return _result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)


def sr_constants(flt):
    """(sc, Wm, Wc, idx, Voff, Noff, Sq, Sr, S0) of an SR-UKF instance, as the kernels take them."""
    m = flt.model
    n, p = m.n, m.p
    pts = flt.points
    P = 2 * pts.L + 1
    if flt._aug:
        idx, (Voff, Noff) = pts.index.astype(np.int64), pts.noise
    else:
        idx, Voff, Noff = np.arange(P, dtype=np.int64), np.zeros((P, n)), np.zeros((P, p))
    sc = np.array([pts.gamma, flt._sqrtWi, flt._Wc0, flt._sqrtWc0, float(flt._sign0), 1.0 if flt._aug else 0.0])
    return (sc, np.array(pts.Wm, dtype=float), np.array(pts.Wc, dtype=float), idx,
            np.ascontiguousarray(Voff, dtype=float), np.ascontiguousarray(Noff, dtype=float),
            np.ascontiguousarray(flt._Sq), np.ascontiguousarray(flt._Sr), np.ascontiguousarray(flt._S0))


def run_srukf(flt, y, u, horizons, x0, store_covariance):
    from . import compiled
    m = flt.model
    hs, xs, Ps, pred, rejected, nis, resets, tau = _common(flt, y, horizons, store_covariance)
    sc, Wm, Wc, idx, Voff, Noff, Sq, Sr, S0 = sr_constants(flt)
    srukf_run(y, np.ascontiguousarray(u), x0, S0, compiled.model_params(m), sc, Wm, Wc, idx, Voff, Noff, Sq, Sr,
              flt.gate, tau, hs, xs, Ps, pred, rejected, nis, resets, store_covariance)
    return _result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)
