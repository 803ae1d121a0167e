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
"""

from __future__ import annotations

from ..params import chi2_quantile
from ..validation import fail, is_real
from .linalg import mahalanobis_sq   # νᵀ S⁻¹ ν, the gate's d_M

__all__ = ["DEFAULT_GATE_PROBABILITY", "gate_threshold", "mahalanobis_sq"]

DEFAULT_GATE_PROBABILITY = 0.999


def gate_threshold(p: int, probability: float | None = None, threshold: float | None = None) -> float:
    """τ: an explicit ``threshold`` > 0, or the χ²_p quantile of ``probability`` in (0, 1)."""
    if threshold is not None:
        if not (is_real(threshold) and threshold > 0):
            fail("gate_threshold", threshold, "a number > 0")
        return float(threshold)
    probability = DEFAULT_GATE_PROBABILITY if probability is None else probability
    if not (is_real(probability) and 0.0 < probability < 1.0):
        fail("gate_probability", probability, "a probability in (0, 1)")
    return chi2_quantile(probability, p)
