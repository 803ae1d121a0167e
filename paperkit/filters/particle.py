r"""Generic particle filter: sampling importance resampling (SIR, paper Algorithm 2; ReBEL ``pf.m``).

The posterior is a cloud of N weighted particles :math:`\{x^{(i)}, w^{(i)}\}`. With the transition
prior as proposal (the "bootstrap" filter) one step is

.. math:: x_k^{(i)} = f(x_{k-1}^{(i)}, u_{k-1}) + v^{(i)},\quad v^{(i)} \sim \mathcal N(0, Q),
          \qquad w_k^{(i)} \propto w_{k-1}^{(i)}\,\ell^{(i)},\quad
          \ell^{(i)} = \mathcal N(\nu^{(i)}; 0, R) + 10^{-99},

with the wrapped residual :math:`\nu^{(i)} = y_k - h(x_k^{(i)})` (heading component wrapped). When
the effective sample size :math:`N_{eff} = 1/\sum_i (w^{(i)})^2` falls below ``threshold``·N the
cloud is resampled and the weights reset to 1/N. The estimate is the weighted mean
:math:`\hat x_k = \sum_i w^{(i)} x^{(i)}`, taken after resampling (as ReBEL does).

**The likelihood floor** (ReBEL adds 1e-99; ALGORITHMS.md §7). Weights live in the log domain and the
floor is applied as :math:`\log\ell = \operatorname{logaddexp}(\log\mathcal N, \log 10^{-99})`. A
measurement far from every particle (an outlier metres away) then has ℓ = 1e-99 for *all*
particles, so the normalized weights do not change: the floor is an implicit gate at about 22σ.
``floor=False`` gives the plain log-sum-exp filter, which jumps to the particle nearest the outlier.

**Horizon predictions** :math:`\hat x_{k+h|k}` propagate the cloud h times with the known inputs
and take the weighted mean; ``predict_noise=True`` (default) adds process noise as the time update
does, drawing from the filter's own random stream (so it changes the numbers of later steps: a run
with horizons differs from one without); ``predict_noise=False`` propagates noise-free and leaves
the filtering numbers unchanged.

**With the Improbability Filter** (not in the paper) the gate uses the moment-matched predictive
measurement distribution of the predicted cloud,
:math:`\hat y = \sum_i w^{(i)} h(x^{(i)})`,
:math:`S = \sum_i w^{(i)} (h^{(i)} - \hat y)(h^{(i)} - \hat y)^T + R` (the particles' heading is
continuous, so the deviations are not wrapped; only the innovation is).
The predicted particles already carry the process noise, so :math:`HQH^T` is *not* added again.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .base import Filter, Option
from .linalg import wrap_angle
from .resampling import SCHEMES, effective_sample_size, normalize_log_weights, resample

__all__ = ["PF", "ParticleState", "LOG_FLOOR"]

LOG_FLOOR = float(np.log(1e-99))          # ReBEL's likelihood floor, in the log domain
_LOG2PI = float(np.log(2.0 * np.pi))
_TWO_PI = 2.0 * np.pi


def _is_int(v, lo=1):
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) and v >= lo


def _is_ratio(v):
    return (isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
            and np.isfinite(v) and 0.0 < v <= 1.0)


def _is_bool(v):
    return isinstance(v, (bool, np.bool_))


@dataclass
class ParticleState:
    particles: np.ndarray     # (R, N, n)
    logw: np.ndarray          # (R, N) normalized log-weights
    w: np.ndarray             # (R, N) normalized weights, exp(logw)
    rng: Any                  # BatchRNG, one stream per run
    resets: np.ndarray        # (R,) always 0 (a PF has no covariance to reset)


class GaussianLikelihood:
    """log N(wrap(y − H x); 0, R) for points (..., n), with R's inverse Cholesky precomputed."""

    def __init__(self, model):
        self.H = np.asarray(model.H, float)
        L = np.linalg.cholesky(model.R)
        self.Linv_T = np.linalg.inv(L).T                  # d @ Linv_T = (L⁻¹ d)ᵀ
        self.const = -np.sum(np.log(np.diag(L))) - 0.5 * model.p * _LOG2PI
        self.angles = tuple(model.obs_angles)
        self.HT = self.H.T.copy()

    def __call__(self, y, X):
        """y (R, p), X (R, N, n) -> (R, N)."""
        d = y[:, None, :] - X @ self.HT
        for a in self.angles:                  # wrap to [−π, π] (±π give the same density)
            d[..., a] -= _TWO_PI * np.round(d[..., a] * (1.0 / _TWO_PI))
        z = d @ self.Linv_T
        return self.const - 0.5 * np.einsum("...i,...i->...", z, z)


def apply_floor(logl, floor: bool):
    """ReBEL's ℓ + 1e-99, in the log domain (identity when floor is False)."""
    return np.logaddexp(logl, LOG_FLOOR) if floor else logl


def weighted_mean(w, X):
    """Σ_i w_i X_i for w (R, N), X (R, N, n)."""
    return (w[:, None, :] @ X)[:, 0]


def weighted_cov(w, X, mean=None, angles=()):
    """Σ_i w_i (X_i − m)(X_i − m)ᵀ (R, n, n); the components ``angles`` of the deviations wrapped."""
    m = weighted_mean(w, X) if mean is None else mean
    D = X - m[:, None, :]
    for a in angles:
        D[..., a] = wrap_angle(D[..., a])
    P = np.swapaxes(D * w[..., None], -1, -2) @ D
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def gather(X, idx):
    """X (R, N, ...) reindexed per run by ancestor indices idx (R, N)."""
    R, N = idx.shape
    flat = (idx + X.shape[1] * np.arange(R)[:, None]).ravel()
    return np.take(X.reshape((R * X.shape[1],) + X.shape[2:]), flat, axis=0).reshape((R, N) + X.shape[2:])


def normalized(logw, logw_old, w_old, accept):
    """Normalize log-weights (R, N) where ``accept``; elsewhere keep the old (logw, w) exactly."""
    w, dlog = normalize_log_weights(logw)
    ok = np.isfinite(dlog)[:, None]
    N = logw.shape[1]
    logw = np.where(ok, logw - np.where(ok, dlog[:, None], 0.0), -np.log(N))
    a = accept[:, None]
    return np.where(a, logw, logw_old), np.where(a, w, w_old)


def resample_step(logw, w, arrays, rng, scheme, threshold, accept):
    """Resample ``arrays`` (each (R, N, ...)) where accept & N_eff < threshold·N.

    The resampler is called for every run at every step (the random draws of run r then depend on
    its own stream only, so a batch equals single runs); its result is used where the mask holds.
    Exactly equal weights never trigger a resample (N_eff = N up to rounding).
    """
    R, N = w.shape
    neff = effective_sample_size(w)
    mask = accept & (neff < threshold * N * (1.0 - 1e-9))
    idx = resample(w, rng, scheme)
    if not mask.any():
        return logw, w, arrays, mask
    idx = np.where(mask[:, None], idx, np.arange(N))
    arrays = [gather(a, idx) for a in arrays]
    m = mask[:, None]
    return np.where(m, -np.log(N), logw), np.where(m, 1.0 / N, w), arrays, mask


class PF(Filter):
    """SIR particle filter (paper Algorithm 2).

    Defaults: ``particles=600`` (paper §5); ``resampling="residual"`` (ReBEL's
    ``residualresample``, with a stratified remainder, see :mod:`.resampling`);
    ``resample_threshold=1.0`` (N_eff/N; 1.0 resamples every step as Algorithm 2 does; ReBEL's demos
    use 0.5 or 1); ``floor=True`` (ReBEL's 1e-99 likelihood floor); ``predict_noise=True`` (horizon
    predictions propagate the cloud with process noise, as the filter's own time update).
    """

    name = "pf"
    uses_rng = True
    OPTIONS = {
        "particles": Option(600, _is_int, "an integer >= 1", "number of particles N (paper §5: 600)"),
        "resampling": Option("residual", lambda v: v in SCHEMES, f"one of {SCHEMES}",
                             "resampling scheme (ReBEL: residual)"),
        "resample_threshold": Option(1.0, _is_ratio, "a ratio N_eff/N in (0, 1]",
                                     "resample when N_eff < threshold·N (Algorithm 2: 1.0, every step)"),
        "floor": Option(True, _is_bool, "True or False", "ReBEL's 1e-99 likelihood floor"),
        "predict_noise": Option(True, _is_bool, "True or False",
                                "horizon predictions add process noise (True) or are noise-free"),
    }

    def _configure(self):
        m = self.model
        self.N = int(self.options["particles"])
        self._LqT = np.linalg.cholesky(m.Q).T
        self._L0T = np.linalg.cholesky(m.P0).T
        self._lik = GaussianLikelihood(m)
        self._HT = m.H.T.copy()

    # ---- contract ----------------------------------------------------------------------------
    def initialize(self, x0, rng=None):
        if rng is None:
            raise ValueError(f"{self.name}: initialize needs a BatchRNG (rng=None)")
        R, N = x0.shape[0], self.N
        X = x0[:, None, :] + rng.standard_normal((N, self.model.n)) @ self._L0T
        logw = np.full((R, N), -np.log(N))
        return ParticleState(particles=X, logw=logw, w=np.full((R, N), 1.0 / N), rng=rng,
                             resets=np.zeros(R, int))

    def _propagate(self, X, u, rng, noise=True):
        Xn = self.model.f(X, u[:, None, :])
        if noise:
            Xn += rng.standard_normal(X.shape[1:]) @ self._LqT
        return Xn

    def predict(self, st, u):
        return replace(st, particles=self._propagate(st.particles, u, st.rng))

    def wants_moments(self):
        return False

    def moments(self, st):
        Y = st.particles @ self._HT                               # (R, N, p)
        y_hat = weighted_mean(st.w, Y)
        S = weighted_cov(st.w, Y, y_hat) + self.model.R          # continuous heading: no wrap
        return y_hat, S, None

    def correct(self, st, y, nu, aux, accept):
        logl = apply_floor(self._lik(y, st.particles), self.options["floor"])
        logw = np.where(accept[:, None], st.logw + logl, st.logw)
        logw, w = normalized(logw, st.logw, st.w, accept)
        logw, w, (X,), _ = resample_step(logw, w, [st.particles], st.rng, self.options["resampling"],
                                         self.options["resample_threshold"], accept)
        return replace(st, particles=X, logw=logw, w=w)

    def mean(self, st):
        return weighted_mean(st.w, st.particles)

    def covariance(self, st):
        return weighted_cov(st.w, st.particles)

    def predict_mean_ahead(self, st, inputs):
        noise = self.options["predict_noise"]
        out, X = [], st.particles
        for u in inputs:
            X = self._propagate(X, u, st.rng, noise)
            out.append(weighted_mean(st.w, X))
        return out
