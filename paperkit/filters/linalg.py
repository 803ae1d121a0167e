"""Batched linear-algebra helpers shared by the Kalman-type filters.

Every function accepts leading batch axes: vectors are ``(..., n)`` and
matrices ``(..., n, n)`` (runs first, then particles, as everywhere in paperkit).
Nothing here loops in Python over batch elements; the few loops that exist run
over the small state dimension ``n`` (rows of a triangular factor).

Why these helpers: the square-root filters of van der Merwe (SR-UKF, SR-CDKF in
ReBEL) and Nørgaard's DD1/DD2 store the *lower* Cholesky factor ``S`` with
``P = S Sᵀ`` and update it by QR triangularization (:func:`tria`) and rank-one
Cholesky updates and downdates (:func:`cholupdate`).  A downdate can fail (the
result would not be positive definite) and so can a plain Cholesky factorization
of a full covariance; the paper resets ``P`` in that case, so both functions
report failures per batch element instead of raising (:func:`cholupdate`,
:func:`cholesky_or_reset`) and leave the decision to the caller.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "wrap_angle",
    "wrap_components",
    "symmetrize",
    "tria",
    "cholupdate",
    "cholesky_or_reset",
    "solve_lower",
    "solve_upper",
    "chol_solve",
    "right_chol_solve",
    "mahalanobis_sq",
    "gaussian_logpdf",
    "inv_small",
    "reset_nonfinite",
    "TWO_PI",
    "LOG_2PI",
    "FLOOR",
    "LOG_FLOOR",
]

TWO_PI = 2.0 * np.pi
LOG_2PI = float(np.log(TWO_PI))          # log 2π, in every normalized Gaussian log density
#: ReBEL's density floor: its particle filters add 1e-99 to every likelihood, prior and proposal
#: density (and its EM to every component density), which the filters here apply in the log domain
FLOOR = 1e-99
LOG_FLOOR = float(np.log(FLOOR))

# Up to this many update vectors (sign = +1) the rank-one Givens rotations are used;
# beyond, one QR of [S W] is about as fast or faster.  Measured for batch 120, n = 6
# (staged rotations): k = 1 Givens 131 µs vs QR 173 µs; k = 3: 295 vs 354; k = 13: 549 vs 356.
_GIVENS_MAX_K = 1


# --------------------------------------------------------------------------- helpers
_F64 = np.dtype(np.float64)


def _as_float(name, a):
    if type(a) is np.ndarray and a.dtype is _F64:            # the common case, without the checks
        return a
    a = np.asarray(a)
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise TypeError(f"{name} must be a real numeric array, got dtype {a.dtype}")
    return a.astype(np.result_type(a.dtype, np.float64), copy=False)


def _check_square(name, M):
    if M.ndim < 2 or M.shape[-1] != M.shape[-2]:
        raise ValueError(f"{name} must have shape (..., n, n), got {M.shape}")


def _flip_to_nonneg_diag(S):
    """Flip the sign of every column whose diagonal entry is negative (S Sᵀ unchanged)."""
    d = np.diagonal(S, axis1=-2, axis2=-1)
    sgn = np.where(d < 0, -1.0, 1.0)
    return S * sgn[..., None, :]


# --------------------------------------------------------------------------- angles
def wrap_angle(a):
    """Wrap angles to the half-open interval (−π, π].

    Values already inside (−π, π] are returned bit-for-bit unchanged; −π maps
    to +π.

    Parameters
    ----------
    a : array_like
        Angles in radians, any shape.

    Returns
    -------
    ndarray
        Wrapped angles, same shape as ``a``.
    """
    a = _as_float("a", a)
    r = np.remainder(a + np.pi, TWO_PI) - np.pi              # in [−π, π]
    if r.size and not r.min() > -np.pi:                      # (True with NaN too)
        r = np.where(r <= -np.pi, r + TWO_PI, r)              # −π ↦ π
    # |a| = π takes r, which is π for both signs; the run loop calls this on every wrapped innovation,
    # hence the one comparison here and the skipped np.where above when no r is −π
    return np.where(np.abs(a) < np.pi, a, r)


def wrap_components(v, idx):
    """Return a copy of ``v`` with the components ``idx`` of the last axis wrapped.

    Parameters
    ----------
    v : array_like, shape (..., n)
    idx : sequence of int
        Indices on the last axis (may be empty; negative indices allowed).

    Returns
    -------
    ndarray, shape (..., n)
    """
    v = np.array(_as_float("v", v), copy=True)
    idx = np.asarray(idx, dtype=np.intp).reshape(-1) if np.size(idx) else np.zeros(0, np.intp)
    if v.ndim == 0:
        raise ValueError("v must have at least one axis, got a scalar")
    n = v.shape[-1]
    if idx.size and (idx.max() >= n or idx.min() < -n):
        raise ValueError(f"idx must index the last axis of length {n}, got {idx.tolist()}")
    if idx.size:
        v[..., idx] = wrap_angle(v[..., idx])
    return v


# --------------------------------------------------------------------------- factors
def symmetrize(P):
    """Return (P + Pᵀ)/2 on the last two axes."""
    if not (type(P) is np.ndarray and P.dtype is _F64 and P.ndim > 1 and P.shape[-1] == P.shape[-2]):
        P = _as_float("P", P)          # the checks, for anything but float64 square matrices (hot path)
        _check_square("P", P)
    return 0.5 * (P + P.mT)


def tria(M):
    """Lower-triangular square root of M Mᵀ by QR ("triangularization").

    Parameters
    ----------
    M : array_like, shape (..., n, m) with m ≥ n

    Returns
    -------
    S : ndarray, shape (..., n, n)
        Lower triangular with non-negative diagonal and ``S Sᵀ = M Mᵀ``.
        It is Rᵀ from the QR decomposition Mᵀ = Q R.
    """
    M = _as_float("M", M)
    if M.ndim < 2:
        raise ValueError(f"M must have shape (..., n, m), got {M.shape}")
    n, m = M.shape[-2:]
    if m < n:
        raise ValueError(f"M must have at least as many columns as rows (m >= n), got shape {M.shape}")
    R = np.linalg.qr(np.swapaxes(M, -1, -2), mode="r")  # (..., n, n), upper
    S = np.swapaxes(R, -1, -2)
    return _flip_to_nonneg_diag(S)


_PLANS: dict = {}


def _upper(n):
    """Index of the strict upper triangle of an (n, n, ...) array."""
    return np.triu_indices(n, 1)


def _diag(n):
    r = np.arange(n)
    return r, r


def _wavefront(n, k):
    """Schedule of the n·k rotations (vector i, column j) in n + k − 1 stages t = i + j.

    Rotation (i, j) needs (i − 1, j) (same column j of S) and (i, j − 1) (same vector i), both of
    stage t − 1, and the rotations of one stage touch disjoint columns and vectors, so each stage
    is one batched operation and the arithmetic is exactly that of the sequential loop (vector
    after vector, column after column).
    Per stage: (vector slice, vector indices, columns, column slice, first column j0).
    """
    plan = _PLANS.get((n, k))
    if plan is None:
        plan = []
        for t in range(n + k - 1):
            i0, i1 = max(0, t - n + 1), min(k, t + 1)
            stop = t - i1
            plan.append((slice(i0, i1), np.arange(i0, i1), np.arange(t - i0, stop, -1),
                         slice(t - i0, stop if stop >= 0 else None, -1), stop + 1))
        _PLANS[(n, k)] = plan
    return plan


def _rotate(L, V, sign):
    """In-place rank-k update (sign>0) or downdate, batch axis LAST.

    ``L`` (n, n, B) holds the lower factors (L[:, j] is column j of S) and ``V`` (n, k, B) the k
    vectors as columns; V is consumed. With the batch innermost every operation below runs over
    contiguous runs of length B. Each rotation (i, j) acts on (column j of S, vector i): a Givens
    rotation for an update (keeps s sᵀ + v vᵀ), a hyperbolic one for a downdate (keeps s sᵀ − v vᵀ).
    Returns the ok mask (B,); failed elements hold garbage (possibly NaN) in ``L``.
    """
    n, k, B = V.shape
    ok = np.ones(B, dtype=bool)
    for isl, iv, js, jsl, j0 in _wavefront(n, k):
        d = L[js, js]                          # (m, B) diagonal entries S_jj
        w = V[js, iv]                          # (m, B) entries v_ij
        if sign > 0:
            r = np.hypot(d, w)
            if not r.all():                    # S_jj = v_ij = 0: identity rotation
                rs = np.where(r > 0, r, 1.0)
                c, s = np.where(r > 0, d / rs, 1.0), w / rs
            else:
                c, s = d / r, w / r
        else:
            r2 = (d - w) * (d + w)
            ok &= np.all(r2 > 0, axis=0)
            r = np.sqrt(r2)                    # NaN where the downdate fails (ok is False there)
            c, s = d / r, w / r
        a = L[j0:, jsl]                        # (n − j0, m, B): the stage's columns of S
        b = V[j0:, isl]                        # (n − j0, m, B): the stage's vectors
        na = c * a
        if sign > 0:
            na += s * b
        else:
            na -= s * b
        nb = c * b
        nb -= s * a
        a[...] = na
        b[...] = nb
        # rows < j of both columns are exactly zero, so rotating from row j0 leaves them zero;
        # the pivot row is set exactly (r, and 0 for the consumed vector entry)
        L[js, js] = r
        V[js, iv] = 0.0
    return ok


def cholupdate(S, W, sign):
    """Rank-k Cholesky update or downdate of a lower-triangular factor.

    Parameters
    ----------
    S : array_like, shape (..., n, n)
        Lower-triangular factor (only the lower triangle is read; a negative
        diagonal is allowed and is made non-negative first).
    W : array_like, shape (..., n) or (..., n, k)
        One vector, or k vectors as columns.
    sign : {+1, -1}
        +1 for ``S Sᵀ + W Wᵀ``, −1 for ``S Sᵀ − W Wᵀ``.

    Returns
    -------
    S_new : ndarray, shape (..., n, n)
        Lower triangular, non-negative diagonal, ``S_new S_newᵀ = S Sᵀ + sign·W Wᵀ``.
        Where a downdate fails, ``S_new`` is ``S`` (after the diagonal-sign
        normalization) for that batch element.
    ok : ndarray of bool, shape (...)
        False where the downdated matrix would not be positive definite
        (or where the input contains NaN/inf).
    """
    if sign not in (1, -1):
        raise ValueError(f"sign must be +1 or -1, got {sign!r}")
    S = _as_float("S", S)
    _check_square("S", S)
    W = _as_float("W", W)
    n = S.shape[-1]
    if W.ndim == S.ndim - 1 and W.shape[-1] == n:
        W = W[..., None]
    if W.ndim < 2 or W.shape[-2] != n:
        raise ValueError(f"W must have shape (..., {n}) or (..., {n}, k) to match S {S.shape}, got {W.shape}")
    batch = np.broadcast_shapes(S.shape[:-2], W.shape[:-2])
    k = W.shape[-1]
    if sign > 0 and k > _GIVENS_MAX_K:
        S = _flip_to_nonneg_diag(np.tril(np.broadcast_to(S, batch + (n, n))))
        S_new = tria(np.concatenate([S, np.broadcast_to(W, batch + W.shape[-2:])], axis=-1))
        ok = np.all(np.isfinite(S_new), axis=(-2, -1))
        return np.where(ok[..., None, None], S_new, S), ok

    # batch axis last: (n, n, B) and (n, k, B); tril and the sign normalization happen there
    B = int(np.prod(batch, dtype=np.int64))
    L = np.broadcast_to(S, batch + (n, n)).reshape(B, n, n).transpose(1, 2, 0).copy()   # never a view
    V = np.broadcast_to(W, batch + (n, k)).reshape(B, n, k).transpose(1, 2, 0).copy()
    L[_upper(n)] = 0.0
    neg = L[_diag(n)] < 0                                       # (n, B)
    if neg.any():
        L *= np.where(neg, -1.0, 1.0)
    ok = np.isfinite(L).all(axis=(0, 1)) & np.isfinite(V).all(axis=(0, 1))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        ok &= _rotate(L, V, sign)
    Sf = np.ascontiguousarray(L.transpose(2, 0, 1)).reshape(batch + (n, n))
    ok = ok.reshape(batch)
    if ok.all():
        return Sf, ok
    S = _flip_to_nonneg_diag(np.tril(np.broadcast_to(S, batch + (n, n))))
    return np.where(ok[..., None, None], Sf, S), ok


def _chol_rows(P):
    """Vectorized Cholesky (lower) of P (B, n, n) looping over columns; returns (L, ok)."""
    B, n, _ = P.shape
    L = np.zeros_like(P)
    ok = np.all(np.isfinite(P), axis=(-2, -1))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for j in range(n):
            d = P[:, j, j] - np.einsum("bi,bi->b", L[:, j, :j], L[:, j, :j])
            ok &= d > 0
            ljj = np.sqrt(np.where(d > 0, d, 1.0))
            L[:, j, j] = ljj
            if j + 1 < n:
                L[:, j + 1:, j] = (P[:, j + 1:, j] - np.einsum("bri,bi->br", L[:, j + 1:, :j], L[:, j, :j])) / ljj[:, None]
    return L, ok


def cholesky_or_reset(P, fallback_factor):
    """Batched lower Cholesky factor with a per-element fallback.

    Parameters
    ----------
    P : array_like, shape (..., n, n)
        Symmetric matrices (only the lower triangle is read).
    fallback_factor : array_like, broadcastable to (..., n, n)
        Factor returned where ``P`` is not positive definite (e.g. chol(P0)).

    Returns
    -------
    S : ndarray, shape (..., n, n)
        ``np.linalg.cholesky(P)`` where it exists, else ``fallback_factor``.
    failed : ndarray of bool, shape (...)
        True where P was not positive definite or contained NaN/inf.
    """
    P = _as_float("P", P)
    _check_square("P", P)
    n = P.shape[-1]
    F = _as_float("fallback_factor", fallback_factor)
    if F.ndim < 2 or F.shape[-2:] != (n, n):
        raise ValueError(f"fallback_factor must have shape (..., {n}, {n}), got {F.shape}")
    batch = P.shape[:-2]
    finite = np.all(np.isfinite(P), axis=(-2, -1))
    if finite.all():
        try:
            S = np.linalg.cholesky(P)
            return S, np.zeros(batch, dtype=bool)
        except np.linalg.LinAlgError:
            pass
    # Slow path: locate failures with the same pivot test LAPACK uses.
    Pf = P.reshape((-1, n, n))
    L, ok = _chol_rows(Pf)
    if ok.any():
        try:  # refactor the good ones with LAPACK, so results match the fast path
            L[ok] = np.linalg.cholesky(Pf[ok])
        except np.linalg.LinAlgError:  # borderline rounding: keep the row-loop factors
            pass
    failed = (~ok).reshape(batch)
    L = L.reshape(P.shape)
    S = np.where(failed[..., None, None], np.broadcast_to(F, np.broadcast_shapes(F.shape, P.shape)), L)
    return S, failed


# --------------------------------------------------------------------------- solves
def _check_rhs(S, B, name="B"):
    S = _as_float("S", S)
    _check_square("S", S)
    B = _as_float(name, B)
    n = S.shape[-1]
    if B.ndim < 2 or B.shape[-2] != n:
        raise ValueError(f"{name} must have shape (..., {n}, k) (use b[..., None] for a vector), got {B.shape}")
    return S, B


def solve_lower(S, B):
    """Solve S X = B for lower-triangular S by forward substitution.

    Parameters
    ----------
    S : array_like, shape (..., n, n)
    B : array_like, shape (..., n, k)
        Right-hand sides as columns (use ``b[..., None]`` for a vector).
        Batch shapes broadcast.

    Returns
    -------
    X : ndarray, shape (broadcast batch, n, k)
    """
    S, B = _check_rhs(S, B)
    n = S.shape[-1]
    shape = np.broadcast_shapes(S.shape[:-2], B.shape[:-2]) + B.shape[-2:]
    X = np.empty(shape, dtype=np.result_type(S, B))
    for i in range(n):
        acc = B[..., i, :]
        if i:
            acc = acc - (S[..., i:i + 1, :i] @ X[..., :i, :])[..., 0, :]
        X[..., i, :] = acc / S[..., i, i, None]
    return X


def solve_upper(U, B):
    """Solve U X = B for upper-triangular U by back substitution (shapes as :func:`solve_lower`)."""
    U, B = _check_rhs(U, B)
    n = U.shape[-1]
    shape = np.broadcast_shapes(U.shape[:-2], B.shape[:-2]) + B.shape[-2:]
    X = np.empty(shape, dtype=np.result_type(U, B))
    for i in range(n - 1, -1, -1):
        acc = B[..., i, :]
        if i < n - 1:
            acc = acc - (U[..., i:i + 1, i + 1:] @ X[..., i + 1:, :])[..., 0, :]
        X[..., i, :] = acc / U[..., i, i, None]
    return X


def chol_solve(S, B):
    """Solve (S Sᵀ) X = B given the lower factor S; B is (..., n, k)."""
    return solve_upper(np.swapaxes(_as_float("S", S), -1, -2), solve_lower(S, B))


def right_chol_solve(B, S):
    """Return B (S Sᵀ)⁻¹ for B (..., m, n) and lower S (..., n, n), e.g. the gain K = Pxy (Sy Syᵀ)⁻¹."""
    B = _as_float("B", B)
    return np.swapaxes(chol_solve(S, np.swapaxes(B, -1, -2)), -1, -2)


# --------------------------------------------------------------------------- distances
def mahalanobis_sq(nu, S_or_P, factor=False):
    """Squared Mahalanobis distance νᵀ P⁻¹ ν.

    Parameters
    ----------
    nu : array_like, shape (..., n)
    S_or_P : array_like, shape (..., n, n)
        The covariance P, or its lower Cholesky factor S if ``factor=True``.
        Batch shapes broadcast with ``nu``'s.
    factor : bool

    Returns
    -------
    ndarray, shape (broadcast batch)
    """
    nu = _as_float("nu", nu)
    M = _as_float("S_or_P", S_or_P)
    _check_square("S_or_P", M)
    if nu.ndim < 1 or nu.shape[-1] != M.shape[-1]:
        raise ValueError(f"nu must have shape (..., {M.shape[-1]}) to match S_or_P {M.shape}, got {nu.shape}")
    if factor:
        z = solve_lower(M, nu[..., None])[..., 0]
        return np.einsum("...i,...i->...", z, z)
    x = np.linalg.solve(M, nu[..., None])[..., 0]
    return np.einsum("...i,...i->...", nu, x)


def gaussian_logpdf(d, S):
    """Log density log N(d; 0, S Sᵀ) for residuals d and a LOWER factor S.

    ``−½‖S⁻¹d‖² − Σ log|S_ii| − (n/2) log 2π``; the absolute value makes a
    negative diagonal (as QR may give) harmless.

    Parameters
    ----------
    d : array_like, shape (..., n)
    S : array_like, shape (..., n, n)
        Batch shapes broadcast, e.g. d (R, N, n) with S (R, 1, n, n) or (n, n).

    Returns
    -------
    ndarray, shape (broadcast batch)
    """
    d = _as_float("d", d)
    S = _as_float("S", S)
    _check_square("S", S)
    n = S.shape[-1]
    if d.ndim < 1 or d.shape[-1] != n:
        raise ValueError(f"d must have shape (..., {n}) to match S {S.shape}, got {d.shape}")
    z = solve_lower(S, d[..., None])[..., 0]
    logdet = np.sum(np.log(np.abs(np.diagonal(S, axis1=-2, axis2=-1))), axis=-1)
    return -0.5 * np.einsum("...i,...i->...", z, z) - logdet - 0.5 * n * LOG_2PI


def _adjugate_index():
    # adj(S)[i, j] = C[j, i] = S[j+1, i+1] S[j+2, i+2] − S[j+1, i+2] S[j+2, i+1] (indices mod 3),
    # as positions in the flattened 3×3 matrix
    idx = np.zeros((4, 9), np.intp)
    for i in range(3):
        for j in range(3):
            r1, r2, c1, c2 = (j + 1) % 3, (j + 2) % 3, (i + 1) % 3, (i + 2) % 3
            idx[:, 3 * i + j] = (3 * r1 + c1, 3 * r2 + c2, 3 * r1 + c2, 3 * r2 + c1)
    return idx


_ADJ3 = _adjugate_index()


def inv_small(S):
    """Batched inverse of small matrices (..., p, p): closed-form adjugate for p ≤ 3, else LAPACK.

    For the 3×3 innovation covariances of the robot, the adjugate on (R,) arrays is several times
    faster than ``np.linalg.inv`` on a batch of tiny matrices; it is computed on the flattened
    matrices with one gather.
    """
    S = np.asarray(S, dtype=float)
    p = S.shape[-1]
    if S.size <= 8 * p * p:              # a handful of matrices: LAPACK's per-call cost is lower
        return np.linalg.inv(S)
    if p == 1:
        return 1.0 / S
    if p == 2:
        a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
        det = a * d - b * c
        out = np.empty_like(S)
        out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = d / det, -b / det, -c / det, a / det
        return out
    if p == 3:
        Sf = S.reshape(S.shape[:-2] + (9,))
        t = Sf[..., _ADJ3]
        adj = t[..., 0, :] * t[..., 1, :] - t[..., 2, :] * t[..., 3, :]
        det = np.einsum("...i,...i->...", Sf[..., :3], adj[..., ::3])
        return (adj / det[..., None]).reshape(S.shape)
    return np.linalg.inv(S)


def reset_nonfinite(S, fallback_factor, resets):
    """Replace non-finite factors S (R, n, n) by ``fallback_factor`` and count them in ``resets`` (R,).

    QR of finite numbers cannot produce a non-finite factor, so this only fires after an overflow or
    a NaN upstream; the run then restarts from the fallback (P0) as the paper's reset does.
    """
    bad = ~np.all(np.isfinite(S), axis=(-2, -1))
    if bad.any():
        S = np.where(bad[:, None, None], fallback_factor, S)
        resets = resets + bad
    return S, resets
