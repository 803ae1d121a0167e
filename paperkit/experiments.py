"""The filter notebooks' small experiments (02–04): each runs library code and returns its numbers.

Nothing here plots or formats: the tables and figures of these results are in
:mod:`paperkit.presentation.tables_filters` and :mod:`paperkit.presentation.plots_filters`. None of
it is used by the study (:mod:`paperkit.study`), so it is left out of the study's code hash.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .filters import make_filter
from .filters.particle import GaussianLikelihood, apply_floor, weighted_mean
from .filters.resampling import SCHEMES, normalize_log_weights, resample
from .filters.sigma_points import CentralDifference, ScaledUnscented
from .model import omni_robot
from .params import NoiseParams
from .rng import BatchRNG, spawn_streams

__all__ = ["HORIZONS", "run_configs", "gate_sweep", "PointSetMoments", "point_set_moments",
           "offspring_counts", "offspring_variance", "FloorCases", "floor_cases"]

HORIZONS = (1, 4, 8)


def run_configs(model, y, u, configs, gates=(False,), horizons=HORIZONS, **run_kw) -> dict:
    """Run every ``(label, name, options)`` of ``configs`` with each gate flag of ``gates`` on the same
    data; returns {(label, gate): FilterResult}."""
    return {(label, gate): make_filter(name, model, gate=gate, **opts).run(y, u, horizons=horizons, **run_kw)
            for label, name, opts in configs for gate in gates}


def gate_sweep(sim, quantiles, q_modes=("literal", "rate_T2"), horizons=HORIZONS) -> dict:
    """The EKF with the IF on ``sim`` for every reading of Q and gate quantile: {(q_mode, quantile): FilterResult}."""
    out = {}
    for q_mode in q_modes:
        m = omni_robot(noise=NoiseParams(q_mode=q_mode))
        for q in quantiles:
            out[(q_mode, q)] = make_filter("ekf", m, gate=True, gate_probability=q).run(sim.y, sim.u, horizons=horizons)
    return out


# ---- notebook 03: point sets on a nonlinear map ------------------------------------------------------
@dataclass
class PointSetMoments:
    """Moments of y = g(z), z ~ N(mean, cov), from a Monte Carlo cloud and from each point set."""

    Z_mc: np.ndarray                 # (samples, 2) draws of z
    Y_mc: np.ndarray                 # their images
    mc_mean: np.ndarray
    mc_cov: np.ndarray
    points: dict                     # name -> (Z (P, 2) points, Y (P, 2) images)
    estimates: dict                  # name -> (mean, covariance) of y


def point_set_moments(g, jacobian, mean, cov, samples: int, seed: int = 0) -> PointSetMoments:
    """Push N(mean, cov) through ``g`` with the scaled unscented sets (ReBEL's α = 1, β = 2, κ = 0, and
    κ = 1), the central-difference set (h = √3) with its first-order (DD1) and second-order (CDKF, DD2)
    covariances, and the linearization g(mean), J P Jᵀ (``jacobian(mean)``); and with ``samples``
    Monte Carlo draws from ``np.random.default_rng(seed)``."""
    mean, cov = np.asarray(mean, float), np.asarray(cov, float)
    S = np.linalg.cholesky(cov)
    Z_mc = mean + np.random.default_rng(seed).standard_normal((samples, len(mean))) @ S.T
    Y_mc = g(Z_mc)
    ut, ut3, cd = ScaledUnscented(1.0, 2.0, 0.0), ScaledUnscented(1.0, 2.0, 1.0), CentralDifference()
    Zu, Zu3, Zc = ut.points(mean, S), ut3.points(mean, S), cd.points(mean, S)
    Yu, Yu3, Yc = g(Zu), g(Zu3), g(Zc)
    est = {}
    for name, sp, Y in (("UT α=1, β=2, κ=0", ut, Yu), ("UT α=1, β=2, κ=1", ut3, Yu3)):
        m = sp.mean(Y)
        est[name] = (m, sp.covariance(Y - m))
    A, B = cd.deviation_factors(Yc)
    est["CD h=√3 (CDKF, DD2)"] = (cd.mean(Yc), A @ A.T + B @ B.T)
    est["DD1 (first order)"] = (g(mean), A @ A.T)
    J = jacobian(mean)
    est["linearization (EKF)"] = (g(mean), J @ cov @ J.T)
    return PointSetMoments(Z_mc, Y_mc, Y_mc.mean(0), np.cov(Y_mc.T),
                           {"UT (κ=0)": (Zu, Yu), "CD (h=√3)": (Zc, Yc)}, est)


# ---- notebook 04: resampling and the likelihood floor --------------------------------------------
def offspring_counts(w, reps: int, seed: int = 0, schemes=SCHEMES) -> dict:
    """Offspring counts of the particles of fixed weights ``w`` (N,) over ``reps`` repetitions (one
    batch run each; scheme j uses the streams (seed, 90 + j, r)): {scheme: (reps, N) counts}."""
    w = np.asarray(w, float)
    N = len(w)
    W = np.broadcast_to(w, (reps, N))
    counts = {}
    for j, scheme in enumerate(schemes):
        rng = BatchRNG([spawn_streams(seed, 90 + j, r) for r in range(reps)], chunk=64)
        idx = resample(W, rng, scheme)
        counts[scheme] = (idx[:, :, None] == np.arange(N)).sum(axis=1)
    return counts


def offspring_variance(w, scheme: str):
    """Var c_i of the offspring counts in theory, (N,): multinomial N w_i (1 − w_i); residual with a
    multinomial remainder N_r r_i (1 − r_i); None for the schemes without a simple formula."""
    w = np.asarray(w, float)
    N = len(w)
    if scheme == "multinomial":
        return N * w * (1 - w)
    if scheme == "residual_multinomial":
        n_res = N - np.floor(N * w).sum()
        r = (N * w - np.floor(N * w)) / n_res
        return n_res * r * (1 - r)
    return None


@dataclass
class FloorCases:
    """The PF's weights at an inlier frame and at a far relocation, with and without the 1e-99 floor."""

    run: int                          # the run of the relocation
    frame: int                        # the frame of the relocation
    cases: dict                       # label -> (particles (N, n), weights (N,), estimate (n,), best log-lik, frame)


def floor_cases(model, sim, particles: int, seed: int = 0, distance: float = 0.5) -> FloorCases:
    """Step the library's PF (the calls Filter.run makes) to the first relocation farther than
    ``distance`` [m] from the robot (frame ≥ 2; any relocation when there is none so far), and weigh the
    frame before it (an inlier) and that frame with the floor, and that frame without it."""
    far = sim.outlier & (np.linalg.norm(sim.y[..., :2] - sim.x_true[..., :2], axis=-1) > distance)
    far[:, :2] = False
    if not far.any():
        far = sim.outlier.copy()
        far[:, :2] = False
    if not far.any():
        raise ValueError("floor_cases: the simulation has no relocation after frame 1")
    r_out = int(np.unravel_index(np.argmax(far.T.ravel()), far.T.shape)[1])   # the earliest frame's run
    k_out = int(np.argmax(far[r_out]))
    runs = sim.y.shape[0]
    pf = make_filter("pf", model, particles=particles)
    st = pf.initialize(model.x0(sim.y[:, 0]), BatchRNG([spawn_streams(seed, 1, r) for r in range(runs)]))
    accept = np.ones(runs, bool)
    for k in range(1, k_out + 1):
        st = pf.predict(st, np.broadcast_to(sim.u[k - 1], (runs, sim.u.shape[-1])))
        if k == k_out - 1:
            before = st
        if k < k_out:
            st = pf.correct(st, sim.y[:, k], None, None, accept)
    lik = GaussianLikelihood(model)
    cases = {}
    for label, state, k, floor in ((f"frame {k_out - 1} (inlier), floor on", before, k_out - 1, True),
                                   (f"frame {k_out} (outlier), floor on", st, k_out, True),
                                   (f"frame {k_out} (outlier), floor off", st, k_out, False)):
        logl = lik(sim.y[:, k], state.particles)
        w, _ = normalize_log_weights(state.logw + apply_floor(logl, floor))
        cases[label] = (state.particles[r_out], w[r_out], weighted_mean(w, state.particles)[r_out],
                        logl[r_out].max(), k)
    return FloorCases(r_out, k_out, cases)
