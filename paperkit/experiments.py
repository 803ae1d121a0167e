"""The filter notebooks' small experiments (02–04): each runs library code and returns its numbers.

Nothing here plots or formats: the tables and figures of these results are in
:mod:`paperkit.presentation.tables_filters`, :mod:`paperkit.presentation.plots_filters` and
:mod:`paperkit.presentation.plots_sppf`. None of it is used by the study (:mod:`paperkit.study`;
the SPPF's experiments read its data, settings and streams), so it is left out of the study's code hash.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import metrics, study
from .filters import make_filter
from .filters.bank import mixture_moments
from .filters.linalg import wrap_components
from .filters.particle import GaussianLikelihood, apply_floor, weighted_mean
from .filters.resampling import SCHEMES, normalize_log_weights, resample
from .filters.sigma_points import CentralDifference, ScaledUnscented
from .model import omni_robot
from .params import NoiseParams
from .rng import BatchRNG, spawn_streams
from .validation import fail, is_bool, is_int

__all__ = ["HORIZONS", "WARM_STREAM", "warmed_run", "run_configs", "gate_sweep", "PointSetMoments", "point_set_moments",
           "offspring_counts", "offspring_variance", "FloorCases", "floor_cases",
           "SPPFData", "sppf_data", "weight_statistics", "optimal_proposal_cov", "SPPFDiagnostics",
           "sppf_diagnostics", "nis_decomposition", "diagnostics_summary", "ParticleSweep", "sweep_runs", "sppf_particle_sweep"]

HORIZONS = (1, 4, 8)


#: the key of the untimed warm-up runs' stream, spawn_streams(0, WARM_STREAM): no run draws from it
#: (run() gives run r of a seed spawn_streams(seed, 1, r), the study spawn_streams(seed, FILTER_STREAM, …))
WARM_STREAM = 10**6


def warmed_run(flt, y, u, horizons=HORIZONS, **run_kw):
    """``flt.run(y, u, horizons=horizons, **run_kw)`` after an untimed run of ``flt`` on the first frames of
    the first run (and its x0), on a stream of its own: a compiled kernel's first call in a process loads
    it from numba's cache (0.1–0.2 s, more than a batched EKF run of a notebook), which the result's
    ``elapsed``, the notebooks' cost columns, must not count. The arguments are checked as run()'s,
    before either run."""
    yc, uc, hs, x0 = flt._check_inputs(y, u, horizons, run_kw.get("x0"))
    k = min(yc.shape[1], max(hs, default=0) + 2)
    warm = {key: v for key, v in run_kw.items() if key not in ("rng", "x0")}
    flt.run(yc[:1, :k], uc[:1, :k], horizons=hs, x0=None if x0 is None else x0[:1],
            rng=BatchRNG([spawn_streams(0, WARM_STREAM)]) if flt.uses_rng else None, **warm)
    return flt.run(y, u, horizons=horizons, **run_kw)


def run_configs(model, y, u, configs, gates=(False,), horizons=HORIZONS, **run_kw) -> dict:
    """Run every ``(label, name, options)`` of ``configs`` with each gate flag of ``gates`` on the same
    data (each after an untimed warm-up, :func:`warmed_run`); returns {(label, gate): FilterResult}."""
    return {(label, gate): warmed_run(make_filter(name, model, gate=gate, **opts), y, u, horizons, **run_kw)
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


# ---- notebook 04 §7: why the SPPF trails the SR-UKF ------------------------------------------------
@dataclass
class SPPFData:
    """The study's measurements for the SPPF experiments: the first ``sppf_runs`` runs of every
    trajectory of the profile, ``sppf_steps`` frames each, stacked trajectory by trajectory."""

    settings: Any                    # the study's Settings with those runs and frames
    model: Any
    y: np.ndarray                    # (R, K, p)
    u: np.ndarray                    # (R, K, m)
    x_true: np.ndarray               # (R, K, n)
    outlier: np.ndarray              # (R, K) bool

    def rng(self, name: str = "sppf"):
        """The study's streams of filter ``name`` for these runs."""
        return study.filter_rng(self.settings, name)

    def first(self, runs: int) -> "SPPFData":
        """The same data with the first ``runs`` runs of every trajectory (the study's measurements and
        streams of those runs: a run's numbers do not depend on how many runs there are)."""
        return _sppf_data(dataclasses.replace(self.settings, runs=int(runs)))

    def rows_of(self, runs: int) -> np.ndarray:
        """The rows of these data that :meth:`first` (``runs``) holds, in its order."""
        T, R0 = len(self.settings.trajectories), self.settings.runs
        return (np.arange(T)[:, None] * R0 + np.arange(runs)[None, :]).ravel()


def sppf_data(profile: str) -> SPPFData:
    """:class:`SPPFData` of ``profile`` (sizes from ``study.PROFILES``: ``sppf_runs``, ``sppf_steps``)."""
    if profile not in study.PROFILES:
        fail("profile", profile, f"one of {', '.join(study.PROFILES)}")
    sizes = study.PROFILES[profile]
    return _sppf_data(study.settings_for(profile, runs=sizes["sppf_runs"], steps=sizes["sppf_steps"]))


def _sppf_data(s) -> SPPFData:
    model, y, u, x_true, outlier = study.stacked_data(s)
    return SPPFData(s, model, y, u, x_true, outlier)


def weight_statistics(logw) -> tuple:
    """(N_eff, σ_log w) of normalized log-weights (..., N): the effective sample size
    N_eff = 1/Σ_i w_i² (eq. ESS) and the standard deviation of the log-weights over the particles."""
    logw = np.asarray(logw, dtype=float)
    w = np.exp(logw)
    return 1.0 / np.sum(w * w, axis=-1), logw.std(axis=-1)


def optimal_proposal_cov(model) -> np.ndarray:
    """Σ_opt = (Q⁻¹ + Hᵀ R⁻¹ H)⁻¹: the covariance of the locally optimal proposal p(x_k | x_(k−1), y_k)
    for the Gaussian transition and the linear measurement (the same for every particle)."""
    Qi, Ri = np.linalg.inv(model.Q), np.linalg.inv(model.R)
    return np.linalg.inv(Qi + model.H.T @ Ri @ model.H)


@dataclass
class SPPFDiagnostics:
    """Per run and frame (R, K) of one SPPF run; frame 0 (the initialization) and, for the weight
    read-outs, the frames the gate rejected are NaN."""

    particles: int
    gate: bool
    neff: np.ndarray                 # N_eff of the weights before resampling
    logw_sd: np.ndarray              # σ of the normalized log-weights over the particles
    term_sd: dict                    # "loglik", "logprior", "logq" -> σ over the particles of that term
    var_ratio: np.ndarray            # (R, K, n) median over particles of diag(Σ_i) / diag(Σ_opt)
    accepted: np.ndarray             # (R, K) bool: the measurement was used (frame 0: False)
    nis: np.ndarray                  # νᵀ S⁻¹ ν with the bank's S (every frame but 0)
    nu: np.ndarray                   # (R, K, p) the innovation y − ŷ
    S: np.ndarray                    # (R, K, p, p) the bank's S
    S_within: np.ndarray             # (R, K, p, p) its part Σ_i w_i S_y,i S_y,iᵀ (the members' own)
    d: np.ndarray                    # (R, K, p) H x_true − ŷ: the error of the predicted measurement
    err: np.ndarray                  # (R, K, n) the estimate's error x̂ − x_true (heading wrapped)
    P_sample: np.ndarray             # (R, K, n, n) the weighted spread of the proposal draws (the filter's P)
    P_bank: np.ndarray               # (R, K, n, n) the resampled bank's covariance Σ w (x xᵀ + S Sᵀ) − x̂ x̂ᵀ
    x: np.ndarray                    # (R, K, n) the estimates (those of run())


def sppf_diagnostics(data: SPPFData, particles: int, gate: bool = True) -> SPPFDiagnostics:
    """Step the library's SPPF with N = ``particles`` (NumPy; the calls :meth:`Filter.advance` makes,
    with the study's streams and gate) through ``data`` and read, every frame, the weights before
    resampling (``SPPFState.proposal``), the bank's S and the errors."""
    if not is_int(particles):
        fail("particles", particles, "an integer >= 1")
    y, u, xt = data.y, data.u, data.x_true
    model, s = data.model, data.settings
    R, K, p = y.shape
    n = model.n
    flt = make_filter("sppf", model, gate=gate, gate_probability=s.gate_probability if gate else None,
                      backend="numpy", particles=particles)
    d_opt = np.diag(optimal_proposal_cov(model))
    nan = np.full((R, K), np.nan)
    out = dict(neff=nan.copy(), logw_sd=nan.copy(), var_ratio=np.full((R, K, n), np.nan),
               accepted=np.zeros((R, K), bool), nis=nan.copy(), nu=np.full((R, K, p), np.nan),
               S=np.full((R, K, p, p), np.nan), S_within=np.full((R, K, p, p), np.nan),
               d=np.full((R, K, p), np.nan), err=np.full((R, K, n), np.nan),
               P_sample=np.full((R, K, n, n), np.nan), P_bank=np.full((R, K, n, n), np.nan),
               x=np.full((R, K, n), np.nan))
    terms = {t: nan.copy() for t in ("loglik", "logprior", "logq")}
    st = flt.initialize(model.x0(y[:, 0]), data.rng())
    out["x"][:, 0] = flt.mean(st)
    for k in range(1, K):
        st = flt.predict(st, u[:, k - 1])
        y_hat, S, aux = flt.moments(st)
        nu = wrap_components(y[:, k] - y_hat, model.obs_angles)
        d2 = flt.innovation_distance(nu, S, aux)
        accept = d2 <= flt.threshold if gate else np.ones(R, bool)
        Sy = aux[1][1].reshape(R, -1, p, p)
        S_within = np.einsum("rn,rnij->rij", st.w, Sy @ np.swapaxes(Sy, -1, -2))
        st = flt.correct(st, y[:, k], nu, aux, accept)
        prop = st.proposal
        neff, sd = weight_statistics(prop["logw"])
        a = accept
        out["neff"][a, k], out["logw_sd"][a, k] = neff[a], sd[a]
        for t in terms:
            terms[t][a, k] = prop[t][a].std(axis=-1)
        var = np.diagonal(prop["S"] @ np.swapaxes(prop["S"], -1, -2), axis1=-2, axis2=-1)
        out["var_ratio"][a, k] = np.median(var / d_opt, axis=1)[a]
        out["accepted"][:, k], out["nis"][:, k], out["nu"][:, k] = accept, d2, nu
        out["S"][:, k], out["S_within"][:, k] = S, S_within
        out["d"][:, k] = wrap_components(xt[:, k] @ model.H.T - y_hat, model.obs_angles)
        est = flt.mean(st)
        out["x"][:, k] = est
        out["err"][:, k] = wrap_components(est - xt[:, k], model.state_angles)
        out["P_sample"][:, k] = flt.covariance(st)
        out["P_bank"][:, k] = mixture_moments(st.w, st.x, st.S @ np.swapaxes(st.S, -1, -2))[1]
    return SPPFDiagnostics(particles=flt.N, gate=gate, term_sd=terms, **out)


def nis_decomposition(nu, S, S_within, d, R, mask) -> dict:
    """What the gate's NIS is made of, over the frames ``mask`` (R, K): ν (…, p), the bank's S and its
    within-member part (…, p, p), the predicted measurement's error d = H x_true − ŷ (…, p), the
    measurement noise R (p, p). Returns the mean NIS (3 for a consistent filter of the pose), the
    empirical innovation covariance C = mean ννᵀ, the mean S and its parts (within, between = S −
    within), what the bank claims for the predicted measurement (mean S − R) against its actual error
    covariance D = mean ddᵀ, and the NIS that the mean S and that R + D would give, tr(S̄⁻¹C) and
    tr((R + D)⁻¹C) (the second ≈ p when the innovations are the measurement noise plus that error)."""
    m = np.asarray(mask, bool)
    nu, S, S_within, d = (np.asarray(a, float)[m] for a in (nu, S, S_within, d))
    R = np.asarray(R, float)
    if not len(nu):
        raise ValueError("mask: selects no frame (expected at least one accepted frame)")
    nis = np.einsum("ki,ki->k", nu, np.linalg.solve(S, nu[..., None])[..., 0])
    C = nu.T @ nu / len(nu)
    S_mean, W = S.mean(axis=0), S_within.mean(axis=0)
    D = d.T @ d / len(d)
    return {"nis": float(nis.mean()), "frames": int(len(nu)), "C": C, "S": S_mean, "S_within": W,
            "S_between": S_mean - W, "claimed": S_mean - R, "D": D,
            "nis_mean_S": float(np.trace(np.linalg.solve(S_mean, C))),
            "nis_actual": float(np.trace(np.linalg.solve(R + D, C)))}


def diagnostics_summary(diag: SPPFDiagnostics, mask) -> dict:
    """The numbers of :class:`SPPFDiagnostics` over the frames ``mask`` (R, K) (e.g. the accepted
    inliers): N_eff (median, quartiles, mean share of N), the median σ of the log-weights and of each
    of its terms, the median proposal/optimal variance ratio per state, and the estimate's RMS error
    per state against the square roots of the mean diagonal of the bank's covariance after
    resampling and of the weighted spread of the proposal draws (the filter's P)."""
    m = np.asarray(mask, bool)
    if not m.any():
        raise ValueError("mask: selects no frame (expected at least one accepted frame)")
    neff = diag.neff[m]
    return {"N": diag.particles, "frames": int(m.sum()),
            "neff_median": float(np.median(neff)), "neff_quartiles": tuple(np.percentile(neff, [25, 75])),
            "neff_share": float(np.mean(neff) / diag.particles),
            "logw_sd": float(np.median(diag.logw_sd[m])),
            "term_sd": {t: float(np.median(v[m])) for t, v in diag.term_sd.items()},
            "var_ratio": np.median(diag.var_ratio[m], axis=0),
            "err_rms": np.sqrt(np.mean(diag.err[m] ** 2, axis=0)),
            "bank_sd": np.sqrt(np.mean(np.diagonal(diag.P_bank[m], axis1=-2, axis2=-1), axis=0)),
            "sample_sd": np.sqrt(np.mean(np.diagonal(diag.P_sample[m], axis1=-2, axis2=-1), axis=0))}


@dataclass
class ParticleSweep:
    """Position RMSE per run of the SPPF for each number of particles N, and of its SR-UKF (the
    limit N → ∞ on this nearly linear, Gaussian model) on the same runs."""

    particles: tuple
    gates: tuple
    horizons: tuple
    rows: dict                       # N -> the rows of the data it ran on (the SR-UKF row of each of its runs)
    rmse: dict                       # (gate, N) -> {h: (runs,) position RMSE [m]}
    nis: dict                        # (gate, N) -> mean NIS of the accepted frames
    inliers_rejected: dict           # (gate, N) -> share of the inliers the gate rejected
    limit: dict                      # gate -> {h: (R,) the SR-UKF's position RMSE on every run}
    limit_nis: dict                  # gate -> the SR-UKF's mean accepted NIS


def sweep_runs(particles: int, runs: int, trajectories: int, frames: int, budget: int) -> int:
    """Runs per trajectory for N particles within ``budget`` particle-frames (N · runs · trajectories ·
    frames), at least 1 and at most ``runs``."""
    return int(min(runs, max(1, budget // (particles * trajectories * frames))))


def _sweep_run(s, name: str, gate: bool, options: tuple, horizons: tuple) -> dict:
    """One run of the sweep on the data of settings ``s`` (the study's measurements and streams):
    per-run position RMSE per horizon, the mean accepted NIS, the share of inliers rejected."""
    d = _sppf_data(s)
    flt = make_filter(name, d.model, gate=gate, gate_probability=s.gate_probability if gate else None, **dict(options))
    res = flt.run(d.y, d.u, horizons=horizons, rng=d.rng(name) if flt.uses_rng else None, store_covariance=False)
    out = {f"pos_{h}": metrics.rmse(res.pred[h], d.x_true, h)[0] for h in horizons}
    out["nis"] = np.array(metrics.accepted_nis(res))
    out["inliers_rejected"] = np.array(float(res.rejected[~d.outlier].mean()))
    return out


def sppf_particle_sweep(data: SPPFData, particles, budget: int, gates=(True, False),
                        horizons=HORIZONS, cache=None, jobs: int | None = None, progress: bool = False) -> ParticleSweep:
    """Run the SPPF with each N of ``particles`` (the study's streams and gate; ``run``, so either
    backend) on the first :func:`sweep_runs` runs of every trajectory, and the SR-UKF on every run,
    with and without the IF. Each run is one task of the study's engine (``jobs`` processes, default
    one per core), stored in the study's ``cache`` as it ends: a rerun loads it. The tasks rebuild
    their data from ``data.settings`` (the study's measurements and streams, as :func:`sppf_data` and
    :meth:`SPPFData.first` make them): an :class:`SPPFData` whose arrays were changed by hand is not
    what they run on."""
    particles = tuple(particles)
    if not particles or not all(is_int(N) for N in particles):
        fail("particles", particles, "a non-empty sequence of integers >= 1")
    if not is_int(budget):
        fail("budget", budget, "an integer >= 1 (particle-frames per N)")
    if not gates or not all(is_bool(g) for g in gates):
        fail("gates", gates, "a non-empty sequence of True/False")
    cache = study.check_cache(cache)
    s = data.settings
    T, K = len(s.trajectories), data.y.shape[1]
    runs = {N: sweep_runs(N, s.runs, T, K - 1, budget) for N in particles}
    # (what, settings it runs on, filter, gate, options), the costliest first
    jobs_ = [(("sppf", gate, int(N)), dataclasses.replace(s, runs=runs[N]), "sppf", gate, (("particles", int(N)),))
             for N in sorted(particles, key=lambda N: -N * runs[N]) for gate in gates]
    jobs_ += [(("srukf", gate, None), s, "srukf", gate, ()) for gate in gates]
    items = []
    for i, (what, sk, name, gate, opts) in enumerate(jobs_):
        key = study.work_key(sk, {"run": repr(what), "horizons": list(horizons)}, "sppf-sweep", __file__)
        path = cache / s.profile / f"sppf-sweep-{name}-{'if' if gate else 'noif'}-{key[:20]}.npz"
        items.append((what, f"sppf-sweep-{i}", (sk, name, gate, opts, tuple(horizons)), path, key))
    cells = study.run_cached(items, _sweep_run, cache, f"sppf sweep[{s.profile}]", jobs=jobs, progress=progress)
    unpack = lambda c: ({h: c[f"pos_{h}"] for h in horizons}, float(c["nis"]), float(c["inliers_rejected"]))  # noqa: E731
    rows, rmse, nis, inl, limit, limit_nis = {}, {}, {}, {}, {}, {}
    for gate in gates:
        limit[gate], limit_nis[gate], _ = unpack(cells["srukf", gate, None])
    for N in particles:
        rows[N] = data.rows_of(runs[N])
        for gate in gates:
            rmse[gate, N], nis[gate, N], inl[gate, N] = unpack(cells["sppf", gate, int(N)])
    return ParticleSweep(tuple(int(N) for N in particles), tuple(gates), tuple(horizons), rows, rmse, nis, inl,
                         limit, limit_nis)
