r"""Sigma-point particle filter (SPPF; van der Merwe 2004, ReBEL ``sppf.m``; ALGORITHMS.md §8).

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

**Initialization**: every particle at x0 with S = chol(P0), so the particle mixture is exactly the
prior N(x0, P0) (ReBEL's demo sets the particles to x0).

**Improbability Filter** (§10). The gate uses the moment-matched predictive measurement density of
the particles' own SR-UKF predictions, the mixture :math:`\sum_i w_i \mathcal N(\hat y_i, S_{y,i}S_{y,i}^T)`:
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

from .base import Filter, Option
from .particle import (GaussianLikelihood, _is_bool, _is_int, _is_ratio, apply_floor, normalized,
                       resample_step, weighted_cov, weighted_mean)
from .linalg import wrap_components
from .resampling import SCHEMES
from .ukf import SRUKF, SRUKFState

__all__ = ["SPPF", "SPPFState"]

_LOG2PI = float(np.log(2.0 * np.pi))


def _real(v):
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_)) \
        and bool(np.isfinite(v))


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


def inner_srukf(flt) -> SRUKF:
    """The SR-UKF inside an SPPF or GMSPPF, built from its alpha, beta, kappa; an option it refuses
    is reported under the outer filter's name."""
    try:
        return SRUKF(flt.model, alpha=flt.options["alpha"], beta=flt.options["beta"], kappa=flt.options["kappa"])
    except ValueError as exc:
        raise ValueError(str(exc).replace(f"{SRUKF.name}:", f"{flt.name}:", 1)) from None


def mixture_moments(w, mu, C, angles=()):
    """Mean and covariance of Σ_i w_i N(mu_i, C_i): w (R, N), mu (R, N, d), C (R, N, d, d)."""
    mean = weighted_mean(w, mu)
    return mean, weighted_cov(w, mu, mean, angles) + np.einsum("rn,rnij->rij", w, C)


class SPPF(Filter):
    """Sigma-point particle filter with SR-UKF proposals (ReBEL ``sppf.m``).

    Defaults: ``particles=20`` (the paper does not say; params.ASSUMPTIONS['sppf_particles']);
    ``resampling="residual"`` and ``resample_threshold=1.0`` (ReBEL's demos); ``floor=True``
    (ReBEL's 1e-99 floors); ``alpha, beta, kappa = 1, 2, 0`` for the inner SR-UKF: ReBEL's SPPF demo
    uses [1 0 2], but we keep the values of our SR-UKF (ReBEL's UKF demos, ALGORITHMS.md §12) so the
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
        "particles": Option(20, _is_int, "an integer >= 1", "N; the paper does not say (ASSUMPTIONS)"),
        "resampling": Option("residual", lambda v: v in SCHEMES, f"one of {SCHEMES}", "ReBEL: residual"),
        "resample_threshold": Option(1.0, _is_ratio, "a ratio N_eff/N in (0, 1]", "ReBEL demos: 1"),
        "floor": Option(True, _is_bool, "True or False", "ReBEL's 1e-99 floors on lik, prior, proposal"),
        "alpha": Option(1.0, lambda v: _real(v) and v > 0, "a finite real number > 0", "inner SR-UKF"),
        "beta": Option(2.0, _real, "a finite real number", "inner SR-UKF"),
        "kappa": Option(0.0, _real, "a finite real number", "inner SR-UKF"),
        "predict_noise": Option(True, _is_bool, "True or False",
                                "horizons: SR-UKF time updates (True) or noise-free f (False)"),
        "carry": Option("sample", lambda v: v in ("sample", "mean"), "'sample' or 'mean'",
                        "what the next step's SR-UKF starts from: the sampled point (ReBEL) or m_i"),
    }

    def _configure(self):
        m = self.model
        self.N = int(self.options["particles"])
        self.ukf = inner_srukf(self)
        self._lik = GaussianLikelihood(m)
        Lq = np.linalg.cholesky(m.Q)
        self._LqinvT = np.linalg.inv(Lq).T
        self._qconst = -np.sum(np.log(np.diag(Lq))) - 0.5 * m.n * _LOG2PI
        self._S0 = np.linalg.cholesky(m.P0)
        # (state, u, inner prediction) of predict_mean_ahead's first step, which is exactly the
        # next predict(state, u) of the run loop: that call reuses it instead of recomputing
        self._ahead = None

    # ---- helpers -------------------------------------------------------------------------------
    def _flat(self, a, k):
        return a.reshape((-1,) + a.shape[k:])

    def _uflat(self, u):
        R = u.shape[0]
        return np.broadcast_to(u[:, None, :], (R, self.N, u.shape[-1])).reshape(R * self.N, -1)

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

    def _inner_predict(self, st, u):
        """The SR-UKF time update of every particle (flat batch R·N); resets counted in it."""
        R, N, _ = st.x.shape
        cached = self._ahead
        self._ahead = None
        if cached is not None and cached[0] is st and np.array_equal(cached[1], u):
            return cached[2]
        return self.ukf.predict(SRUKFState(x=self._flat(st.x, 2), S=self._flat(st.S, 2),
                                           resets=np.zeros(R * N, int)), self._uflat(u))

    def predict(self, st, u):
        R, N, n = st.x.shape
        inner = self._inner_predict(st, u)
        resets = st.resets + inner.resets.reshape(R, N).sum(axis=1)
        inner = replace(inner, resets=np.zeros(R * N, int))
        return replace(st, inner=inner, x_prev=st.x, u=u, x=inner.x.reshape(R, N, n),
                       S=inner.S.reshape(R, N, n, n), resets=resets, est=None, P=None)

    def _inner_moments(self, st):
        ym, _, aux = self.ukf.moments(st.inner)
        return ym, aux

    def moments(self, st):
        return bank_moments(self, st, st.w)

    def correct(self, st, y, nu, aux, accept):
        R, N, n = st.x.shape
        ym, inner_aux = aux if aux is not None else self._inner_moments(st)
        yf = np.broadcast_to(y[:, None, :], (R, N, y.shape[-1])).reshape(R * N, -1)
        acc_f = np.repeat(accept, N)
        post = self.ukf.correct(st.inner, yf, wrap_components(yf - ym, self.model.obs_angles), inner_aux, acc_f)
        resets = st.resets + post.resets.reshape(R, N).sum(axis=1)
        m = post.x.reshape(R, N, n)              # proposal means (= x⁻ where not accepted)
        Sp = post.S.reshape(R, N, n, n)

        # sample from the proposal (every run draws, so a batch equals single runs)
        eps = st.rng.standard_normal((N, n))
        xs = m + (Sp @ eps[..., None])[..., 0]
        floor = self.options["floor"]
        loglik = apply_floor(self._lik(y, xs), floor)
        z = (xs - self.model.f(st.x_prev, st.u[:, None, :])) @ self._LqinvT
        logprior = apply_floor(self._qconst - 0.5 * np.einsum("...i,...i->...", z, z), floor)
        logdet = np.sum(np.log(np.abs(np.diagonal(Sp, axis1=-2, axis2=-1))), axis=-1)
        logq = apply_floor(-0.5 * np.einsum("...i,...i->...", eps, eps) - logdet - 0.5 * n * _LOG2PI, floor)
        logw = np.where(accept[:, None], st.logw + loglik + logprior - logq, st.logw)
        logw, w = normalized(logw, st.logw, st.w, accept)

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
                       inner=None, x_prev=None, u=None, m=m)

    def _moments_of(self, st):
        """(mean, covariance) of the state: stored after a correction, of the weighted bank of
        Gaussians N(x_i, S_i S_iᵀ) after a prediction."""
        if st.est is None:
            return mixture_moments(st.w, st.x, st.S @ np.swapaxes(st.S, -1, -2))
        return st.est, st.P

    def mean(self, st):
        return self._moments_of(st)[0]

    def covariance(self, st):
        return self._moments_of(st)[1]

    def predict_mean_ahead(self, st, inputs):
        return bank_mean_ahead(self, st, st.x, st.w, inputs)

    def compiled_unavailable(self):
        from . import compiled_unscented
        return compiled_unscented.sppf_unavailable(self)

    def _run_compiled(self, y, u, horizons, x0, rng, store_covariance):
        from . import compiled_unscented
        return compiled_unscented.run_sppf(self, y, u, horizons, x0, rng, store_covariance)


def bank_mean_ahead(flt, st, points, weights, inputs):
    """h-step predicted means of a weighted bank of SR-UKF means (SPPF particles, GMSPPF components).

    With ``predict_noise`` the bank's own SR-UKF time update is iterated: its first step is the full
    time update the run loop's next ``predict(st, u)`` reuses (cached in ``flt._ahead``), the last
    needs only the mean. Without it the means are pushed through the noise-free f.
    """
    R, M, n = points.shape
    out = []
    if not flt.options["predict_noise"]:
        x = points.reshape(R * M, n)
        for u in inputs:
            x = flt.model.f(x, flt._uflat(u))
            out.append(weighted_mean(weights, x.reshape(R, M, n)))
        return out
    for j, u in enumerate(inputs):
        if j == 0:              # the full time update, kept for the next predict(st, u)
            inner = flt._inner_predict(st, u)
            flt._ahead = (st, np.array(u, copy=True), inner)
            x, S = inner.x, inner.S
        elif j < len(inputs) - 1:
            x, S = flt.ukf.time_update(x, S, flt._uflat(u))
        else:                   # the last mean needs no factor
            x = flt.ukf._propagate(x, S, flt._uflat(u))[0]
        out.append(weighted_mean(weights, x.reshape(R, M, n)))
    return out


def bank_moments(flt, st, weights):
    """Predictive measurement moments of a weighted bank of SR-UKFs (SPPF particles, GMSPPF
    components): the mixture Σ_i w_i N(ŷ_i, S_y,i S_y,iᵀ) moment-matched, for the IF and the NIS."""
    R, M = weights.shape
    ym, aux = flt._inner_moments(st)
    Sy = aux[1]
    p = ym.shape[-1]
    y_hat, S = mixture_moments(weights, ym.reshape(R, M, p), (Sy @ np.swapaxes(Sy, -1, -2)).reshape(R, M, p, p))
    return y_hat, S, (ym, aux)
