"""Small dense linear algebra for the compiled kernels, on ONE matrix at a time (numba).

The scalar twins of :mod:`paperkit.filters.linalg`: the same algorithms, so a kernel's numbers
equal the batched NumPy reference to rounding (``tests/test_compiled.py`` checks each against it).
Every function writes into arrays it is given and reports failure by its return value instead of
raising, so a kernel can reset a run the way the NumPy filters do.
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import _jit


#: :func:`~.compiled._jit` with the sums free to be reordered (SIMD lanes): for weighted moments over
#: many points, whose NumPy reference (BLAS) has no fixed summation order either
_jit_reassoc = _jit(reassoc=True, refcount=False)

__all__ = ["cholesky", "cholupdate", "tria", "tria_into", "solve_lower", "solve_upper_T", "chol_inverse",
           "pairwise_sum", "weighted_mean", "weighted_moments"]


@_jit(refcount=False)
def cholesky(P, L):
    """L = lower Cholesky factor of P (reads the lower triangle); False if P is not positive definite
    (the pivot test LAPACK uses: a pivot ≤ 0 or not finite), L then holds garbage."""
    n = P.shape[0]
    for j in range(n):
        d = P[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        ljj = math.sqrt(d)
        L[j, j] = ljj
        for i in range(j + 1, n):
            s = P[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / ljj
        for i in range(j):
            L[i, j] = 0.0
    return True


@_jit(refcount=False)
def cholupdate(S, v, sign):
    """In place: S Sᵀ + sign·v vᵀ for a lower factor S (non-negative diagonal) and one vector v
    (consumed), by Givens (update) or hyperbolic (downdate) rotations, column after column: the
    arithmetic of linalg.cholupdate's sequential loop. Returns False where a downdate fails."""
    n = S.shape[0]
    for j in range(n):
        d = S[j, j]
        w = v[j]
        if sign > 0:
            r = math.hypot(d, w)
            if r > 0.0:
                c = d / r
                s = w / r
            else:
                c = 1.0
                s = 0.0
        else:
            r2 = (d - w) * (d + w)
            if not r2 > 0.0:
                return False
            r = math.sqrt(r2)
            c = d / r
            s = w / r
        for i in range(j + 1, n):
            a = S[i, j]
            b = v[i]
            if sign > 0:
                S[i, j] = c * a + s * b
            else:
                S[i, j] = c * a - s * b
            v[i] = c * b - s * a
        S[j, j] = r
        v[j] = 0.0
    return True


@_jit
def tria(M, S):
    """S = lower-triangular square root of M Mᵀ (M (n, m), m ≥ n) with a non-negative diagonal: Rᵀ of
    the QR decomposition Mᵀ = Q R (linalg.tria)."""
    n = M.shape[0]
    R = np.linalg.qr(np.ascontiguousarray(M.T))[1]
    for i in range(n):
        sg = -1.0 if R[i, i] < 0.0 else 1.0
        for j in range(n):
            S[j, i] = sg * R[i, j] if j >= i else 0.0


@_jit_reassoc
def tria_into(M, S):
    """As :func:`tria` (S lower triangular, non-negative diagonal, S Sᵀ = M Mᵀ for M (n, m), m ≥ n), by
    Householder reflections on the rows of M, which it overwrites: no allocation, several times
    faster than LAPACK's QR on the small matrices of the sigma-point filters. Mᵀ = Q R with the
    reflections of LAPACK's dgeqr2 (v₀ = 1, β = −sign(α)‖x‖), so S equals tria's to rounding.
    (The loops index with unsigned integers, so numba emits no negative-index wraparound, and their
    sums may be reordered into SIMD lanes.)"""
    n, m = M.shape
    un, um, one = np.uint64(n), np.uint64(m), np.uint64(1)
    for j in range(un):
        alpha = M[j, j]
        ss = 0.0
        for c in range(j + one, um):
            ss += M[j, c] * M[j, c]
        if ss > 0.0:
            beta = -math.copysign(math.sqrt(alpha * alpha + ss), alpha)
            tau = (beta - alpha) / beta
            scal = 1.0 / (alpha - beta)
            for c in range(j + one, um):
                M[j, c] *= scal
            M[j, j] = beta
            for i in range(j + one, un):       # the rows below: columns of Mᵀ, reflected
                w = M[i, j]
                for c in range(j + one, um):
                    w += M[j, c] * M[i, c]
                w *= tau
                M[i, j] -= w
                for c in range(j + one, um):
                    M[i, c] -= w * M[j, c]
    for j in range(n):
        sg = -1.0 if M[j, j] < 0.0 else 1.0
        for i in range(n):
            S[i, j] = sg * M[i, j] if i >= j else 0.0


@_jit(refcount=False)
def solve_lower(L, b, out):
    """out = L⁻¹ b for a lower-triangular L and a vector b (forward substitution)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]


@_jit(refcount=False)
def solve_upper_T(L, b, out):
    """out = L⁻ᵀ b for a lower-triangular L (back substitution on Lᵀ)."""
    n = L.shape[0]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@_jit
def chol_inverse(L, out):
    """out = (L Lᵀ)⁻¹ from a lower factor L."""
    n = L.shape[0]
    e = np.zeros(n)
    t = np.empty(n)
    col = np.empty(n)
    for j in range(n):
        e[:] = 0.0
        e[j] = 1.0
        solve_lower(L, e, t)
        solve_upper_T(L, t, col)
        for i in range(n):
            out[i, j] = col[i]


@_jit(refcount=False)
def _pairwise_leaf(a, lo, n):
    if n < 8:
        s = 0.0
        for i in range(n):
            s += a[lo + i]
        return s
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        s += a[lo + i]
        i += 1
    return s


@_jit
def pairwise_sum(a, lo, n):
    """a[lo] + … + a[lo + n − 1] summed as NumPy's ``np.sum`` sums a contiguous row (pairwise: blocks
    of ≤ 128 with 8 accumulators, halves n//2 − (n//2 mod 8) and the rest above), so the two agree
    bit for bit. (The halving runs on an explicit stack: numba's cache mishandles recursion.)"""
    if n <= 128:
        return _pairwise_leaf(a, lo, n)
    # post-order walk of the halving tree: (lo, n) to expand, or n = −1 to add the last two sums
    slo = np.empty(192, np.int64)
    sn = np.empty(192, np.int64)
    vals = np.empty(64)
    top = 0
    nv = 0
    slo[0] = lo
    sn[0] = n
    top = 1
    while top:
        top -= 1
        l, m = slo[top], sn[top]
        if m < 0:
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
        elif m <= 128:
            vals[nv] = _pairwise_leaf(a, l, m)
            nv += 1
        else:
            m2 = m // 2
            m2 -= m2 % 8
            sn[top] = -1
            slo[top + 1], sn[top + 1] = l + m2, m - m2
            slo[top + 2], sn[top + 2] = l, m2
            top += 3
    return vals[0]


@_jit_reassoc
def weighted_mean(X, w, k, m):
    """m[a] = Σ_i w_i X[a, i] for the first k rows of points stored as columns, X (n, N)."""
    N = X.shape[1]
    for a in range(k):
        s = 0.0
        for i in range(N):
            s += w[i] * X[a, i]
        m[a] = s


@_jit_reassoc
def weighted_moments(X, w, k, m, P, D):
    """The weighted mean m (k,) and covariance P (k, k) = Σ_i w_i (X_i − m)(X_i − m)ᵀ (symmetric) of
    the first k rows of points stored as columns, X (n, N); D (≥ k, N) is scratch."""
    N = X.shape[1]
    weighted_mean(X, w, k, m)
    for a in range(k):
        ma = m[a]
        for i in range(N):
            D[a, i] = X[a, i] - ma
    for a in range(k):
        for b in range(a, k):
            s = 0.0
            for i in range(N):
                s += D[a, i] * w[i] * D[b, i]
            P[a, b] = s
            P[b, a] = s
