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

**The likelihood floor** (ReBEL's ``pf.m`` adds 1e-99 to every particle's likelihood). Weights live in the log domain and the
floor is applied as :math:`\log\ell = \operatorname{logaddexp}(\log\mathcal N, \log 10^{-99})`. A
measurement far from every particle (an outlier metres away) then has ℓ = 1e-99 for *all*
particles, so the normalized weights do not change: the floor is an implicit gate at about 22σ.
``floor=False`` gives the plain log-sum-exp filter, which jumps to the particle nearest the outlier.

**Horizon predictions** :math:`\hat x_{k+h|k}` propagate the cloud h times with the known inputs
and take the weighted mean; ``predict_noise=True`` (default) adds process noise as the time update
does, drawing from the filter's own random stream (so it changes the numbers of later steps: a run
with horizons differs from one without); ``predict_noise=False`` propagates noise-free and leaves
the filtering numbers unchanged.

**The NIS and the Improbability Filter** (the gate is not in the paper) use the moment-matched
predictive measurement distribution of the predicted cloud,
:math:`\hat y = \sum_i w^{(i)} h(x^{(i)})`,
:math:`S = \sum_i w^{(i)} (h^{(i)} - \hat y)(h^{(i)} - \hat y)^T + R` (the particles' heading is
continuous, so the deviations are not wrapped; only the innovation is).
The predicted particles already carry the process noise, so :math:`HQH^T` is *not* added again.
These moments draw no random numbers, so computing them on every frame (for ``FilterResult.nis``, with
or without the gate) leaves every estimate unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..validation import is_bool, is_int, is_ratio
from .base import Filter, Option
from .linalg import LOG_2PI, LOG_FLOOR, TWO_PI, symmetrize, wrap_angle
from .resampling import SCHEMES, ancestors_flat, effective_sample_size, normalize_log_weights, resample

__all__ = ["PF", "ParticleState", "LOG_FLOOR"]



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
        self.const = -np.sum(np.log(np.diag(L))) - 0.5 * model.p * LOG_2PI
        self.angles = tuple(model.obs_angles)
        self.HT = self.H.T.copy()

    def __call__(self, y, X):
        """y (R, p), X (R, N, n) -> (R, N)."""
        d = y[:, None, :] - X @ self.HT
        for a in self.angles:
            _wrap_residual(d[..., a])
        z = d @ self.Linv_T
        return self.const - 0.5 * np.einsum("...i,...i->...", z, z)


def _wrap_residual(d):
    """Wrap the residual angles d in place to [−π, π] by the nearest multiple of 2π (±π both
    occur; they give the same density, so the likelihoods need not pick one as wrap_angle does)."""
    d -= TWO_PI * np.round(d * (1.0 / TWO_PI))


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
    return symmetrize(np.swapaxes(D * w[..., None], -1, -2) @ D)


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


def _components(X):
    """Particles (R, N, n) as the component-major array (n, R, N) (a view when X came from the PF)."""
    Xc = X.transpose(2, 0, 1)
    return Xc if Xc.flags.c_contiguous else np.ascontiguousarray(Xc)


def _particles(Xc):
    """The (R, N, n) view of component-major particles (n, R, N)."""
    return Xc.transpose(1, 2, 0)


def _mean_c(w, Xc):
    """Σ_i w_i X_i (R, n) for component-major particles (n, R, N)."""
    return (Xc.transpose(1, 0, 2) @ w[:, :, None])[..., 0]


def _cov_c(w, Xc, m):
    """Σ_i w_i (X_i − m)(X_i − m)ᵀ (R, n, n), symmetrized, for component-major particles."""
    D = Xc - m.T[:, :, None]                                  # (n, R, N)
    Dw = D * w
    return symmetrize(Dw.transpose(1, 0, 2) @ D.transpose(1, 2, 0))


class PF(Filter):
    """SIR particle filter (paper Algorithm 2).

    Defaults: ``particles=600`` (paper §5); ``resampling="residual"`` (ReBEL's
    ``residualresample``, with a stratified remainder, see :mod:`.resampling`);
    ``resample_threshold=1.0`` (N_eff/N; 1.0 resamples every step as Algorithm 2 does; ReBEL's demos
    use 0.5 or 1); ``floor=True`` (ReBEL's 1e-99 likelihood floor); ``predict_noise=True`` (horizon
    predictions propagate the cloud with process noise, as the filter's own time update).

    Internally the cloud is stored component-major, (n, R, N), so every per-component operation
    (f, the noise, the likelihood) runs on contiguous rows; ``state.particles`` is its (R, N, n)
    view.
    """

    name = "pf"
    label = "PF"
    family = "particle"
    stream = 7
    paper_gate = False          # §5: the PF was not run with the IF
    study_options = {'particles': 'particles'}
    cost = 50
    uses_rng = True
    OPTIONS = {
        "particles": Option(600, is_int, "an integer >= 1", "number of particles N (paper §5: 600)"),
        "resampling": Option("residual", lambda v: v in SCHEMES, f"one of {SCHEMES}",
                             "resampling scheme (ReBEL: residual)"),
        "resample_threshold": Option(1.0, is_ratio, "a ratio N_eff/N in (0, 1]",
                                     "resample when N_eff < threshold·N (Algorithm 2: 1.0, every step)"),
        "floor": Option(True, is_bool, "True or False", "ReBEL's 1e-99 likelihood floor"),
        "predict_noise": Option(True, is_bool, "True or False",
                                "horizon predictions add process noise (True) or are noise-free"),
    }

    def _configure(self):
        m = self.model
        self.N = int(self.options["particles"])
        self._LqT = np.linalg.cholesky(m.Q).T
        self._q_diag = np.diag(self._LqT).copy() if np.all(self._LqT == np.diag(np.diag(self._LqT))) else None
        self._L0T = np.linalg.cholesky(m.P0).T
        self._lik = GaussianLikelihood(m)
        self._HT = m.H.T.copy()
        self._f_out = _accepts_out(m.f)
        # y − h(x) per measurement component as Σ_j H_ij x_j over the nonzero H_ij, and
        # z = L⁻¹ d over the nonzero entries of L⁻¹ (L = chol(R)); for the robot both are diagonal
        H = m.H
        self._h_terms = [[(j, float(H[i, j])) for j in np.flatnonzero(H[i])] for i in range(m.p)]
        Linv = self._lik.Linv_T.T
        self._z_terms = [[(k, float(Linv[i, k])) for k in np.flatnonzero(Linv[i])] for i in range(m.p)]

    # ---- contract ----------------------------------------------------------------------------
    def initialize(self, x0, rng=None):
        if rng is None:
            raise ValueError(f"{self.name}: initialize needs a BatchRNG (rng=None)")
        R, N, n = x0.shape[0], self.N, self.model.n
        Xc = np.empty((n, R, N))
        _particles(Xc)[...] = x0[:, None, :] + rng.standard_normal((N, n)) @ self._L0T
        logw = np.full((R, N), -np.log(N))
        return ParticleState(particles=_particles(Xc), logw=logw, w=np.full((R, N), 1.0 / N), rng=rng,
                             resets=np.zeros(R, int))

    def _propagate(self, Xc, u, rng, noise=True):
        """f(X, u) + v for component-major particles; a new (n, R, N) array."""
        out = np.empty(Xc.shape)
        if self._f_out:
            self.model.f(_particles(Xc), u[:, None, :], out=_particles(out))
        else:
            _particles(out)[...] = self.model.f(_particles(Xc), u[:, None, :])
        if noise:
            eps = rng.standard_normal((Xc.shape[2], Xc.shape[0]))          # (R, N, n)
            if self._q_diag is not None:     # diagonal Q: ε_j·σ_j, equal to ε @ chol(Q)ᵀ exactly
                for j, s in enumerate(self._q_diag):
                    out[j] += s * eps[:, :, j]
            else:
                out += (eps @ self._LqT).transpose(2, 0, 1)
        return out

    def predict(self, st, u):
        Xc = _components(st.particles)
        return replace(st, particles=_particles(self._propagate(Xc, u, st.rng)))

    def moments(self, st):
        Y = st.particles @ self._HT                               # (R, N, p)
        y_hat = weighted_mean(st.w, Y)
        S = weighted_cov(st.w, Y, y_hat) + self.model.R          # continuous heading: no wrap
        return y_hat, S, None

    def _log_likelihood(self, y, Xc):
        """log N(wrap(y − H x); 0, R) (R, N) for component-major particles (the class above, fused)."""
        d = []
        for i, terms in enumerate(self._h_terms):
            hx = None
            for j, h in terms:
                t = Xc[j] if h == 1.0 else h * Xc[j]
                hx = t if hx is None else hx + t
            di = y[:, i, None] - hx
            if i in self._lik.angles:
                _wrap_residual(di)
            d.append(di)
        q = None
        for i, terms in enumerate(self._z_terms):
            zi = None
            for k, c in terms:
                t = c * d[k]
                zi = t if zi is None else zi + t
            zi *= zi
            q = zi if q is None else q + zi
        q *= -0.5
        q += self._lik.const
        return q

    def correct(self, st, y, nu, aux, accept):
        Xc = _components(st.particles)
        R, N = st.w.shape
        logl = self._log_likelihood(y, Xc)
        # w_i ∝ w_i⁻ (ℓ_i + 1e-99) normalized directly in the linear domain, shifted by
        # c = max_i log w_i⁻ + max(log ℓ_i, log 1e-99) (so nothing overflows and the largest term is 1)
        a = st.logw + logl
        if self.options["floor"]:
            b = st.logw + LOG_FLOOR
            c = np.maximum(a, b).max(axis=1, keepdims=True)
            c = np.where(np.isfinite(c), c, 0.0)
            e = np.exp(a - c)
            e += np.exp(b - c)
        else:
            c = a.max(axis=1, keepdims=True)
            c = np.where(np.isfinite(c), c, 0.0)
            e = np.exp(a - c)
        s = e.sum(axis=1, keepdims=True)
        alive = s > 0
        w = np.where(alive, e / np.where(alive, s, 1.0), 1.0 / N)
        acc = accept[:, None]
        w = np.where(acc, w, st.w)

        neff = effective_sample_size(w)
        mask = accept & (neff < self.options["resample_threshold"] * N * (1.0 - 1e-9))
        flat = ancestors_flat(w, st.rng, self.options["resampling"], checked=True)   # drawn every step
        if mask.any():
            if not mask.all():
                flat = np.where(np.repeat(mask, N), flat, np.arange(R * N))
            n = Xc.shape[0]
            Xc = np.take(Xc.reshape(n, R * N), flat, axis=1).reshape(n, R, N)
        if mask.all():
            logw = np.full((R, N), -np.log(N))
            w = np.full((R, N), 1.0 / N)
        else:
            # the exact log-weights, only for the runs that keep their (updated) weights
            logw = np.full((R, N), -np.log(N))
            logw[~accept] = st.logw[~accept]
            keep = accept & ~mask
            if keep.any():
                dlog = c[keep] + np.log(np.where(alive[keep], s[keep], 1.0))
                lw = st.logw[keep] + apply_floor(logl[keep], self.options["floor"]) - dlog
                logw[keep] = np.where(alive[keep], lw, -np.log(N))
            w = np.where(mask[:, None], 1.0 / N, w)
        return replace(st, particles=_particles(Xc), logw=logw, w=w)

    def mean(self, st):
        return _mean_c(st.w, _components(st.particles))

    def covariance(self, st):
        Xc = _components(st.particles)
        return _cov_c(st.w, Xc, _mean_c(st.w, Xc))

    def compiled_unavailable(self):
        from . import compiled, compiled_particle
        reason = compiled.supports_model(self.model)
        if reason is None and self.options["resampling"] not in compiled_particle.SCHEMES:
            reason = (f"the kernel resamples with {', '.join(compiled_particle.SCHEMES)} "
                      f"(not resampling={self.options['resampling']!r})")
        return reason

    def _run_compiled(self, y, u, horizons, x0, rng, store_covariance):
        from . import compiled_particle
        return compiled_particle.run(self, y, u, horizons, x0, rng, store_covariance)

    def _advance(self, state, y, u, have, gate_state):
        """One frame (a tracker's, or run()'s loop with held or zero future inputs): in the kernel
        (compiled_particle.advance, one step of run()'s) on the compiled backend, else on NumPy."""
        if self.backend == "numba":
            from . import compiled_particle
            out = compiled_particle.advance(self, state, y, u, have)
            if out is not None:
                return out
        return super()._advance(state, y, u, have, gate_state)

    def predict_mean_ahead(self, st, inputs):
        if self.backend == "numba":
            from . import compiled_particle
            out = compiled_particle.ahead(self, st, inputs)
            if out is not None:
                return out
        noise = self.options["predict_noise"]
        out, Xc = [], _components(st.particles)
        for u in inputs:
            Xc = self._propagate(Xc, u, st.rng, noise)
            out.append(_mean_c(st.w, Xc))
        return out


def _accepts_out(f) -> bool:
    """Whether the transition f takes an ``out=`` keyword (the generated robot functions do)."""
    import inspect
    try:
        return "out" in inspect.signature(f).parameters
    except (TypeError, ValueError):
        return False
