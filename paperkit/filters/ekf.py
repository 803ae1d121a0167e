r"""Extended Kalman filter (paper Algorithm 1).

Time update with the Jacobian :math:`F_x = \partial f/\partial x` at the previous estimate,

.. math:: \hat x_k^- = f(\hat x_{k-1}, u_{k-1}),\qquad P_k^- = F_x P_{k-1} F_x^T + Q,

and measurement update with :math:`H = [\mathbb I_3\ 0]` (eq. MESE),

.. math:: S_k = H P_k^- H^T + R,\quad K_k = P_k^- H^T S_k^{-1},\quad
          \hat x_k = \hat x_k^- + K_k \nu_k,\quad P_k = P_k^- - K_k S_k K_k^T,

which equals the paper's :math:`(I - K_kH)P_k^-` for the optimal gain; it is symmetrized after each
update. The innovation :math:`\nu_k` wraps its heading component.

``jacobian="full"`` (default) uses the generated :math:`\partial f/\partial x`, which includes the θ
column :math:`T\,\partial(P_0(\theta)\mathbf v^r)/\partial\theta`; ``jacobian="A"`` uses
:math:`A(\theta_{k-1})` alone, the matrix the paper prints (DEM1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Filter, Option
from .linalg import inv_small, symmetrize

__all__ = ["EKF"]


@dataclass
class GaussianState:
    x: np.ndarray          # (R, n)
    P: np.ndarray          # (R, n, n)
    resets: np.ndarray     # (R,)


class EKF(Filter):
    """Extended Kalman filter; option ``jacobian='full'`` (default: the exact ∂f/∂x) or ``'A'``."""

    name = "ekf"
    label = "EKF"
    family = "gaussian"
    stream = 0
    cost = 1
    ahead_from = "mean"             # run() predicts ahead after the loop: f iterated on the means
    OPTIONS = {
        "jacobian": Option("full", lambda v: v in ("full", "A"), "'full' or 'A'",
                           "'full': generated ∂f/∂x; 'A': A(θ) alone, as printed in DEM1"),
    }

    def _configure(self):
        m = self.model
        if self.options["jacobian"] == "A":
            if m.F_A is None:
                raise ValueError("ekf: option jacobian='A' needs a model with an A(θ) Jacobian (F_A)")
            self._jac = m.F_A
        else:
            self._jac = m.F
        self._H = m.H
        self._sel = m.measured_index             # H = rows of the identity: index instead of multiply
        self._Q, self._R = m.Q, m.R
        self._fF = m.f_and_F if self.options["jacobian"] == "full" else None

    def initialize(self, x0, rng=None):
        R = x0.shape[0]
        return GaussianState(x=x0.copy(), P=np.broadcast_to(self.model.P0, (R,) + self.model.P0.shape).copy(),
                             resets=np.zeros(R, int))

    def predict(self, st, u):
        if self._fF is not None:
            x, F = self._fF(st.x, u)
        else:
            F = self._jac(st.x, u)
            x = self.model.f(st.x, u)
        P = (F @ st.P) @ F.mT.copy()              # a contiguous Fᵀ multiplies faster
        P += self._Q
        return GaussianState(x=x, P=P, resets=st.resets)

    def moments(self, st, r_scale=None):
        sel = self._sel
        Rm = self._R if r_scale is None else r_scale[:, None, None] * self._R     # robust update: R/w
        if sel is not None:
            PHt = st.P[..., :, sel]
            S = PHt[..., sel, :] + Rm
            y_hat = st.x[..., sel]
        else:
            PHt = st.P @ self._H.T
            S = self._H @ PHt + Rm
            y_hat = st.x @ self._H.T
        return y_hat, S, (PHt, inv_small(S))

    def innovation_distance(self, nu, S, aux):
        return np.einsum("...i,...ij,...j->...", nu, aux[1], nu)

    def correct(self, st, y, nu, aux, accept):
        PHt, S_inv = aux
        K = PHt @ S_inv                                              # P Hᵀ S⁻¹
        x = st.x + np.einsum("...ij,...j->...i", K, nu)
        # P⁻ − K S Kᵀ = P⁻ − K H P⁻ = (I − KH) P⁻; H P⁻ = (P⁻Hᵀ)ᵀ up to rounding, and a row slice is contiguous
        HP = st.P[..., self._sel, :] if self._sel is not None else PHt.mT
        P = symmetrize(st.P - K @ HP)
        if not accept.all():
            a = accept[:, None]
            x, P = np.where(a, x, st.x), np.where(a[..., None], P, st.P)
        return GaussianState(x=x, P=P, resets=st.resets)

    def compiled_unavailable(self):
        from . import compiled
        if self.options["jacobian"] != "full":
            return "the kernel uses the full Jacobian (jacobian='full')"
        return compiled.supports_model(self.model)

    def _run_compiled(self, y, u, horizons, x0, rng, store_covariance):
        from . import compiled
        m = self.model
        hs, xs, Ps, pred, rejected, nis, resets, tau = compiled.kernel_outputs(self, y, horizons, store_covariance)
        compiled.ekf_run(y, np.ascontiguousarray(u), x0, m.P0, m.Q, m.R, compiled.model_params(m), self.gate,
                         tau, hs, xs, Ps, pred, rejected, nis, store_covariance)
        return compiled.kernel_result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance)

    def _advance(self, state, y, u, have, gate_state):
        """:meth:`Filter.advance`'s frame; on the compiled backend one call of :func:`.compiled.ekf_advance` for
        every track (a tracker's frame: the NumPy step costs some 60 µs of interpreter overhead, the
        kernel about a microsecond), the same numbers to rounding. The νᵀS⁻¹ν of a track without a
        measurement (meaningless) is NaN there, 0 on NumPy."""
        if self.backend != "numba":
            return super()._advance(state, y, u, have, gate_state)
        from . import compiled
        m = self.model
        y = compiled.frame_y(y, have)
        x, P = np.array(state.x, dtype=float), np.array(state.P, dtype=float)
        d2 = np.empty(x.shape[0])
        tau = np.inf if self.threshold is None else float(self.threshold)
        refused = compiled.ekf_advance(x, P, y, np.require(u, float, ("C", "W")), m.Q, m.R, self._params(),
                                       self.gate, tau, d2)
        accept = np.isfinite(y).all(axis=1) & ~refused
        return GaussianState(x=x, P=P, resets=state.resets), accept, d2

    def mean(self, st):
        return st.x

    def covariance(self, st):
        return st.P

    def ahead_state(self, x, P):
        return GaussianState(x=x, P=P, resets=np.zeros(x.shape[:-1], int))

    def predict_mean_ahead(self, st, inputs):
        # the EKF's predicted mean is f iterated on the mean: the covariance is not needed
        return self._f_iterated(st.x, inputs)
