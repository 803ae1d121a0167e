r"""A weighted bank of SR-UKFs: what the SPPF and the GMSPPF share.

Both filters carry, per run, M Gaussians :math:`(x^{(i)}, S^{(i)})` with weights :math:`w^{(i)}`
(the SPPF's particles, the GMSPPF's mixture components) and step every one of them with the same
square-root unscented Kalman filter. :class:`SRUKFBank` runs the R·M filters as one flat batch and
owns what does not depend on what the members mean:

* the time update of every member (:meth:`SRUKFBank._predict_bank`) and its measurement update
  (:meth:`SRUKFBank._correct_bank`), with the factor resets summed per run;
* the gate's predictive measurement density, the mixture
  :math:`\sum_i w^{(i)} \mathcal N(\hat y^{(i)}, S_y^{(i)}S_y^{(i)T})` moment-matched
  (:meth:`SRUKFBank.moments`);
* the h-step means :math:`\sum_i w^{(i)} x^{(i)}_{k+h|k}` (:meth:`SRUKFBank.predict_mean_ahead`):
  with ``predict_noise`` the members' own SR-UKF time updates iterated, otherwise their means
  through the noise-free f. The first of those time updates is exactly the run loop's next
  ``predict(state, u)``, so the bank keeps it and that call reuses it.

A subclass says where its members are (:meth:`SRUKFBank._members`) and builds its states.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..validation import is_bool, is_real
from .base import Filter, Option
from .linalg import wrap_components
from .particle import GaussianLikelihood, weighted_cov, weighted_mean
from .ukf import SRUKF, SRUKFState

__all__ = ["SRUKFBank", "BANK_OPTIONS", "mixture_moments"]

#: The options of the inner SR-UKF and of the horizon predictions, the same in every bank filter.
BANK_OPTIONS = {
    "alpha": Option(1.0, lambda v: is_real(v) and v > 0, "a finite real number > 0", "inner SR-UKF"),
    "beta": Option(2.0, is_real, "a finite real number", "inner SR-UKF"),
    "kappa": Option(0.0, is_real, "a finite real number", "inner SR-UKF"),
    "predict_noise": Option(True, is_bool, "True or False",
                            "horizons: SR-UKF time updates (True) or noise-free f (False)"),
}


def mixture_moments(w, mu, C, angles=()):
    """Mean and covariance of Σ_i w_i N(mu_i, C_i): w (R, N), mu (R, N, d), C (R, N, d, d)."""
    mean = weighted_mean(w, mu)
    return mean, weighted_cov(w, mu, mean, angles) + np.einsum("rn,rnij->rij", w, C)


class SRUKFBank(Filter):
    """Base class of the filters that run a weighted bank of SR-UKFs (see the module docstring).

    A subclass implements :meth:`_members` and keeps the predicted flat SR-UKF state in
    ``state.inner`` between ``predict`` and ``correct``; it calls ``super()._configure()``.
    """

    def _configure(self):
        m = self.model
        try:
            self.ukf = SRUKF(m, alpha=self.options["alpha"], beta=self.options["beta"], kappa=self.options["kappa"])
        except ValueError as exc:       # an option the inner SR-UKF refuses is reported under our name
            raise ValueError(str(exc).replace(f"{SRUKF.name}:", f"{self.name}:", 1)) from None
        self._lik = GaussianLikelihood(m)
        # (state, u, inner prediction) of predict_mean_ahead's first step, which is exactly the
        # next predict(state, u) of the run loop: that call reuses it instead of recomputing
        self._ahead = None

    def _members(self, st):
        """The members of a state: means (R, M, n), lower factors (R, M, n, n), weights (R, M)."""
        raise self._missing("_members")

    @staticmethod
    def _uflat(u, M):
        """The input (R, m) of every member: (R·M, m)."""
        R = u.shape[0]
        return np.broadcast_to(u[:, None, :], (R, M, u.shape[-1])).reshape(R * M, -1)

    # ---- the members' SR-UKF steps -----------------------------------------------------------
    def _inner_predict(self, st, u):
        """The SR-UKF time update of every member (flat batch R·M); resets counted in it."""
        cached, self._ahead = self._ahead, None
        if cached is not None and cached[0] is st and np.array_equal(cached[1], u):
            return cached[2]
        x, S, _ = self._members(st)
        R, M, n = x.shape
        return self.ukf.predict(SRUKFState(x=x.reshape(R * M, n), S=S.reshape(R * M, n, n),
                                           resets=np.zeros(R * M, int)), self._uflat(u, M))

    def _predict_bank(self, st, u):
        """The time update of the bank: ``(inner, x⁻ (R, M, n), S⁻ (R, M, n, n), resets (R,))``,
        ``inner`` the predicted flat SR-UKF state (its resets moved into ``resets``)."""
        R, M, n = self._members(st)[0].shape
        inner = self._inner_predict(st, u)
        resets = st.resets + inner.resets.reshape(R, M).sum(axis=1)
        inner = replace(inner, resets=np.zeros(R * M, int))
        return inner, inner.x.reshape(R, M, n), inner.S.reshape(R, M, n, n), resets

    def _inner_moments(self, st):
        ym, _, aux = self.ukf.moments(st.inner)
        return ym, aux

    def _correct_bank(self, st, y, aux, accept):
        """The measurement update of every member where ``accept``: ``(x (R, M, n), S (R, M, n, n),
        resets (R,), ν (R·M, p), inner aux)``; the rejected runs keep the predicted members."""
        R, M, n = self._members(st)[0].shape
        ym, inner_aux = aux if aux is not None else self._inner_moments(st)
        yf = np.broadcast_to(y[:, None, :], (R, M, y.shape[-1])).reshape(R * M, -1)
        nu = wrap_components(yf - ym, self.model.obs_angles)
        post = self.ukf.correct(st.inner, yf, nu, inner_aux, np.repeat(accept, M))
        resets = st.resets + post.resets.reshape(R, M).sum(axis=1)
        return post.x.reshape(R, M, n), post.S.reshape(R, M, n, n), resets, nu, inner_aux

    # ---- contract ------------------------------------------------------------------------------
    def _moments_of(self, st):
        """(mean, covariance) of a state: the ones stored after a correction (``st.est``, ``st.P``),
        or, after a prediction (which sets them to None), the moments of the weighted members."""
        if st.est is None:
            x, S, w = self._members(st)
            return mixture_moments(w, x, S @ np.swapaxes(S, -1, -2))
        return st.est, st.P

    def mean(self, st):
        return self._moments_of(st)[0]

    def covariance(self, st):
        return self._moments_of(st)[1]

    def moments(self, st):
        """The members' predictive measurement densities as one moment-matched mixture (the IF's
        and the NIS's ŷ, S); ``aux`` is what :meth:`_correct_bank` needs again."""
        w = self._members(st)[2]
        R, M = w.shape
        ym, aux = self._inner_moments(st)
        Sy = aux[1]
        p = ym.shape[-1]
        y_hat, S = mixture_moments(w, ym.reshape(R, M, p), (Sy @ Sy.mT).reshape(R, M, p, p))
        return y_hat, S, (ym, aux)

    def predict_mean_ahead(self, st, inputs):
        """The weighted mean of the members after each input (see the module docstring)."""
        points, _, weights = self._members(st)
        R, M, n = points.shape
        out = []
        if not self.options["predict_noise"]:
            x = points.reshape(R * M, n)
            for u in inputs:
                x = self.model.f(x, self._uflat(u, M))
                out.append(weighted_mean(weights, x.reshape(R, M, n)))
            return out
        for j, u in enumerate(inputs):
            if j == 0:              # the full time update, kept for the next predict(st, u)
                inner = self._inner_predict(st, u)
                self._ahead = (st, np.array(u, copy=True), inner)
                x, S = inner.x, inner.S
            elif j < len(inputs) - 1:
                x, S = self.ukf.time_update(x, S, self._uflat(u, M))
            else:                   # the last mean needs no factor
                x = self.ukf.time_update_mean(x, S, self._uflat(u, M))
            out.append(weighted_mean(weights, x.reshape(R, M, n)))
        return out
