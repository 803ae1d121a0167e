r"""Unscented Kalman filter (UKF) and its square-root form (SR-UKF), after ReBEL ``ukf.m``/``srukf.m``.

**Scaled unscented transform** (Julier 2002). For a Gaussian of dimension L with mean z̄ and lower
factor S (P = S Sᵀ), the 2L+1 points are z̄, z̄ ± γ S[:, i] with γ = √(L+λ), λ = α²(L+κ) − L, and
weights Wm0 = λ/(L+λ), Wc0 = Wm0 + 1 − α² + β, Wi = 1/(2(L+λ)). A function g is pushed through the
points and ȳ = Σ Wm_j g(Z_j), P_y = Σ Wc_j dY_j dY_jᵀ with dY_j = g(Z_j) − ȳ.

**Augmented form** (``augmented=True``, ReBEL). The points cover z = [x; v; w] (L = n + n + p;
15 for the robot, 31 points), z̄ = [x̂; 0; 0], S_z = blockdiag(S_x, √Q, √R). The time update is

.. math:: X_j = f(Z_j^x, u) + Z_j^v,\quad \hat x^- = \sum W^m_j X_j,\quad
          P^- = \sum W^c_j\,dX_j dX_j^T,

and the measurement update uses the *same* propagated points, Y_j = h(X_j) + Z_j^w:

.. math:: \hat y = \sum W^m_j Y_j,\quad P_{yy} = \sum W^c_j\,dY_j dY_j^T,\quad
          P_{xy} = \sum W^c_j\,dX_j dY_j^T,

.. math:: K = P_{xy}P_{yy}^{-1},\quad \hat x = \hat x^- + K\nu,\quad P = P^- - K P_{yy} K^T.

**Additive form** (``augmented=False``, as FilterPy's ``UnscentedKalmanFilter``): L = n, the noises
enter as P⁻ = Σ Wc dX dXᵀ + Q and P_yy = Σ Wc dY dYᵀ + R, and the measurement update draws new
points from (x̂⁻, P⁻).

**Square root** (SR-UKF, van der Merwe & Wan 2001). The lower factor S is carried instead of P:
S⁻ = tria(√Wi dX_{1..2L} [, √Q]) followed by a rank-one update (Wc0 > 0) or downdate (Wc0 < 0) with
√|Wc0| dX_0; S_y likewise; K = (P_xy / S_yᵀ) / S_y by two triangular solves; and the posterior
factor is S⁻ downdated by each column of K S_y. It equals the UKF up to rounding.

Innovations wrap their heading component (model.obs_angles). The state heading is never wrapped,
so the deviations of the sigma points from their mean are not wrapped either: with a continuous
heading they only cross ±π if the spread itself exceeds π, and wrapping them then corrupts the
covariance. A failed Cholesky factorization (UKF) or downdate (SR-UKF) resets
that run's covariance to P0 and counts it in ``state.resets``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..validation import is_bool, is_real
from .base import Filter, Option
from .linalg import (cholesky_or_reset, cholupdate, inv_small, right_chol_solve, symmetrize, tria,
                     wrap_components)
from .sigma_points import ScaledUnscented

__all__ = ["UKF", "SRUKF", "UKFState", "SRUKFState", "SRUKFStep"]


_OPTIONS = {
    "alpha": Option(1.0, lambda v: is_real(v) and v > 0, "a finite real number > 0",
                    "spread of the sigma points; 1 in ReBEL's state-estimation demos (demse1-5)"),
    "beta": Option(2.0, is_real, "a finite real number",
                   "prior-knowledge weight; 2 (optimal for Gaussian priors) in ReBEL's demos"),
    "kappa": Option(0.0, is_real, "a finite real number with L + kappa > 0",
                    "secondary scaling; 0 in ReBEL's demos"),
    "augmented": Option(True, is_bool, "True or False",
                        "True: ReBEL's augmented points over [x; v; w]; False: additive noise (FilterPy)"),
}


@dataclass
class UKFState:
    """UKF state for a batch (..., n). X/dX: the points the measurement update uses, if predicted."""

    x: np.ndarray                   # (..., n)
    P: np.ndarray                   # (..., n, n)
    resets: np.ndarray              # (...,)
    S: np.ndarray | None = None     # lower factor of P when known (additive form after predict)
    X: np.ndarray | None = None     # (..., 2L+1, n) measurement-update points
    dX: np.ndarray | None = None    # (..., 2L+1, n) their deviations from x


@dataclass
class SRUKFState:
    """SR-UKF state for a batch (..., n): the mean and the lower factor S (P = S Sᵀ)."""

    x: np.ndarray
    S: np.ndarray
    resets: np.ndarray
    X: np.ndarray | None = None
    dX: np.ndarray | None = None


@dataclass
class SRUKFStep:
    """What :meth:`SRUKF.step` computed besides the posterior (ReBEL's internal variables)."""

    x_pred: np.ndarray      # x⁻ (..., n)
    S_pred: np.ndarray      # S⁻ (..., n, n), the predicted factor
    y_hat: np.ndarray       # ŷ (..., p)
    Sy: np.ndarray          # innovation factor (..., p, p), Sy Syᵀ = P_yy
    nu: np.ndarray          # wrapped innovation (..., p)
    resets: np.ndarray      # (...,) int: resets in this step


class _Unscented(Filter):
    """What the UKF and SR-UKF share: the point set they hold, the time propagation, the
    measurement transform.

    ``self.points`` is the :class:`~paperkit.filters.sigma_points.UnscentedPoints` of the options:
    over [x; v; w] (noise factors √Q, √R) when ``augmented``, over x alone otherwise.
    """

    OPTIONS = _OPTIONS

    def _configure(self):
        m = self.model
        n, p = m.n, m.p
        aug = bool(self.options["augmented"])
        L = n + n + p if aug else n
        if L + self.options["kappa"] <= 0:
            raise ValueError(f"{self.name}: option kappa={self.options['kappa']!r} is not allowed: "
                             f"expected L + kappa > 0 with L = {L} (augmented={aug})")
        self._aug = aug
        self._S0 = np.linalg.cholesky(m.P0)
        self._Sq = np.linalg.cholesky(m.Q)
        self._Sr = np.linalg.cholesky(m.R)
        su = ScaledUnscented(self.options["alpha"], self.options["beta"], self.options["kappa"])
        self.points = su.point_set(n, (self._Sq, self._Sr) if aug else ())
        Wc = self.points.Wc
        self._sqrtWi = np.sqrt(float(Wc[1]))
        self._Wc0 = float(Wc[0])
        self._sqrtWc0 = np.sqrt(abs(self._Wc0))
        self._sign0 = 1 if self._Wc0 > 0 else -1
        self._H = m.H
        self._sel = m.measured_index             # H = rows of the identity: index instead of multiply
        self._obs_angles = tuple(m.obs_angles)

    # ---- shared pieces ----------------------------------------------------------------------------
    def _propagate(self, x, S, u):
        """Time propagation of the points: (x⁻, X, dX) with X (..., 2L+1, n).

        f runs on the 2n+1 distinct state parts; augmented, point j then takes its state part's
        image and adds its process-noise part (additive noise: the same as f on every point)."""
        pts = self.points
        u = np.asarray(u, dtype=float)
        Xs = self.model.f(pts.state_points(x, S), u[..., None, :])
        X = Xs[..., pts.index, :] + pts.noise[0] if self._aug else Xs
        xm = pts.mean(X)
        return xm, X, X - xm[..., None, :]

    def _redraw(self, x, S):
        """Additive form: new points from (x⁻, S⁻) for the measurement update (as FilterPy)."""
        X = self.points.state_points(x, S)
        return X, X - x[..., None, :]

    def _meas_points(self, X):
        Y = self.model.h(X)
        if self._aug:
            Y = Y + self.points.noise[1]
        ym = self.points.mean(Y)
        dY = Y - ym[..., None, :]       # not wrapped: the state heading is continuous and h is linear, so these deviations never cross ±π; wrapping them would break once the spread itself exceeds π
        return ym, dY

    def _resets0(self, x0):
        return np.zeros(x0.shape[:-1], int)


class UKF(_Unscented):
    """Unscented Kalman filter (paper Algorithm 2; ReBEL ``ukf.m``).

    Options (defaults with their source):

    * ``alpha=1.0``, ``beta=2.0``, ``kappa=0.0``: the scaled unscented parameters of every ReBEL
      state-estimation demo (demse1-5; ReBEL has no built-in default). With L = 15 this gives
      λ = 0, Wm0 = 0, Wc0 = 2.
    * ``augmented=True``: ReBEL's augmented sigma points over [x; v; w] (L = 2n + p = 15, 31
      points), measurement points from the same propagated points. ``False``: the additive-noise
      UKF (L = n, 13 points, new points for the measurement update, as FilterPy does).

    Computation: with additive noise, the augmented points share only 2n+1 distinct state points,
    so f is evaluated on those with their weights summed (the ± noise offsets add exactly Q), and
    because h(x) = H x is linear the measurement transform is exact (ŷ = H x⁻, P_xy = P⁻Hᵀ,
    P_yy = H P⁻Hᵀ + R) in both forms. ``literal=True`` runs ReBEL's / FilterPy's literal point
    computations instead (every sigma point through f and h); the tests check both agree to rounding.
    """

    name = "ukf"
    label = "UKF"
    family = "gaussian"
    stream = 3
    cost = 7
    OPTIONS = {**_OPTIONS, "literal": Option(
        False, is_bool, "True or False",
        "True: every sigma point through f and h, as ReBEL and FilterPy compute them; False: the "
        "algebraically equal fast path (f on the distinct points, exact linear measurement transform)")}

    def _configure(self):
        super()._configure()
        self._literal = bool(self.options["literal"])
        self._Q, self._R = self.model.Q, self.model.R

    # run() computes the h-step predictions after the loop from the recorded (x, P): the posterior
    # state is exactly UKFState(x, P) (correct() keeps nothing else)
    ahead_from = "moments"

    def ahead_state(self, x, P):
        return UKFState(x=x, P=P, resets=self._resets0(x))

    def initialize(self, x0, rng=None):
        x0 = np.asarray(x0, dtype=float)
        P = np.broadcast_to(self.model.P0, x0.shape[:-1] + self.model.P0.shape).copy()
        return UKFState(x=x0.copy(), P=P, resets=self._resets0(x0))

    def _factor(self, P, resets):
        """chol(P), resetting non-PD runs to P0; returns (S, P, resets)."""
        try:
            S = np.linalg.cholesky(P)
            if math.isfinite(S.sum()):           # one reduction; NaN/inf (or overflow) take the slow path
                return S, P, resets
        except np.linalg.LinAlgError:
            pass
        S, failed = cholesky_or_reset(P, self._S0)
        P = np.where(failed[..., None, None], self.model.P0, P)
        return S, P, resets + failed

    def predict(self, st, u):
        resets = st.resets
        if st.S is not None:
            S = st.S
        else:
            S, _, resets = self._factor(st.P, resets)
        if not self._literal:
            # fast path: f on the 2n+1 distinct state points with their summed weights; the ± noise
            # parts of the augmented points contribute exactly Q (their cross terms cancel in pairs)
            pts = self.points
            u = np.asarray(u, dtype=float)
            Xs = self.model.f(pts.state_points(st.x, S), u[..., None, :])
            xm = pts.wm @ Xs
            dX = Xs - xm[..., None, :]
            Pm = (dX.mT * pts.wc) @ dX
            Pm += self._Q
            return UKFState(x=xm, P=symmetrize(Pm), resets=resets)
        xm, X, dX = self._propagate(st.x, S, u)
        Pm = self.points.covariance(dX, dX)
        if self._aug:
            return UKFState(x=xm, P=symmetrize(Pm), resets=resets, X=X, dX=dX)
        Pm = symmetrize(Pm + self.model.Q)
        Sm, Pm, resets = self._factor(Pm, resets)
        X, dX = self._redraw(xm, Sm)
        return UKFState(x=xm, P=Pm, resets=resets, S=Sm, X=X, dX=dX)

    def moments(self, st, r_scale=None):
        if r_scale is not None:
            # robust update (R/w): additive noise independent of x changes only P_yy, by (1/w − 1) R
            y_hat, Pyy, (Pxy, _) = self.moments(st)
            Pyy = symmetrize(Pyy + (r_scale - 1.0)[:, None, None] * self.model.R)
            return y_hat, Pyy, (Pxy, inv_small(Pyy))
        if not self._literal:
            # h is linear (StateSpaceModel: h(x) = H x), so the unscented transform of the
            # measurement is exact: ŷ = H x⁻, P_xy = P⁻Hᵀ, P_yy = H P⁻ Hᵀ + R, in both forms
            P = st.P
            if self._sel is not None:
                sel = self._sel
                Pxy = P[..., :, sel]
                Pyy = Pxy[..., sel, :] + self._R
                y_hat = st.x[..., sel]
            else:
                H = self._H
                Pxy = P @ H.T
                Pyy = symmetrize(H @ Pxy + self.model.R)
                y_hat = st.x @ H.T
            return y_hat, Pyy, (Pxy, inv_small(Pyy))
        if st.X is None:
            raise ValueError(f"{self.name}: moments() needs a predicted state (call predict first)")
        ym, dY = self._meas_points(st.X)
        Pyy = self.points.covariance(dY, dY)
        if not self._aug:
            Pyy = Pyy + self.model.R
        Pyy = symmetrize(Pyy)
        Pxy = self.points.covariance(st.dX, dY)
        return ym, Pyy, (Pxy, inv_small(Pyy))

    def innovation_distance(self, nu, S, aux):
        return np.einsum("...i,...ij,...j->...", nu, aux[1], nu)

    def correct(self, st, y, nu, aux, accept):
        if aux is None or nu is None:
            ym, _, aux = self.moments(st)
            nu = y - ym
            if self._obs_angles:
                nu = wrap_components(nu, self._obs_angles)
        Pxy, Pyy_inv = aux
        K = Pxy @ Pyy_inv                                      # Pxy Pyy⁻¹
        x = st.x + np.einsum("...ij,...j->...i", K, nu)
        # P⁻ − K Pyy Kᵀ = P⁻ − K Pxyᵀ; in the fast path Pxyᵀ = H P⁻ up to rounding, a contiguous row slice
        PyxT = st.P[..., self._sel, :] if (self._sel is not None and not self._literal) else Pxy.mT
        P = symmetrize(st.P - K @ PyxT)
        accept = np.asarray(accept, bool)
        if not accept.all():
            a = accept[..., None]
            x, P = np.where(a, x, st.x), np.where(a[..., None], P, st.P)
        return UKFState(x=x, P=P, resets=st.resets)

    def mean(self, st):
        return st.x

    def covariance(self, st):
        return st.P

    def compiled_unavailable(self):
        from . import compiled_unscented
        return compiled_unscented.ukf_unavailable(self)

    def _run_compiled(self, y, u, horizons, x0, rng, store_covariance):
        from . import compiled_unscented
        return compiled_unscented.run_ukf(self, y, u, horizons, x0, store_covariance)

    def _advance(self, state, y, u, have, gate_state):
        """:meth:`Filter.advance`'s frame; on the compiled backend one call of
        :func:`.compiled_unscented.ukf_advance` for every track (a tracker's frame, without the NumPy
        step's interpreter overhead), the same numbers to rounding. The νᵀP_yy⁻¹ν of a track without a
        measurement (meaningless) is NaN there, 0 on NumPy."""
        if self.backend != "numba":
            return super()._advance(state, y, u, have, gate_state)
        from . import compiled_unscented
        return compiled_unscented.advance_ukf(self, state, y, u, have)

    def predict_mean_ahead(self, st, inputs):
        """The h-step means (the time update iterated); on the compiled backend one call of
        :func:`.compiled_unscented.ukf_ahead` (a tracker's predictions), the same numbers to rounding."""
        if self.backend != "numba" or not inputs:
            return super().predict_mean_ahead(st, inputs)
        from . import compiled_unscented
        return compiled_unscented.ahead_ukf(self, st, inputs)


class SRUKF(_Unscented):
    """Square-root unscented Kalman filter (ReBEL ``srukf.m``); the same options as :class:`UKF`.

    Works on any leading batch shape (..., n). Besides the Filter contract it offers
    :meth:`time_update` and :meth:`time_update_mean` (the SPPF's and GMSPPF's horizon predictions,
    which iterate one SR-UKF per particle or component) and :meth:`step` (one ungated time +
    measurement update); a model with other Q, R is made with
    ``dataclasses.replace(model, Q=..., R=...)``.

    Defaults as :class:`UKF`: α = 1, β = 2, κ = 0 (ReBEL demos), ``augmented=True`` (ReBEL).
    """

    name = "srukf"
    label = "SR-UKF"
    family = "gaussian"
    stream = 5
    cost = 6

    def initialize(self, x0, rng=None):
        x0 = np.asarray(x0, dtype=float)
        S = np.broadcast_to(self._S0, x0.shape[:-1] + self._S0.shape).copy()
        return SRUKFState(x=x0.copy(), S=S, resets=self._resets0(x0))

    # ---- the two halves ---------------------------------------------------------------------------
    def _time(self, x, S, u):
        """x⁻, S⁻, the measurement points X, dX, and the reset mask (failed S⁻ downdate)."""
        xm, X, dX = self._propagate(x, S, u)
        M = self._sqrtWi * dX[..., 1:, :].mT                                  # (..., n, 2L)
        if not self._aug:
            M = np.concatenate([M, np.broadcast_to(self._Sq, M.shape[:-1] + (self.model.n,))], axis=-1)
        Sm = tria(M)
        failed = np.zeros(x.shape[:-1], bool)
        if self._Wc0 != 0:
            Sm, ok = cholupdate(Sm, self._sqrtWc0 * dX[..., 0, :], self._sign0)
            failed = ~ok
            if failed.any():
                Sm = np.where(failed[..., None, None], self._S0, Sm)
        if not self._aug:
            X, dX = self._redraw(xm, Sm)
        return xm, Sm, X, dX, failed

    def _measurement(self, X, dX):
        """ŷ, Sy, Pxy and the mask where the Sy downdate (Wc0 < 0) failed."""
        ym, dY = self._meas_points(X)
        M = self._sqrtWi * dY[..., 1:, :].mT                                  # (..., p, 2L)
        if not self._aug:
            M = np.concatenate([M, np.broadcast_to(self._Sr, M.shape[:-1] + (self.model.p,))], axis=-1)
        Sy = tria(M)
        failed = np.zeros(X.shape[:-2], bool)
        if self._Wc0 != 0:
            Sy1, ok = cholupdate(Sy, self._sqrtWc0 * dY[..., 0, :], self._sign0)
            failed = ~ok                      # fallback: keep the outer-point factor, count a reset
            Sy = Sy1
        Pxy = self.points.covariance(dX, dY)
        return ym, Sy, Pxy, failed

    def _update(self, x, Sm, Pxy, Sy, nu):
        """Posterior (x, S) and the failed-downdate mask (those runs get S = chol(P0))."""
        K = right_chol_solve(Pxy, Sy)                                          # (Pxy / Syᵀ) / Sy
        xp = x + (K @ nu[..., None])[..., 0]
        S, ok = cholupdate(Sm, K @ Sy, -1)
        failed = ~ok
        if failed.any():
            S = np.where(failed[..., None, None], self._S0, S)
        return xp, S, failed

    def _nu(self, y, ym):
        nu = np.asarray(y, dtype=float) - ym
        return wrap_components(nu, self._obs_angles) if self._obs_angles else nu

    # ---- public batch API (SPPF / GMSPPF) ---------------------------------------------------------
    def time_update(self, x, S, u):
        """x⁻, S⁻ from x (..., n), lower S (..., n, n), u broadcastable to (..., m)."""
        xm, Sm, _, _, _ = self._time(np.asarray(x, float), np.asarray(S, float), u)
        return xm, Sm

    def time_update_mean(self, x, S, u):
        """x⁻ alone (the time update without its factor) from x (..., n), lower S (..., n, n)."""
        return self._propagate(np.asarray(x, float), np.asarray(S, float), u)[0]

    def step(self, x, S, y, u):
        """One ungated time + measurement update on a batch: ``(x_post, S_post, info)``.

        x (..., n), S (..., n, n) lower, y (..., p), u broadcastable to (..., m); ``info`` is a
        :class:`SRUKFStep` with x⁻, S⁻, ŷ, Sy, ν and the resets of this step.
        """
        xm, Sm, X, dX, f1 = self._time(np.asarray(x, float), np.asarray(S, float), u)
        ym, Sy, Pxy, f2 = self._measurement(X, dX)
        nu = self._nu(y, ym)
        xp, Sp, f3 = self._update(xm, Sm, Pxy, Sy, nu)
        info = SRUKFStep(x_pred=xm, S_pred=Sm, y_hat=ym, Sy=Sy, nu=nu,
                         resets=f1.astype(int) + f2 + f3)
        return xp, Sp, info

    # ---- Filter contract --------------------------------------------------------------------------
    def predict(self, st, u):
        xm, Sm, X, dX, failed = self._time(st.x, st.S, u)
        return SRUKFState(x=xm, S=Sm, resets=st.resets + failed, X=X, dX=dX)

    def moments(self, st, r_scale=None):
        if st.X is None:
            raise ValueError(f"{self.name}: moments() needs a predicted state (call predict first)")
        ym, Sy, Pxy, failed = self._measurement(st.X, st.dX)
        if r_scale is not None:
            # robust update (R/w): S_y of P_yy + (1/w − 1) R; the cross-covariance is unchanged
            Sy = np.linalg.cholesky(symmetrize(Sy @ Sy.mT + (r_scale - 1.0)[:, None, None] * self.model.R))
        return ym, Sy @ Sy.mT, (Pxy, Sy, failed)

    def correct(self, st, y, nu, aux, accept):
        if aux is None or nu is None:
            ym, _, aux = self.moments(st)
            nu = self._nu(y, ym)
        Pxy, Sy, f_sy = aux
        xp, Sp, failed = self._update(st.x, st.S, Pxy, Sy, nu)
        a = np.asarray(accept, bool)
        resets = st.resets + (a & (failed | f_sy))
        return SRUKFState(x=np.where(a[..., None], xp, st.x), S=np.where(a[..., None, None], Sp, st.S),
                          resets=resets)

    def mean(self, st):
        return st.x

    def covariance(self, st):
        return st.S @ st.S.mT

    def compiled_unavailable(self):
        from . import compiled_unscented
        return compiled_unscented.srukf_unavailable(self)

    def _run_compiled(self, y, u, horizons, x0, rng, store_covariance):
        from . import compiled_unscented
        return compiled_unscented.run_srukf(self, y, u, horizons, x0, store_covariance)
