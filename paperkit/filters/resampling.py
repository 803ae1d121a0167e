"""Particle resampling and log-weight normalization, vectorized over runs.

A resampling step replaces N weighted particles by N equally weighted ones. Particle i gets
:math:`c_i` copies (its *offspring count*) with :math:`\\sum_i c_i = N`; every scheme here is
unbiased, :math:`E[c_i] = N w_i`, and they differ in the variance of :math:`c_i`.

All schemes are "inverse CDF" schemes. With the cumulative weights :math:`C_i = \\sum_{k\\le i} w_k`
and M sorted positions :math:`u_j \\in [0, 1)`, a position lands on particle i when
:math:`C_{i-1} \\le u_j < C_i`, so :math:`c_i = F(C_i) - F(C_{i-1})` where
:math:`F(x) = \\#\\{j : u_j < x\\}`. For the regular grids, F has a closed form, which avoids any
per-row search:

* **systematic** (one uniform U per run): :math:`u_j = (j + U)/N`, :math:`F(x) = \\lceil Nx - U\\rceil`;
* **stratified** (N uniforms): :math:`u_j = (j + U_j)/N`; with :math:`m = \\lfloor Nx \\rfloor`,
  :math:`F(x) = m + [U_m < Nx - m]`;
* **multinomial** (N uniforms): i.i.d. positions, found by one stable merge-sort of
  :math:`(C, u)` per row;
* **residual** (ReBEL's ``residualresample``, the default): :math:`\\lfloor N w_i \\rfloor`
  deterministic copies, and the remaining :math:`N_r = N - \\sum_i \\lfloor N w_i \\rfloor` copies
  drawn from the residual weights :math:`(N w_i - \\lfloor N w_i \\rfloor)/N_r`. ReBEL draws the
  remainder with ordered i.i.d. uniforms (multinomially); ``"residual"`` here draws it
  **stratified** (:math:`N_r` strata, lower variance, still unbiased), and
  ``"residual_multinomial"`` reproduces ReBEL's multinomial remainder.

Random draws per call and run, independent of the data (so a batch of R runs equals R single
runs): systematic 1 uniform; every other scheme N uniforms (the residual schemes use only the
first :math:`N_r`).

Weights are normalized in the log domain by :func:`normalize_log_weights` (log-sum-exp), which
also returns the log of the normalizing constant, i.e. the increment of the log evidence.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SCHEMES", "resample", "ancestors_flat", "effective_sample_size", "normalize_log_weights"]

SCHEMES = ("residual", "systematic", "stratified", "multinomial", "residual_multinomial")


def _check_weights(w) -> np.ndarray:
    w = np.asarray(w, dtype=float)
    if w.ndim != 2 or w.shape[1] < 1:
        raise ValueError(f"w: expected weights of shape (R, N) with N >= 1, got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("w: expected finite, non-negative weights")
    total = w.sum(axis=1, keepdims=True)
    if np.any(total <= 0):
        raise ValueError("w: every row must have a positive sum")
    return w / total


def _cdf(w: np.ndarray) -> np.ndarray:
    """Cumulative weights per row, exactly 1.0 at the end; equal entries stay equal (zero weight)."""
    c = np.cumsum(w, axis=1)
    last = c[:, -1:]
    return c / np.where(last > 0, last, 1.0)


def _grid_counts(c: np.ndarray, u: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Offspring counts for the stratified grid ``(j + u_j)/m``, j < m, per row (m: (R,) ints)."""
    mf = m[:, None].astype(float)
    a = mf * c                                           # (R, N) positions in grid units, >= 0
    k = a.astype(np.intp)                                # floor (a >= 0)
    inside = k < m[:, None]
    kk = np.where(inside, k, 0)
    extra = inside & (np.take_along_axis(u, kk, axis=1) < a - k)
    F = k + extra                                        # F(C_i) = #{j : u_j < C_i}
    return np.diff(F, axis=1, prepend=0)


def _merge_ancestors(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Ancestor of every position in ``u``, in sorted order: #{i : C_i <= u}, by one stable sort."""
    R, N = c.shape
    order = np.argsort(np.concatenate([c, u], axis=1), axis=1, kind="stable")
    is_c = order < N                                     # ties: C_i sorts before u, so C_i <= u counts
    below = np.cumsum(is_c, axis=1)
    return below[~is_c].reshape(R, u.shape[1])


def _bincount_rows(idx: np.ndarray, bins: int) -> np.ndarray:
    R = idx.shape[0]
    flat = idx + bins * np.arange(R)[:, None]
    return np.bincount(flat.ravel(), minlength=R * bins).reshape(R, bins)


def resample(w, rng, scheme: str = "residual") -> np.ndarray:
    """Ancestor indices (R, N), sorted per row, for normalized weights ``w`` (R, N).

    ``scheme`` is one of :data:`SCHEMES`; ``rng`` is a :class:`paperkit.rng.BatchRNG` with R runs.
    """
    w = _check_weights(w)
    R, N = w.shape
    return ancestors_flat(w, rng, scheme, checked=True).reshape(R, N) - N * np.arange(R)[:, None]


def ancestors_flat(w, rng, scheme: str = "residual", checked: bool = False) -> np.ndarray:
    """Ancestors as indices into the flattened (R·N) particles: row r's are r·N + :func:`resample`'s.

    ``checked=True`` skips the validation of ``w`` (the caller guarantees finite non-negative rows
    with a positive sum); the weights are still renormalized, so the numbers equal :func:`resample`'s.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme: unknown resampling scheme {scheme!r}; expected one of {SCHEMES}")
    if checked:
        w = np.asarray(w, dtype=float)
        w = w / w.sum(axis=1, keepdims=True)
    else:
        w = _check_weights(w)
    R, N = w.shape
    if getattr(rng, "runs", R) != R:
        raise ValueError(f"rng: has {rng.runs} runs but w has {R} rows")

    if scheme == "systematic":
        U = rng.random((1,))                                     # (R, 1)
        F = np.clip(np.ceil(N * _cdf(w) - U), 0, N).astype(np.intp)
        counts = np.diff(F, axis=1, prepend=0)
    elif scheme == "stratified":
        counts = _grid_counts(_cdf(w), rng.random((N,)), np.full(R, N))
    elif scheme == "multinomial":
        return (_merge_ancestors(_cdf(w), rng.random((N,))) + N * np.arange(R)[:, None]).ravel()
    else:                                                        # residual, residual_multinomial
        U = rng.random((N,))
        Nw = N * w
        base = np.floor(Nw)
        res = Nw - base
        counts = base.astype(np.intp)
        n_res = N - counts.sum(axis=1)                           # (R,) copies left to draw
        if np.any(n_res > 0):
            c = _cdf(np.where(n_res[:, None] > 0, res, 1.0))    # rows without remainder: dummy cdf
            if scheme == "residual":
                counts += _grid_counts(c, U, n_res)
            else:
                pos = np.where(np.arange(N) < n_res[:, None], U, 2.0)   # unused draws park past 1
                counts += _bincount_rows(_merge_ancestors(c, pos), N + 1)[:, :N]
    return np.repeat(np.arange(R * N), counts.ravel())


def effective_sample_size(w) -> np.ndarray:
    """N_eff = 1 / sum_i w_i^2 per row, for normalized weights (R, N)."""
    w = np.asarray(w, dtype=float)
    return 1.0 / np.sum(w * w, axis=-1)


def normalize_log_weights(logw):
    """Normalize log-weights (R, N) by log-sum-exp.

    Returns ``(w, dlog)``: weights (R, N) whose rows sum to 1, and ``dlog`` (R,) = log sum_i exp(logw_i),
    the log evidence increment. Entries may be -inf; a row that is all -inf gets uniform weights and
    ``dlog = -inf``. (+inf and NaN entries are not supported.)
    """
    logw = np.asarray(logw, dtype=float)
    if logw.ndim != 2:
        raise ValueError(f"logw: expected shape (R, N), got {logw.shape}")
    m = np.max(logw, axis=1, keepdims=True)
    dead = ~np.isfinite(m)                                       # all -inf
    m = np.where(dead, 0.0, m)
    e = np.exp(logw - m)
    e = np.where(dead, 1.0, e)
    s = e.sum(axis=1, keepdims=True)
    w = e / s
    dlog = np.where(dead[:, 0], -np.inf, m[:, 0] + np.log(s[:, 0]))
    return w, dlog
