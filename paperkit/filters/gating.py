r"""Browning's Improbability Filter (paper §2.3, eqs. IF and MD): a Mahalanobis gate.

After the time update of any filter, the measurement is taken as locally Gaussian around the
predicted measurement :math:`\hat y_k^-` with the filter's own innovation covariance
:math:`S_k = H P_k^- H^T + R` (or its sigma-point equivalent, R included). With the wrapped
innovation :math:`\nu_k = y_k - \hat y_k^-`,

.. math:: d_M = \nu_k^T S_k^{-1} \nu_k ,

and the measurement is *rejected* when :math:`d_M > \tau`: no update is made, so the covariance
keeps growing through the time update until measurements become likely again. Under the Gaussian
hypothesis :math:`d_M \sim \chi^2_p`, so :math:`\tau` is set from a quantile; the paper tuned it
"empirically" and does not give it (see :mod:`paperkit.params`).

**Automatic gate** (``gate_threshold="auto"``, :class:`AutoGate`). Each run learns its own τ from
its own d_M values, online, as a two-component mixture (eq. MIX): inliers :math:`d_M \sim s\,\chi^2_p`
(s = 1 for a consistent filter; learned, because a filter with a cautious Q has s < 1), outliers
(relocations, jumps, confusions) a broad component :math:`d_M \sim \kappa\,\chi^2_p`, κ > s, with
outlier weight π. The posterior odds of "outlier" are

.. math:: \log\frac{r}{1-r} = \log\frac{\pi}{1-\pi} - \frac p2\log\frac\kappa s
          + \frac{d_M}{2}\Bigl(\frac1s - \frac1\kappa\Bigr),

so "reject where r > 1/2" is the gate :math:`d_M > \tau` with (eq. AUTO)

.. math:: \tau(\pi, s, \kappa) = \frac{p\log(\kappa/s) - 2\log\frac{\pi}{1-\pi}}{1/s - 1/\kappa}.

Every frame decides with the current (π, s, κ), then adds its responsibility r to the sufficient
statistics (online EM: one E-step per frame, never revisited): :math:`\pi = N_o/(N_i + N_o)`,
:math:`s = \sum (1-r)\,d_M / (p\,N_i)`, :math:`\kappa = \sum r\,d_M / (p\,N_o)`, from a weak prior
(:data:`AUTO_PRIOR`: 100 inlier frames at s = 1, one outlier frame at κ = 20). Nothing about the
true outlier rate or the truth enters.

**Robust update** (``robust_update``; no threshold). The measurement update with R replaced by
:math:`R/w` for a per-run weight w ∈ (0, 1] (:func:`robust_weight`): ``"huber"`` takes
:math:`w = \min(1, c/\sqrt{d_M})` with :math:`c^2 = \chi^2_p(0.95)` (Huber's M-estimator on the
Mahalanobis distance, eq. HUB); ``"student-t"`` models the measurement noise as Student-t with ν
degrees of freedom (``robust_dof``) and iterates the variational-Bayes update (eq. STU)

.. math:: w \leftarrow \frac{\nu + p}{\nu + \operatorname{tr}\bigl(R^{-1}[e e^T + H P H^T]\bigr)},
          \qquad e = y - H\hat x,

with :math:`\hat x, P` the posterior of the update with :math:`R/w` (:data:`STUDENT_ITERATIONS`
times from w = 1). Because the noise is additive and independent of the state, :math:`R/w` changes
only the innovation covariance: :math:`S_w = S + (1/w - 1)R`, the cross-covariance and ŷ stay.
Each Gaussian filter's ``moments(state, r_scale=1/w)`` returns its update with R/w in its own form
(covariance or square-root factor).

Both options run on NumPy: the compiled kernels implement the fixed τ only, so a filter built with
either resolves ``backend='auto'`` to NumPy (and refuses ``backend='numba'``).
"""

from __future__ import annotations

import numpy as np

from ..params import chi2_quantile
from ..validation import fail, is_real
from .linalg import mahalanobis_sq   # νᵀ S⁻¹ ν, the gate's d_M

__all__ = ["DEFAULT_GATE_PROBABILITY", "AUTO", "AUTO_PRIOR", "ROBUST_UPDATES", "STUDENT_DOF", "STUDENT_ITERATIONS",
           "AutoGate", "auto_threshold", "gate_threshold", "huber_constant", "mahalanobis_sq", "robust_weight",
           "student_weight"]

DEFAULT_GATE_PROBABILITY = 0.999
AUTO = "auto"
#: the automatic gate's prior, as pseudo-frames: inliers (at scale s = 1), outliers at scale κ
AUTO_PRIOR = dict(inliers=100.0, outliers=1.0, scale=20.0)
AUTO_MIN_RATIO = 2.0        # κ ≥ 2 s: the broad component stays broader than the inliers'
AUTO_S_BOUNDS = (0.25, 4.0)   # s stays near a consistent filter's 1 (a lock-out must not teach s)
ROBUST_UPDATES = (None, "huber", "student-t")
HUBER_PROBABILITY = 0.95    # c² = χ²_p(0.95): Huber's weight is 1 for 95% of consistent innovations
STUDENT_DOF = 4.0           # ν of the Student-t update unless robust_dof says otherwise
STUDENT_ITERATIONS = 5      # variational-Bayes passes of the Student-t update (from w = 1)


def gate_threshold(p: int, probability: float | None = None, threshold: float | str | None = None):
    """τ: an explicit ``threshold`` > 0, or the χ²_p quantile of ``probability`` in (0, 1), or
    ``"auto"`` (returned as is: the run learns τ per run, :class:`AutoGate`)."""
    if isinstance(threshold, str) and threshold == AUTO:
        if probability is not None:
            fail("gate_probability", probability, "None with gate_threshold='auto' (the gate learns its τ)")
        return AUTO
    if threshold is not None:
        if not (is_real(threshold) and threshold > 0):
            fail("gate_threshold", threshold, "a number > 0 or 'auto'")
        return float(threshold)
    probability = DEFAULT_GATE_PROBABILITY if probability is None else probability
    if not (is_real(probability) and 0.0 < probability < 1.0):
        fail("gate_probability", probability, "a probability in (0, 1)")
    return chi2_quantile(probability, p)


def auto_threshold(pi, kappa, p: int, s=1.0):
    """τ(π, s, κ) of eq. AUTO: where the outlier posterior of the sχ²_p / κχ²_p mixture is one half."""
    pi, kappa, s = np.asarray(pi, float), np.asarray(kappa, float), np.asarray(s, float)
    return (p * np.log(kappa / s) - 2.0 * (np.log(pi) - np.log1p(-pi))) / (1.0 / s - 1.0 / kappa)


class AutoGate:
    """The automatic gate of R runs: per-run mixture statistics (eq. MIX), τ (eq. AUTO), online EM.

    ``threshold()`` is τ (R,) for the frame about to be decided; ``observe(d2, measured)`` adds the
    frame's d_M (R,) of the runs that have a measurement. ``prior`` overrides :data:`AUTO_PRIOR`.
    """

    def __init__(self, runs: int, p: int, prior: dict | None = None):
        pr = {**AUTO_PRIOR, **(prior or {})}
        self.p = int(p)
        self.n_in = np.full(runs, float(pr["inliers"]))
        self.n_out = np.full(runs, float(pr["outliers"]))
        self.t_out = self.n_out * self.p * float(pr["scale"])       # Σ r d_M
        self.t_in = self.n_in * self.p                               # Σ (1 − r) d_M, prior at s = 1

    @property
    def pi(self) -> np.ndarray:
        return self.n_out / (self.n_in + self.n_out)

    @property
    def s(self) -> np.ndarray:
        return np.clip(self.t_in / (self.p * self.n_in), *AUTO_S_BOUNDS)

    @property
    def kappa(self) -> np.ndarray:
        return np.maximum(self.t_out / (self.p * self.n_out), AUTO_MIN_RATIO * self.s)

    def threshold(self) -> np.ndarray:
        return auto_threshold(self.pi, self.kappa, self.p, self.s)

    def posterior(self, d2) -> np.ndarray:
        """r: the outlier posterior of each d_M under the current (π, s, κ)."""
        pi, kappa, s = self.pi, self.kappa, self.s
        logit = (np.log(pi) - np.log1p(-pi) - 0.5 * self.p * np.log(kappa / s)
                 + 0.5 * np.asarray(d2, float) * (1.0 / s - 1.0 / kappa))
        return 0.5 * (1.0 + np.tanh(0.5 * np.clip(logit, -700, 700)))     # the logistic, overflow-free

    def observe(self, d2, measured=None) -> None:
        d2 = np.asarray(d2, float)
        use = np.isfinite(d2) if measured is None else (measured & np.isfinite(d2))
        r = np.where(use, self.posterior(np.where(use, d2, 0.0)), 0.0)
        self.n_out += r
        self.n_in += np.where(use, 1.0 - r, 0.0)
        self.t_out += r * np.where(use, d2, 0.0)
        self.t_in += (1.0 - r) * np.where(use, d2, 0.0)


def huber_constant(p: int) -> float:
    """c of the Huber weight (eq. HUB): c² = χ²_p(0.95)."""
    return float(np.sqrt(chi2_quantile(HUBER_PROBABILITY, p)))


def robust_weight(d2, p: int) -> np.ndarray:
    """Huber's weight w = min(1, c/√d_M) (R,) on R (eq. HUB)."""
    d = np.sqrt(np.maximum(np.asarray(d2, float), 0.0))
    c = huber_constant(p)
    return np.where(d > c, c / np.where(d > c, d, 1.0), 1.0)


def student_weight(e, HPHt, R_inv, dof: float) -> np.ndarray:
    """The Student-t variational weight (eq. STU): (ν+p)/(ν + tr(R⁻¹[e eᵀ + H P Hᵀ])) (R,)."""
    p = e.shape[-1]
    tr = np.einsum("...i,ij,...j->...", e, R_inv, e) + np.einsum("ij,...ji->...", R_inv, HPHt)
    return (dof + p) / (dof + tr)
