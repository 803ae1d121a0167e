r"""Sigma-point particle filter (SPPF; van der Merwe 2004, ReBEL ``sppf.m``).

A particle filter whose proposal is a Gaussian computed, for each particle, by a square-root
unscented Kalman filter that has already seen the current measurement. Particle i carries a point
:math:`x^{(i)}` and a lower factor :math:`S^{(i)}`; one step is

.. math:: (m^{(i)}, \Sigma^{(i)}) = \text{SR-UKF}(x^{(i)}_{k-1}, S^{(i)}_{k-1}, y_k, u_{k-1}),\qquad
          \tilde x^{(i)} = m^{(i)} + \Sigma^{(i)}\varepsilon^{(i)},\ \varepsilon \sim \mathcal N(0, I),

.. math:: w^{(i)} \propto w^{(i)}\,
          \frac{\ell(y_k\mid\tilde x^{(i)})\;\mathcal N(\tilde x^{(i)}; f(x^{(i)}_{k-1}, u), Q)}
               {\mathcal N(\tilde x^{(i)}; m^{(i)}, \Sigma^{(i)}\Sigma^{(i)T})},

all three densities in the log domain, each with ReBEL's +1e-99 floor when ``floor=True``. The
estimate is :math:`\sum_i w^{(i)}\tilde x^{(i)}`, taken *before* resampling (ReBEL); then
:math:`(\tilde x, \Sigma)` are resampled jointly when N_eff < threshold·N and become the next
:math:`(x, S)`: the sampled point, not the SR-UKF mean, is carried (ReBEL). ``carry="mean"``
carries :math:`m^{(i)}` instead (a diagnostic: with one particle the SPPF then *is* its SR-UKF).
The state after a correction keeps, as a read-out, the proposal factors, the three log-density
terms and the normalized log-weights before resampling (``SPPFState.proposal``; the effective
sample size :math:`N_{eff} = 1/\sum_i w_i^2` of the weights is computed from it).

**Initialization**: every particle at x0 with S = chol(P0), so the particle mixture is exactly the
prior N(x0, P0) (ReBEL's demo sets the particles to x0).

**Improbability Filter.** The paper gates the SPPF but does not say with what density; here the
gate uses the moment-matched predictive measurement density of the particles' own SR-UKF
predictions, the mixture :math:`\sum_i w_i \mathcal N(\hat y_i, S_{y,i}S_{y,i}^T)`:
:math:`\hat y = \sum_i w_i \hat y_i`, :math:`S = \sum_i w_i (S_{y,i}S_{y,i}^T + (\hat y_i - \hat y)(\hat y_i - \hat y)^T)`.
It is the density the filter itself predicts (R and Q are inside every :math:`S_{y,i}`), and for one
particle it is exactly the SR-UKF's gate. A rejected (or missing) measurement time-updates every
particle only (SR-UKF time update: the mean moves, the factor grows) and keeps the weights.

**Horizon predictions** take the weighted mean of the particles propagated h times:
``predict_noise=True`` (default) iterates each particle's SR-UKF time update (its Gaussian spreads
with Q; the paper's cost growth with h suggests the filters' own predictors were iterated),
``False`` propagates the particle points through the noise-free f. Neither draws random numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..validation import is_bool, is_int, is_ratio
from .bank import BANK_OPTIONS, SRUKFBank, mixture_moments
from .base import Option
from .linalg import LOG_2PI
from .particle import apply_floor, normalized, resample_step, weighted_cov, weighted_mean
from .resampling import SCHEMES

__all__ = ["SPPF", "SPPFState"]

@dataclass
class SPPFState:
    x: np.ndarray             # (R, N, n) particle points
    S: np.ndarray             # (R, N, n, n) their lower factors
    logw: np.ndarray          # (R, N)
    w: np.ndarray             # (R, N)
    est: np.ndarray | None    # (R, n) the estimate (weighted mean before resampling); None after predict
    P: np.ndarray | None      # (R, n, n) its covariance (None after predict: computed on demand)
    rng: Any
    resets: np.ndarray        # (R,) SR-UKF factor resets, summed over particles
    inner: Any = None         # predicted SRUKFState over the flat batch (R*N) after predict()
    x_prev: Any = None        # (R, N, n) the points before predict (for the transition prior)
    u: Any = None             # (R, m) the input of the last predict
    m: Any = None             # (R, N, n) proposal means of the last update (introspection)
    # a read-out of the last update, before resampling (diagnostics; nothing reads it back): the
    # proposal factors "S" (R, N, n, n), the log-weight terms "loglik", "logprior", "logq" (R, N)
    # and the normalized log-weights "logw" (R, N) they gave (equal to the old ones where rejected)
    proposal: Any = None


class SPPF(SRUKFBank):
    """Sigma-point particle filter with SR-UKF proposals (ReBEL ``sppf.m``).

    Defaults: ``particles=20`` (the paper does not say; params.ASSUMPTIONS['sppf_particles']);
    ``resampling="residual"`` and ``resample_threshold=1.0`` (ReBEL's demos); ``floor=True``
    (ReBEL's 1e-99 floors); ``alpha, beta, kappa = 1, 2, 0`` for the inner SR-UKF: ReBEL's SPPF demo
    uses [1 0 2], but we keep the values of our SR-UKF (those of ReBEL's UKF demos) so the
    proposal is the same filter as the stand-alone SR-UKF of the comparison; augmented points
    (ReBEL); ``predict_noise=True`` (horizons iterate SR-UKF time updates); ``carry="sample"``
    (ReBEL: the sampled point is the next SR-UKF's mean).
    """

    name = "sppf"
    label = "SPPF"
    family = "particle"
    stream = 8
    study_options = {'particles': 'sppf_particles'}
    cost = 80
    uses_rng = True
    OPTIONS = {
        "particles": Option(20, is_int, "an integer >= 1", "N; the paper does not say (ASSUMPTIONS)"),
        "resampling": Option("residual", lambda v: v in SCHEMES, f"one of {SCHEMES}", "ReBEL: residual"),
        "resample_threshold": Option(1.0, is_ratio, "a ratio N_eff/N in (0, 1]", "ReBEL demos: 1"),
        "floor": Option(True, is_bool, "True or False", "ReBEL's 1e-99 floors on lik, prior, proposal"),
        **BANK_OPTIONS,                  # alpha, beta, kappa of the inner SR-UKF; predict_noise
        "carry": Option("sample", lambda v: v in ("sample", "mean"), "'sample' or 'mean'",
                        "what the next step's SR-UKF starts from: the sampled point (ReBEL) or m_i"),
    }

    def _configure(self):
        super()._configure()
        m = self.model
        self.N = int(self.options["particles"])
        Lq = np.linalg.cholesky(m.Q)
        self._LqinvT = np.linalg.inv(Lq).T
        self._qconst = -np.sum(np.log(np.diag(Lq))) - 0.5 * m.n * LOG_2PI
        self._S0 = np.linalg.cholesky(m.P0)

    def _members(self, st):
        return st.x, st.S, st.w

    # ---- contract ------------------------------------------------------------------------------
    def initialize(self, x0, rng=None):
        if rng is None:
            raise ValueError(f"{self.name}: initialize needs a BatchRNG (rng=None)")
        R, N, n = x0.shape[0], self.N, self.model.n
        x = np.broadcast_to(x0[:, None, :], (R, N, n)).copy()
        S = np.broadcast_to(self._S0, (R, N, n, n)).copy()
        return SPPFState(x=x, S=S, logw=np.full((R, N), -np.log(N)), w=np.full((R, N), 1.0 / N),
                         est=x0.copy(), P=np.broadcast_to(self.model.P0, (R, n, n)).copy(), rng=rng,
                         resets=np.zeros(R, int))

    def predict(self, st, u):
        inner, x, S, resets = self._predict_bank(st, u)
        return replace(st, inner=inner, x_prev=st.x, u=u, x=x, S=S, resets=resets, est=None, P=None)

    def correct(self, st, y, nu, aux, accept):
        R, N, n = st.x.shape
        # the proposals N(m, Sp Spᵀ): every particle's SR-UKF update (m = x⁻ where not accepted)
        m, Sp, resets, _, _ = self._correct_bank(st, y, aux, accept)

        # sample from the proposal (every run draws, so a batch equals single runs)
        eps = st.rng.standard_normal((N, n))
        xs = m + (Sp @ eps[..., None])[..., 0]
        floor = self.options["floor"]
        loglik = apply_floor(self._lik(y, xs), floor)
        z = (xs - self.model.f(st.x_prev, st.u[:, None, :])) @ self._LqinvT
        logprior = apply_floor(self._qconst - 0.5 * np.einsum("...i,...i->...", z, z), floor)
        logdet = np.sum(np.log(np.abs(np.diagonal(Sp, axis1=-2, axis2=-1))), axis=-1)
        logq = apply_floor(-0.5 * np.einsum("...i,...i->...", eps, eps) - logdet - 0.5 * n * LOG_2PI, floor)
        logw = np.where(accept[:, None], st.logw + loglik + logprior - logq, st.logw)
        logw, w = normalized(logw, st.logw, st.w, accept)
        proposal = {"S": Sp, "loglik": loglik, "logprior": logprior, "logq": logq, "logw": logw}

        a = accept[:, None]
        x_new = np.where(a[..., None], xs, m)    # rejected: the time-updated means
        est_s = weighted_mean(w, xs)
        P_s = weighted_cov(w, xs, est_s)
        est_m, P_m = mixture_moments(w, m, Sp @ np.swapaxes(Sp, -1, -2))
        est = np.where(a, est_s, est_m)
        P = np.where(a[..., None], P_s, P_m)

        carry = x_new if self.options["carry"] == "sample" else m
        logw, w, (x_new, S_new), _ = resample_step(logw, w, [carry, Sp], st.rng, self.options["resampling"],
                                                   self.options["resample_threshold"], accept)
        return replace(st, x=x_new, S=S_new, logw=logw, w=w, est=est, P=P, resets=resets,
                       inner=None, x_prev=None, u=None, m=m, proposal=proposal)

    def compiled_unavailable(self):
        from . import compiled_unscented
        return compiled_unscented.sppf_unavailable(self)

    def _run_compiled(self, y, u, horizons, x0, rng, store_covariance):
        from . import compiled_unscented
        return compiled_unscented.run_sppf(self, y, u, horizons, x0, rng, store_covariance)
