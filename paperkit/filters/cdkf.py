r"""Central difference Kalman filter (CDKF) and its square-root form (SR-CDKF), ReBEL ``cdkf.m`` /
``srcdkf.m`` (Ito & Xiong 2000; Nørgaard, Poulsen & Ravn 2000).

The central-difference point set (:class:`~paperkit.filters.sigma_points.CentralDifference`) over
a mean :math:`\bar z` and a lower factor :math:`S_z` of dimension L is
:math:`Z_0 = \bar z,\ Z_i^\pm = \bar z \pm h\,S_z[:, i]`, with mean weights
:math:`w_0 = (h^2 - L)/h^2`, :math:`w_i = 1/(2h^2)` and square-root column coefficients
:math:`c_1 = 1/(2h)`, :math:`c_2 = \sqrt{h^2-1}/(2h^2)` (Stirling interpolation to second order).

**Time update** over the augmented :math:`z = [x; v]` (:math:`L_x = n + n_v`, here
:math:`n_v = n` because the process noise is additive), :math:`S_z = \mathrm{diag}(S_x, S_v)`,
:math:`S_v = \mathrm{chol}(Q)`, and :math:`X_i = f(Z_i^x, u) + Z_i^v`:

.. math:: \hat x^- = w_0 X_0 + w_i\textstyle\sum_i (X_i^+ + X_i^-),\qquad
          S_x^- = \mathrm{tria}\big([\,c_1(X^+ - X^-),\ c_2(X^+ + X^- - 2X_0)\,]\big).

**Measurement update** over NEW points :math:`z = [\hat x^-; w]` from :math:`S_x^-`
(:math:`L_y = n + p`), :math:`Y_i = h(Z_i^x) + Z_i^w`. The state heading is continuous, so the
deviations :math:`Y_i - Y_0` are not wrapped (only the innovation is); wrapping them would corrupt
the covariance whenever the points spread over more than π:

.. math:: \hat y = Y_0 + w_i\textstyle\sum_i (Y_i - Y_0),\quad C = c_1(Y^+ - Y^-),\quad
          D = c_2(Y^+ + Y^- - 2Y_0),\quad S_y = \mathrm{tria}([C\ D]),

.. math:: P_{xy} = S_x^- C_x^T,\quad K = P_{xy}(S_yS_y^T)^{-1},\quad \hat x = \hat x^- + K\nu,\quad
          S_x = \mathrm{tria}([\,S_x^- - K C_x,\ K C_w,\ K D\,]),

where :math:`C_x, C_w` are the columns of C that belong to the state and to the noise. The update
is a QR triangularization, so no Cholesky downdate is ever needed. :math:`S_yS_y^T` is the
innovation covariance the Improbability Filter uses.

:class:`CDKF` is the full-covariance twin (ReBEL ``cdkf.m``): it carries P, factors it at every
time update with ``chol`` (a failure resets P to P0 and is counted), runs the same steps, and stores
:math:`P^- = S_x^-S_x^{-T}` and :math:`P = S_xS_x^T`.

Because the additive noise enters f and h linearly, the noise points need no evaluation of f or h:
:math:`X^\pm_{v_j} = f(\hat x, u) \pm h\,S_v[:, j]` exactly, so f is evaluated on the 2n+1 state
points only and the augmented set is assembled from them (the same numbers as evaluating all
2L+1 points).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from ..validation import is_real
from .base import Filter, Option
from .linalg import (cholesky_or_reset, reset_nonfinite, right_chol_solve, symmetrize, tria,
                     wrap_components)
from .sigma_points import CentralDifference

__all__ = ["CDKF", "SRCDKF"]


H_OPTION = Option(math.sqrt(3.0), lambda v: is_real(v) and v > 1, "a finite real number > 1",
                  "central-difference step h; √3 (h² = 3, the Gaussian kurtosis) in every ReBEL demo "
                  "and hard-coded in Kalmtool")


@dataclass
class SRState:
    x: np.ndarray          # (R, n)
    S: np.ndarray          # (R, n, n) lower factor, P = S Sᵀ
    resets: np.ndarray     # (R,)


@dataclass
class CovState:
    x: np.ndarray          # (R, n)
    P: np.ndarray          # (R, n, n)
    resets: np.ndarray     # (R,)
    S: np.ndarray | None = None   # factor of P⁻ from the last time update (ReBEL uses it directly)


class _Moments(NamedTuple):
    Sx: np.ndarray         # (R, n, n) prior factor S_x⁻
    Sy: np.ndarray         # (R, p, p)
    Cx: np.ndarray         # (R, p, n) first-order columns, state part
    Cw: np.ndarray         # (R, p, p) first-order columns, noise part
    D: np.ndarray          # (R, p, Ly) second-order columns


class _CentralDifferenceCore(Filter):
    """The central-difference time and measurement updates on (x, lower factor S)."""

    OPTIONS = {"h": H_OPTION}

    def _configure(self):
        m = self.model
        n, p = m.n, m.p
        self._cd = CentralDifference(self.options["h"])
        h = self._cd.h
        self._c1, self._c2 = self._cd.c1, self._cd.c2
        self._Lx, self._Ly = n + n, n + p                      # n_v = n (additive process noise)
        self._Wx = self._cd.weights(self._Lx)                  # (2Lx+1,)
        self._wi = 1.0 / (2.0 * h * h)
        self._Sv = np.linalg.cholesky(m.Q)
        self._Sw = np.linalg.cholesky(m.R)
        self._hSvT = h * self._Sv.T                            # row j = h·Sv[:, j]
        self._hSwT = h * self._Sw.T
        self._S0 = np.linalg.cholesky(m.P0)
        self._Ht = m.H.T

    # ---- time update -----------------------------------------------------------------------
    def _time_update(self, x, S, u):
        n = self.model.n
        # state points x, x ± h S[:, i]  (R, 2n+1, n); the noise points share the centre x
        Xs = self._cd.points(x, S)
        Fs = self.model.f(Xs, u[:, None, :])
        F0 = Fs[:, :1]
        # augmented propagated set, ReBEL order: X0, X⁺ (state, noise), X⁻ (state, noise)
        X = np.concatenate([F0, Fs[:, 1:n + 1], F0 + self._hSvT, Fs[:, n + 1:], F0 - self._hSvT], axis=1)
        x_prior = np.einsum("j,rjn->rn", self._Wx, X)
        A, B = self._cd.deviation_factors(X)                   # (R, n, Lx) each
        S_prior = tria(np.concatenate([A, B], axis=-1))
        return x_prior, S_prior

    # ---- measurement update ----------------------------------------------------------------
    def _measurement_moments(self, x, S, r_scale=None):
        n, Ly = self.model.n, self._Ly
        Ys = self._cd.points(x, S) @ self._Ht                 # h at the state points (R, 2n+1, p)
        Y0 = Ys[:, :1]
        Y = np.concatenate([Ys[:, 1:n + 1], Y0 + self._hSwT, Ys[:, n + 1:], Y0 - self._hSwT], axis=1)
        dev = Y - Y0           # not wrapped: the state heading is continuous (see the module docstring)
        dp, dm = dev[:, :Ly], dev[:, Ly:]
        y_hat = Y0[:, 0] + self._wi * dev.sum(axis=1)          # = w0 Y0 + wi Σ Yi (pivot form)
        C = np.swapaxes(self._c1 * (dp - dm), -1, -2)          # (R, p, Ly)
        D = np.swapaxes(self._c2 * (dp + dm), -1, -2)
        if r_scale is not None:
            # robust update (R/w): the noise columns C_w (= chol R; their D columns vanish) times √(1/w)
            C = np.concatenate([C[..., :n], np.sqrt(r_scale)[:, None, None] * C[..., n:]], axis=-1)
        Sy = tria(np.concatenate([C, D], axis=-1))
        return y_hat, Sy, _Moments(Sx=S, Sy=Sy, Cx=C[..., :n], Cw=C[..., n:], D=D)

    def _measurement_update(self, x, nu, mo: _Moments):
        Pxy = mo.Sx @ np.swapaxes(mo.Cx, -1, -2)               # (R, n, p)
        K = right_chol_solve(Pxy, mo.Sy)                       # Pxy (Sy Syᵀ)⁻¹, two triangular solves
        x_post = x + np.einsum("rij,rj->ri", K, nu)
        S_post = tria(np.concatenate([mo.Sx - K @ mo.Cx, K @ mo.Cw, K @ mo.D], axis=-1))
        return x_post, S_post, K

    def _guard(self, S, resets):
        return reset_nonfinite(S, self._S0, resets)

    def wants_moments(self):
        return True

    def compiled_unavailable(self):
        from . import compiled
        return compiled.supports_model(self.model)

    def _run_compiled(self, y, u, horizons, x0, rng, store_covariance):
        from . import compiled_central
        return compiled_central.run_cd(self, y, u, horizons, x0, store_covariance)


class SRCDKF(_CentralDifferenceCore):
    """Square-root central difference Kalman filter (ReBEL ``srcdkf.m``).

    Option ``h`` (default √3: every ReBEL demo and Kalmtool's hard-coded h² = 3; must be > 1).
    The state carries the lower factor S (P = S Sᵀ); its updates are QR triangularizations, so
    ``resets`` only counts non-finite factors (none in practice).
    """

    name = "srcdkf"
    label = "SR-CDKF"
    family = "gaussian"
    stream = 6
    cost = 4

    def initialize(self, x0, rng=None):
        R = x0.shape[0]
        return SRState(x=x0.copy(), S=np.broadcast_to(self._S0, (R,) + self._S0.shape).copy(),
                       resets=np.zeros(R, int))

    def predict(self, st, u):
        x, S = self._time_update(st.x, st.S, u)
        S, resets = self._guard(S, st.resets)
        return replace(st, x=x, S=S, resets=resets)

    def moments(self, st, r_scale=None):
        y_hat, Sy, mo = self._measurement_moments(st.x, st.S, r_scale)
        return y_hat, Sy @ np.swapaxes(Sy, -1, -2), mo

    def correct(self, st, y, nu, mo, accept):
        if mo is None:
            y_hat, _, mo = self._measurement_moments(st.x, st.S)
            nu = wrap_components(y - y_hat, self.model.obs_angles)
        x, S, _ = self._measurement_update(st.x, nu, mo)
        S, resets = self._guard(S, st.resets)
        a = accept[:, None]
        return replace(st, x=np.where(a, x, st.x), S=np.where(a[..., None], S, st.S),
                       resets=np.where(accept, resets, st.resets))

    def mean(self, st):
        return st.x

    def covariance(self, st):
        return st.S @ np.swapaxes(st.S, -1, -2)


class CDKF(_CentralDifferenceCore):
    """Central difference Kalman filter with a full covariance (ReBEL ``cdkf.m``).

    Option ``h`` (default √3, as :class:`SRCDKF`). At every time update P is factored by
    Cholesky; where that fails P is reset to P0 for that run and ``resets`` counts it. The same
    steps as :class:`SRCDKF` follow; the posterior is stored as P = S_x S_xᵀ with
    S_x = tria([S_x⁻ − K C_x, K C_w, K D]) (the Joseph-like square-root form, PSD by construction),
    symmetrized. (The covariance form P⁻ − K S_yS_yᵀ Kᵀ is algebraically equal; see the tests.)
    """

    name = "cdkf"
    label = "CDKF"
    family = "gaussian"
    stream = 4
    cost = 5

    def initialize(self, x0, rng=None):
        R = x0.shape[0]
        return CovState(x=x0.copy(), P=np.broadcast_to(self.model.P0, (R,) + self.model.P0.shape).copy(),
                        resets=np.zeros(R, int))

    def predict(self, st, u):
        S, failed = cholesky_or_reset(st.P, self._S0)
        x, S_prior = self._time_update(st.x, S, u)
        S_prior, resets = self._guard(S_prior, st.resets + failed)
        return CovState(x=x, P=symmetrize(S_prior @ np.swapaxes(S_prior, -1, -2)), resets=resets, S=S_prior)

    def _prior_factor(self, st):
        if st.S is not None:
            return st.S, st.resets
        S, failed = cholesky_or_reset(st.P, self._S0)
        return S, st.resets + failed

    def moments(self, st, r_scale=None):
        S, _ = self._prior_factor(st)
        y_hat, Sy, mo = self._measurement_moments(st.x, S, r_scale)
        return y_hat, Sy @ np.swapaxes(Sy, -1, -2), mo

    def correct(self, st, y, nu, mo, accept):
        resets = st.resets
        if mo is None:
            S, resets = self._prior_factor(st)
            y_hat, _, mo = self._measurement_moments(st.x, S)
            nu = wrap_components(y - y_hat, self.model.obs_angles)
        x, S_post, _ = self._measurement_update(st.x, nu, mo)
        S_post, resets_post = self._guard(S_post, resets)
        P = symmetrize(S_post @ np.swapaxes(S_post, -1, -2))
        a = accept[:, None]
        return CovState(x=np.where(a, x, st.x), P=np.where(a[..., None], P, st.P),
                        resets=np.where(accept, resets_post, resets), S=None)

    def mean(self, st):
        return st.x

    def covariance(self, st):
        return st.P
