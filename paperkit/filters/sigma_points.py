"""Sigma-point sets shared by the UKF, SR-UKF, CDKF and SR-CDKF (and the SPPF proposal).

A point set turns a mean ``x̄`` (..., L) and a LOWER factor ``S`` (..., L, L)
(``P = S Sᵀ``) into 2L+1 points (..., 2L+1, L) in ReBEL's order::

    X_0 = x̄,   X_i = x̄ + c S[:, i-1],   X_{L+i} = x̄ − c S[:, i-1]    (i = 1..L)

with ``c = γ = √(L+λ)`` for the scaled unscented set and ``c = h`` for the
central-difference set.  FilterPy's ``MerweScaledSigmaPoints`` uses the same
order: its rows ``U[k]`` of the upper factor ``U = chol((L+λ)P)`` are the
columns of ``γ S``.  The points axis is always axis −2, so propagated points
Y have shape (..., 2L+1, m) and weights have length 2L+1.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..validation import is_int, is_real

__all__ = ["ScaledUnscented", "CentralDifference"]


def _check_L(L):
    if not is_int(L):
        raise ValueError(f"L (the dimension) must be a positive integer, got {L!r}")
    return int(L)


def _symmetric_points(mean, S, c):
    """(..., 2L+1, L) points mean, mean ± c·S[:, i] (ReBEL order)."""
    mean = np.asarray(mean, dtype=float)
    S = np.asarray(S, dtype=float)
    if mean.ndim < 1:
        raise ValueError(f"mean must have shape (..., L), got {mean.shape}")
    L = mean.shape[-1]
    if S.ndim < 2 or S.shape[-2:] != (L, L):
        raise ValueError(f"S must have shape (..., {L}, {L}) to match mean {mean.shape}, got {S.shape}")
    cols = c * np.swapaxes(S, -1, -2)  # row i = c·S[:, i]
    batch = np.broadcast_shapes(mean.shape[:-1], S.shape[:-2])
    cols = np.broadcast_to(cols, batch + (L, L))
    offsets = np.concatenate([np.zeros(batch + (1, L)), cols, -cols], axis=-2)
    return mean[..., None, :] + offsets


def _L_from_points(Y):
    P = Y.shape[-2] if Y.ndim >= 2 else -1
    if P < 3 or P % 2 == 0:
        raise ValueError(f"Y must have shape (..., 2L+1, m) with the points on axis -2, got {Y.shape}")
    return (P - 1) // 2


class ScaledUnscented:
    """Scaled unscented sigma points (Julier 2002; van der Merwe 2004).

    Parameters
    ----------
    alpha : float, > 0
        Spread of the points around the mean.
    beta : float
        Prior-knowledge term in the centre covariance weight (2 is optimal
        for Gaussian priors).
    kappa : float
        Secondary scaling; needs L + kappa > 0.

    Notes
    -----
    Defaults α = 1, β = 2, κ = 0 are those of ReBEL's state-estimation demos
    (demse1–5; ReBEL itself has no built-in default), see ALGORITHMS.md §3 and
    §12.  Then λ = 0, Wm0 = 0 and Wc0 = 2.
    """

    def __init__(self, alpha=1.0, beta=2.0, kappa=0.0):
        for name, v in (("alpha", alpha), ("beta", beta), ("kappa", kappa)):
            if not is_real(v):
                raise ValueError(f"{name} must be a finite real number, got {v!r}")
        if alpha <= 0:
            raise ValueError(f"alpha must be > 0, got {alpha!r}")
        self.alpha, self.beta, self.kappa = float(alpha), float(beta), float(kappa)

    def __repr__(self):
        return f"ScaledUnscented(alpha={self.alpha!r}, beta={self.beta!r}, kappa={self.kappa!r})"

    @staticmethod
    def num_points(L):
        """Number of points, 2L+1."""
        return 2 * _check_L(L) + 1

    def lam(self, L):
        """λ = α²(L+κ) − L; raises ValueError unless L + λ > 0 (i.e. L + κ > 0)."""
        L = _check_L(L)
        lam = self.alpha**2 * (L + self.kappa) - L
        if L + lam <= 0:
            raise ValueError(f"kappa must satisfy L + kappa > 0 (L = {L}), got kappa = {self.kappa!r}")
        return lam

    def gamma(self, L):
        """Point spread γ = √(L+λ)."""
        return math.sqrt(L + self.lam(L))

    def weights(self, L):
        """Mean and covariance weights ``(Wm, Wc)``, each of length 2L+1 (read-only)."""
        return _unscented_weights(self.alpha, self.beta, self.kappa, _check_L(L), self.lam(L))

    def points(self, mean, S):
        """Sigma points (..., 2L+1, L) from mean (..., L) and lower factor S (..., L, L)."""
        L = np.shape(mean)[-1] if np.ndim(mean) else 0
        return _symmetric_points(mean, S, self.gamma(L) if L else 1.0)

    def mean(self, Y):
        """Weighted mean Σ Wm_i Y_i over the points axis (−2): (..., 2L+1, m) → (..., m)."""
        Y = np.asarray(Y, dtype=float)
        Wm, _ = self.weights(_L_from_points(Y))
        return np.einsum("j,...jm->...m", Wm, Y)

    def covariance(self, dX, dY=None):
        """Σ Wc_i dX_i dY_iᵀ for deviations dX (..., 2L+1, a), dY (..., 2L+1, b) → (..., a, b).

        With ``dY=None`` this is the covariance of dX.
        """
        dX = np.asarray(dX, dtype=float)
        dY = dX if dY is None else np.asarray(dY, dtype=float)
        L = _L_from_points(dX)
        if dY.ndim < 2 or dY.shape[-2] != dX.shape[-2]:
            raise ValueError(f"dY must have the same number of points as dX {dX.shape}, got {dY.shape}")
        _, Wc = self.weights(L)
        return np.swapaxes(dX * Wc[:, None], -1, -2) @ dY


@lru_cache(maxsize=64)
def _unscented_weights(alpha, beta, kappa, L, lam):
    Wm = np.full(2 * L + 1, 0.5 / (L + lam))
    Wc = Wm.copy()
    Wm[0] = lam / (L + lam)
    Wc[0] = Wm[0] + 1.0 - alpha**2 + beta
    Wm.flags.writeable = False
    Wc.flags.writeable = False
    return Wm, Wc


class CentralDifference:
    """Central-difference (Stirling interpolation) sigma points.

    Ito & Xiong (2000), Nørgaard, Poulsen & Ravn (2000).  Used by the CDKF and
    SR-CDKF, and the same differences as DD2.

    Parameters
    ----------
    h : float, > 1
        Interval length; h² = 3 is optimal for Gaussian priors (h² equals the
        kurtosis), and √3 is the ReBEL and Kalmtool default.

    Notes
    -----
    Weights: w0 = (h² − L)/h², wi = 1/(2h²).  Covariance coefficients:
    c1 = 1/(2h) for the first-order columns and c2 = √(h² − 1)/(2h²) for the
    second-order columns, see :meth:`deviation_factors`.
    """

    def __init__(self, h=math.sqrt(3.0)):
        if not is_real(h):
            raise ValueError(f"h must be a finite real number > 1, got {h!r}")
        if h <= 1:
            raise ValueError(f"h must be > 1, got {h!r}")
        self.h = float(h)

    def __repr__(self):
        return f"CentralDifference(h={self.h!r})"

    @staticmethod
    def num_points(L):
        """Number of points, 2L+1."""
        return 2 * _check_L(L) + 1

    @property
    def c1(self):
        """First-order coefficient 1/(2h)."""
        return 1.0 / (2.0 * self.h)

    @property
    def c2(self):
        """Second-order coefficient √(h² − 1)/(2h²)."""
        return math.sqrt(self.h**2 - 1.0) / (2.0 * self.h**2)

    def weights(self, L):
        """Mean weights Wm of length 2L+1: w0 = (h² − L)/h², wi = 1/(2h²) (read-only)."""
        return _cd_weights(self.h, _check_L(L))

    def points(self, mean, S):
        """Points (..., 2L+1, L): mean, mean ± h·S[:, i] for lower factor S (..., L, L)."""
        return _symmetric_points(mean, S, self.h)

    def mean(self, Y):
        """Weighted mean Σ Wm_i Y_i over the points axis (−2): (..., 2L+1, m) → (..., m)."""
        Y = np.asarray(Y, dtype=float)
        return np.einsum("j,...jm->...m", self.weights(_L_from_points(Y)), Y)

    def deviation_factors(self, Y):
        """First- and second-order square-root columns of propagated points.

        Parameters
        ----------
        Y : array_like, shape (..., 2L+1, m)
            Points in :meth:`points` order after propagation.

        Returns
        -------
        A : ndarray, shape (..., m, L)
            c1 (Y⁺ᵢ − Y⁻ᵢ).
        B : ndarray, shape (..., m, L)
            c2 (Y⁺ᵢ + Y⁻ᵢ − 2Y₀).

        ``tria([A B])`` is the square root of the propagated covariance.
        """
        Y = np.asarray(Y, dtype=float)
        L = _L_from_points(Y)
        Y0, Yp, Ym = Y[..., :1, :], Y[..., 1:L + 1, :], Y[..., L + 1:, :]
        A = self.c1 * (Yp - Ym)
        B = self.c2 * (Yp + Ym - 2.0 * Y0)
        return np.swapaxes(A, -1, -2), np.swapaxes(B, -1, -2)


@lru_cache(maxsize=64)
def _cd_weights(h, L):
    h2 = h * h
    Wm = np.full(2 * L + 1, 0.5 / h2)
    Wm[0] = (h2 - L) / h2
    Wm.flags.writeable = False
    return Wm
