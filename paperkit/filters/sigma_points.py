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

__all__ = ["ScaledUnscented", "UnscentedPoints", "CentralDifference"]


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
    Defaults α = 1, β = 2, κ = 0 are those of every UKF and SR-UKF run in ReBEL's
    state-estimation demos (demse1–5); ReBEL itself has no built-in default.
    Then λ = 0, Wm0 = 0 and Wc0 = 2 for any L.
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

    def point_set(self, n, noise=()):
        """The points of a state of dimension ``n``, augmented by zero-mean noise blocks with the
        fixed lower factors ``noise`` (none: the plain set, L = n), as the object a filter holds
        (:class:`UnscentedPoints`)."""
        return UnscentedPoints(self, n, noise)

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


class UnscentedPoints:
    """The scaled unscented points of one Gaussian layout: what the UKF and SR-UKF hold and call
    (FilterPy's UKF takes such an object as ``points=``); made by :meth:`ScaledUnscented.point_set`.

    The Gaussian is a state x of dimension n, augmented by zero-mean noise blocks with fixed lower
    factors N_1, N_2, … (ReBEL's augmented UKF: z = [x; v; w], S_z = blockdiag(S, √Q, √R), so
    L = n + Σ dim N_b), or by none (L = n). Its 2L+1 points in ReBEL's order are
    z̄, z̄ + γ S_z[:, i], z̄ − γ S_z[:, i] with γ = √(L+λ). Their state parts take only 2n+1 distinct
    values, x and x ± γ S[:, i], and their noise parts do not depend on the state, so the set is
    held as

    * :meth:`state_points` (..., 2n+1, n): the distinct state parts, in that order;
    * ``index`` (2L+1,): which of them is point j's state part;
    * ``noise``: per noise block, its part of every point (2L+1, dim N_b), a constant;
    * ``Wm``, ``Wc`` (2L+1,): the mean and covariance weights; ``wm``, ``wc`` (2n+1,): the weights
      of the points that share a state part, summed.

    Point j of the augmented set is therefore ``[state_points(x, S)[..., index[j], :], noise[0][j],
    noise[1][j], …]``: a filter with additive noise evaluates f on the 2n+1 distinct state parts
    only and adds the noise parts afterwards, which gives the same numbers as every point through f
    (f acts point by point). The methods take float arrays and check nothing: they run at every step.
    """

    def __init__(self, su: ScaledUnscented, n, noise=()):
        n = _check_L(n)
        noise = tuple(np.asarray(N, dtype=float) for N in noise)
        for N in noise:
            if N.ndim != 2 or N.shape[0] != N.shape[1] or N.shape[0] < 1:
                raise ValueError(f"noise: expected square lower factors, got shape {N.shape}")
        L = n + sum(N.shape[0] for N in noise)
        self.n, self.L = n, L
        self.Wm, self.Wc = su.weights(L)
        self.gamma = g = su.gamma(L)
        # the offsets 0, +γ e_i, −γ e_i as a matrix: x ± γ S[:, i] = x + (G Sᵀ)_j exactly (the other
        # terms of each sum are exact zeros), one matrix product for any batch of factors
        self._G = np.concatenate([np.zeros((1, n)), g * np.eye(n), -g * np.eye(n)])
        P = 2 * L + 1
        index = np.zeros(P, np.intp)
        index[1:n + 1] = np.arange(1, n + 1)
        index[L + 1:L + n + 1] = np.arange(n + 1, 2 * n + 1)
        parts, o = [], n                       # o: the first column of the block in S_z
        for N in noise:
            d = N.shape[0]
            part = np.zeros((P, d))
            part[1 + o:1 + o + d] = g * N.T
            part[L + 1 + o:L + 1 + o + d] = -g * N.T
            part.flags.writeable = False
            parts.append(part)
            o += d
        index.flags.writeable = False
        self.index, self.noise = index, tuple(parts)
        if noise:
            self.wm = np.bincount(index, weights=self.Wm, minlength=2 * n + 1)
            self.wc = np.bincount(index, weights=self.Wc, minlength=2 * n + 1)
        else:
            self.wm, self.wc = self.Wm, self.Wc

    def __repr__(self):
        return f"UnscentedPoints(n={self.n}, L={self.L}, gamma={self.gamma!r})"

    def state_points(self, x, S):
        """The distinct state parts x, x ± γ S[:, i] (..., 2n+1, n) of x (..., n) and lower S (..., n, n)."""
        return x[..., None, :] + self._G @ S.mT

    def mean(self, Y):
        """Σ Wm_j Y_j over the points axis (−2): (..., 2L+1, m) → (..., m)."""
        return np.einsum("j,...jm->...m", self.Wm, Y)

    def covariance(self, dA, dB):
        """Σ Wc_j dA_j dB_jᵀ for deviations dA (..., 2L+1, a), dB (..., 2L+1, b) → (..., a, b)."""
        return (dA.mT * self.Wc) @ dB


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
