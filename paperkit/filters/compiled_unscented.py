r"""Compiled kernels (numba) of the unscented family: UKF, SR-UKF, SPPF and GMSPPF (banks of SR-UKFs).

The design is that of :mod:`paperkit.filters.compiled`: each kernel is the filter's step for ONE
run, written as plain loops on small arrays, inside the loops over runs (outer) and time (inner);
the NumPy classes stay the tested reference and a compiled run equals them to rounding
(``tests/test_compiled.py``), except the GMSPPF's where the algorithm amplifies rounding
(:data:`GMSPPF_ROUNDING`). What each kernel computes, in the NumPy code's terms:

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
  bank-moment gate. Its random numbers are the NumPy filter's: the kernel draws them itself from
  the runs' PCG64 streams, in the order of the NumPy filter's calls on the same
  :class:`~paperkit.rng.BatchRNG` (:func:`sppf_plan`; :mod:`.compiled_random`, as the PF kernel
  does), or, for generators other than PCG64, has them served from Python per block of steps, so
  both backends consume the same stream.
* **GMSPPF** (:class:`~paperkit.filters.gmsppf.GMSPPF`): a bank of SR-UKFs for the mixture's
  components, importance sampling from the posterior mixture, and the EM refit of gmm.py (k-means
  start, floors, collapse resets) for one run at a time, with the same draws (:func:`gmsppf_plan`,
  drawn as the SPPF's). Without the IF (after an accepted outlier) or with few particles and several
  components (a singular refit) its runs part from NumPy's, as NumPy's own runs part when the
  measurements change by one ulp (:data:`GMSPPF_ROUNDING`): the algorithm, not the kernel, amplifies
  rounding there.

The h-frame predictions are those of the NumPy ``run()``: from each posterior, the filter's own
time update iterated h times (the UKF's and SR-UKF's full predict, the SPPF's bank of SR-UKF time
updates or the noise-free f, and the weighted mean); the first of these time updates is the next
step's prediction, which the kernels reuse.

The triangularization ``tria`` is a Householder LQ on the rows of M (no Q is formed, nothing is
allocated): the same factor as linalg.tria's QR to rounding.

Performance notes. The loops over runs and time (``_ukf_loops``, ``_srukf_loops``) and the
per-step helpers are compiled without numba's reference counting (``_jit(refcount=False)``); the
kernels that call the loops allocate their scratch. With reference counting, every array a function
takes, and every variable an inlined helper binds to one, costs two atomic updates per call: a
quarter of the UKF's and SR-UKF's samples in perf, which run 17% and 14% faster without them. The
bank helpers take whole arrays and an index (``xb, i`` for ``xb[i]``) and copy through small scratch
arrays rather than pass array views, which the refcounted kernels would count. The exps and logs of
the mixture densities (EM included) and the exps of the weights' normalization are
:func:`~paperkit.filters.compiled_particle.exp_poly` and ``log_poly``, in loops over the points
alone: libm's do not vectorize, and took about 40% of the GMSPPF kernel's time. They are within
1 ulp of libm's, as NumPy's own SIMD exp and log are, so the kernels still equal the NumPy filters
to rounding (where rounding is not amplified: :data:`GMSPPF_ROUNDING`). The GMSPPF's weighted
sums over the points (the EM's M-step, the estimate) may be reassociated (``_jit_sums``), so that
they too vectorize: about 15% of the kernel's time.
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import (_jit, correct_direct, correct_scratch, cp1, cp2, f_rows_inplace, inv3, kernel_outputs,
                       kernel_result, logaddexp, quad3, wrap)
from .compiled_linalg import cholesky, cholupdate
from .compiled_particle import draw_blocks, exp_poly, log_poly
from .compiled_random import streams as _streams, take_or_serve as _take, unserved as _unserved

__all__ = ["ukf_run", "ukf_advance", "ukf_ahead", "srukf_run", "sppf_block", "gmsppf_block", "gmm_fit1", "run_ukf",
           "advance_ukf", "ahead_ukf", "run_srukf", "run_sppf", "run_gmsppf", "ukf_unavailable", "srukf_unavailable",
           "sppf_unavailable", "gmsppf_unavailable"]

_LOG2PI = math.log(2.0 * math.pi)
_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI
_LOG_FLOOR = math.log(1e-99)
_LOGE2 = math.log(2.0)


# --------------------------------------------------------------------------------------- helpers
#: :func:`~.compiled._jit` with reassociation, for the weighted sums over the points
_jit_sums = _jit(reassoc=True, refcount=False)


@_jit(refcount=False)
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


@_jit(refcount=False)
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


@_jit(refcount=False)
def _finite2(A):
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if not math.isfinite(A[i, j]):
                return False
    return True


@_jit(refcount=False)
def _finite1(v):
    for i in range(v.shape[0]):
        if not math.isfinite(v[i]):
            return False
    return True


@_jit(inline=True)
def _update1(S, v, sign):
    """linalg.cholupdate of one vector v (consumed): False where it fails (a non-finite input, or a
    downdate that would not be positive definite); S then holds garbage."""
    if not (_finite2(S) and _finite1(v)):
        return False
    return cholupdate(S, v, sign)


@_jit(inline=True)
def _points_f(xb, i, Sb, si, uu, p, gamma, Xs, o):
    """Xs[o, j] = f(point j, uu) for the 2n+1 points x, x ± γ S[:, l] (ReBEL order) of x = xb[i],
    S = Sb[si]: the points are written into Xs[o] and f is applied there in place, in one call
    (the model's subexpressions of the parameters and the input computed once, not per point)."""
    n = xb.shape[1]
    for a in range(n):
        xa = xb[i, a]
        Xs[o, 0, a] = xa
        for l in range(n):
            Xs[o, 1 + l, a] = xa + gamma * Sb[si, a, l]
            Xs[o, 1 + n + l, a] = xa + (-gamma) * Sb[si, a, l]
    f_rows_inplace(Xs[o], uu, p)


# Index-style copies, for the refcounted particle block kernels (sppf_block, gmsppf_block), where a
# view (src[i]) costs two reference-count updates; refcount-free code copies views with
# compiled.cp1 / cp2 instead, and reads a frame's u[r, k] as a view.

@_jit(refcount=False)
def _load(src, r, k, dst):
    """dst = src[r, k] (a 3-D array's row, without a view)."""
    for a in range(dst.shape[0]):
        dst[a] = src[r, k, a]


@_jit(refcount=False)
def _cp1(src, i, dst, o):
    """dst[o] = src[i] for banks of vectors."""
    for a in range(src.shape[1]):
        dst[o, a] = src[i, a]


@_jit(refcount=False)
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
        if t > 45.0 and abs(x) >= 1e-3:
            return x                                # e ≤ exp(-45) ≈ 2.9e-20 < 5e-17 · 1e-3: as below, without exp
        e = math.exp(-t)
        if e < 5e-17 * abs(x):
            return x
        return x + math.log1p(e)
    return logaddexp(x, _LOG_FLOOR)


# --------------------------------------------------------------------------------------- UKF
@_jit(refcount=False)
def _ukf_time(x, P, uu, p, gamma, wm, wc, Q, S0, S, Xs, xo, Po, mean_only):
    """The UKF fast-path time update of x (n,) and P: xo, Po (unless mean_only); returns True when
    chol(P) failed and S = chol(P0) was used. S (n, n) and the points Xs (2n+1, n) are scratch."""
    n = x.shape[0]
    failed = not cholesky(P, S)
    if not failed:
        failed = not _finite2(S)
    if failed:
        cp2(S0, S)
    # the 2n+1 points x, x ± γ S[:, l] (ReBEL order), then f on them in place
    for a in range(n):
        xa = x[a]
        Xs[0, a] = xa
        for l in range(n):
            Xs[1 + l, a] = xa + gamma * S[a, l]
            Xs[1 + n + l, a] = xa + (-gamma) * S[a, l]
    f_rows_inplace(Xs, uu, p)
    if n == 6:
        _mean_cov6(Xs, wm, wc, Q, xo, Po, mean_only)
    else:
        _mean_cov(Xs, wm, wc, Q, xo, Po, mean_only)
    return failed


@_jit(refcount=False)
def _mean_cov(Xs, wm, wc, Q, xo, Po, mean_only):
    """_ukf_time's x⁻ = Σ_j Wm_j X_j and P⁻ = Σ_j Wc_j dX_j dX_jᵀ + Q of the points Xs (2n+1, n), which
    become the deviations dX unless mean_only (any n; :func:`_mean_cov6` for n = 6)."""
    npts, n = Xs.shape
    for a in range(n):
        s = 0.0
        for j in range(npts):
            s += wm[j] * Xs[j, a]
        xo[a] = s
    if mean_only:
        return
    for j in range(npts):
        for a in range(n):
            Xs[j, a] -= xo[a]
    # P⁻[a, b] = Σ_j Wc_j dX_ja dX_jb + Q_ab, two entries per pass over the points (two independent
    # sums in flight instead of one chain of additions; each entry's sum in the same order)
    for a in range(n):
        b = 0
        while b < a:
            s = 0.0
            t = 0.0
            for j in range(npts):
                wa = wc[j] * Xs[j, a]
                s += wa * Xs[j, b]
                t += wa * Xs[j, b + 1]
            s += Q[a, b]
            t += Q[a, b + 1]
            Po[a, b] = s
            Po[b, a] = s
            Po[a, b + 1] = t
            Po[b + 1, a] = t
            b += 2
        if b == a:
            s = 0.0
            for j in range(npts):
                s += wc[j] * Xs[j, a] * Xs[j, a]
            Po[a, a] = s + Q[a, a]


@_jit(inline=True)
def _outer6(acc, w, d0, d1, d2, d3, d4, d5):
    """acc + the lower triangle of (w d) dᵀ for d (6,), row by row (00, 10, 11, 20, …, 55): the 21
    accumulators of a weighted covariance for n = 6, one point's terms, as (w·d_a)·d_b."""
    e0 = w * d0
    e1 = w * d1
    e2 = w * d2
    e3 = w * d3
    e4 = w * d4
    e5 = w * d5
    return (acc[0] + e0 * d0,
            acc[1] + e1 * d0, acc[2] + e1 * d1,
            acc[3] + e2 * d0, acc[4] + e2 * d1, acc[5] + e2 * d2,
            acc[6] + e3 * d0, acc[7] + e3 * d1, acc[8] + e3 * d2, acc[9] + e3 * d3,
            acc[10] + e4 * d0, acc[11] + e4 * d1, acc[12] + e4 * d2, acc[13] + e4 * d3, acc[14] + e4 * d4,
            acc[15] + e5 * d0, acc[16] + e5 * d1, acc[17] + e5 * d2, acc[18] + e5 * d3, acc[19] + e5 * d4,
            acc[20] + e5 * d5)


@_jit(refcount=False)
def _mean_cov6(Xs, wm, wc, Q, xo, Po, mean_only):
    """:func:`_mean_cov` for n = 6, each sum over the points in the same order as its loops (so the
    same rounding, bit for bit: tests/test_compiled_unscented.py), but all of them in one pass, as
    independent accumulators: the loops' short chains of additions cost more than the products (the
    time update 430 -> 336 ns). Xs becomes the deviations dX unless mean_only."""
    npts = wm.shape[0]
    m0 = m1 = m2 = m3 = m4 = m5 = 0.0
    for j in range(npts):
        w = wm[j]
        m0 += w * Xs[j, 0]
        m1 += w * Xs[j, 1]
        m2 += w * Xs[j, 2]
        m3 += w * Xs[j, 3]
        m4 += w * Xs[j, 4]
        m5 += w * Xs[j, 5]
    xo[0], xo[1], xo[2], xo[3], xo[4], xo[5] = m0, m1, m2, m3, m4, m5
    if mean_only:
        return
    acc = (0.0,) * 21
    for j in range(npts):
        d0 = Xs[j, 0] - m0
        d1 = Xs[j, 1] - m1
        d2 = Xs[j, 2] - m2
        d3 = Xs[j, 3] - m3
        d4 = Xs[j, 4] - m4
        d5 = Xs[j, 5] - m5
        Xs[j, 0], Xs[j, 1], Xs[j, 2], Xs[j, 3], Xs[j, 4], Xs[j, 5] = d0, d1, d2, d3, d4, d5
        acc = _outer6(acc, wc[j], d0, d1, d2, d3, d4, d5)
    k = 0
    for a in range(6):
        for b in range(a + 1):
            v = acc[k] + Q[a, b]
            Po[a, b] = v
            Po[b, a] = v
            k += 1


@_jit(inline=True)
def _ukf_scratch(n, npts, m):
    """The arrays of one track's UKF time update: x (n,), P, the updated xo, Po, S (n, n),
    uu (m,) and the points Xs (npts, n)."""
    return (np.empty(n), np.empty((n, n)), np.empty(n), np.empty((n, n)), np.empty((n, n)), np.empty(m),
            np.empty((npts, n)))


@_jit
def ukf_run(y, u, x0, P0, S0, Q, Rm, p, gamma, wm, wc, gate, tau, hs, xs, Ps, pred, rejected, nis,
            resets, store_P):
    """The UKF (fast path) on every run: y (R, K, 3), u (R, K, 3), x0 (R, n); writes xs, Ps (if
    store_P), pred (len(hs), R, K, n) where k + h < K, rejected, nis, resets (R,)."""
    n = x0.shape[1]
    x, P, xm, Pm, S, _, Xs = _ukf_scratch(n, wm.shape[0], u.shape[2])
    Sy, Si, G, nu = correct_scratch(n)
    _ukf_loops(y, u, x0, P0, S0, Q, Rm, p, gamma, wm, wc, gate, tau, hs, xs, Ps, pred, rejected, nis, resets,
               store_P, x, P, xm, Pm, S, Xs, np.empty(n), np.empty((n, n)), np.empty(n), np.empty((n, n)),
               Sy, Si, G, nu)


@_jit(refcount=False)
def _ukf_loops(y, u, x0, P0, S0, Q, Rm, p, gamma, wm, wc, gate, tau, hs, xs, Ps, pred, rejected, nis, resets,
               store_P, x, P, xm, Pm, S, Xs, xa, Pa, xb, Pb, Sy, Si, G, nu):
    """ukf_run's loops over runs and time, on the scratch arrays it allocates: the prior x, P, the next
    prior xm, Pm, the h-frame predictions' xa, Pa and xb, Pb (the frames' y and u are read through
    views, which cost nothing without reference counting)."""
    R, K, _ = y.shape
    n = x0.shape[1]
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
    for r in range(R):
        for a in range(n):
            x[a] = x0[r, a]
        cp2(P0, P)
        nres = 0
        failed = False
        for k in range(K):
            if k > 0:
                # the prior of step k was computed at the end of step k − 1
                cp1(xm, x)
                cp2(Pm, P)
                if failed:
                    nres += 1
                d2, refused = correct_direct(x, P, y[r, k], Rm, gate, tau, Sy, Si, G, nu, Pm)
                if not math.isnan(d2):
                    nis[r, k] = d2
                rejected[r, k] = refused
            for a in range(n):
                xs[r, k, a] = x[a]
            if store_P:
                for a in range(n):
                    for b in range(n):
                        Ps[r, k, a, b] = P[a, b]
            if k == K - 1:
                break
            # the time update to step k + 1: the next prior and the first h-frame prediction
            failed = _ukf_time(x, P, u[r, k], p, gamma, wm, wc, Q, S0, S, Xs, xm, Pm, False)
            if H:
                for i in range(hs.shape[0]):
                    if hs[i] == 1:
                        for a in range(n):
                            pred[i, r, k, a] = xm[a]
                if H > 1 and k + 2 <= K - 1:
                    cp1(xm, xa)
                    cp2(Pm, Pa)
                    for j in range(2, H + 1):
                        if k + j > K - 1:
                            break
                        _ukf_time(xa, Pa, u[r, k + j - 1], p, gamma, wm, wc, Q, S0, S, Xs, xb, Pb, j == H)
                        cp1(xb, xa)
                        cp2(Pb, Pa)
                        for i in range(hs.shape[0]):
                            if hs[i] == j:
                                for a in range(n):
                                    pred[i, r, k, a] = xa[a]
        resets[r] = nres


@_jit
def ukf_advance(x, P, y, u, S0, Q, Rm, p, gamma, wm, wc, gate, tau, d2, resets):
    """One frame of every track, in place on x (R, n), P (R, n, n) and resets (R,) (:meth:`Filter.advance`,
    for a tracker): the time update with u (R, m) (a P that Cholesky cannot factor: S = chol(P0),
    counted), the IF and the measurement update with y (R, 3), NaN rows not seen. Writes d2 (R,) (NaN
    without a measurement); returns the refused (R,) bool."""
    R, n = x.shape
    xr, Pr, xm, Pm, S, uu, Xs = _ukf_scratch(n, wm.shape[0], u.shape[1])
    Sy, Si, G, nu = correct_scratch(n)
    refused = np.zeros(R, np.bool_)
    for r in range(R):
        xr[:] = x[r]
        Pr[:, :] = P[r]
        uu[:] = u[r]
        if _ukf_time(xr, Pr, uu, p, gamma, wm, wc, Q, S0, S, Xs, xm, Pm, False):
            resets[r] += 1
        xr[:] = xm
        Pr[:, :] = Pm
        d2[r], refused[r] = correct_direct(xr, Pr, y[r], Rm, gate, tau, Sy, Si, G, nu, Pm)
        x[r] = xr
        P[r] = Pr
    return refused


@_jit
def ukf_ahead(x, P, inputs, S0, Q, p, gamma, wm, wc, out):
    """out[j] = the mean after j + 1 time updates from (x (R, n), P (R, n, n)) with inputs[0], …,
    inputs[j] (H, R, m): UKF.predict_mean_ahead (the last step's covariance is not computed)."""
    H, R, _ = inputs.shape
    xa, Pa, xb, Pb, S, uu, Xs = _ukf_scratch(x.shape[1], wm.shape[0], inputs.shape[2])
    for r in range(R):
        xa[:] = x[r]
        Pa[:, :] = P[r]
        for j in range(H):
            uu[:] = inputs[j, r]
            _ukf_time(xa, Pa, uu, p, gamma, wm, wc, Q, S0, S, Xs, xb, Pb, j == H - 1)
            xa[:] = xb
            Pa[:, :] = Pb
            out[j, r] = xa


# --------------------------------------------------------------------------------------- SR-UKF
# The constants of an SR-UKF (sr_constants): sc = (γ, √Wi, Wc0, √|Wc0|, sign0, augmented, c₀,
# c_q, √|c₀|), wm the weights aggregated on the 2n+1 state points (as UnscentedPoints.wm), and for the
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


@_jit(inline=True)
def sr_time(xb, Sb, i, uu, p, sc, wm, Sq, S0, Xs, Lw, Bw, v, xm, Sm, o, mean_only):
    """The SR-UKF time update of (xb[i], Sb[i]) (compact form, see above): xm[o], Sm[o] and the
    propagated state points Xs[o] (2n+1, n), Xs[o, 0] = f(x, u). Returns True when S⁻ failed
    (Sm[o] = S0 then). Lw (n, n), Bw (n, 2n + [c₀ > 0]) scratch. mean_only: Xs and xm only."""
    n = xb.shape[1]
    gamma, sqrtWi, Wc0, c0, cq, sqrtc0 = sc[0], sc[1], sc[2], sc[6], sc[7], sc[8]
    _points_f(xb, i, Sb, i, uu, p, gamma, Xs, o)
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


@_jit(inline=True)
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


@_jit(inline=True)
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


@_jit(refcount=False)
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
    n = x0.shape[1]
    Lw, Bw, Lc, Bc = _sr_scratch(sc, n, 3)
    _srukf_loops(y, u, x0, p, sc, wm, Wm, Wc, idx, Voff, Noff, Sq, Sr, S0, gate, tau, hs, xs, Ps, pred,
                 rejected, nis, resets, store_P, Lw, Bw, Lc, Bc,
                 # the state (x, S), the prior, the posterior: banks of one
                 np.empty((1, n)), np.empty((1, n, n)), np.empty((1, n)), np.empty((1, n, n)),
                 np.empty((1, 2 * n + 1, n)), np.empty((1, n)), np.empty((1, n, n)),
                 # the h-frame predictions: input and output, never the same array (passing one array as
                 # both made LLVM crash at interpreter exit)
                 np.empty((1, n)), np.empty((1, n, n)), np.empty((1, n)), np.empty((1, n, n)),
                 np.empty((1, 2 * n + 1, n)),
                 np.empty(n), np.empty((1, 3)), np.empty((1, 3, 3)), np.empty((1, n, 3)),
                 np.empty(3), np.empty((n, 3)), np.empty((n, 3)), np.empty(3))


@_jit(refcount=False)
def _srukf_loops(y, u, x0, p, sc, wm, Wm, Wc, idx, Voff, Noff, Sq, Sr, S0, gate, tau, hs, xs, Ps, pred,
                 rejected, nis, resets, store_P, Lw, Bw, Lc, Bc, X1, S1, xm, Sm, Xs, xp, Sp, XA, SA, XB, SB,
                 XsA, v, ym, Sy, Pxy, T, Kg, U, nu):
    """srukf_run's loops over runs and time, on the scratch arrays it allocates."""
    R, K, _ = y.shape
    n = x0.shape[1]
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
    aug = sc[5] != 0.0
    for r in range(R):
        cp1(x0[r], X1[0])
        cp2(S0, S1[0])
        nres = 0
        failed = False
        for k in range(K):
            if k > 0:
                cp1(xm[0], X1[0])
                cp2(Sm[0], S1[0])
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
                        cp1(xp[0], X1[0])
                        cp2(Sp[0], S1[0])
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
            failed = sr_time(X1, S1, 0, u[r, k], p, sc, wm, Sq, S0, Xs, Lw, Bw, v, xm, Sm, 0, False)
            if H:
                for i in range(hs.shape[0]):
                    if hs[i] == 1:
                        for a in range(n):
                            pred[i, r, k, a] = xm[0, a]
                if H > 1 and k + 2 <= K - 1:
                    cp1(xm[0], XA[0])
                    cp2(Sm[0], SA[0])
                    for j in range(2, H + 1):
                        if k + j > K - 1:
                            break
                        sr_time(XA, SA, 0, u[r, k + j - 1], p, sc, wm, Sq, S0, XsA, Lw, Bw, v, XB, SB, 0, j == H)
                        cp1(XB[0], XA[0])
                        cp2(SB[0], SA[0])
                        for i in range(hs.shape[0]):
                            if hs[i] == j:
                                for a in range(n):
                                    pred[i, r, k, a] = XA[0, a]
        resets[r] = nres


# --------------------------------------------------------------------------------------- banks
# A bank of M SR-UKFs with weights (the SPPF's particles, the GMSPPF's mixture components): their
# time update, the moment-matched predictive measurement density that gates, their measurement
# updates, the weighted moments and the h-frame predictions (sppf.bank_moments, bank_mean_ahead).
@_jit(refcount=False)
def _bank_prior(X, S, uu, p, sc, wm, Sq, S0, XsP, Lw, Bw, v, xm, Sm, tfail):
    """Every member's SR-UKF time update; returns how many failed (resets)."""
    nf = 0
    for i in range(X.shape[0]):
        tfail[i] = sr_time(X, S, i, uu, p, sc, wm, Sq, S0, XsP, Lw, Bw, v, xm, Sm, i, False)
        if tfail[i]:
            nf += 1
    return nf


@_jit(refcount=False)
def _bank_gate(wts, xm, Sm, XsP, tfail, sc, Wm, Wc, idx, Voff, Noff, Sr, Lc, Bc, ym, Sy, Pxy, fsy, y0, y1, y2,
               nu, yh, Smix):
    """Every member's ŷ, Sy, Pxy, and d² = νᵀ S⁻¹ ν of the mixture Σ_i w_i N(ŷ_i, Sy_i Sy_iᵀ) moment-
    matched (sppf.bank_moments), ν = y − ŷ wrapped."""
    M = xm.shape[0]
    p = ym.shape[1]
    aug = sc[5] != 0.0
    for i in range(M):
        fsy[i] = False
        if tfail[i] and aug:
            fsy[i] = sr_moments_literal(XsP, i, sc, Wm, Wc, idx, Voff, Noff, Sr, ym, Sy, Pxy, i)
        else:
            sr_moments(xm, Sm, i, Sr, Lc, Bc, ym, Sy, Pxy, i)
    for b in range(p):
        s = 0.0
        for i in range(M):
            s += wts[i] * ym[i, b]
        yh[b] = s
    for a in range(p):
        for b in range(a + 1):
            s = 0.0
            t = 0.0
            for i in range(M):
                s += wts[i] * (ym[i, a] - yh[a]) * (ym[i, b] - yh[b])
                q = 0.0
                for c in range(b + 1):
                    q += Sy[i, a, c] * Sy[i, b, c]
                t += wts[i] * q
            Smix[a, b] = s + t
            Smix[b, a] = s + t
    nu[0] = y0 - yh[0]
    nu[1] = y1 - yh[1]
    nu[2] = wrap(y2 - yh[2])
    inv3(Smix, Smix)                 # in place: inv3 reads every entry before it writes (Smix is scratch)
    return quad3(Smix, nu)


@_jit(refcount=False)
def _bank_update(xm, Sm, Pxy, Sy, ym, fsy, y0, y1, y2, S0, nu, T, Kg, U3, v, Lw, mp, Spr):
    """Every member's SR-UKF measurement update into (mp, Spr); returns the resets (a failed
    posterior or Sy downdate)."""
    nr = 0
    for i in range(xm.shape[0]):
        nu[0] = y0 - ym[i, 0]
        nu[1] = y1 - ym[i, 1]
        nu[2] = wrap(y2 - ym[i, 2])
        fup = sr_update(xm, Sm, Pxy, Sy, i, nu, S0, T, Kg, U3, v, Lw, mp, Spr, i)
        if fup or fsy[i]:
            nr += 1
    return nr


@_jit(refcount=False)
def _mixture_moments(wts, xm, Sm, est, Pe, store_P):
    """Mean and covariance of Σ_i w_i N(xm_i, Sm_i Sm_iᵀ) (sppf.mixture_moments)."""
    M, n = xm.shape
    for a in range(n):
        s = 0.0
        for i in range(M):
            s += wts[i] * xm[i, a]
        est[a] = s
    if store_P:
        for a in range(n):
            for b in range(a + 1):
                s = 0.0
                t = 0.0
                for i in range(M):
                    s += wts[i] * (xm[i, a] - est[a]) * (xm[i, b] - est[b])
                    q = 0.0
                    for c in range(b + 1):
                        q += Sm[i, a, c] * Sm[i, b, c]
                    t += wts[i] * q
                Pe[a, b] = s + t
                Pe[b, a] = s + t


@_jit(refcount=False)
def _bank_ahead(r, k, K, H, hs, wts, xm, Sm, XsP, u, p, sc, wm, Sq, S0, XsA, Lw, Bw, v, XA, SA, XB, SB, acc,
                predict_noise, pred):
    """pred[·, r, k] = the weighted mean of the members after h time updates (sppf.bank_mean_ahead):
    from the next prior (xm, Sm; XsP[:, 0] = f(x_i, u_k)), each member's SR-UKF time update
    iterated, or (predict_noise False) its point through the noise-free f."""
    n = xm.shape[1]
    acc[:, :] = 0.0
    for i in range(xm.shape[0]):
        wi = wts[i]
        if predict_noise:
            for a in range(n):
                acc[1, a] += wi * xm[i, a]
            cp1(xm[i], XA[0])
            cp2(Sm[i], SA[0])
        else:
            for a in range(n):
                acc[1, a] += wi * XsP[i, 0, a]
                XA[0, a] = XsP[i, 0, a]
        for j in range(2, H + 1):
            if k + j > K - 1:
                break
            uk = u[r, k + j - 1]
            if predict_noise:
                sr_time(XA, SA, 0, uk, p, sc, wm, Sq, S0, XsA, Lw, Bw, v, XB, SB, 0, j == H)
                cp1(XB[0], XA[0])
                cp2(SB[0], SA[0])
            else:
                f_rows_inplace(XA, uk, p)
            for a in range(n):
                acc[j, a] += wi * XA[0, a]
    for i in range(hs.shape[0]):
        if k + hs[i] <= K - 1:
            for a in range(n):
                pred[i, r, k, a] = acc[hs[i], a]


@_jit(refcount=False)
def _normalize_logw(lw, wn):
    """resampling.normalize_log_weights of one row: wn = the weights; returns dlog (−inf when every
    entry is −inf or one is NaN: then wn is uniform)."""
    N = lw.shape[0]
    mx = -np.inf
    has_nan = False
    for i in range(N):
        if math.isnan(lw[i]):
            has_nan = True
        elif lw[i] > mx:
            mx = lw[i]
    dead = has_nan or not math.isfinite(mx)
    if dead:
        mx = 0.0
    for i in range(N):                      # apart from the sum, so that the exps vectorize
        wn[i] = 1.0 if dead else exp_poly(lw[i] - mx)
    s = 0.0
    for i in range(N):
        s += wn[i]
    for i in range(N):
        wn[i] = wn[i] / s
    return -np.inf if dead else mx + math.log(s)




# --------------------------------------------------------------------------------------- SPPF
@_jit(refcount=False)
def _residual_ancestors(w, us, uo, Nw, c, counts, anc):
    """resampling.resample(w, ·, 'residual') of one run with its N uniforms us[uo:uo + N]: ⌊N w_i⌋
    copies, the remainder stratified over the residual weights; anc (N,) sorted ancestors."""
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
            if kk < n_res and us[uo + kk] < a - kk:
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
               floor, carry_mean, thr, predict_noise, gate, tau, hs, gen, st, nleft, uleft, chunk, nb, noff, ub, uoff,
               Xb, Sb, logw, w, resets, xs, Ps, pred, rejected, nis, store_P):
    """Steps k0 … k1−1 of the SPPF on every run; the bank (Xb (R, N, n), Sb (R, N, n, n), logw, w,
    resets) carries the state from one block to the next. The random numbers, in SPPF.correct's
    order (per step k ≥ 1: ε (N, n), then the resampler's N uniforms): with ``gen``, drawn here from
    the runs' PCG64 states st (R, 4) and buffers whose unserved numbers are nleft, uleft (R, ·)
    (BatchRNG.export_pcg64; returns the buffers' unserved numbers, st updated); else served from
    Python, nb[:, noff:] and ub[:, uoff:] in :func:`sppf_plan` order (returns empty arrays)."""
    R, K, _ = y.shape
    N, n = Xb.shape[1], Xb.shape[2]
    p_ = 3
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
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
    # h-frame predictions of one particle: input and output (never the same array, see srukf_run)
    XA = np.empty((1, n))
    SA = np.empty((1, n, n))
    XB = np.empty((1, n))
    SB = np.empty((1, n, n))
    XsA = np.empty((1, 2 * n + 1, n))
    acc = np.empty((H + 1, n))
    # scratch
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
    nN = N * n
    nbuf = np.empty(max(nleft.shape[1], nN - 1 + max(chunk, nN)) if gen else 0)
    ubuf = np.empty(max(uleft.shape[1], N - 1 + max(chunk, N)) if gen else 0)
    nout = np.empty((0, 0))
    uout = np.empty((0, 0))
    for r in range(R):
        X = Xb[r]
        S = Sb[r]
        lwr = logw[r]
        wr = w[r]
        nres = resets[r]
        ready = False
        ns, us, sr, npos, nend, upos, uend = _streams(gen, r, st, nleft, uleft, nbuf, ubuf, nb, noff, ub, uoff)
        for k in range(k0, k1):
            if k == 0:
                for a in range(n):
                    est[a] = X[0, a]
                Pe[:, :] = P0
            else:
                on, npos, nend = _take(gen, ns, npos, nend, nN, chunk, sr, True)
                uo, upos, uend = _take(gen, us, upos, uend, N, chunk, sr, False)
                if not ready:
                    _load(u, r, k - 1, uu)
                    _bank_prior(X, S, uu, p, sc, wm, Sq, S0, XsP, Lw, Bw, v, xm, Sm, tfail)
                for i in range(N):
                    if tfail[i]:
                        nres += 1
                y0, y1, y2 = y[r, k, 0], y[r, k, 1], y[r, k, 2]
                accept = False
                if math.isfinite(y0) and math.isfinite(y1) and math.isfinite(y2):
                    d2 = _bank_gate(wr, xm, Sm, XsP, tfail, sc, Wm, Wc, idx, Voff, Noff, Sr, Lc, Bc, ym, Sy, Pxy,
                                    fsy, y0, y1, y2, nu, yh, Smix)
                    nis[r, k] = d2
                    if gate and not d2 <= tau:
                        rejected[r, k] = True
                    else:
                        accept = True
                if accept:
                    # each particle's SR-UKF measurement update: the proposal N(m_i, S_i S_iᵀ)
                    nres += _bank_update(xm, Sm, Pxy, Sy, ym, fsy, y0, y1, y2, S0, nu, T, Kg, U3, v, Lw, mp, Spr)
                    # sample, weigh (likelihood × transition prior / proposal, floored), normalize
                    for i in range(N):
                        for a in range(n):
                            s = 0.0
                            for c in range(a + 1):
                                s += Spr[i, a, c] * ns[on + i * n + c]
                            xsm[i, a] = mp[i, a] + s
                        loglik = _loglik(y0 - xsm[i, 0], y1 - xsm[i, 1], y2 - xsm[i, 2], LinvT, lconst)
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
                            e = ns[on + i * n + a]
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
                    dlog = _normalize_logw(lw, wr)
                    ok = math.isfinite(dlog)
                    for i in range(N):
                        lwr[i] = lw[i] - dlog if ok else -logN
                    # the estimate: the weighted samples, before resampling
                    _weighted_points(wr, xsm, est, Pe, store_P)
                    # carry (x, S) on, resampled where N_eff < threshold·N
                    Xc = mp if carry_mean else xsm
                    q = 0.0
                    for i in range(N):
                        q += wr[i] * wr[i]
                    if 1.0 / q < thr * N * (1.0 - 1e-9):
                        _residual_ancestors(wr, us, uo, Nw, cdf, counts, anc)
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
                    _mixture_moments(wr, xm, Sm, est, Pe, store_P)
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
            _bank_prior(X, S, uu, p, sc, wm, Sq, S0, XsP, Lw, Bw, v, xm, Sm, tfail)
            ready = k + 1 < k1
            if H:
                _bank_ahead(r, k, K, H, hs, wr, xm, Sm, XsP, u, p, sc, wm, Sq, S0, XsA, Lw, Bw, v, XA,
                            SA, XB, SB, acc, predict_noise, pred)
        resets[r] = nres
        if gen:
            nout, uout = _unserved(r, R, ns, npos, nend, us, upos, uend, nout, uout)
    return nout, uout


@_jit(refcount=False)
def _loglik(d0, d1, d2, LinvT, lconst):
    """GaussianLikelihood: log N(wrap(d); 0, R) of the residual d = y − h(x), R's inverse factor
    LinvT (the heading wrapped to [−π, π] as there)."""
    d2 = d2 - _TWO_PI * np.rint(d2 * _INV_TWO_PI)
    q = 0.0
    for c in range(3):
        s = d0 * LinvT[0, c] + d1 * LinvT[1, c] + d2 * LinvT[2, c]
        q += s * s
    return lconst - 0.5 * q


@_jit(refcount=False)
def _weighted_points(wts, X, est, Pe, store_P):
    """est = Σ_i w_i X_i and (store_P) Pe = Σ_i w_i (X_i − est)(X_i − est)ᵀ (particle.weighted_cov)."""
    N, n = X.shape
    for a in range(n):
        s = 0.0
        for i in range(N):
            s += wts[i] * X[i, a]
        est[a] = s
    if store_P:
        for a in range(n):
            for b in range(a + 1):
                s = 0.0
                for i in range(N):
                    s += wts[i] * (X[i, a] - est[a]) * (X[i, b] - est[b])
                Pe[a, b] = s
                Pe[b, a] = s


# --------------------------------------------------------------------------------------- GMSPPF
# Gaussian mixtures (paperkit.filters.gmm) for ONE run: points XT (n, N) component-major, weights
# (N,), mixtures alpha (G,), mu (G, n), lower factors S (G, n, n). The arithmetic of gmm.py: the
# same column-by-column Cholesky (_chol), the explicit inverse of the factors (_tril_inv), the
# shifted mixture terms with ReBEL's floors, EM warm-started or after the deterministic weighted
# k-means, the collapse tests and resets, the per-run stopping rule.
_SQRT_EPS = math.sqrt(np.finfo(np.float64).eps)
_DEAD_MASS = 1e-10
_KMEANS_ITERS = 5


@_jit(refcount=False)
def _chol_gmm(P, L, g):
    """gmm._chol of P (n, n) into L[g]: a non-positive or non-finite pivot fails (returns False)
    and is replaced by 1 with a zero column below, as the NumPy code continues."""
    n = P.shape[0]
    ok = True
    for j in range(n):
        s = 0.0
        for k in range(j):
            s += L[g, j, k] * L[g, j, k]
        d2 = P[j, j] - s
        good = math.isfinite(d2) and d2 > 0.0
        ok = ok and good
        d = math.sqrt(d2) if good else 1.0
        L[g, j, j] = d
        for i in range(j + 1, n):
            t = 0.0
            for k in range(j):
                t += L[g, i, k] * L[g, j, k]
            L[g, i, j] = (P[i, j] - t) / d if good else 0.0
        for i in range(j):
            L[g, i, j] = 0.0
    return ok


@_jit(refcount=False)
def _tril_inv_g(S, g, inv):
    """inv = S[g]⁻¹ for a lower-triangular S[g] (gmm._tril_inv: row by row)."""
    n = inv.shape[0]
    for j in range(n):
        for c in range(n):
            s = 0.0
            for k in range(j):
                s += S[g, j, k] * inv[k, c]
            row = -s
            if c == j:
                row += 1.0
            inv[j, c] = row / S[g, j, j]


@_jit(refcount=False)
def _logdet_g(S, g):
    n = S.shape[1]
    s = 0.0
    for a in range(n):
        s += math.log(abs(S[g, a, a]))
    return s


@_jit(refcount=False)
def _comp_logpdf(XT, mu, S, g, Sinv, out):
    """out[i] = log N(x_i; mu[g], S[g] S[g]ᵀ) for the points XT (n, N) (gmm._logpdf_from_dev)."""
    n, N = XT.shape
    _tril_inv_g(S, g, Sinv)
    c = _logdet_g(S, g) + 0.5 * n * _LOG2PI
    if n == 6:
        _comp_logpdf6(XT, mu, g, Sinv, c, out)
    else:
        _comp_logpdf_n(XT, mu, g, Sinv, c, out)


@_jit(refcount=False)
def _comp_logpdf_n(XT, mu, g, Sinv, c, out):
    """out[i] = −½ ‖Sinv (x_i − mu[g])‖² − c for the points XT (n, N), Sinv lower triangular (any n)."""
    n, N = XT.shape
    for i in range(N):
        q = 0.0
        for a in range(n):
            z = 0.0
            for b in range(a + 1):
                z += Sinv[a, b] * (XT[b, i] - mu[g, b])
            q += z * z
        out[i] = -0.5 * q - c


@_jit(refcount=False)
def _comp_logpdf6(XT, mu, g, Sinv, c, out):
    """:func:`_comp_logpdf_n` for n = 6 with every sum written out: no inner loops, so the loop over
    the points runs in SIMD lanes (the robot's case; the sums reassociated, so equal to rounding)."""
    N = XT.shape[1]
    s00 = Sinv[0, 0]
    s10, s11 = Sinv[1, 0], Sinv[1, 1]
    s20, s21, s22 = Sinv[2, 0], Sinv[2, 1], Sinv[2, 2]
    s30, s31, s32, s33 = Sinv[3, 0], Sinv[3, 1], Sinv[3, 2], Sinv[3, 3]
    s40, s41, s42, s43, s44 = Sinv[4, 0], Sinv[4, 1], Sinv[4, 2], Sinv[4, 3], Sinv[4, 4]
    s50, s51, s52, s53, s54, s55 = Sinv[5, 0], Sinv[5, 1], Sinv[5, 2], Sinv[5, 3], Sinv[5, 4], Sinv[5, 5]
    m0, m1, m2, m3, m4, m5 = mu[g, 0], mu[g, 1], mu[g, 2], mu[g, 3], mu[g, 4], mu[g, 5]
    x0, x1, x2, x3, x4, x5 = XT[0], XT[1], XT[2], XT[3], XT[4], XT[5]
    for i in range(N):
        d0 = x0[i] - m0
        d1 = x1[i] - m1
        d2 = x2[i] - m2
        d3 = x3[i] - m3
        d4 = x4[i] - m4
        d5 = x5[i] - m5
        z0 = s00 * d0
        z1 = s10 * d0 + s11 * d1
        z2 = s20 * d0 + s21 * d1 + s22 * d2
        z3 = s30 * d0 + s31 * d1 + s32 * d2 + s33 * d3
        z4 = s40 * d0 + s41 * d1 + s42 * d2 + s43 * d3 + s44 * d4
        z5 = s50 * d0 + s51 * d1 + s52 * d2 + s53 * d3 + s54 * d4 + s55 * d5
        out[i] = -0.5 * (z0 * z0 + z1 * z1 + z2 * z2 + z3 * z3 + z4 * z4 + z5 * z5) - c


@_jit(refcount=False)
def _mixture(XT, alpha, mu, S, floor, Sinv, lcomp, have_comp, lc, e, m, s, f):
    """gmm._mixture_terms of the points: e (G, N), m, s, f (N,); floor ≤ 0: none. lcomp (G, N) holds
    the components' log densities log N_g(x_i), computed here unless have_comp."""
    G = alpha.shape[0]
    N = XT.shape[1]
    for g in range(G):
        if not have_comp:
            _comp_logpdf(XT, mu, S, g, Sinv, lcomp[g])
        la = math.log(alpha[g]) if alpha[g] > 0.0 else -np.inf
        for i in range(N):
            lc[g, i] = lcomp[g, i] + la             # joint = log α_g + log N_g
    logF = math.log(floor) if floor > 0.0 else 0.0
    # every loop below runs over the points alone, so that it vectorizes (an inner loop over the G
    # components does not): the largest term m (f marks a NaN term until it holds the floor's exp)
    for i in range(N):
        m[i] = -np.inf
        f[i] = 0.0
    for g in range(G):
        for i in range(N):
            v = lc[g, i]
            if math.isnan(v):
                f[i] = 1.0
            elif v > m[i]:
                m[i] = v
    # NaN, then np.maximum(m, log floor) (NaN stays NaN), then 0 where not finite; the exps are
    # exp_poly's (exp(0) = 1 exactly: the largest term); s sums the terms in the components' order,
    # as gmm.py does
    for i in range(N):
        mx = np.nan if f[i] != 0.0 else m[i]
        if floor > 0.0 and not mx >= logF and not math.isnan(mx):
            mx = logF
        if not math.isfinite(mx):
            mx = 0.0
        m[i] = mx
        f[i] = exp_poly(logF - mx) if floor > 0.0 else 0.0
        s[i] = 0.0
    for g in range(G):
        ag = alpha[g]
        for i in range(N):
            ev = exp_poly(lc[g, i] - m[i])
            if floor > 0.0:
                ev = ev + ag * f[i]
            e[g, i] = ev
            s[i] += ev


@_jit(refcount=False)
def _gmm_logpdf(XT, alpha, mu, S, floor, Sinv, lcomp, lc, e, m, s, f, out):
    """gmm.gmm_logpdf: out[i] = log Σ_g α_g (N_g(x_i) + floor); leaves the mixture's terms in lcomp,
    lc, e, m, s, f (:func:`_mixture`)."""
    _mixture(XT, alpha, mu, S, floor, Sinv, lcomp, False, lc, e, m, s, f)
    for i in range(XT.shape[1]):
        out[i] = m[i] + log_poly(s[i])


@_jit_sums
def _wsums(XT, wr, g, out):
    """Σ_i wr[g, i] (returned) and out[g] = Σ_i wr[g, i] x_i (:func:`_wsums6` for n = 6)."""
    if XT.shape[0] == 6:
        return _wsums6(XT, wr, g, out)
    return _wsums_n(XT, wr, g, out)


@_jit_sums
def _wsums_n(XT, wr, g, out):
    """_wsums for any n, one sum at a time."""
    n, N = XT.shape
    ms = 0.0
    for i in range(N):
        ms += wr[g, i]
    for a in range(n):
        t = 0.0
        for i in range(N):
            t += wr[g, i] * XT[a, i]
        out[g, a] = t
    return ms


@_jit_sums
def _wsums6(XT, wr, g, out):
    """_wsums for n = 6: the 7 sums in one pass."""
    N = XT.shape[1]
    x0, x1, x2, x3, x4, x5 = XT[0], XT[1], XT[2], XT[3], XT[4], XT[5]
    w = wr[g]
    ms = t0 = t1 = t2 = t3 = t4 = t5 = 0.0
    for i in range(N):
        wi = w[i]
        ms += wi
        t0 += wi * x0[i]
        t1 += wi * x1[i]
        t2 += wi * x2[i]
        t3 += wi * x3[i]
        t4 += wi * x4[i]
        t5 += wi * x5[i]
    out[g, 0], out[g, 1], out[g, 2], out[g, 3], out[g, 4], out[g, 5] = t0, t1, t2, t3, t4, t5
    return ms


@_jit(refcount=False)
def _wmoments(XT, wr, g, mu, P):
    """gmm._weighted_moments of component g with the weights wr[g] (N,): mass; mu[g], P (n, n)."""
    n = XT.shape[0]
    mass = _wsums(XT, wr, g, mu)
    safe = mass if mass > 0.0 else 1.0
    for a in range(n):
        mu[g, a] = mu[g, a] / safe
    _wcov(XT, wr, g, mu, safe, P)
    return mass


@_jit(refcount=False)
def _wcov(XT, wr, g, mu, safe, P):
    """P = Σ_i wr[g, i] (x_i − mu[g])(x_i − mu[g])ᵀ / safe, symmetrized."""
    if XT.shape[0] == 6:
        _wcov6(XT, wr[g], mu[g, 0], mu[g, 1], mu[g, 2], mu[g, 3], mu[g, 4], mu[g, 5], safe, P)
    else:
        _wcov_n(XT, wr, g, mu, safe, P)


@_jit(refcount=False)
def _wcov_n(XT, wr, g, mu, safe, P):
    """_wcov for any n, entry by entry."""
    n, N = XT.shape
    for a in range(n):
        for b in range(a + 1):
            t = 0.0
            for i in range(N):
                t += (XT[a, i] - mu[g, a]) * wr[g, i] * (XT[b, i] - mu[g, b])
            P[a, b] = t / safe
            P[b, a] = t / safe


@_jit_sums
def _wcov6(XT, w, m0, m1, m2, m3, m4, m5, safe, P):
    """_wcov for n = 6: the 21 sums in one pass over the points (independent accumulators instead
    of 21 passes, each a chain of dependent additions)."""
    N = XT.shape[1]
    x0, x1, x2, x3, x4, x5 = XT[0], XT[1], XT[2], XT[3], XT[4], XT[5]
    acc = (0.0,) * 21
    for i in range(N):
        acc = _outer6(acc, w[i], x0[i] - m0, x1[i] - m1, x2[i] - m2, x3[i] - m3, x4[i] - m4, x5[i] - m5)
    k = 0
    for a in range(6):
        for b in range(a + 1):
            P[a, b] = acc[k] / safe
            P[b, a] = P[a, b]
            k += 1


@_jit(refcount=False)
def _collapsed(S, g, ok, mass, scale, check_cov):
    """gmm._collapsed for component g."""
    n = S.shape[1]
    if not ok or mass < _DEAD_MASS:
        return True
    dmin = np.inf
    rmin = np.inf
    for a in range(n):
        for b in range(n):
            if not math.isfinite(S[g, a, b]):
                return True
        d = abs(S[g, a, a])
        dmin = min(dmin, d)
        rmin = min(rmin, d / scale[a])
    if dmin == 0.0:
        return True
    return check_cov and rmin < _SQRT_EPS


@_jit(refcount=False)
def _dist2(ZT, C, g, i):
    s = 0.0
    for a in range(ZT.shape[0]):
        t = ZT[a, i] - C[g, a]
        s += t * t
    return s


@_jit
def gmm_fit1(XT, wts, weighted, G, a0, m0, S0, has_init, tol, max_iter, check_cov, floor, alpha, mu, S):
    """gmm.gmm_fit of ONE run's points XT (n, N): weights wts (N,) if weighted (else uniform), warm
    start (a0, m0, S0) if has_init (else the weighted k-means); writes alpha (G,), mu (G, n),
    S (G, n, n). Allocates its scratch."""
    none1, none2 = np.empty(0), np.empty((0, 0))
    gmm_fit_known(XT, wts, weighted, G, a0, m0, S0, has_init, tol, max_iter, check_cov, floor, alpha, mu, S,
                  False, np.empty(0, np.int64), none2, none2, none1, none1, none1)


@_jit
def gmm_fit_known(XT, wts, weighted, G, a0, m0, S0, has_init, tol, max_iter, check_cov, floor, alpha, mu, S,
                  known, src, klcomp, ke, km, ks, kf):
    """gmm_fit1, given (if known) the warm start's mixture terms (:func:`_mixture`) at other points:
    klcomp, ke (G, M), km, ks, kf (M,) of (a0, m0, S0), where point i of XT is point src[i] of those
    (the GMSPPF refits the particles it has just weighed by that mixture, or copies of them). EM's
    first E-step then gathers them instead of computing them again, where its start is that mixture
    (the same numbers: a point's terms depend on it and the mixture alone): all of them when a0 sums
    to 1 exactly (its normalized copy is a0 itself), the components' log densities when only the
    factors are S0's (no column's sign flipped, none singular; the means are m0's copy)."""
    n, N = XT.shape
    w = np.empty(N)
    if weighted:
        t = 0.0
        for i in range(N):
            t += wts[i]
        for i in range(N):
            w[i] = wts[i] / t
    else:
        for i in range(N):
            w[i] = 1.0 / N
    # the pooled moments, factor and per-dimension scale (gmm._pooled)
    w1 = w.reshape((1, N))
    mp = np.empty((1, n))
    P = np.empty((n, n))
    _wmoments(XT, w1, 0, mp, P)
    scale = np.empty(n)
    top = 0.0
    for a in range(n):
        scale[a] = math.sqrt(max(P[a, a], 0.0))
        top = max(top, scale[a])
    ref = top
    if not top > 0.0:
        ref = 1.0
        for a in range(n):
            ref = max(ref, abs(mp[0, a]))
    for a in range(n):
        scale[a] = max(scale[a], 1e-6 * ref)
    Lp = np.empty((1, n, n))
    okp = _chol_gmm(P, Lp, 0)
    bad = not okp
    for a in range(n):
        if abs(Lp[0, a, a]) / scale[a] < _SQRT_EPS:
            bad = True
    if bad:
        for a in range(n):
            P[a, a] += (1e-6 * scale[a]) ** 2
        _chol_gmm(P, Lp, 0)
    S_res = np.empty((G, n, n))
    a_ = np.empty(G)
    m_ = np.empty((G, n))
    S_ = np.empty((G, n, n))
    start_S0 = has_init                             # EM starts from S0's factors as they are
    start_a0 = False                                # ... and from a0's weights as they are
    if has_init:
        t = 0.0
        for g in range(G):
            t += a0[g]
        start_a0 = t == 1.0
        for g in range(G):
            a_[g] = a0[g] / t
            for a in range(n):
                m_[g, a] = m0[g, a]
            dmin = np.inf
            for b in range(n):
                sg = -1.0 if S0[g, b, b] < 0.0 else 1.0
                start_S0 = start_S0 and sg > 0.0
                for a in range(n):
                    S_res[g, a, b] = S0[g, a, b] * sg
                dmin = min(dmin, abs(S0[g, b, b]))
            if dmin == 0.0:                         # a singular incoming factor: the pooled one
                start_S0 = False
                S_res[g] = Lp[0]
            S_[g] = S_res[g]
    else:
        _kmeans_init(XT, w, G, Lp, mp, scale, check_cov, a_, m_, S_)
        for g in range(G):
            S_res[g] = Lp[0]
    # EM; a run stops when its log evidence changed by less than tol (relative)
    lc = np.empty((G, N))
    e = np.empty((G, N))
    mm = np.empty(N)
    s = np.empty(N)
    f = np.empty(N)
    Sinv = np.empty((n, n))
    wr = np.empty((G, N))
    tr = np.empty(N)
    mass = np.empty(G)
    mu_new = np.empty((G, n))
    Snew = np.empty((G, n, n))
    ll_old = -np.inf
    lcomp = np.empty((G, N))
    for it in range(max_iter):
        if it == 0 and known and start_S0:
            if start_a0:
                for g in range(G):
                    for i in range(N):
                        e[g, i] = ke[g, src[i]]
                for i in range(N):
                    j = src[i]
                    mm[i] = km[j]
                    s[i] = ks[j]
                    f[i] = kf[j]
            else:
                for g in range(G):
                    for i in range(N):
                        lcomp[g, i] = klcomp[g, src[i]]
                _mixture(XT, a_, m_, S_, floor, Sinv, lcomp, True, lc, e, mm, s, f)
        else:
            _mixture(XT, a_, m_, S_, floor, Sinv, lcomp, False, lc, e, mm, s, f)
        for i in range(N):
            s[i] += f[i]                            # the evidence (+ floor)
            tr[i] = log_poly(s[i])                  # (apart from the sum, so that it vectorizes)
        ll = 0.0
        for i in range(N):
            ll += w[i] * (mm[i] + tr[i])
        ll *= N
        if it > 0 and abs(ll - ll_old) < tol * abs(ll_old):
            break
        ll_old = ll
        # responsibilities (+ floor, renormalized; loops over the points, which vectorize; tr sums
        # over the components in their order) and the M-step
        if floor > 0.0:
            for i in range(N):
                tr[i] = 0.0
            for g in range(G):
                for i in range(N):
                    rr = e[g, i] / s[i] + floor
                    wr[g, i] = rr
                    tr[i] += rr
            for g in range(G):
                for i in range(N):
                    wr[g, i] = wr[g, i] / tr[i] * w[i]
        else:
            for g in range(G):
                for i in range(N):
                    wr[g, i] = e[g, i] / s[i] * w[i]
        tm = 0.0
        for g in range(G):
            ms = _wsums(XT, wr, g, mu_new)
            mass[g] = ms
            tm += ms
            safe = ms if ms > 0.0 else 1.0
            for a in range(n):
                mu_new[g, a] = mu_new[g, a] / safe
            if ms < _DEAD_MASS:                     # keeps its mean; its factor is reset below
                for a in range(n):
                    mu_new[g, a] = m_[g, a]
            _wcov(XT, wr, g, mu_new, safe, P)
            ok = _chol_gmm(P, Snew, g)
            if _collapsed(Snew, g, ok, ms, scale, check_cov):
                Snew[g] = S_res[g]
        for g in range(G):
            a_[g] = mass[g] / tm
            m_[g] = mu_new[g]
            S_[g] = Snew[g]
    for g in range(G):
        alpha[g] = a_[g]
        mu[g] = m_[g]
        S[g] = S_[g]


@_jit
def _kmeans_init(XT, w, G, Lp, mp, scale, check_cov, alpha, mu, S):
    """gmm._kmeans_init: farthest-point seeding from the particle nearest the weighted mean, then
    weighted Lloyd iterations (Euclidean, raw units); collapsed clusters get the pooled factor."""
    n, N = XT.shape
    ZT = np.empty((n, N))
    for a in range(n):
        for i in range(N):
            ZT[a, i] = XT[a, i] - mp[0, a]
    C = np.empty((G, n))
    best = np.inf
    first = 0
    for i in range(N):
        if w[i] > 0.0:
            t = 0.0
            for a in range(n):
                t += ZT[a, i] * ZT[a, i]
            if t < best:
                best = t
                first = i
    for a in range(n):
        C[0, a] = ZT[a, first]
    dmin = np.empty(N)
    for i in range(N):
        dmin[i] = _dist2(ZT, C, 0, i)
    for g in range(1, G):
        pick = 0
        top = -np.inf
        for i in range(N):
            v = dmin[i] if w[i] > 0.0 else -1.0
            if v > top:
                top = v
                pick = i
        for a in range(n):
            C[g, a] = ZT[a, pick]
        for i in range(N):
            dmin[i] = min(dmin[i], _dist2(ZT, C, g, i))
    lab = np.empty(N, np.int64)
    oh = np.zeros((G, N))
    for it in range(_KMEANS_ITERS + 1):
        for i in range(N):
            bg = 0
            bd = np.inf
            for g in range(G):
                dd = _dist2(ZT, C, g, i)
                if dd < bd:
                    bd = dd
                    bg = g
            lab[i] = bg
        for g in range(G):
            for i in range(N):
                oh[g, i] = w[i] if lab[i] == g else 0.0
        if it == _KMEANS_ITERS:
            break
        for g in range(G):
            ms = 0.0
            for i in range(N):
                ms += oh[g, i]
            if ms > 0.0:
                for a in range(n):
                    t = 0.0
                    for i in range(N):
                        t += oh[g, i] * ZT[a, i]
                    C[g, a] = t / ms
    P = np.empty((n, n))
    tm = 0.0
    mass = np.empty(G)
    for g in range(G):
        ms = _wmoments(XT, oh, g, mu, P)
        mass[g] = ms
        tm += ms
        if not ms > 0.0:
            for a in range(n):
                mu[g, a] = C[g, a] + mp[0, a]
        ok = _chol_gmm(P, S, g)
        if _collapsed(S, g, ok, ms, scale, check_cov):
            S[g] = Lp[0]
    for g in range(G):
        alpha[g] = mass[g] / tm


@_jit
def gmsppf_block(k0, k1, y, u, p, sc, wm, Wm, Wc, idx, Voff, Noff, Sq, Sr, S0, x0, L0, LinvT, lconst, floor,
                 weighted, tol, max_iter, predict_noise, gate, tau, hs, N, gen, st, nleft, uleft, chunk, nb, noff, ub,
                 uoff, Ab, Mb, Sb, resets, xs, Ps, pred, rejected, nis, store_P):
    """Steps k0 … k1−1 of the GMSPPF with N particles on every run; the mixture (Ab (R, G),
    Mb (R, G, n), Sb (R, G, n, n), resets) carries the state from block to block. The random
    numbers, in the NumPy filter's order (:func:`gmsppf_plan`: at k = 0 the initial particles' N×n
    normals; per step k ≥ 1 gmm_sample's N uniforms and N×n normals, then the resampler's N uniforms
    with em='resample'): drawn here or served from Python as in :func:`sppf_block`. floor ≤ 0: no
    floors."""
    R, K, _ = y.shape
    G, n = Mb.shape[1], Mb.shape[2]
    p_ = 3
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
    Lw, Bw, Lc, Bc = _sr_scratch(sc, n, p_)
    # the components' prior, moments and posteriors
    xm = np.empty((G, n))
    Sm = np.empty((G, n, n))
    XsP = np.empty((G, 2 * n + 1, n))
    tfail = np.zeros(G, np.bool_)
    ym = np.empty((G, p_))
    Sy = np.empty((G, p_, p_))
    Pxy = np.empty((G, n, p_))
    fsy = np.zeros(G, np.bool_)
    mp = np.empty((G, n))
    Spr = np.empty((G, n, n))
    apost = np.empty(G)
    lg = np.empty(G)
    cdf = np.empty(G)
    # the particles (component-major) and their weights
    XT = np.empty((n, N))
    XrT = np.empty((n, N))
    lw = np.empty(N)
    wn = np.empty(N)
    lpq = np.empty(N)
    lq = np.empty((G, N))
    lc = np.empty((G, N))
    e = np.empty((G, N))
    mm = np.empty(N)
    s_ = np.empty(N)
    f_ = np.empty(N)
    Sinv = np.empty((n, n))
    Nw = np.empty(N)
    cdfN = np.empty(N)
    counts = np.empty(N, np.int64)
    anc = np.empty(N, np.int64)
    ident = np.arange(N)
    # h-frame predictions of one component
    XA = np.empty((1, n))
    SA = np.empty((1, n, n))
    XB = np.empty((1, n))
    SB = np.empty((1, n, n))
    XsA = np.empty((1, 2 * n + 1, n))
    acc = np.empty((H + 1, n))
    uu = np.empty(u.shape[2])
    v = np.empty(n)
    T = np.empty(p_)
    Kg = np.empty((n, p_))
    U3 = np.empty((n, p_))
    nu = np.empty(p_)
    yh = np.empty(p_)
    Smix = np.empty((p_, p_))
    est = np.empty(n)
    Pe = np.empty((n, n))
    logN3 = 0.5 * p_ * _LOG2PI
    nN = N * n
    nbuf = np.empty(max(nleft.shape[1], nN - 1 + max(chunk, nN)) if gen else 0)
    ubuf = np.empty(max(uleft.shape[1], N - 1 + max(chunk, N)) if gen else 0)
    nout = np.empty((0, 0))
    uout = np.empty((0, 0))
    ug = np.zeros(N)
    # the initial particles as a one-component mixture N(x0, L0 L0ᵀ) (_sample_mixture)
    one = np.ones(1)
    L1 = np.empty((1, n, n))
    cp2(L0, L1[0])
    x1 = np.empty((1, n))
    for r in range(R):
        alpha = Ab[r]
        mu = Mb[r]
        S = Sb[r]
        nres = resets[r]
        ready = False
        ns, us, sr, npos, nend, upos, uend = _streams(gen, r, st, nleft, uleft, nbuf, ubuf, nb, noff, ub, uoff)
        uo = 0
        for k in range(k0, k1):
            if k == 0:
                # N particles from N(x0, P0) and a G-component EM fit from the k-means start
                on, npos, nend = _take(gen, ns, npos, nend, nN, chunk, sr, True)
                cp1(x0[r], x1[0])
                _sample_mixture(ns, on, ug, one, L1, x1, XT)       # one component: every ug picks it
                gmm_fit1(XT, wn, False, G, apost, mp, Spr, False, tol, max_iter, True, floor, alpha, mu, S)
                _mixture_moments(alpha, mu, S, est, Pe, store_P)
            else:
                ou, upos, uend = _take(gen, us, upos, uend, N, chunk, sr, False)
                for i in range(N):              # kept: the resampler's take below may refill the buffer
                    ug[i] = us[ou + i]
                on, npos, nend = _take(gen, ns, npos, nend, nN, chunk, sr, True)
                if not weighted:
                    uo, upos, uend = _take(gen, us, upos, uend, N, chunk, sr, False)
                if not ready:
                    _load(u, r, k - 1, uu)
                    _bank_prior(mu, S, uu, p, sc, wm, Sq, S0, XsP, Lw, Bw, v, xm, Sm, tfail)
                for g in range(G):
                    if tfail[g]:
                        nres += 1
                y0, y1, y2 = y[r, k, 0], y[r, k, 1], y[r, k, 2]
                accept = False
                if math.isfinite(y0) and math.isfinite(y1) and math.isfinite(y2):
                    d2 = _bank_gate(alpha, xm, Sm, XsP, tfail, sc, Wm, Wc, idx, Voff, Noff, Sr, Lc, Bc, ym, Sy, Pxy,
                                    fsy, y0, y1, y2, nu, yh, Smix)
                    nis[r, k] = d2
                    if gate and not d2 <= tau:
                        rejected[r, k] = True
                    else:
                        accept = True
                if accept:
                    # 1. every component's SR-UKF update; α_g ∝ α_g⁻ (N(ν_g; 0, Sy Syᵀ) + floor)
                    nres += _bank_update(xm, Sm, Pxy, Sy, ym, fsy, y0, y1, y2, S0, nu, T, Kg, U3, v, Lw, mp, Spr)
                    for g in range(G):
                        nu[0] = y0 - ym[g, 0]
                        nu[1] = y1 - ym[g, 1]
                        nu[2] = wrap(y2 - ym[g, 2])
                        lev = -0.5 * _maha_lower(Sy, g, nu, T) - _logdet_g(Sy, g) - logN3
                        if floor > 0.0:
                            lev = _log_floor(lev)
                        lg[g] = (math.log(alpha[g]) if alpha[g] > 0.0 else -np.inf) + lev
                    _normalize_logw(lg, apost)
                    # 2. N particles from the posterior mixture (gmm_sample), weighed by
                    #    likelihood × predicted mixture / posterior mixture
                    t = 0.0
                    for g in range(G):
                        t += apost[g]
                        cdf[g] = t
                    for g in range(G):
                        cdf[g] = cdf[g] / t
                    _sample_mixture(ns, on, ug, cdf, Spr, mp, XT)
                    for i in range(N):
                        ll = _loglik(y0 - XT[0, i], y1 - XT[1, i], y2 - XT[2, i], LinvT, lconst)
                        lw[i] = _log_floor(ll) if floor > 0.0 else ll
                    _gmm_logpdf(XT, alpha, xm, Sm, floor, Sinv, lq, lc, e, mm, s_, f_, lpq)
                    for i in range(N):
                        lw[i] += lpq[i]
                    _gmm_logpdf(XT, apost, mp, Spr, floor, Sinv, lq, lc, e, mm, s_, f_, lpq)
                    for i in range(N):
                        lw[i] -= lpq[i]
                    _normalize_logw(lw, wn)
                    # the estimate: the weighted particles
                    _weighted_points_T(wn, XT, est, Pe, store_P)
                    # 3. refit the mixture, warm-started at the posterior mixture
                    if weighted:
                        gmm_fit_known(XT, wn, True, G, apost, mp, Spr, True, tol, max_iter, True, floor, alpha,
                                      mu, S, True, ident, lq, e, mm, s_, f_)
                    else:
                        _residual_ancestors(wn, us, uo, Nw, cdfN, counts, anc)
                        for i in range(N):
                            for a in range(n):
                                XrT[a, i] = XT[a, anc[i]]
                        gmm_fit_known(XrT, wn, False, G, apost, mp, Spr, True, tol, max_iter, True, floor,
                                      alpha, mu, S, True, anc, lq, e, mm, s_, f_)
                else:
                    # predict only: the time-updated components and their weights
                    for g in range(G):
                        _cp1(xm, g, mu, g)
                        _cp2(Sm, g, S, g)
                    _mixture_moments(alpha, xm, Sm, est, Pe, store_P)
            for a in range(n):
                xs[r, k, a] = est[a]
            if store_P:
                for a in range(n):
                    for b in range(n):
                        Ps[r, k, a, b] = Pe[a, b]
            ready = False
            if k == K - 1 or (k + 1 >= k1 and not (H and predict_noise)):
                continue
            _load(u, r, k, uu)
            _bank_prior(mu, S, uu, p, sc, wm, Sq, S0, XsP, Lw, Bw, v, xm, Sm, tfail)
            ready = k + 1 < k1
            if H:
                _bank_ahead(r, k, K, H, hs, alpha, xm, Sm, XsP, u, p, sc, wm, Sq, S0, XsA, Lw, Bw, v,
                            XA, SA, XB, SB, acc, predict_noise, pred)
        resets[r] = nres
        if gen:
            nout, uout = _unserved(r, R, ns, npos, nend, us, upos, uend, nout, uout)
    return nout, uout


@_jit(refcount=False)
def _sample_mixture(ns, on, ug, cdf, Spr, mp, XT):
    """gmm_sample's points XT (n, N): particle i from the component its uniform ug[i] picks in the
    cumulative weights cdf (G,), x = mp[g] + Spr[g] ε with the normals ε = ns[on + i·n + c] and the
    lower-triangular factor Spr[g] (only that triangle is read)."""
    G = cdf.shape[0]
    n, N = XT.shape
    for i in range(N):
        ui = ug[i]
        g = 0
        for j in range(G):
            if ui >= cdf[j]:
                g += 1
        g = min(g, G - 1)
        if n == 6:
            _draw6(ns, on + i * n, Spr, g, mp, XT, i)
        else:
            _draw(ns, on + i * n, Spr, g, mp, XT, i)


@_jit(inline=True)
def _draw(ns, o, Spr, g, mp, XT, i):
    """XT[:, i] = mp[g] + Spr[g] ε for the normals ε = ns[o:o + n] (Spr[g] lower triangular; any n)."""
    n = XT.shape[0]
    for a in range(n):
        t = 0.0
        for c in range(a + 1):
            t += ns[o + c] * Spr[g, a, c]
        XT[a, i] = t + mp[g, a]


@_jit(inline=True)
def _draw6(ns, o, Spr, g, mp, XT, i):
    """:func:`_draw` for n = 6, its sums written out (each from 0.0, in the loop's order: the same
    rounding, bit for bit): the triangular loops' short, varying trip counts cost more than the products."""
    z0, z1, z2, z3, z4, z5 = ns[o], ns[o + 1], ns[o + 2], ns[o + 3], ns[o + 4], ns[o + 5]
    XT[0, i] = (0.0 + z0 * Spr[g, 0, 0]) + mp[g, 0]
    XT[1, i] = ((0.0 + z0 * Spr[g, 1, 0]) + z1 * Spr[g, 1, 1]) + mp[g, 1]
    XT[2, i] = (((0.0 + z0 * Spr[g, 2, 0]) + z1 * Spr[g, 2, 1]) + z2 * Spr[g, 2, 2]) + mp[g, 2]
    XT[3, i] = ((((0.0 + z0 * Spr[g, 3, 0]) + z1 * Spr[g, 3, 1]) + z2 * Spr[g, 3, 2])
                + z3 * Spr[g, 3, 3]) + mp[g, 3]
    XT[4, i] = (((((0.0 + z0 * Spr[g, 4, 0]) + z1 * Spr[g, 4, 1]) + z2 * Spr[g, 4, 2])
                 + z3 * Spr[g, 4, 3]) + z4 * Spr[g, 4, 4]) + mp[g, 4]
    XT[5, i] = ((((((0.0 + z0 * Spr[g, 5, 0]) + z1 * Spr[g, 5, 1]) + z2 * Spr[g, 5, 2])
                  + z3 * Spr[g, 5, 3]) + z4 * Spr[g, 5, 4]) + z5 * Spr[g, 5, 5]) + mp[g, 5]


@_jit(refcount=False)
def _weighted_points_T(wts, XT, est, Pe, store_P):
    """_weighted_points for component-major points XT (n, N)."""
    n = XT.shape[0]
    w1 = wts.reshape((1, wts.shape[0]))
    e1 = est.reshape((1, n))
    _wsums(XT, w1, 0, e1)
    if store_P:
        _wcov(XT, w1, 0, e1, 1.0, Pe)


# --------------------------------------------------------------------------------------- Python side
def _arg(a):
    """A C-contiguous writeable float array (a copy only if needed): numba compiles one
    specialization per layout and writeability, so a read-only broadcast u (a single run) would
    compile (or load) a second kernel."""
    return np.require(a, dtype=float, requirements=["C", "W"])


def ukf_unavailable(flt):
    from . import compiled
    if flt.options["literal"]:
        return "the kernel runs the fast path (literal=False), which equals the literal points to rounding"
    return compiled.supports_model(flt.model)


def srukf_unavailable(flt):
    from . import compiled
    return compiled.supports_model(flt.model)


def run_ukf(flt, y, u, horizons, x0, store_covariance):
    m = flt.model
    hs, xs, Ps, pred, rejected, nis, resets, tau = kernel_outputs(flt, y, horizons, store_covariance)
    ukf_run(_arg(y), _arg(u), _arg(x0), m.P0, flt._S0, m.Q, m.R, *_ukf_constants(flt), flt.gate, tau, hs, xs, Ps,
            pred, rejected, nis, resets, store_covariance)
    return kernel_result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)


def _ukf_constants(flt):
    """ukf_run's constants of the UKF ``flt``: the robot's parameters (Filter._params), γ, Wm, Wc."""
    pts = flt.points
    wm, wc = (np.ascontiguousarray(w, dtype=float) for w in (pts.wm, pts.wc))
    return flt._params(), float(pts.gamma), wm, wc


def advance_ukf(flt, state, y, u, have):
    """UKF._advance of a tracker's frame in the kernel (:func:`ukf_advance`): ``(state, accept, d2)`` as
    the NumPy frame (d2 NaN where a track has no measurement, where NumPy's is meaningless)."""
    from .ukf import UKFState
    from .compiled import frame_y
    m = flt.model
    y = frame_y(y, have)
    x, P = _arg(np.array(state.x, dtype=float)), _arg(np.array(state.P, dtype=float))
    resets = np.array(state.resets, dtype=np.int64)
    d2 = np.empty(x.shape[0])
    tau = np.inf if flt.threshold is None else float(flt.threshold)
    p, gamma, wm, wc = _ukf_constants(flt)
    refused = ukf_advance(x, P, _arg(y), _arg(u), flt._S0, m.Q, m.R, p, gamma, wm, wc, flt.gate, tau, d2, resets)
    accept = np.isfinite(y).all(axis=1) & ~refused
    return UKFState(x=x, P=P, resets=resets), accept, d2


def ahead_ukf(flt, state, inputs):
    """UKF.predict_mean_ahead in the kernel (:func:`ukf_ahead`): ``[x̂]`` per input of ``inputs``, for
    states of any batch shape (a tracker's (R,), run()'s rebuilt (R, k))."""
    from .compiled import stack_inputs
    m = flt.model
    x = np.array(state.x, dtype=float)
    batch = x.shape[:-1]
    U = stack_inputs(inputs, batch, m.m)
    out = np.empty((len(inputs), x[..., 0].size, m.n))
    p, gamma, wm, wc = _ukf_constants(flt)
    P = np.broadcast_to(state.P, batch + (m.n, m.n))
    ukf_ahead(_arg(x.reshape(-1, m.n)), _arg(P.reshape(-1, m.n, m.n)), U.reshape(len(inputs), -1, m.m), flt._S0, m.Q,
              p, gamma, wm, wc, out)
    return list(out.reshape((len(inputs),) + batch + (m.n,)))


def sr_constants(flt):
    """(sc, wm, Wm, Wc, idx, Voff, Noff, Sq, Sr, S0) of an SR-UKF instance (see the SR-UKF section)."""
    m = flt.model
    n, p = m.n, m.p
    pts = flt.points
    P = 2 * pts.L + 1
    if flt._aug:
        idx, (Voff, Noff) = pts.index.astype(np.int64), pts.noise
        c0 = float(np.bincount(pts.index, weights=pts.Wc)[0])
        cq = math.sqrt(2.0 * float(pts.Wc[1])) * pts.gamma
        wm = np.array(pts.wm)[:2 * n + 1]
    else:
        idx, Voff, Noff = np.arange(P, dtype=np.int64), np.zeros((P, n)), np.zeros((P, p))
        c0, cq = flt._Wc0, 1.0
        wm = np.array(pts.Wm)
    sc = np.array([pts.gamma, flt._sqrtWi, flt._Wc0, flt._sqrtWc0, float(flt._sign0), 1.0 if flt._aug else 0.0,
                   c0, cq, math.sqrt(abs(c0))])
    f = lambda a: np.array(a, dtype=float, order="C")       # noqa: E731 (writeable C copies: one signature)
    return (sc, f(wm), f(pts.Wm), f(pts.Wc), idx, f(Voff), f(Noff), f(flt._Sq), f(flt._Sr), f(flt._S0))


def run_srukf(flt, y, u, horizons, x0, store_covariance):
    from . import compiled
    hs, xs, Ps, pred, rejected, nis, resets, tau = kernel_outputs(flt, y, horizons, store_covariance)
    srukf_run(_arg(y), _arg(u), _arg(x0), compiled.model_params(flt.model), *sr_constants(flt), flt.gate, tau,
              hs, xs, Ps, pred, rejected, nis, resets, store_covariance)
    return kernel_result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)


# --------------------------------------------------------------------------------------- SPPF (Python)
def sppf_unavailable(flt):
    from . import compiled
    if flt.options["resampling"] != "residual":
        return f"the kernel resamples with 'residual' (the default), not {flt.options['resampling']!r}"
    return compiled.supports_model(flt.model)


#: numbers per block of the draws served from Python (R × numbers of the block's steps): bounds their memory
_DRAW_BLOCK = 1 << 20


def sppf_plan(k0, k1, N, n):
    """The BatchRNG calls of the SPPF's steps k0 … k1−1 as ``(kind, count)`` (0 normals, 1 uniforms):
    SPPF.correct's ε (N, n), then the resampler's N uniforms, at every step k ≥ 1."""
    return [c for k in range(max(k0, 1), k1) for c in ((0, N * n), (1, N))]


def gmsppf_plan(k0, k1, N, n, resample):
    """The BatchRNG calls of the GMSPPF's steps k0 … k1−1: GMSPPF.initialize's N×n normals at k = 0;
    per step k ≥ 1, gmm_sample's N uniforms and N×n normals, then the resampler's N uniforms
    (em='resample')."""
    step = ((1, N), (0, N * n)) + (((1, N),) if resample else ())
    return ([(0, N * n)] if k0 == 0 else []) + [c for k in range(max(k0, 1), k1) for c in step]


def run_sppf(flt, y, u, horizons, x0, rng, store_covariance):
    from . import compiled
    m = flt.model
    R, K, _ = y.shape
    N, n = flt.N, m.n
    hs, xs, Ps, pred, rejected, nis, resets, tau = kernel_outputs(flt, y, horizons, store_covariance)
    c = sr_constants(flt.ukf)
    S0 = c[-1]
    X = np.broadcast_to(x0[:, None, :], (R, N, n)).copy()
    S = np.broadcast_to(S0, (R, N, n, n)).copy()
    logw = np.full((R, N), -np.log(N))
    w = np.full((R, N), 1.0 / N)
    y, u, x0 = _arg(y), _arg(u), _arg(x0)
    lik = flt._lik
    opts = flt.options
    p = compiled.model_params(m)
    for k0, k1, own, (st, nleft, uleft, chunk), ((nb, noff), (ub, uoff)) in draw_blocks(
            rng, K, N * (n + 1), lambda k0, k1: sppf_plan(k0, k1, N, n), _DRAW_BLOCK):
        left = sppf_block(k0, k1, y, u, p, *c, m.P0,
                          np.ascontiguousarray(lik.Linv_T), float(lik.const), np.ascontiguousarray(flt._LqinvT),
                          float(flt._qconst), bool(opts["floor"]), opts["carry"] == "mean",
                          float(opts["resample_threshold"]), bool(opts["predict_noise"]), flt.gate, tau, hs,
                          own, st, nleft, uleft, chunk, nb, noff, ub, uoff,
                          X, S, logw, w, resets, xs, Ps, pred, rejected, nis, store_covariance)
        if own:
            rng.import_pcg64(st, *left)
    return kernel_result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)


# --------------------------------------------------------------------------------------- GMSPPF (Python)
#: Why the GMSPPF kernel is the default although its runs do not always equal NumPy's to 1e-10. Two
#: cases amplify rounding: after an accepted outlier (no IF) the resampled particles are copies of a
#: few and the EM refits that follow are so ill-conditioned that rounding differences grow by orders
#: of magnitude per step (from 1e-14 to 1e-10 within two steps, to O(1) a few outliers later); and with
#: few particles for several components a refit meets a singular component, with the IF too. The NumPy
#: filter does the same to itself. Measured with every measurement multiplied by 1 + 2^-52:
#: - without the IF, on the study's 120 runs (paper profile), 80-85% of NumPy's runs part from the
#:   unperturbed ones (per-run RMSE up to 37% apart) and the cells' mean RMSEs move by up to 0.10 of
#:   their 95% half-widths; the kernel against NumPy: 86-90% of the runs, up to 37%, up to 0.09;
#: - with the IF, 100 particles and 3 components, on 2 runs of each of the study's trajectories:
#:   every run parts (from step 6 to 62), the 4-frame RMSE up to 2% apart, in NumPy against itself as
#:   in the kernel against NumPy; with 100 particles and 1 component, or 300 and 3 (the front's
#:   points), no run parts (largest difference 6e-15).
#: There a run's numbers are set by its rounding, the kernel's as much as NumPy's (whose exp and log,
#: and so its runs, differ between CPUs too), and only statistics over runs are the algorithm's. The
#: kernel is held to NumPy to 1e-10 wherever rounding is not amplified: up to the first accepted
#: outlier, and with the IF and the paper's 600 particles (on every one of the study's 120 runs: largest
#: difference 2.7e-11) (tests/test_compiled_unscented.py).
GMSPPF_ROUNDING = ("the GMSPPF's runs part at rounding level after an accepted outlier (no IF) or a singular refit "
                   "(few particles), NumPy's from themselves as much as the kernel's from NumPy's "
                   "(compiled_unscented.GMSPPF_ROUNDING)")


def gmsppf_unavailable(flt):
    from . import compiled
    if flt.options["em"] == "resample" and flt.options["resampling"] != "residual":
        return f"the kernel resamples with 'residual' (the default), not {flt.options['resampling']!r}"
    unsupported = compiled.supports_model(flt.model)
    return unsupported


def run_gmsppf(flt, y, u, horizons, x0, rng, store_covariance):
    from . import compiled
    m = flt.model
    R, K, _ = y.shape
    N, G, n = flt.N, flt.G, m.n
    hs, xs, Ps, pred, rejected, nis, resets, tau = kernel_outputs(flt, y, horizons, store_covariance)
    c = sr_constants(flt.ukf)
    A = np.empty((R, G))
    M = np.empty((R, G, n))
    S = np.empty((R, G, n, n))
    y, u, x0 = _arg(y), _arg(u), _arg(x0)
    lik = flt._lik
    opts = flt.options
    resample = opts["em"] == "resample"
    p = compiled.model_params(m)
    for k0, k1, own, (st, nleft, uleft, chunk), ((nb, noff), (ub, uoff)) in draw_blocks(
            rng, K, N * (n + 2), lambda k0, k1: gmsppf_plan(k0, k1, N, n, resample), _DRAW_BLOCK):
        left = gmsppf_block(k0, k1, y, u, p, *c, x0, np.ascontiguousarray(flt._L0T.T),
                            np.ascontiguousarray(lik.Linv_T), float(lik.const), 1e-99 if opts["floor"] else 0.0,
                            not resample, float(opts["em_tol"]), int(opts["em_iterations"]),
                            bool(opts["predict_noise"]), flt.gate, tau, hs, N, own, st, nleft, uleft, chunk,
                            nb, noff, ub, uoff, A, M, S, resets, xs, Ps, pred, rejected, nis, store_covariance)
        if own:
            rng.import_pcg64(st, *left)
    return kernel_result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)
