r"""Divided-difference filters DD1 and DD2 (Nørgaard, Poulsen & Ravn 2000; Kalmtool ``dd1.m`` /
``dd2.m``).

Both are square-root filters built on Stirling's interpolation formula with step h (h² = 3).
With the factor :math:`S_x` of the current estimate, every column j is perturbed in turn,
:math:`f^\pm_j = f(\hat x \pm h S_x[:, j], u)`, :math:`f_0 = f(\hat x, u)`. The process noise is
perturbed column by column as well, :math:`f(\hat x, u, \pm h S_v[:, j])`; for the additive noise of
our models this is :math:`f_0 \pm h S_v[:, j]`, so its first-order columns are exactly
:math:`S_v = \mathrm{chol}(Q)` and its second-order columns vanish.

**DD1** (first order, an "SR-EKF with divided-difference Jacobians"):

.. math:: \bar x = f_0,\quad S_{x\hat x}[:, j] = \frac{f^+_j - f^-_j}{2h},\quad
          \bar S_x = \mathrm{tria}([S_{x\hat x}\ \ S_v]).

**DD2** adds the second-order columns and the mean correction

.. math:: S^{(2)}_{x\hat x}[:, j] = \frac{\sqrt{h^2-1}}{2h^2}(f^+_j + f^-_j - 2f_0),\qquad
          \bar x = \frac{h^2 - n_x - n_v}{h^2} f_0 + \sum_{j=1}^{n_x}\frac{f^+_j + f^-_j}{2h^2}
                   + \sum_{j=1}^{n_v}\frac{(f_0 + hS_{v,j}) + (f_0 - hS_{v,j})}{2h^2}
          = f_0 + \sum_{j=1}^{n_x}\frac{f^+_j + f^-_j - 2f_0}{2h^2},

:math:`\bar S_x = \mathrm{tria}([S^{(1)}_{x\hat x}\ S_v\ S^{(2)}_{x\hat x}])`.

**Measurement update** (both): :math:`\bar y` and the columns :math:`S_{y\bar x}` of h over
:math:`\bar S_x` (first and, for DD2, second order; the state heading is continuous, so the deviations are not wrapped), :math:`S_{yw} = S_w =
\mathrm{chol}(R)`, :math:`S_y = \mathrm{tria}([S_{y\bar x}\ S_{yw}\ S^{(2)}_{y\bar x}])`,
:math:`K = \bar S_x S^{(1)T}_{y\bar x}(S_yS_y^T)^{-1}`, :math:`\hat x = \bar x + K\nu`,
:math:`S_x = \mathrm{tria}([\bar S_x - KS^{(1)}_{y\bar x},\ KS_{yw},\ KS^{(2)}_{y\bar x}])`.
Here h is linear (:math:`h(x) = Hx`), so its divided differences are exact:
:math:`S^{(1)}_{y\bar x} = H\bar S_x`, :math:`S^{(2)}_{y\bar x} = 0`, :math:`\bar y = H\bar x`; the
option ``linear_measurement=True`` (default) uses these directly, as Kalmtool's ``optpar.C`` flag
does, and ``False`` evaluates the divided differences.

Kalmtool runs *measurement update, then time update* in each sample, starting from the prior
(x0, P0); :meth:`paperkit.filters.base.Filter.run` runs time update then measurement update from
the posterior at k = 0. Since the first measurement initializes x0, both orders give the same
sequence of posteriors. Kalmtool's ``triag`` returns an *upper*-triangular factor; because the
perturbation columns are the columns of the factor, this choice changes the second-order terms for
a nonlinear f (option ``factor``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from ..validation import is_bool
from .base import Filter, Option
from .cdkf import H_OPTION
from .linalg import reset_nonfinite, right_chol_solve, tria, wrap_components
from .sigma_points import CentralDifference

__all__ = ["DD1", "DD2"]


@dataclass
class DDState:
    x: np.ndarray          # (R, n)
    S: np.ndarray          # (R, n, n) square-root factor, P = S Sᵀ (upper or lower, see ``factor``)
    resets: np.ndarray     # (R,)


class _Aux(NamedTuple):
    S: np.ndarray          # prior factor S̄x
    Sy: np.ndarray         # (R, p, p) lower
    Syx: np.ndarray        # (R, p, n) first-order columns of h over S̄x
    rest: np.ndarray       # (R, p, ·) [Syw, Syx2]: the columns that enter as K·rest


def _triag_upper(M):
    """Upper-triangular U with U Uᵀ = M Mᵀ (the convention of Kalmtool's ``triag``)."""
    return tria(M[..., ::-1, :])[..., ::-1, ::-1]


class _DividedDifference(Filter):
    second_order: bool = False
    OPTIONS = {
        "h": H_OPTION,
        "linear_measurement": Option(True, is_bool, "True or False",
                                     "h(x) = Hx is linear: use H S̄x exactly (Kalmtool optpar.C)"),
        "factor": Option("upper", lambda v: v in ("upper", "lower"), "'upper' or 'lower'",
                         "'upper': Kalmtool's triag convention; 'lower': the QR/Cholesky factor of ReBEL"),
    }

    def _configure(self):
        m = self.model
        cd = CentralDifference(self.options["h"])
        h = cd.h
        self._h, self._h2 = h, h * h
        self._c1, self._c2 = cd.c1, cd.c2               # Kalmtool's scal1 = 1/(2h), scal2 = √(h²−1)/(2h²)
        self._tri = _triag_upper if self.options["factor"] == "upper" else tria
        # Kalmtool square-roots P0, Q, R by eigendecomposition; only Sv Svᵀ and Sw Swᵀ matter for
        # additive noise, so Cholesky factors serve; P0's factor is triangularized like Kalmtool's.
        self._Sv = np.linalg.cholesky(m.Q)
        self._Sw = np.linalg.cholesky(m.R)
        self._S0 = self._tri(np.linalg.cholesky(m.P0))
        self._H = m.H

    def _perturbations(self, x, S):
        """Points x̂, x̂ + h S[:, j], x̂ − h S[:, j] stacked on axis 1: (R, 2n+1, n)."""
        hSt = self._h * np.swapaxes(S, -1, -2)           # row j = h S[:, j]
        xc = x[:, None, :]
        return np.concatenate([xc, xc + hSt, xc - hSt], axis=1)

    def initialize(self, x0, rng=None):
        R = x0.shape[0]
        return DDState(x=x0.copy(), S=np.broadcast_to(self._S0, (R,) + self._S0.shape).copy(),
                       resets=np.zeros(R, int))

    # ---- time update -----------------------------------------------------------------------
    def predict(self, st, u):
        n = self.model.n
        Fx = self.model.f(self._perturbations(st.x, st.S), u[:, None, :])
        f0, fp, fm = Fx[:, 0], Fx[:, 1:n + 1], Fx[:, n + 1:]
        Sxx1 = np.swapaxes(self._c1 * (fp - fm), -1, -2)            # (R, n, n) first order, state
        Sxv1 = np.broadcast_to(self._Sv, Sxx1.shape[:1] + self._Sv.shape)  # first order, noise (= Sv)
        if self.second_order:
            Sxx2 = np.swapaxes(self._c2 * (fp + fm - 2.0 * f0[:, None]), -1, -2)
            # Sxv2 = c2 ((f0 + hSv) + (f0 − hSv) − 2 f0) = 0: omitted
            nx = nv = n
            x_bar = ((self._h2 - nx - nv) / self._h2) * f0 + (fp + fm).sum(axis=1) / (2 * self._h2) \
                + nv * (2.0 * f0) / (2 * self._h2)                  # noise terms: Σ (f0+hSv)+(f0−hSv)
            M = np.concatenate([Sxx1, Sxv1, Sxx2], axis=-1)
        else:
            x_bar = f0
            M = np.concatenate([Sxx1, Sxv1], axis=-1)
        S_bar, resets = self._guard(self._tri(M), st.resets)
        return replace(st, x=x_bar, S=S_bar, resets=resets)

    # ---- measurement update ----------------------------------------------------------------
    def moments(self, st, r_scale=None):
        n = self.model.n
        x, S = st.x, st.S
        R = x.shape[0]
        Syw = np.broadcast_to(self._Sw, (R,) + self._Sw.shape)     # (g(x̄, +hSw) − g(x̄, −hSw))/(2h)
        if r_scale is not None:
            Syw = np.sqrt(r_scale)[:, None, None] * Syw              # robust update: the factor of R/w
        if self.options["linear_measurement"]:
            y_bar = x @ self._H.T
            Syx1 = self._H @ S                                      # exact first-order columns
            Syx2 = None                                             # second order: exactly zero
        else:
            Y = self._perturbations(x, S) @ self._H.T
            y0 = Y[:, :1]
            dev = Y[:, 1:] - y0          # not wrapped: the state heading is continuous
            dp, dm = dev[:, :n], dev[:, n:]
            Syx1 = np.swapaxes(self._c1 * (dp - dm), -1, -2)
            if self.second_order:
                Syx2 = np.swapaxes(self._c2 * (dp + dm), -1, -2)
                # ((h² − nx − nw)/h²) y0 + Σ (y⁺+y⁻)/(2h²) + nw y0/h²  in pivot form
                y_bar = y0[:, 0] + (dp + dm).sum(axis=1) / (2 * self._h2)
            else:
                Syx2, y_bar = None, y0[:, 0]
        rest = Syw if Syx2 is None else np.concatenate([Syw, Syx2], axis=-1)
        Sy = tria(np.concatenate([Syx1, rest], axis=-1))            # only Sy Syᵀ is used: lower
        return y_bar, Sy @ np.swapaxes(Sy, -1, -2), _Aux(S=S, Sy=Sy, Syx=Syx1, rest=rest)

    def correct(self, st, y, nu, aux, accept):
        if aux is None:
            y_bar, _, aux = self.moments(st)
            nu = wrap_components(y - y_bar, self.model.obs_angles)
        K = right_chol_solve(aux.S @ np.swapaxes(aux.Syx, -1, -2), aux.Sy)   # S̄x Syxᵀ (Sy Syᵀ)⁻¹
        x = st.x + np.einsum("rij,rj->ri", K, nu)
        S, resets = self._guard(self._tri(np.concatenate([aux.S - K @ aux.Syx, K @ aux.rest], axis=-1)),
                                st.resets)
        a = accept[:, None]
        return replace(st, x=np.where(a, x, st.x), S=np.where(a[..., None], S, st.S),
                       resets=np.where(accept, resets, st.resets))

    def _guard(self, S, resets):
        return reset_nonfinite(S, self._S0, resets)

    def compiled_unavailable(self):
        from . import compiled
        return compiled.supports_model(self.model)

    def _run_compiled(self, y, u, horizons, x0, rng, store_covariance):
        from . import compiled_central
        return compiled_central.run_dd(self, y, u, horizons, x0, store_covariance)

    def mean(self, st):
        return st.x

    def covariance(self, st):
        return st.S @ np.swapaxes(st.S, -1, -2)


class DD1(_DividedDifference):
    """First-order divided-difference filter (Kalmtool ``dd1.m``).

    Options: ``h`` (default √3: Kalmtool hard-codes h² = 3; must be > 1), ``linear_measurement``
    (default True: h(x) = Hx, so H S̄x is the exact divided difference; Kalmtool's ``optpar.C``),
    ``factor`` (default ``'upper'``, the upper-triangular factor of Kalmtool's ``triag``).
    """

    name = "dd1"
    label = "DD1"
    family = "gaussian"
    stream = 1
    cost = 2
    second_order = False

    def predict_mean_ahead(self, st, inputs):
        # DD1's predicted mean is f iterated on the mean (no mean correction): S is not needed
        return self._f_iterated(st.x, inputs)


class DD2(_DividedDifference):
    """Second-order divided-difference filter (Kalmtool ``dd2.m``).

    Options as :class:`DD1` (h default √3 from Kalmtool's h² = 3, ``linear_measurement=True``,
    ``factor='upper'``). With ``factor='lower'`` and additive noise it is the SR-CDKF's algorithm.
    """

    name = "dd2"
    label = "DD2"
    family = "gaussian"
    stream = 2
    cost = 3
    second_order = True
