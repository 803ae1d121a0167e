"""The tables of the filter notebooks (02 EKF and IF, 03 sigma-point filters, 04 particle filters).

Each function takes results the library computed (filter results on a simulation, or the
experiments of :mod:`paperkit.experiments`) and returns a list of dicts, one per row, ready for
:func:`paperkit.presentation.report.markdown_table` and ``write_table``. Means ± 95% CIs are printed
with one number of decimals per column (:func:`paperkit.presentation.tables.format_ci_columns`).
"""

from __future__ import annotations

import numpy as np

from .. import metrics, paper
from .tables import MeanCI, format_ci_columns, paper_text

__all__ = ["HORIZONS", "rmse_ci_table", "gate_statistics", "gate_sweep_table", "rmse_table",
           "unscented_weights_table", "central_difference_table", "moment_error_table", "agreement_table",
           "gaussian_rmse_table", "gaussian_cost_table", "pair_table", "score_row", "offspring_table",
           "floor_table", "smoothness_table", "sppf_particles_table", "sppf_diagnostics_table"]

HORIZONS = (1, 4, 8)


def _scores(res, sim, h):
    """Per-run (position RMSE, heading RMSE) of the h-frame prediction."""
    return metrics.rmse(res.pred[h], sim.x_true, h)


def _paper_pair(h: int, name: str, what: str) -> str:
    cells = paper.TABLES[h][name]
    return ", ".join(paper_text(cells[k].value, k) for k in (f"{what}_if", what))


def _rejected(res, sim) -> tuple[float, float]:
    """(% of the outliers rejected (NaN without outliers), % of the good frames rejected)."""
    out = 100 * res.rejected[sim.outlier].mean() if sim.outlier.any() else float("nan")
    return out, 100 * res.rejected[~sim.outlier].mean()


# ---- notebook 02 --------------------------------------------------------------------------------
def rmse_ci_table(sim, by_tag: dict, name: str = "ekf", horizons=HORIZONS) -> list[dict]:
    """Per horizon: position and heading RMSE (mean ± 95% CI over runs) of each result of ``by_tag``
    ({'w/IF': res, 'wo/IF': res}), beside the paper's values for filter ``name`` (all six trajectories)."""
    rows = []
    for h in horizons:
        row = {"horizon": h}
        for tag, res in by_tag.items():
            ep, eth = _scores(res, sim, h)
            row[f"pos {tag} [m]"] = MeanCI(*metrics.mean_ci(ep))
            row[f"head {tag} [rad]"] = MeanCI(*metrics.mean_ci(eth))
        row["paper pos w/IF, wo/IF"] = _paper_pair(h, name, "pos")
        row["paper head w/IF, wo/IF"] = _paper_pair(h, name, "head")
        rows.append(row)
    return format_ci_columns(rows)


def gate_statistics(res, sim) -> list[dict]:
    """What a gated run did: its threshold, the shares of outliers and inliers rejected, the mean NIS
    of the accepted frames, the covariance resets."""
    out, good = _rejected(res, sim)
    return [{"quantity": "threshold τ", "value": f"{res.threshold:.2f}"},
            {"quantity": "outliers rejected", "value": f"{out:.1f}%"},
            {"quantity": "inliers rejected", "value": f"{good:.2f}%"},
            {"quantity": "mean NIS of accepted frames (χ²₃ mean: 3)", "value": f"{metrics.accepted_nis(res):.3f}"},
            {"quantity": "covariance resets", "value": int(res.resets.sum())}]


def gate_sweep_table(sim, sweep: dict, horizons=HORIZONS) -> list[dict]:
    """One row per (reading of Q, gate quantile) of :func:`paperkit.experiments.gate_sweep`: the
    threshold, the rejections and the mean position RMSE per horizon."""
    rows = []
    for (q_mode, q), res in sweep.items():
        out, good = _rejected(res, sim)
        row = {"Q": q_mode, "quantile": q, "τ": round(res.threshold, 2), "outliers rejected %": out,
               "inliers rejected %": good}
        row.update({f"pos RMSE {h} [m]": _scores(res, sim, h)[0].mean() for h in horizons})
        rows.append(row)
    return rows


def rmse_table(sim, by_label: dict, key: str = "filter", horizons=HORIZONS) -> list[dict]:
    """Mean position RMSE per horizon, then mean heading RMSE per horizon, one row per labelled result."""
    rows = []
    for label, res in by_label.items():
        s = {h: _scores(res, sim, h) for h in horizons}
        row = {key: label}
        row.update({f"pos RMSE {h} [m]": s[h][0].mean() for h in horizons})
        row.update({f"head RMSE {h} [rad]": s[h][1].mean() for h in horizons})
        rows.append(row)
    return rows


# ---- notebook 03 --------------------------------------------------------------------------------
def unscented_weights_table(cases) -> list[dict]:
    """The scaled unscented set of each ``(label, L, (α, β, κ))``: points, λ, γ and weights."""
    from ..filters.sigma_points import ScaledUnscented
    rows = []
    for label, L, (a, b, k) in cases:
        sp = ScaledUnscented(a, b, k)
        Wm, Wc = sp.weights(L)
        rows.append({"case": label, "α, β, κ": f"{a}, {b}, {k}", "L": L, "points": sp.num_points(L),
                     "λ": round(sp.lam(L), 4), "γ": round(sp.gamma(L), 4), "Wm0": round(Wm[0], 4),
                     "Wc0": round(Wc[0], 4), "Wi": round(Wm[1], 5), "Σ Wm": round(Wm.sum(), 12)})
    return rows


def central_difference_table(cases, cd=None) -> list[dict]:
    """The central-difference set (``cd``, default h = √3) of each ``(label, L)``: points, weights, c1, c2."""
    from ..filters.sigma_points import CentralDifference
    cd = cd or CentralDifference()
    rows = []
    for label, L in cases:
        W = cd.weights(L)
        rows.append({"set": label, "L": L, "points": cd.num_points(L), "h": round(cd.h, 4), "w0": round(W[0], 4),
                     "wi": round(W[1], 4), "c1": round(cd.c1, 4), "c2": round(cd.c2, 4), "Σ w": round(W.sum(), 12)})
    return rows


def moment_error_table(demo) -> list[dict]:
    """Each moment estimate of :func:`paperkit.experiments.point_set_moments` against Monte Carlo."""
    rows = []
    for name, (m, P) in demo.estimates.items():
        rows.append({"method": name, "mean error [mm]": 1e3 * np.linalg.norm(m - demo.mc_mean),
                     "covariance error ‖ΔP‖/‖P‖": np.linalg.norm(P - demo.mc_cov) / np.linalg.norm(demo.mc_cov),
                     "tr P / tr P_MC": np.trace(P) / np.trace(demo.mc_cov)})
    return rows


def agreement_table(reference, by_label: dict, horizon: int = 8) -> list[dict]:
    """Largest differences of each labelled result from ``reference`` (the exact KF): estimates,
    covariances, ``horizon``-frame predictions and NIS."""
    return [{"filter": label, "max Δx̂ vs KF": np.abs(r.x - reference.x).max(),
             "max ΔP vs KF": np.abs(r.P - reference.P).max(),
             f"max Δx̂(k+{horizon}) vs KF": np.nanmax(np.abs(r.pred[horizon] - reference.pred[horizon])),
             "max ΔNIS vs KF": np.nanmax(np.abs(r.nis - reference.nis))} for label, r in by_label.items()]


def gaussian_rmse_table(sim, results: dict, configs, horizons=HORIZONS) -> list[dict]:
    """Per horizon and configuration ``(label, name, options)``: mean position and heading RMSE with
    and without the IF (results keyed (label, gate)), beside the paper's values for ``name``."""
    rows = []
    for h in horizons:
        for label, name, _ in configs:
            (p1, t1), (p0, t0) = (tuple(v.mean() for v in _scores(results[label, g], sim, h)) for g in (True, False))
            rows.append({"h": h, "filter": label, "pos w/IF [m]": f"{p1:.5f}", "head w/IF [rad]": f"{t1:.5f}",
                         "pos wo/IF [m]": f"{p0:.5f}", "head wo/IF [rad]": f"{t0:.5f}",
                         "paper pos w/IF, wo/IF": _paper_pair(h, name, "pos"),
                         "paper head w/IF, wo/IF": _paper_pair(h, name, "head")})
    return rows


def gaussian_cost_table(sim, results: dict, configs, reference: str, horizons=HORIZONS) -> list[dict]:
    """Per configuration: µs per run and frame and the ratio to the ``reference`` label, with and
    without the IF; the paper's 4-frame Tc/Tc_min; the resets; and the largest difference of its
    position RMSE from the reference's over the horizons and both gate settings."""
    R, K = sim.y.shape[:2]
    rows = []
    for label, name, _ in configs:
        row = {"filter": label}
        for gate, tag in ((True, "w/IF"), (False, "wo/IF")):
            res = results[label, gate]
            row[f"µs per run·frame {tag}"] = 1e6 * res.elapsed / (R * K)
            row[f"× {reference} {tag}"] = res.elapsed / results[reference, gate].elapsed
        p4 = paper.TABLES[4][name]
        row["paper Tc/Tc_min (4 frames) w/IF, wo/IF"] = f"{p4['tc_if'].value}, {p4['tc'].value}"
        row["resets"] = int(results[label, True].resets.sum() + results[label, False].resets.sum())
        row[f"max Δ pos RMSE vs {reference} (all h, ±IF)"] = max(
            abs(_scores(results[label, g], sim, h)[0].mean() - _scores(results[reference, g], sim, h)[0].mean())
            for h in horizons for g in (False, True))
        rows.append(row)
    return rows


def pair_table(results: dict, pairs, horizon: int = 8) -> list[dict]:
    """Two forms of a filter on the same data, for each ``(a, b)`` of ``pairs`` and gate setting
    (results keyed (label, gate)): largest differences, differing gate decisions, resets."""
    rows = []
    for a, b in pairs:
        for gate in (False, True):
            ra, rb = results[a, gate], results[b, gate]
            rows.append({"pair": f"{a} vs {b}", "IF": gate, "max Δx̂": np.abs(ra.x - rb.x).max(),
                         "max ΔP / max P": np.abs(ra.P - rb.P).max() / np.abs(ra.P).max(),
                         f"max Δx̂(k+{horizon})": np.nanmax(np.abs(ra.pred[horizon] - rb.pred[horizon])),
                         "different gate decisions": int((ra.rejected != rb.rejected).sum()),
                         "resets": f"{int(ra.resets.sum())}, {int(rb.resets.sum())}"})
    return rows


# ---- notebook 04 --------------------------------------------------------------------------------
def score_row(label: str, res, sim, ref_time: float | None = None, ref_label: str = "EKF+IF",
              horizons=HORIZONS) -> dict:
    """One filter run on ``sim``: mean position and heading RMSE per horizon, µs per run and frame
    (and × ``ref_time``, the reference's elapsed seconds), the shares of outliers and inliers rejected."""
    R, K = sim.y.shape[:2]
    row = {"filter": label}
    for h in horizons:
        ep, eth = _scores(res, sim, h)
        row[f"pos {h} [m]"] = ep.mean()
        row[f"head {h} [rad]"] = eth.mean()
    row["µs per run·frame"] = 1e6 * res.elapsed / (R * K)
    if ref_time:
        row[f"× {ref_label}"] = res.elapsed / ref_time
    row["outliers rejected %"], row["inliers rejected %"] = _rejected(res, sim)
    return row


def offspring_table(w, counts: dict) -> list[dict]:
    """Bias and variance of the offspring counts (:func:`paperkit.experiments.offspring_counts`) per
    scheme, beside the theoretical variance where there is a formula."""
    from ..experiments import offspring_variance
    Nw = len(w) * np.asarray(w, float)
    rows = []
    for s, c in counts.items():
        theory = offspring_variance(w, s)
        rows.append({"scheme": s, "max bias of mean c_i": np.abs(c.mean(0) - Nw).max(), "Σ Var c_i": c.var(0).sum(),
                     "Σ Var c_i (theory)": None if theory is None else theory.sum(), "max Var c_i": c.var(0).max()})
    return rows


def floor_table(fc, sim) -> list[dict]:
    """The cases of :func:`paperkit.experiments.floor_cases`: effective sample size, largest weight,
    best particle's log-likelihood and the estimate's position error."""
    from ..filters.resampling import effective_sample_size
    return [{"case": label, "N_eff": effective_sample_size(w[None])[0], "max weight": w.max(),
             "best particle log-lik": ll,
             "estimate error [mm]": 1e3 * np.linalg.norm(est[:2] - sim.x_true[fc.run, k, :2])}
            for label, (X, w, est, ll, k) in fc.cases.items()]


def smoothness_table(sim, predictors: dict, horizon: int) -> list[dict]:
    """RMS second difference (mean ± 95% CI over runs, mm/frame²) of the reference path ``horizon``
    frames ahead and of each predictor's ``horizon``-frame prediction, its ratio to the reference's,
    and each predictor's mean position RMSE."""
    K = sim.y.shape[1] - horizon
    ref = metrics.second_difference_rms(sim.x_true[:, horizon:])
    paths = {f"reference x(k+{horizon})": (ref, None)}
    paths.update({k: (metrics.second_difference_rms(r.pred[horizon][:, :K]), r) for k, r in predictors.items()})
    return format_ci_columns([{"path": k, "RMS 2nd difference [mm/frame²]": MeanCI(*metrics.mean_ci(v), scale=1e3),
                               "× reference": v.mean() / ref.mean(),
                               f"pos RMSE {horizon} [m]": None if r is None else _scores(r, sim, horizon)[0].mean()}
                              for k, (v, r) in paths.items()])


def _yes(gate) -> str:
    return "yes" if gate else "no"


def sppf_particles_table(sweep) -> list[dict]:
    """:func:`paperkit.experiments.sppf_particle_sweep`: per IF setting, the SR-UKF (the limit) and the
    SPPF with each N: runs, position RMSE per horizon (mean ± 95% CI over runs, mm), the SPPF's
    excess over the SR-UKF on the same runs (paired), the mean accepted NIS and the inliers rejected."""
    rows = []
    for gate in sweep.gates:
        lim = sweep.limit[gate]
        row = {"IF": _yes(gate), "filter": "SR-UKF (limit)", "N": "", "runs": len(lim[sweep.horizons[0]])}
        for h in sweep.horizons:
            row[f"pos {h} [mm]"] = MeanCI(*metrics.mean_ci(lim[h]), scale=1e3)
            row[f"SPPF − SR-UKF {h} [mm]"] = None
        row["NIS"] = sweep.limit_nis[gate]
        row["inliers rejected %"] = None
        rows.append(row)
        for N in sweep.particles:
            e, idx = sweep.rmse[gate, N], sweep.rows[N]
            row = {"IF": _yes(gate), "filter": "SPPF", "N": N, "runs": len(idx)}
            for h in sweep.horizons:
                row[f"pos {h} [mm]"] = MeanCI(*metrics.mean_ci(e[h]), scale=1e3)
                row[f"SPPF − SR-UKF {h} [mm]"] = MeanCI(*metrics.mean_ci(e[h] - lim[h][idx]), scale=1e3)
            row["NIS"] = sweep.nis[gate, N]
            row["inliers rejected %"] = 100 * sweep.inliers_rejected[gate, N]
            rows.append(row)
    return format_ci_columns(rows)


def _mm(v) -> str:
    """Position (x, y) in mm and heading in mrad of a (≥3,) vector in m and rad."""
    return f"{1e3 * v[0]:.1f}, {1e3 * v[1]:.1f} mm; {1e3 * v[2]:.1f} mrad"


def sppf_diagnostics_table(summary: dict, parts: dict) -> list[dict]:
    """The SPPF's weights and gate (:func:`paperkit.experiments.diagnostics_summary` and
    :func:`paperkit.experiments.nis_decomposition` of one run): what the weights do, how wide the
    proposal is, and where the gate's NIS comes from."""
    N, q = summary["N"], summary["neff_quartiles"]
    vr, t = summary["var_ratio"], summary["term_sd"]
    sd = lambda C: np.sqrt(np.diag(C))                       # noqa: E731
    return [
        {"quantity": "particles N; frames (accepted inliers)", "value": f"{N}; {summary['frames']}"},
        {"quantity": "N_eff before resampling: median (quartiles)",
         "value": f"{summary['neff_median']:.2f} ({q[0]:.2f}–{q[1]:.2f}) of {N}"},
        {"quantity": "mean N_eff / N", "value": f"{100 * summary['neff_share']:.1f}%"},
        {"quantity": "σ of the log-weights over the particles (median)", "value": f"{summary['logw_sd']:.2f}"},
        {"quantity": "σ of its terms: log-likelihood, log-prior, log-proposal",
         "value": f"{t['loglik']:.2f}, {t['logprior']:.2f}, {t['logq']:.2f}"},
        {"quantity": "proposal variance / optimal proposal variance (median): x, y, θ",
         "value": f"{vr[0]:.2f}, {vr[1]:.2f}, {vr[2]:.2f}"},
        {"quantity": "the same for the velocities ẋ, ẏ, θ̇", "value": f"{vr[3]:.2f}, {vr[4]:.2f}, {vr[5]:.2f}"},
        {"quantity": "mean NIS of the accepted inliers (χ²₃: 3)", "value": f"{parts['nis']:.2f}"},
        {"quantity": "innovation σ: empirical", "value": _mm(sd(parts["C"]))},
        {"quantity": "innovation σ: the bank's S", "value": _mm(sd(parts["S"]))},
        {"quantity": "  of which the members' own S_y (within)", "value": _mm(sd(parts["S_within"]))},
        {"quantity": "predicted measurement's error σ: the bank's S − R", "value": _mm(sd(parts["claimed"]))},
        {"quantity": "predicted measurement's error σ: actual", "value": _mm(sd(parts["D"]))},
        {"quantity": "NIS with the mean S; with R + the actual error",
         "value": f"{parts['nis_mean_S']:.2f}; {parts['nis_actual']:.2f}"},
        {"quantity": "estimate's error: RMS", "value": _mm(summary["err_rms"])},
        {"quantity": "estimate's error: σ of the resampled bank", "value": _mm(summary["bank_sd"])},
        {"quantity": "estimate's error: σ of the weighted proposal draws (the filter's P)",
         "value": _mm(summary["sample_sd"])},
    ]
