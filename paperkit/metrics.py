r"""Error metrics (paper §4.3), confidence intervals and filter consistency (NEES, NIS).

Position RMSE of the h-frame prediction of one run, against the noise-free reference:

.. math:: e_p = \sqrt{\tfrac1K \sum_k \|\hat p_{k+h|k} - \check p_{k+h}\|^2}, \qquad
          e_\theta = \sqrt{\tfrac1K \sum_k \mathrm{wrap}(\hat\theta_{k+h|k} - \check\theta_{k+h})^2},

computed for every run and then averaged over runs, as the paper does. Consistency: the normalized
estimation error squared :math:`\epsilon_k = e_k^T P_k^{-1} e_k` (NEES, needs the truth) and the
normalized innovation squared (NIS, ``FilterResult.nis``) are :math:`\chi^2` with n and p degrees of
freedom for a consistent filter; averaged over R runs their two-sided bounds are
:math:`\chi^2_{Rn}(\alpha/2)/R,\ \chi^2_{Rn}(1-\alpha/2)/R` (Bar-Shalom, Li & Kirubarajan §5.4).
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from .filters.linalg import wrap_angle

__all__ = ["prediction_errors", "rmse", "mean_ci", "nees", "chi2_bounds", "consistency", "accepted_nis",
           "second_difference_rms"]


def prediction_errors(pred: np.ndarray, x_true: np.ndarray, horizon: int, heading: int = 2):
    """Per-step position error norms and wrapped heading errors of an h-frame prediction.

    pred (R, K, n) holds x_(k+h)|k at index k; x_true (R, K, n). Returns (e_pos, e_theta), each
    (R, K − h), comparing pred[:, k] with x_true[:, k + h].
    """
    if horizon < 0 or horizon >= pred.shape[1]:
        raise ValueError(f"horizon={horizon}: expected an integer in [0, {pred.shape[1] - 1}]")
    p = pred[:, : pred.shape[1] - horizon] if horizon else pred
    t = x_true[:, horizon:]
    e_pos = np.linalg.norm(p[..., :2] - t[..., :2], axis=-1)
    e_th = wrap_angle(p[..., heading] - t[..., heading])
    return e_pos, e_th


def rmse(pred: np.ndarray, x_true: np.ndarray, horizon: int):
    """(position RMSE (R,), heading RMSE (R,)) per run, as the paper defines them."""
    e_pos, e_th = prediction_errors(pred, x_true, horizon)
    return np.sqrt(np.mean(e_pos**2, axis=1)), np.sqrt(np.mean(e_th**2, axis=1))


def accepted_nis(res) -> float:
    """Mean NIS of the frames the gate accepted (3 for a consistent filter of the pose); NaN when no
    frame has a NIS."""
    if not np.isfinite(res.nis).any():
        return float("nan")
    return float(np.nanmean(np.where(res.rejected, np.nan, res.nis)))


def second_difference_rms(path: np.ndarray) -> np.ndarray:
    """RMS second difference of the positions of a path (R, K, ≥2), per run (R,):
    sqrt(mean_k ‖p_(k+1) − 2 p_k + p_(k−1)‖²), the frame-to-frame change of its displacement."""
    p = np.asarray(path, dtype=float)[..., :2]
    d2 = p[:, 2:] - 2 * p[:, 1:-1] + p[:, :-2]
    return np.sqrt(np.mean(np.sum(d2**2, axis=-1), axis=1))


def mean_ci(values, confidence: float = 0.95, axis: int = 0):
    """(mean, half-width) of a Student-t confidence interval over ``axis``."""
    v = np.asarray(values, dtype=float)
    n = v.shape[axis]
    mean = v.mean(axis=axis)
    if n < 2:
        return mean, np.full_like(mean, np.nan)
    half = stats.t.ppf(0.5 + confidence / 2, n - 1) * v.std(axis=axis, ddof=1) / np.sqrt(n)
    return mean, half


def nees(x_est: np.ndarray, P: np.ndarray, x_true: np.ndarray, angles=(2,), components=None,
         return_singular: bool = False):
    """NEES (R, K) of estimates x_est (R, K, n) with covariances P (R, K, n, n).

    ``components`` selects a sub-state (e.g. (0, 1, 2) for the pose); angle errors are wrapped.
    Where a covariance is singular (a particle filter's weighted sample covariance after its weight
    collapsed on fewer particles than states; smallest eigenvalue ≤ 1e-12 × the largest, or not
    finite), the NEES uses the pseudo-inverse, eᵀP⁺e (the error in the directions the filter
    believes possible); ``return_singular=True`` also returns that (R, K) mask.
    """
    e = np.array(x_est - x_true, dtype=float)
    for a in angles:
        if a < e.shape[-1]:
            e[..., a] = wrap_angle(e[..., a])
    P = np.asarray(P, dtype=float)
    if components is not None:
        idx = np.asarray(components)
        e = e[..., idx]
        P = P[..., idx[:, None], idx[None, :]]
    finite = np.isfinite(P).all(axis=(-2, -1))
    w = np.linalg.eigvalsh(np.where(finite[..., None, None], P, 0.0))
    singular = ~finite | ~(w[..., 0] > 1e-12 * np.abs(w[..., -1]))
    out = np.full(P.shape[:-2], np.nan)
    ok = ~singular
    if ok.any():
        out[ok] = np.einsum("...i,...i->...", e[ok], np.linalg.solve(P[ok], e[ok][..., None])[..., 0])
    bad = singular & finite
    if bad.any():
        out[bad] = np.einsum("...i,...ij,...j->...", e[bad], np.linalg.pinv(P[bad], rcond=1e-12, hermitian=True), e[bad])
    return (out, singular) if return_singular else out


def chi2_bounds(dof: int, runs: int, confidence: float = 0.95):
    """Two-sided bounds of the run-average of ``runs`` χ²_dof variables."""
    a = (1 - confidence) / 2
    return stats.chi2.ppf(a, dof * runs) / runs, stats.chi2.ppf(1 - a, dof * runs) / runs


def consistency(values: np.ndarray, dof: int, confidence: float = 0.95) -> dict:
    """Fraction of steps whose run-averaged NEES/NIS lies inside the χ² bounds, and its mean."""
    v = np.asarray(values, dtype=float)
    avg = np.nanmean(v, axis=0)
    runs = v.shape[0]
    lo, hi = chi2_bounds(dof, runs, confidence)
    ok = np.isfinite(avg)
    inside = (avg[ok] >= lo) & (avg[ok] <= hi)
    return {"mean": float(np.nanmean(avg)), "lower": lo, "upper": hi, "dof": dof,
            "inside": float(inside.mean()) if inside.size else float("nan")}
