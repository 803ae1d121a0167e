r"""Measurement noise (paper §3.3, eq. MESE, and §4.2): Gaussian plus "instantaneous relocations".

:math:`y_k = h(x_k) + w_k` with :math:`w_k = w^g_k + w^n_k`: the Gaussian part
:math:`w^g_k \sim N(0, R)` on every frame, and with a Bernoulli probability ``outlier_prob`` a
non-Gaussian part that relocates the measurement uniformly over the court, with a heading uniform
in (−π, π]. The measured heading is wrapped to (−π, π], as a vision system reports it.

Every (trajectory, run) has its own stream, spawned from one root seed
(:func:`paperkit.rng.spawn_streams`), so every filter sees the same measurements, and each run's
draws are the same whatever the batch it is simulated in. Each run draws, in this order, K×3
normals, K Bernoulli uniforms and K×3 relocation uniforms, whatever ``outlier_prob`` is: changing
the probability changes which frames are outliers, not the Gaussian noise.
"""

from __future__ import annotations

import numpy as np

from .filters.linalg import wrap_angle
from .params import NoiseParams
from .rng import BatchRNG, spawn_streams

__all__ = ["MEASUREMENT_STREAM", "measurement_seeds", "measure"]

MEASUREMENT_STREAM = 0       # first spawn key of the measurement streams (filters use 1)


def measurement_seeds(seed: int, trajectory: int, runs) -> list[np.random.SeedSequence]:
    """SeedSequences of the measurement streams of ``runs`` (an int or run indices)."""
    idx = range(runs) if np.isscalar(runs) else runs
    return [spawn_streams(seed, MEASUREMENT_STREAM, trajectory, r) for r in idx]


def measure(x_true: np.ndarray, noise: NoiseParams, seeds, x_other=None) -> tuple[np.ndarray, np.ndarray]:
    """Noisy measurements of the pose x_true (R, K, ≥3), one seed per run.

    The outlier model (``noise.outlier_model``) says what an outlier frame reports: ``'uniform'`` a
    pose uniform over the court, heading uniform; ``'local'`` the true pose plus the Gaussian noise
    with the position moved ``outlier_jump`` metres in a uniformly random direction (a misdetection
    near the robot); ``'decoy'`` the pose of another robot ``x_other`` (R, K, ≥3) plus the Gaussian
    noise (confusion with a team-mate). All three use the same draws, so they differ only in what the
    outlier frames show.

    Returns ``(y, outlier)``: y (R, K, 3) with wrapped heading, outlier (R, K) bool.
    """
    x_true = np.asarray(x_true, dtype=float)
    if x_true.ndim != 3 or x_true.shape[-1] < 3:
        raise ValueError(f"x_true: expected shape (runs, steps, n >= 3), got {x_true.shape}")
    Rn, K = x_true.shape[:2]
    seeds = list(seeds)
    if len(seeds) != Rn:
        raise ValueError(f"seeds: expected one per run ({Rn}), got {len(seeds)}")
    rng = BatchRNG(seeds, chunk=7 * K)
    gauss = rng.standard_normal((K, 3)) * np.asarray(noise.sigma_w)
    bern = rng.random(K) < noise.outlier_prob
    reloc = rng.random((K, 3))
    if noise.first_frame_clean:
        bern[:, 0] = False
    if noise.outlier_model == "uniform":
        court = np.asarray(noise.court)
        jump = np.concatenate([(reloc[..., :2] - 0.5) * court, np.pi - 2 * np.pi * reloc[..., 2:]], axis=-1)
    elif noise.outlier_model == "local":
        phi = 2 * np.pi * reloc[..., 0]
        jump = x_true[..., :3] + gauss
        jump[..., 0] += noise.outlier_jump * np.cos(phi)
        jump[..., 1] += noise.outlier_jump * np.sin(phi)
    else:
        if x_other is None or np.shape(x_other)[:2] != (Rn, K):
            raise ValueError(f"x_other: the 'decoy' outlier model needs the other robot's poses ({Rn}, {K}, 3)")
        jump = np.asarray(x_other, dtype=float)[..., :3] + gauss
    y = np.where(bern[..., None], jump, x_true[..., :3] + gauss)
    y[..., 2] = wrap_angle(y[..., 2])
    return y, bern
