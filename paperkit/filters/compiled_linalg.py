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

__all__ = ["cholesky", "cholupdate", "tria", "solve_lower", "solve_upper_T", "chol_inverse"]


@_jit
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


@_jit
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


@_jit
def solve_lower(L, b, out):
    """out = L⁻¹ b for a lower-triangular L and a vector b (forward substitution)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]


@_jit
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
