r"""Gaussian-mixture sigma-point particle filter (GMSPPF; van der Merwe & Wan 2003, ReBEL
``gmsppf.m``).

The posterior is a Gaussian mixture :math:`\{\alpha_g, \mu_g, S_g\}_{g=1}^G` (lower factors). With
Gaussian Q and R (one noise component each) one step is

1. **SR-UKF bank**: each component runs a full SR-UKF step. Its time update gives the predicted
   mixture :math:`\{\alpha_g, \mu_g^-, S_g^-\}`; its measurement update the posterior components
   :math:`(\mu_g, S_g)` with :math:`\alpha_g \propto \alpha_g^-\,\mathcal N(\nu_g; 0, S_{y,g}S_{y,g}^T)`.
2. **Importance sampling**: N particles :math:`X_i` from the posterior mixture q, weighted by

   .. math:: w_i \propto \ell(y\mid X_i)\; p^-(X_i) / q(X_i),

   :math:`p^-` the predicted mixture (the transition prior averaged over :math:`x_{k-1}`), all in
   the log domain with ReBEL's 1e-99 floors (``floor``). The estimate is :math:`\sum_i w_i X_i`.
3. **Refit** the mixture by EM warm-started at the posterior mixture: ``em="resample"`` (default,
   ReBEL's code) residual-resamples the particles and runs *unweighted* EM; ``em="weighted"`` runs
   weighted EM on the weighted particles (the GMSPPF paper's variant, no resampling).

**Initialization** (ReBEL): N particles from N(x0, P0) and a G-component EM fit with k-means
initialization. (G identical components N(x0, P0) would be the exact prior, but EM can never
separate identical components, so the mixture would stay one Gaussian forever.)

**Improbability Filter**: the paper gates the GMSPPF but does not say with what density; here the
gate uses the posterior predictive measurement density of the predicted mixture,
:math:`\hat y = \sum_g \alpha_g \hat y_g`,
:math:`S = \sum_g \alpha_g (S_{y,g}S_{y,g}^T + (\hat y_g - \hat y)(\hat y_g - \hat y)^T)`. A rejected
(or missing) measurement keeps the time-updated components and their weights, and skips sampling
and EM.

**Horizon predictions**: the mixture mean after h SR-UKF time updates of every component
(``predict_noise=True``), or of the component means pushed through the noise-free f (``False``).

**Backend**: ``backend="auto"`` runs the compiled kernel (with ReBEL's residual resampling). Its
runs equal NumPy's to rounding, except where the algorithm itself amplifies rounding: without the
IF after an accepted outlier (the resampled particles are copies of a few and the EM refits are
ill-conditioned), and with few particles for several components (a singular refit). There a run's
numbers are set by its rounding: the kernel's runs part from NumPy's, but no more than NumPy's part
from themselves when the measurements move by one ulp
(:data:`~paperkit.filters.compiled_unscented.GMSPPF_ROUNDING`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..validation import is_bool, is_int, is_real
from .bank import BANK_OPTIONS, SRUKFBank, mixture_moments
from .base import Option
from .gmm import gmm_fit, gmm_logpdf, gmm_sample
from .linalg import FLOOR, gaussian_logpdf
from .particle import apply_floor, gather, weighted_cov, weighted_mean
from .resampling import SCHEMES, normalize_log_weights, resample

__all__ = ["GMSPPF", "GMSPPFState"]


@dataclass
class GMSPPFState:
    alpha: np.ndarray         # (R, G)
    mu: np.ndarray            # (R, G, n)
    S: np.ndarray             # (R, G, n, n) lower factors
    est: np.ndarray | None    # (R, n) filtered moments; None after predict (computed on demand)
    P: np.ndarray | None      # (R, n, n)
    rng: Any
    resets: np.ndarray        # (R,)
    inner: Any = None         # predicted SRUKFState over the flat batch (R*G)
    w: Any = None             # (R, N) particle weights of the last update (introspection)


class GMSPPF(SRUKFBank):
    """Gaussian-mixture sigma-point particle filter (ReBEL ``gmsppf.m``).

    Defaults: ``components=3`` (ReBEL demos; the paper does not say), ``particles=600`` (as the PF;
    params.ASSUMPTIONS), ``em="resample"`` (ReBEL's code: residual resampling then unweighted EM),
    ``resampling="residual"`` (ReBEL), EM ``tol=1e-3``, ``max_iter=10`` with ``check_cov`` (ReBEL's
    ``[0.001 10]``), ``floor=True`` (ReBEL's 1e-99 floors, also inside EM), inner SR-UKF
    ``alpha, beta, kappa = 1, 2, 0`` (as our SR-UKF; ReBEL's demos use SR-CDKF), and
    ``predict_noise=True`` (horizons iterate the components' SR-UKF time updates).
    """

    name = "gmsppf"
    label = "GMSPPF"
    family = "particle"
    stream = 9
    study_options = {'particles': 'gmsppf_particles', 'components': 'gmsppf_components'}
    cost = 100
    uses_rng = True
    OPTIONS = {
        "components": Option(3, is_int, "an integer >= 1", "mixture components G (ReBEL demos: 3)"),
        "particles": Option(600, is_int, "an integer >= 1", "particles N (as the PF)"),
        "em": Option("resample", lambda v: v in ("resample", "weighted"), "'resample' or 'weighted'",
                     "'resample': ReBEL's resample + unweighted EM; 'weighted': weighted EM (paper)"),
        "resampling": Option("residual", lambda v: v in SCHEMES, f"one of {SCHEMES}", "ReBEL: residual"),
        "em_tol": Option(1e-3, lambda v: is_real(v) and v > 0, "a number > 0", "EM relative tolerance"),
        "em_iterations": Option(10, is_int, "an integer >= 1", "EM iterations (ReBEL: 10)"),
        "floor": Option(True, is_bool, "True or False", "ReBEL's 1e-99 floors"),
        **BANK_OPTIONS,                  # alpha, beta, kappa of the inner SR-UKF; predict_noise
    }

    def _configure(self):
        m = self.model
        self.G = int(self.options["components"])
        self.N = int(self.options["particles"])
        if self.G > self.N:
            raise ValueError(f"{self.name}: option components={self.G} is not allowed: expected at most "
                             f"particles={self.N}")
        super()._configure()
        self._L0T = np.linalg.cholesky(m.P0).T
        self._floor = FLOOR if self.options["floor"] else None

    def _members(self, st):
        return st.mu, st.S, st.alpha

    def _fit(self, X, weights, init):
        return gmm_fit(X, G=self.G, weights=weights, init=init, tol=self.options["em_tol"],
                       max_iter=self.options["em_iterations"], check_cov=True, floor=self._floor)

    # ---- contract ------------------------------------------------------------------------------
    def initialize(self, x0, rng=None):
        if rng is None:
            raise ValueError(f"{self.name}: initialize needs a BatchRNG (rng=None)")
        R, n = x0.shape
        X = x0[:, None, :] + rng.standard_normal((self.N, n)) @ self._L0T
        alpha, mu, S = self._fit(X, None, None)
        est, P = mixture_moments(alpha, mu, S @ np.swapaxes(S, -1, -2))
        return GMSPPFState(alpha=alpha, mu=mu, S=S, est=est, P=P, rng=rng, resets=np.zeros(R, int))

    def predict(self, st, u):
        inner, mu, S, resets = self._predict_bank(st, u)
        return replace(st, inner=inner, mu=mu, S=S, resets=resets, est=None, P=None)

    def correct(self, st, y, nu, aux, accept):
        R, G, n = st.mu.shape
        N = self.N
        mu_p, S_p, resets, nu_g, inner_aux = self._correct_bank(st, y, aux, accept)
        # posterior component weights α_g ∝ α_g⁻ (N(ν_g; 0, Sy Syᵀ) + floor)
        lev = apply_floor(gaussian_logpdf(nu_g, inner_aux[1]).reshape(R, G), self.options["floor"])
        with np.errstate(divide="ignore"):
            a_post, _ = normalize_log_weights(np.log(st.alpha) + lev)

        # importance sampling from the posterior mixture (every run draws: batch = single runs)
        X, _ = gmm_sample(a_post, mu_p, S_p, st.rng, N)
        floor = self._floor
        logl = apply_floor(self._lik(y, X), self.options["floor"])
        logp = gmm_logpdf(X, st.alpha, st.mu, st.S, floor=floor)
        logq = gmm_logpdf(X, a_post, mu_p, S_p, floor=floor)
        w, _ = normalize_log_weights(logl + logp - logq)
        est_s = weighted_mean(w, X)
        P_s = weighted_cov(w, X, est_s)

        # refit the mixture, warm-started at the posterior mixture
        if self.options["em"] == "resample":
            Xr = gather(X, resample(w, st.rng, self.options["resampling"]))
            alpha, mu, S = self._fit(Xr, None, (a_post, mu_p, S_p))
        else:
            alpha, mu, S = self._fit(X, w, (a_post, mu_p, S_p))

        # rejected / missing: keep the predicted mixture, its weights, and its moments
        est_m, P_m = mixture_moments(st.alpha, st.mu, st.S @ np.swapaxes(st.S, -1, -2))
        a1 = accept[:, None]
        return replace(st, alpha=np.where(a1, alpha, st.alpha), mu=np.where(a1[..., None], mu, st.mu),
                       S=np.where(a1[..., None, None], S, st.S), est=np.where(a1, est_s, est_m),
                       P=np.where(a1[..., None], P_s, P_m), resets=resets, inner=None, w=w)

    def compiled_unavailable(self):
        from . import compiled_unscented
        return compiled_unscented.gmsppf_unavailable(self)

    def _run_compiled(self, y, u, horizons, x0, rng, store_covariance):
        from . import compiled_unscented
        return compiled_unscented.run_gmsppf(self, y, u, horizons, x0, rng, store_covariance)
