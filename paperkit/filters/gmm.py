"""Gaussian mixtures with square-root covariances, vectorized over runs, particles and components.

A mixture of G Gaussians in n dimensions has the density

.. math:: p(x) = \\sum_{g=1}^G \\alpha_g\\, \\mathcal N(x; \\mu_g, S_g S_g^\\top),
   \\qquad \\log \\mathcal N = -\\tfrac12 \\lVert S_g^{-1}(x-\\mu_g)\\rVert^2
   - \\sum_j \\log|S_{g,jj}| - \\tfrac n2 \\log 2\\pi ,

with lower-triangular factors :math:`S_g` (ReBEL's ``'sqrt'`` covariance type, whose densities use
:math:`|\\prod_j S_{g,jj}|`). Shapes: ``alpha`` (R, G), ``mu`` (R, G, n), ``S`` (R, G, n, n), points
``X`` (R, N, n). Everything is computed in the log domain: the robot's covariances are mm-scale and
its densities reach 1e10 and more.

**EM** (:func:`gmm_fit`, after ReBEL's ``gmmfit``, itself derived from Netlab's ``gmmem``). Given
sample weights :math:`w_i` (uniform :math:`1/N` by default) each iteration does

* E-step: :math:`r_{ig} = \\alpha_g \\mathcal N_g(x_i) / p(x_i)`; the log evidence is
  :math:`LL = N \\sum_i w_i \\log p(x_i)` (:math:`= \\sum_i \\log p(x_i)` for uniform weights).
  Stop (per run) when :math:`|(LL - LL_{old})/LL_{old}| < tol`; as in ReBEL the test follows the
  E-step, so the returned model is the one whose LL was measured.
* M-step: :math:`\\alpha_g = \\sum_i w_i r_{ig}`, :math:`\\mu_g = \\sum_i w_i r_{ig} x_i / \\alpha_g`,
  :math:`\\Sigma_g = \\sum_i w_i r_{ig} (x_i - \\mu_g)(x_i - \\mu_g)^\\top / \\alpha_g`,
  :math:`S_g = \\operatorname{chol}(\\Sigma_g)` (the same :math:`S_g S_g^\\top` as ReBEL's QR of the
  weighted deviations). With uniform weights this is exactly ReBEL's unweighted EM; with particle
  weights it is the weighted EM of the GMSPPF paper.

ReBEL's floors (``floor=1e-99``, ``None`` disables them): every component likelihood and the
evidence get ``+floor``, and every responsibility gets ``+floor`` before renormalization.

**Collapsed components.** After resampling, a component may own only copies of one particle, so
:math:`\\Sigma_g` is singular. A component is *collapsed* when its factor is non-finite, its Cholesky
fails, its responsibility mass :math:`\\sum_i w_i r_{ig}` is below 1e-10, or (``check_cov``)
:math:`\\min_j |S_{g,jj}| / s_j < \\sqrt{\\epsilon}`, where :math:`s_j` is the pooled standard
deviation of dimension j over all particles (so the test is unit-free; ReBEL compares with the
absolute :math:`\\sqrt{\\epsilon}`). A collapsed factor is reset to its incoming value (``init``'s
factor), or without ``init`` to the pooled factor (the Cholesky factor of the weighted covariance
of all particles, regularized if it is itself singular); a component with (near) zero mass also
keeps its previous mean. The first three tests are applied even with ``check_cov=False``, because
they would otherwise produce NaN.

**Initialization without ``init``**: deterministic weighted k-means with the Euclidean distance in
the data's own units, as Netlab's ``kmeans`` in ReBEL's ``gmminitialize`` (which seeds with random
points; here: farthest-point seeding, first centre = the particle nearest to the weighted mean,
each next one the particle farthest from the centres chosen so far), then 5 weighted Lloyd
iterations; component weights are the cluster masses, factors the cluster covariances (collapsed
ones reset as above). Whitening by the pooled covariance was tried and rejected: it inflates the
within-cluster spread in the directions the clusters do not separate, and k-means then fails.
"""

from __future__ import annotations

import numpy as np

from .linalg import FLOOR, LOG_2PI, symmetrize

__all__ = ["component_logpdf", "gmm_logpdf", "gmm_sample", "gmm_fit"]

_SQRT_EPS = np.sqrt(np.finfo(float).eps)
_DEAD_MASS = 1e-10
_KMEANS_ITERS = 5


# --------------------------------------------------------------------------------------- helpers
def _chol(P: np.ndarray):
    """Batched lower Cholesky factor of symmetric P (..., n, n) and a mask of successes (...).

    Column-by-column (loop over n only). A non-positive or non-finite pivot marks the matrix as
    failed; its factor is then finite but meaningless (callers reset it).
    """
    n = P.shape[-1]
    L = np.zeros_like(P)
    ok = np.ones(P.shape[:-2], dtype=bool)
    for j in range(n):
        lj = L[..., j, :j]
        d2 = P[..., j, j] - np.sum(lj * lj, axis=-1)
        good = np.isfinite(d2) & (d2 > 0)
        ok &= good
        d = np.sqrt(np.where(good, d2, 1.0))
        L[..., j, j] = d
        if j + 1 < n:
            col = P[..., j + 1:, j] - np.einsum("...ik,...k->...i", L[..., j + 1:, :j], lj)
            L[..., j + 1:, j] = np.where(good[..., None], col / d[..., None], 0.0)
    return L, ok


def _tril_inv(S: np.ndarray) -> np.ndarray:
    """Inverse of lower-triangular factors (..., n, n) by forward substitution (loop over n)."""
    n = S.shape[-1]
    inv = np.zeros_like(S)
    for j in range(n):
        # row j of S^{-1}: (e_j - S[j, :j] inv[:j, :]) / S[j, j]
        row = -np.einsum("...k,...kc->...c", S[..., j, :j], inv[..., :j, :])
        row[..., j] += 1.0
        inv[..., j, :] = row / S[..., j, j][..., None]
    return inv


def _log(x):
    with np.errstate(divide="ignore"):
        return np.log(x)


def _check_points(X) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.ndim != 3:
        raise ValueError(f"X: expected points of shape (R, N, n), got shape {X.shape}")
    return X


def _check_mixture(alpha, mu, S, R=None, n=None):
    alpha = np.asarray(alpha, dtype=float)
    mu = np.asarray(mu, dtype=float)
    S = np.asarray(S, dtype=float)
    if alpha.ndim != 2:
        raise ValueError(f"alpha: expected shape (R, G), got {alpha.shape}")
    Rr, G = alpha.shape
    nn = mu.shape[-1] if mu.ndim == 3 else None
    if mu.ndim != 3 or mu.shape[:2] != (Rr, G):
        raise ValueError(f"mu: expected shape ({Rr}, {G}, n), got {mu.shape}")
    if R is not None and Rr != R:
        raise ValueError(f"alpha, mu, S: mixture has {Rr} runs but X has {R}")
    if n is not None and nn != n:
        raise ValueError(f"mu: mixture has dimension {nn} but X has dimension {n}")
    if S.shape != (Rr, G, nn, nn):
        raise ValueError(f"S: expected shape ({Rr}, {G}, {nn}, {nn}), got {S.shape}")
    return alpha, mu, S


# --------------------------------------------------------------------------------------- densities
def _component_logpdf_T(XT, mu, S):
    """Component log densities (R, G, N) for points given transposed, XT (R, n, N)."""
    return _logpdf_from_dev(XT[:, None, :, :] - mu[..., None], S)


def _logpdf_from_dev(dT, S):
    """Component log densities (R, G, N) from the deviations dT = x - mu_g, (R, G, n, N)."""
    z = _tril_inv(S) @ dT                                       # S^{-1} (x - mu), columns
    logdet = np.sum(_log(np.abs(np.diagonal(S, axis1=-2, axis2=-1))), axis=-1)   # (R, G)
    maha = np.einsum("rgin,rgin->rgn", z, z)
    return -0.5 * maha - (logdet[..., None] + 0.5 * dT.shape[2] * LOG_2PI)


def _mixture_terms(lcT, alpha, floor):
    """Shifted mixture terms for component log densities lcT (R, G, N).

    Returns ``(e, m, s, f)`` with ``alpha_g (N_g + floor) = exp(m) e_g`` (R, G, N),
    ``sum_g alpha_g (N_g + floor) = exp(m) s`` (R, N) and ``floor = exp(m) f`` (R, N; 0 without a
    floor). The shift m is the largest term (or log floor), so nothing overflows.
    """
    joint = _log(alpha)[..., None] + lcT
    m = np.max(joint, axis=1)                                   # (R, N)
    if floor is not None:
        m = np.maximum(m, np.log(floor))
    m = np.where(np.isfinite(m), m, 0.0)
    e = np.exp(joint - m[:, None, :])
    if floor is None:
        return e, m, e.sum(axis=1), 0.0
    f = np.exp(np.log(floor) - m)
    e = e + alpha[..., None] * f[:, None, :]
    return e, m, e.sum(axis=1), f


def component_logpdf(X, mu, S) -> np.ndarray:
    """log N(x_i; mu_g, S_g S_g^T) for X (R, N, n), mu (R, G, n), lower factors S (R, G, n, n) -> (R, N, G)."""
    X = _check_points(X)
    mu = np.asarray(mu, dtype=float)
    S = np.asarray(S, dtype=float)
    R, _, n = X.shape
    if mu.ndim != 3 or mu.shape[0] != R or mu.shape[2] != n:
        raise ValueError(f"mu: expected shape ({R}, G, {n}), got {mu.shape}")
    if S.shape != mu.shape + (n,):
        raise ValueError(f"S: expected shape {mu.shape + (n,)}, got {S.shape}")
    return np.swapaxes(_component_logpdf_T(np.swapaxes(X, 1, 2), mu, S), 1, 2)


def gmm_logpdf(X, alpha, mu, S, floor=None) -> np.ndarray:
    """log sum_g alpha_g N(x_i; mu_g, S_g S_g^T) -> (R, N).

    ``floor`` (e.g. 1e-99, ReBEL's ``gmmprobability``) is added to every component density
    (``alpha`` should then sum to 1, as the evidence gets no extra floor here).
    """
    X = _check_points(X)
    alpha, mu, S = _check_mixture(alpha, mu, S, R=X.shape[0], n=X.shape[2])
    lcT = _component_logpdf_T(np.swapaxes(X, 1, 2), mu, S)
    _, m, s, _ = _mixture_terms(lcT, alpha, floor)
    return m + _log(s)


def gmm_sample(alpha, mu, S, rng, N: int):
    """Draw N points per run: returns X (R, N, n) and component labels (R, N).

    The label inverts the CDF of alpha with one uniform per point; the point is mu + S eps with
    eps ~ N(0, I). Per run and call: N uniforms and N*n normals.
    """
    alpha, mu, S = _check_mixture(alpha, mu, S)
    if int(N) != N or N < 1:
        raise ValueError(f"N: expected a positive integer number of samples, got {N!r}")
    N = int(N)
    R, G, n = mu.shape
    if getattr(rng, "runs", R) != R:
        raise ValueError(f"rng: has {rng.runs} runs but the mixture has {R}")
    u = rng.random((N,))                                       # (R, N)
    eps = rng.standard_normal((N, n))                          # (R, N, n)
    cdf = np.cumsum(alpha, axis=1)
    cdf = cdf / cdf[:, -1:]
    labels = np.minimum(np.sum(u[:, :, None] >= cdf[:, None, :], axis=-1), G - 1)
    Y = eps[:, None, :, :] @ np.swapaxes(S, -1, -2) + mu[:, :, None, :]      # (R, G, N, n)
    X = np.take_along_axis(Y, labels[:, None, :, None], axis=1)[:, 0]
    return X, labels


# --------------------------------------------------------------------------------------- EM
def _weighted_moments(X, XT, wrT):
    """Masses (R, G), means (R, G, n), covariances (R, G, n, n) for weights wrT (R, G, N)."""
    mass = wrT.sum(axis=-1)                                     # (R, G)
    safe = np.where(mass > 0, mass, 1.0)
    mu = (wrT @ X) / safe[..., None]
    dT = XT[:, None, :, :] - mu[..., None]                      # (R, G, n, N)
    P = (dT * wrT[:, :, None, :]) @ np.swapaxes(dT, -1, -2) / safe[..., None, None]
    return mass, mu, symmetrize(P)


def _pooled(X, XT, w):
    """Pooled weighted mean (R, n), lower factor (R, n, n) and per-dimension scale (R, n) > 0.

    ``scale`` is the pooled standard deviation, bounded below by 1e-6 of the largest one (or of
    the data magnitude when all points coincide). A singular pooled covariance gets a diagonal
    loading of (1e-6 scale)^2, so the returned factor always passes the collapse test.
    """
    n = X.shape[-1]
    _, m, P = _weighted_moments(X, XT, w[:, None, :])
    m, P = m[:, 0], P[:, 0]
    sd = np.sqrt(np.maximum(np.diagonal(P, axis1=-2, axis2=-1), 0.0))        # (R, n)
    top = np.max(sd, axis=-1, keepdims=True)
    ref = np.where(top > 0, top, np.maximum(np.max(np.abs(m), axis=-1, keepdims=True), 1.0))
    scale = np.maximum(sd, 1e-6 * ref)
    L, ok = _chol(P)
    bad = ~ok | (np.min(np.abs(np.diagonal(L, axis1=-2, axis2=-1)) / scale, axis=-1) < _SQRT_EPS)
    if bad.any():
        Lreg, _ = _chol(P + (1e-6 * scale)[:, :, None] ** 2 * np.eye(n))
        L = np.where(bad[:, None, None], Lreg, L)
    return m, L, scale


def _collapsed(S, ok, mass, scale, check_cov):
    """Mask (R, G) of components whose factor must be reset."""
    bad = ~ok | ~np.all(np.isfinite(S), axis=(-2, -1)) | (mass < _DEAD_MASS)
    diag = np.abs(np.diagonal(S, axis1=-2, axis2=-1))           # (R, G, n)
    bad |= np.min(diag, axis=-1) == 0
    if check_cov:
        bad |= np.min(diag / scale[:, None, :], axis=-1) < _SQRT_EPS
    return bad


def _kmeans_init(X, XT, w, G, L_pool, m_pool, scale, check_cov):
    """Deterministic weighted k-means (Euclidean, raw units) -> (alpha, mu, S)."""
    R, N, n = X.shape
    ZT = XT - m_pool[..., None]                                 # centred points, (R, n, N)
    live = w > 0
    rows = np.arange(R)

    def dist2(C):                                               # (R, G', N) squared distances
        return np.sum((ZT[:, None, :, :] - C[..., None]) ** 2, axis=2)

    first = np.argmin(np.where(live, np.sum(ZT * ZT, axis=1), np.inf), axis=1)
    centers = np.empty((R, G, n))
    centers[:, 0] = ZT[rows, :, first]
    dmin = dist2(centers[:, :1])[:, 0]
    for g in range(1, G):                                       # farthest-point seeding
        pick = np.argmax(np.where(live, dmin, -1.0), axis=1)
        centers[:, g] = ZT[rows, :, pick]
        dmin = np.minimum(dmin, dist2(centers[:, g:g + 1])[:, 0])
    Z = np.swapaxes(ZT, 1, 2)
    for it in range(_KMEANS_ITERS + 1):                         # weighted Lloyd iterations
        onehot = (np.argmin(dist2(centers), axis=1)[:, None, :] == np.arange(G)[:, None]) * w[:, None, :]
        if it == _KMEANS_ITERS:
            break
        mass = onehot.sum(axis=-1)
        new = (onehot @ Z) / np.where(mass > 0, mass, 1.0)[..., None]
        centers = np.where((mass > 0)[..., None], new, centers)   # an empty cluster keeps its centre
    mass, mu, P = _weighted_moments(X, XT, onehot)
    mu = np.where((mass > 0)[..., None], mu, centers + m_pool[:, None, :])   # empty: its centre
    S, ok = _chol(P)
    bad = _collapsed(S, ok, mass, scale, check_cov)
    S = np.where(bad[..., None, None], L_pool[:, None], S)
    alpha = mass / mass.sum(axis=1, keepdims=True)
    return alpha, mu, S


def gmm_fit(X, G=None, weights=None, init=None, tol=1e-3, max_iter=10, check_cov=True, floor=FLOOR):
    """Fit a G-component Gaussian mixture to points X (R, N, n) by EM; returns ``(alpha, mu, S)``.

    ``weights`` (R, N): sample weights (normalized per row); None = unweighted EM. ``init`` =
    ``(alpha, mu, S)`` warm start (e.g. the previous posterior); without it, k-means initialization.
    ``tol``: relative change of the log evidence that stops a run; ``max_iter``: EM iterations;
    ``check_cov``: reset collapsed factors (see the module docstring); ``floor``: ReBEL's 1e-99
    likelihood floor, None to disable. Never returns NaN for finite X.
    """
    X = _check_points(X)
    R, N, n = X.shape
    if N < 1 or n < 1:
        raise ValueError(f"X: need at least one point and one dimension, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("X: points must be finite")
    if not (np.isscalar(tol) and np.isfinite(tol) and tol > 0):
        raise ValueError(f"tol: expected a positive relative tolerance, got {tol!r}")
    if isinstance(max_iter, bool) or int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter: expected an integer >= 1, got {max_iter!r}")
    max_iter = int(max_iter)
    if floor is not None and not (np.isscalar(floor) and floor > 0 and np.isfinite(floor)):
        raise ValueError(f"floor: expected None or a positive number, got {floor!r}")

    if init is not None:
        try:
            a0, m0, S0 = init
        except (TypeError, ValueError):
            raise ValueError("init: expected a tuple (alpha, mu, S)") from None
        a0, m0, S0 = _check_mixture(a0, m0, S0, R=R, n=n)
        if G is not None and G != a0.shape[1]:
            raise ValueError(f"G: {G!r} does not match init's {a0.shape[1]} components")
        G = a0.shape[1]
        if not (np.all(np.isfinite(a0)) and np.all(np.isfinite(m0)) and np.all(np.isfinite(S0))):
            raise ValueError("init: alpha, mu and S must be finite")
        if np.any(a0 < 0) or np.any(a0.sum(axis=1) <= 0):
            raise ValueError("init: alpha must be non-negative with a positive sum per run")
        if np.any(np.triu(S0, 1) != 0):
            raise ValueError("init: S must be lower-triangular")
    if G is None:
        raise ValueError("G: number of components required when init is not given")
    if isinstance(G, bool) or int(G) != G or G < 1:
        raise ValueError(f"G: expected an integer number of components >= 1, got {G!r}")
    G = int(G)
    if G > N:
        raise ValueError(f"G: {G} components but only {N} points")

    if weights is None:
        w = np.full((R, N), 1.0 / N)
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (R, N):
            raise ValueError(f"weights: expected shape ({R}, {N}), got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0) or np.any(w.sum(axis=1) <= 0):
            raise ValueError("weights: expected finite, non-negative weights with a positive sum per run")
        w = w / w.sum(axis=1, keepdims=True)

    XT = np.ascontiguousarray(np.swapaxes(X, 1, 2))            # (R, n, N)
    m_pool, L_pool, scale = _pooled(X, XT, w)
    if init is not None:
        alpha = a0 / a0.sum(axis=1, keepdims=True)
        mu = m0.copy()
        # flip column signs so the diagonal is positive (QR-based factors may have negative ones)
        S0 = S0 * np.where(np.diagonal(S0, axis1=-2, axis2=-1) < 0, -1.0, 1.0)[..., None, :]
        # an incoming factor that is singular falls back to the pooled one
        singular = np.min(np.abs(np.diagonal(S0, axis1=-2, axis2=-1)), axis=-1) == 0
        S_reset = np.where(singular[..., None, None], L_pool[:, None], S0)
        S = S_reset.copy()
    else:
        alpha, mu, S = _kmeans_init(X, XT, w, G, L_pool, m_pool, scale, check_cov)
        S_reset = np.broadcast_to(L_pool[:, None], (R, G, n, n))

    # EM on the runs still iterating only: a run whose log evidence has converged is written to
    # the output and dropped from the working arrays (after a few iterations most runs are done,
    # so the batch shrinks quickly). Per run the arithmetic is that of a full-batch loop.
    alpha, mu, S = alpha.copy(), mu.copy(), np.array(S)
    run = np.arange(R)                                          # working row -> run
    a, m_, S_, S_res, Xa, XTa, wa, sc = alpha, mu, S, S_reset, X, XT, w, scale
    D = XT[:, None, :, :] - mu[..., None]                       # (R, G, n, N) deviations from mu_g
    ll_old = np.full(R, -np.inf)
    for it in range(max_iter):
        # E-step: responsibilities and log evidence under the current model
        e, lm, s_, f = _mixture_terms(_logpdf_from_dev(D, S_), a, floor)
        s_ = s_ + f                                             # evidence (+ floor)
        ll = N * np.sum(wa * (lm + np.log(s_)), axis=1)
        if it > 0:
            with np.errstate(invalid="ignore"):
                done = np.abs(ll - ll_old) < tol * np.abs(ll_old)
            if done.any():                                      # keep the model whose LL was measured
                alpha[run[done]], mu[run[done]], S[run[done]] = a[done], m_[done], S_[done]
                if done.all():
                    run = run[:0]
                    break
                keep = ~done
                run, a, m_, S_, S_res, Xa, XTa, wa, sc = (
                    run[keep], a[keep], m_[keep], S_[keep], S_res[keep], Xa[keep], XTa[keep], wa[keep], sc[keep])
                e, s_, ll, D = e[keep], s_[keep], ll[keep], None
        ll_old = ll
        r = e / s_[:, None, :]                                  # (R, G, N)
        if floor is not None:
            r = r + floor
            r = r / r.sum(axis=1, keepdims=True)
        # M-step
        wr = r * wa[:, None, :]
        mass = wr.sum(axis=-1)                                  # (R, G)
        safe = np.where(mass > 0, mass, 1.0)
        mu_new = (wr @ Xa) / safe[..., None]
        dead = mass < _DEAD_MASS                                # keeps its mean; its factor is reset
        mu_new = np.where(dead[..., None], m_, mu_new)
        # the deviations from the new means serve this covariance and the next E-step (a dead
        # component's covariance is taken about its kept mean, but it is discarded anyway)
        D = XTa[:, None, :, :] - mu_new[..., None]
        P = symmetrize((D * wr[:, :, None, :]) @ np.swapaxes(D, -1, -2) / safe[..., None, None])
        S_new, ok = _chol(P)
        bad = _collapsed(S_new, ok, mass, sc, check_cov)
        a = mass / mass.sum(axis=1, keepdims=True)
        m_ = mu_new
        S_ = np.where(bad[..., None, None], S_res, S_new)
    if run.size:                                                # max_iter reached
        alpha[run], mu[run], S[run] = a, m_, S_
    return alpha, mu, S
