"""The tables of the "beyond the paper" notebooks.

The gate part (notebook 07, :mod:`paperkit.beyond_gate`): the gates' operating points, the prediction
RMSE and lock-outs of every configuration, and the automatic gate against the best fixed quantile.
Each function takes a :class:`paperkit.beyond_gate.GateStudy` and returns a list of dicts, one per row.
"""

from __future__ import annotations

import numpy as np

from .. import metrics
from ..beyond_gate import wilson

__all__ = ["gate_label", "gate_roc_table", "gate_rmse_table", "gate_verdict_table", "gate_verdict_text",
           "gate_closing_table", "gate_filters_table"]


def gate_label(g) -> str:
    """'q 0.999', 'auto', 'Student-t', … for a configuration of the gate study."""
    if isinstance(g, float):
        return f"q {g:g}"
    return {"none": "no gate", "auto": "auto", "huber": "Huber", "student-t": "Student-t"}[g]


def _mm(values) -> str:
    """Mean ± 95% CI half-width over runs, in millimetres, two decimals (the runs' spread is ~0.1 mm)."""
    m, half = metrics.mean_ci(np.asarray(values, float))
    return f"{1000 * m:.2f} ± {1000 * half:.2f}"


def _pct(k, n) -> str:
    """k/n in percent with its 95% Wilson interval."""
    if not np.isfinite(k) or n == 0:
        return "—"
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.2f} [{100 * lo:.2f}, {100 * hi:.2f}]"


def gate_roc_table(gs) -> list[dict]:
    """Per (outlier model, rate, gate): outliers and inliers rejected (% with 95% Wilson intervals), the
    lock-outs, and the final τ of the automatic gate (median over runs)."""
    rows = []
    for m in gs.models:
        for r in gs.rates:
            for g in gs.gates:
                c = gs.cells[(m, r, g)]
                if not c.gated:
                    continue
                rows.append({"outliers": m, "rate": f"{r:g}", "gate": gate_label(g),
                             "outliers rejected %": _pct(c.out_rejected, c.outliers),
                             "inliers rejected %": _pct(c.in_rejected, c.inliers),
                             "lock-outs": f"{int(c.lockouts.sum())}/{c.lockouts.size}",
                             "τ": f"{np.median(c.tau):.1f}" if c.tau is not None else f"{_tau(g):.1f}"})
    return rows


def _tau(q) -> float:
    from ..beyond_gate import fixed_tau
    return fixed_tau(q)


def gate_rmse_table(gs, h: int = 1) -> list[dict]:
    """Position RMSE [mm] of the h-frame prediction (mean ± 95% CI over runs), one row per (model, rate),
    one column per configuration (the robust updates run without a gate)."""
    rows = []
    for m in gs.models:
        for r in gs.rates:
            row = {"outliers": m, "rate": f"{r:g}"}
            for g in gs.gates:
                row[gate_label(g)] = _mm(gs.cells[(m, r, g)].pos[h])
            rows.append(row)
    return rows


def gate_verdict_table(gs, horizons=(1, 4, 8)) -> list[dict]:
    """Per (model, rate): the best fixed quantile (smallest mean 1-frame RMSE, chosen knowing the results),
    its and the automatic gate's rejection rates, the paired RMSE difference auto − best [mm] at each
    horizon with its 95% interval, and the verdict at h = 1 (tie, better, worse)."""
    rows = []
    for v in gs.verdicts(horizons[0]):
        a, b = v["auto"], v["fixed"]
        row = {"outliers": v["model"], "rate": f"{v['rate']:g}", "best fixed": gate_label(v["best"]),
               "best: outliers rej. %": _pct(b.out_rejected, b.outliers),
               "best: inliers rej. %": _pct(b.in_rejected, b.inliers),
               "auto: outliers rej. %": _pct(a.out_rejected, a.outliers),
               "auto: inliers rej. %": _pct(a.in_rejected, a.inliers)}
        for h in horizons:
            row[f"auto − best, {h} fr. [mm]"] = _mm(np.asarray(a.pos[h]) - np.asarray(b.pos[h]))
        row["lock-outs auto, best"] = f"{int(a.lockouts.sum())}, {int(b.lockouts.sum())} of {a.lockouts.size}"
        row["verdict"] = v["verdict"]
        rows.append(row)
    return rows


def gate_verdict_text(gs) -> str:
    """The verdict in words: where the automatic gate matches the best fixed quantile, where it does not,
    and how the Student-t update compares with the best gate."""
    vs = gs.verdicts(1)
    bad = [v for v in vs if not v["matches"]]
    n = len(vs)
    head = (f"The automatic gate matches the best fixed quantile (paired 95% interval of the 1-frame position "
            f"RMSE difference contains zero or lies below it) in {n - len(bad)} of {n} (outlier model, rate) cells")
    if bad:
        where = "; ".join(f"{v['model']} at rate {v['rate']:g} (+{1000 * v['diff']:.2f} ± {1000 * v['half']:.2f} mm "
                          f"against {gate_label(v['best'])})" for v in bad)
        head += f"; it is worse in {where}."
    else:
        head += "."
    better = []
    for m in gs.models:
        for r in gs.rates:
            q = gs.best_fixed(m, r)
            d, half = metrics.mean_ci(np.asarray(gs.cells[(m, r, "student-t")].pos[1])
                                      - np.asarray(gs.cells[(m, r, q)].pos[1]))
            if d + half < 0:
                better.append(f"{m} at {r:g}")
    worse = [f"{m} at {r:g}" for m in gs.models for r in gs.rates
             if _paired_worse(gs, m, r, "student-t")]
    tail = (f" The Student-t update without any gate is better than the best fixed quantile in {len(better)} "
            f"cells ({', '.join(better) or 'none'}) and worse in {len(worse)} ({', '.join(worse) or 'none'}).")
    nogate = [f"{m} at {r:g}" for m in gs.models for r in gs.rates if _paired_better(gs, m, r, "none")]
    if nogate:
        tail += (f" No gate at all beats the best fixed quantile in {', '.join(nogate)}: there the outliers overlap "
                 "the inliers' tail, and a hard gate rejects good frames with the bad.")
    return head + tail


def _paired_better(gs, m, r, g) -> bool:
    q = gs.best_fixed(m, r)
    d, half = metrics.mean_ci(np.asarray(gs.cells[(m, r, g)].pos[1]) - np.asarray(gs.cells[(m, r, q)].pos[1]))
    return bool(d + half < 0)


def _paired_worse(gs, m, r, g) -> bool:
    q = gs.best_fixed(m, r)
    d, half = metrics.mean_ci(np.asarray(gs.cells[(m, r, g)].pos[1]) - np.asarray(gs.cells[(m, r, q)].pos[1]))
    return bool(d - half > 0)





def gate_closing_table(gs) -> list[dict]:
    """The closing note: per outlier rate, the automatic gate's rejection rates against the best fixed
    quantile's (per outlier model: the best quantile at that model and rate), outliers / inliers rejected in %."""
    rows = []
    for r in gs.rates:
        row = {"rate": f"{r:g}"}
        for m in gs.models:
            v = gs.verdict(m, r)
            a, b = v["auto"], v["fixed"]
            row[f"{m}: auto"] = f"{100 * a.outliers_rejected:.2f} / {100 * a.inliers_rejected:.2f}"
            row[f"{m}: best"] = (f"{100 * b.outliers_rejected:.2f} / {100 * b.inliers_rejected:.2f} "
                                 f"({gate_label(v['best'])}, {v['verdict']})")
        rows.append(row)
    return rows


def gate_filters_table(check: dict) -> list[dict]:
    """The every-filter check (:func:`paperkit.beyond_gate.run_filters_check`): per filter and configuration,
    outliers / inliers rejected (%), the 1-frame position RMSE [mm] and the backend it ran on."""
    from ..filters import REGISTRY
    rows = []
    for (n, g), c in check.items():
        rows.append({"filter": REGISTRY[n].label, "configuration": gate_label(g),
                     "outliers rejected %": "—" if not c.gated else f"{100 * c.outliers_rejected:.2f}",
                     "inliers rejected %": "—" if not c.gated else f"{100 * c.inliers_rejected:.2f}",
                     "1-frame pos RMSE [mm]": _mm(c.pos[1]), "backend": c.backend})
    return rows
