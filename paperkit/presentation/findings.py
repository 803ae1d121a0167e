"""The numbers the notebooks' sentences state, computed from the results they show.

A notebook that says "all seven filters give the same RMSE to four digits" or "the decoy is never
closer than 0.23 m" builds that sentence from one of these functions and asserts its qualitative
part, so a changed result fails the notebook or rewrites its own text. Each function returns plain
numbers; the sentence and the assertion stay in the notebook.
"""

from __future__ import annotations

import numpy as np

from .. import metrics

__all__ = ["rmse_agreement", "decoy_distances", "decoy_rejection", "outlier_rate_effect"]


def rmse_agreement(sim, results: dict, labels, horizons=(1, 4, 8)) -> dict:
    """How alike the mean RMSEs of the filters ``labels`` are on ``sim`` (results keyed (label, gate)):
    ``pos_spread`` / ``head_spread``, the largest (max − min) / min of the mean position / heading RMSE
    across them at any horizon and gate setting; ``if_gain_min``, the smallest ratio of the mean position
    RMSE without the IF to that with it over the labels and horizons; ``resets``, every covariance reset."""
    out = {"pos_spread": 0.0, "head_spread": 0.0, "if_gain_min": np.inf, "resets": 0}
    for h in horizons:
        means = {}
        for label in labels:
            for gate in (True, False):
                ep, eth = metrics.rmse(results[label, gate].pred[h], sim.x_true, h)
                means[label, gate] = (ep.mean(), eth.mean())
        for gate in (True, False):
            for i, key in enumerate(("pos_spread", "head_spread")):
                v = np.array([means[label, gate][i] for label in labels])
                out[key] = max(out[key], float((v.max() - v.min()) / v.min()))
        out["if_gain_min"] = min(out["if_gain_min"],
                                 min(float(means[label, False][0] / means[label, True][0]) for label in labels))
    out["resets"] = int(sum(results[label, g].resets.sum() for label in labels for g in (True, False)))
    return out


def decoy_distances(runs: dict, near: float = 0.5) -> dict:
    """The distance between the robots on the decoy frames of :func:`paperkit.decoy.run_ekf`'s runs
    (every reading of Q): ``closest`` [m] and the share of the decoy frames closer than ``near``."""
    d = np.concatenate([np.broadcast_to(sim.distance, sim.outlier.shape)[sim.outlier] for sim, _ in runs.values()])
    return {"closest": float(d.min()), "near": near, "share_near": float(np.mean(d < near)), "frames": int(d.size)}


def decoy_rejection(runs: dict, near: float = 0.5, horizon: int = 4) -> dict:
    """Per reading of Q: the share of the decoy frames closer than ``near`` [m] that the EKF + IF
    rejected, and its mean position RMSE ``horizon`` frames ahead: ``{q_mode: (share, rmse)}``."""
    out = {}
    for q_mode, (sim, res_by_gate) in runs.items():
        res = res_by_gate[True]
        d = np.broadcast_to(sim.distance, sim.outlier.shape)
        sel = sim.outlier & (d < near)
        share = float(res.rejected[sel].mean()) if sel.any() else float("nan")
        out[q_mode] = (share, float(metrics.rmse(res.pred[horizon], sim.x_true, horizon)[0].mean()))
    return out


def outlier_rate_effect(sweep: dict, horizon: int, name: str = "ekf") -> list[tuple]:
    """The variants of :func:`paperkit.study.sensitivity` that change only the outlier rate (the study's
    reading of Q and gate quantile), sorted by the rate: ``(outlier_prob, mean position RMSE of ``name``
    without the IF, with the IF)`` ``horizon`` frames ahead."""
    from ..params import NoiseParams, StudyParams
    q_mode, gate = NoiseParams().q_mode, StudyParams().if_probability
    out = [(r.settings.noise.outlier_prob, r.summary(name, False, horizon)[0], r.summary(name, True, horizon)[0])
           for r in sweep.values() if r.settings.noise.q_mode == q_mode and r.settings.gate_probability == gate]
    return sorted(out)
