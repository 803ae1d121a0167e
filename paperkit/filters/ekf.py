r"""Extended Kalman filter (paper Algorithm 1).

Time update with the Jacobian :math:`F_x = \partial f/\partial x` at the previous estimate,

.. math:: \hat x_k^- = f(\hat x_{k-1}, u_{k-1}),\qquad P_k^- = F_x P_{k-1} F_x^T + Q,

and measurement update with :math:`H = [\mathbb I_3\ 0]` (eq. MESE),

.. math:: S_k = H P_k^- H^T + R,\quad K_k = P_k^- H^T S_k^{-1},\quad
          \hat x_k = \hat x_k^- + K_k \nu_k,\quad P_k = (I - K_kH)P_k^-(I - K_kH)^T + K_kRK_k^T,

the Joseph form of the paper's :math:`(I - K_kH)P_k^-`, equal to it for the optimal gain and
symmetric by construction. The innovation :math:`\nu_k` wraps its heading component.

``jacobian="full"`` (default) uses the generated :math:`\partial f/\partial x`, which includes the θ
column :math:`T\,\partial(P_0(\theta)\mathbf v^r)/\partial\theta`; ``jacobian="A"`` uses
:math:`A(\theta_{k-1})` alone, the matrix the paper prints (DEM1).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .base import Filter, Option
from .linalg import symmetrize

__all__ = ["EKF"]


@dataclass
class GaussianState:
    x: np.ndarray          # (R, n)
    P: np.ndarray          # (R, n, n)
    resets: np.ndarray     # (R,)


class EKF(Filter):
    name = "ekf"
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
        self._I = np.eye(m.n)

    def initialize(self, x0, rng=None):
        R = x0.shape[0]
        return GaussianState(x=x0.copy(), P=np.broadcast_to(self.model.P0, (R,) + self.model.P0.shape).copy(),
                             resets=np.zeros(R, int))

    def predict(self, st, u):
        F = self._jac(st.x, u)
        x = self.model.f(st.x, u)
        P = F @ st.P @ np.swapaxes(F, -1, -2) + self.model.Q
        return replace(st, x=x, P=P)

    def moments(self, st):
        H = self._H
        PHt = st.P @ H.T
        S = H @ PHt + self.model.R
        return st.x @ H.T, S, PHt

    def correct(self, st, y, nu, PHt, accept):
        S = self._H @ PHt + self.model.R
        K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)      # P Hᵀ S⁻¹
        x = st.x + np.einsum("rij,rj->ri", K, nu)
        IKH = self._I - K @ self._H
        P = symmetrize(IKH @ st.P @ np.swapaxes(IKH, -1, -2) + K @ self.model.R @ np.swapaxes(K, -1, -2))
        a = accept[:, None]
        return replace(st, x=np.where(a, x, st.x), P=np.where(a[..., None], P, st.P))

    def mean(self, st):
        return st.x

    def covariance(self, st):
        return st.P

    def predict_mean_ahead(self, st, inputs):
        # the EKF's predicted mean is f iterated on the mean: the covariance is not needed
        out, x = [], st.x
        for u in inputs:
            x = self.model.f(x, u)
            out.append(x)
        return out
