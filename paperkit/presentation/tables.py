"""The paper's tables 1–3 rebuilt from a study, beside the published values.

Every function takes a :class:`paperkit.study.Results` and returns a list of dicts (one per row), so
the notebooks can display them and :func:`write_all` can write them through
:func:`paperkit.presentation.report.write_table` (CSV, Markdown, LaTeX under ``report/tables/``).

Layout (tables tab:result1–3): one row per filter in the paper's order, six columns — position and
heading RMSE with the IF, the same without, and Tc/Tc_min with and without. Each of our cells is
"mean ± half-width of the 95% Student-t interval" over all trajectories × runs, marked ᵃ/ᵇ/ᶜ when it
is the best, second or third *of our means* in its column (lower is better; compared as printed, to
4 decimals for RMSE and 3 for Tc, and one cell is below another only when its 95% interval lies wholly
below the other's, so cells that agree within their intervals share a rank); the
paper's value and its printed rank sit beside it. The PF has no IF, so its w/IF cells are "---".

Rank agreement: Kendall's τ between our means and the paper's values over the filters present in
both (``scipy.stats.kendalltau``, τ-b, with its two-sided p-value); τ = 1 means the same order.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import stats

from .. import paper

__all__ = ["COLUMNS", "COLUMN_TITLES", "our_value", "ranks", "results_table", "results_values",
           "display_columns", "rank_agreement", "trajectory_table", "assumptions_table",
           "errata_table", "paper_rank_check", "write_all", "SUPERSCRIPT", "fmt_ci", "fmt_mean_ci", "ci_decimals",
           "MeanCI", "format_ci_columns", "paper_text",
           "config_label", "table_title", "study_table", "gate_table", "timing_table", "sensitivity_table",
           "decoy_table", "decoy_distance_table"]

# (key, quantity, gate) in the paper's column order
COLUMNS = (("pos_if", "pos", True), ("head_if", "head", True), ("pos", "pos", False),
           ("head", "head", False), ("tc_if", "tc", True), ("tc", "tc", False))
COLUMN_TITLES = {"pos_if": "pos w/IF [m]", "head_if": "head w/IF [rad]", "pos": "pos wo/IF [m]",
                 "head": "head wo/IF [rad]", "tc_if": "Tc/Tcmin w/IF", "tc": "Tc/Tcmin wo/IF"}
SUPERSCRIPT = {"a": "ᵃ", "b": "ᵇ", "c": "ᶜ", "": ""}
DASH = "---"
ABSENT = "n/a"


def _present(results, name: str, gate: bool) -> bool:
    return (name, gate) in results.cells


def our_value(results, name: str, column: str, horizon: int) -> tuple[float, float]:
    """(mean, 95% CI half-width) of one of our cells; (nan, nan) when not computed.

    For the Tc columns the value is Tc/Tc_min within the column and the half-width is half the width
    of its 95% interval (:meth:`paperkit.study.Results.tc_ratio_interval`).
    """
    key = dict((k, (q, g)) for k, q, g in COLUMNS)[column]
    quantity, gate = key
    if not _present(results, name, gate):
        return math.nan, math.nan
    if quantity == "tc":
        r, lo, hi = results.tc_ratio_interval(name, gate, horizon)
        return r, (hi - lo) / 2
    m, ci = results.summary(name, gate, horizon, quantity)
    return m, ci


def ranks(values: dict, decimals: int | None = None, cis: dict | None = None) -> dict:
    """'a', 'b', 'c' for the smallest, second and third finite values, else ''.

    Competition ranking (1 + the number of values below), so ties share a rank. With ``decimals``
    the values are compared as printed (rounded), as the paper does. With ``cis`` ({key: 95% CI
    half-width}, our cells) a value counts as below only when its interval lies wholly below the other's
    (:func:`paperkit.claims.differs`): configurations that agree within their intervals share a rank,
    so no letter separates a tie.
    """
    def key(v):
        if v is None or not np.isfinite(v):
            return None
        return round(float(v), decimals) if decimals is not None else float(v)

    k = {n: key(v) for n, v in values.items()}
    if cis is not None:
        half = {n: (float(cis.get(n)) if cis.get(n) is not None and np.isfinite(cis.get(n)) else 0.0) for n in k}
        below = lambda w, v, m, n: w + half[m] < v - half[n]        # noqa: E731 — m's interval under n's
    else:
        below = lambda w, v, m, n: w < v                            # noqa: E731
    out = {}
    for n, v in k.items():
        r = None if v is None else sum(1 for m, w in k.items() if w is not None and below(w, v, m, n))
        out[n] = "abc"[r] if r is not None and r < 3 else ""
    return out


DECIMALS = {"pos": 4, "head": 4, "tc": 3}     # as the paper prints them; ranks compare these
_QUANTITY = {k: q for k, q, _ in COLUMNS}


def results_values(results, horizon: int) -> list[dict]:
    """Numeric table: per filter and column our mean, CI, rank and the paper's value and rank."""
    cols = {}
    for key, _, _ in COLUMNS:
        means = {n: our_value(results, n, key, horizon) for n in paper.FILTER_ORDER}
        rk = ranks({n: m for n, (m, _) in means.items()}, DECIMALS[_QUANTITY[key]],
                   cis={n: ci for n, (_, ci) in means.items()})
        cols[key] = (means, rk)
    rows = []
    for n in paper.FILTER_ORDER:
        row = {"filter": paper.LABELS[n], "name": n}
        for key, _, _ in COLUMNS:
            (m, ci), r = cols[key][0][n], cols[key][1][n]
            pc = paper.TABLES[horizon][n][key]
            row.update({f"{key}_mean": m, f"{key}_ci": ci, f"{key}_rank": r,
                        f"{key}_paper": pc.value, f"{key}_paper_rank": pc.rank})
        rows.append(row)
    return rows


def ci_decimals(cis) -> int:
    """Decimals for the CI half-widths of one column: the smallest finite non-zero one keeps one
    significant digit (two when they are 10–29), never fewer than the paper's 4, at most 8."""
    c = [abs(float(x)) for x in cis if x is not None and np.isfinite(x) and x != 0]
    if not c:
        return 4
    e = math.floor(math.log10(min(c)))
    lead = min(c) / 10.0 ** e
    return int(min(8, max(4, -e + (1 if lead < 3 else 0))))


def fmt_ci(ci: float, decimals: int | None = None) -> str:
    """A CI half-width in fixed point (:func:`ci_decimals` of itself unless ``decimals``); 0 when it is 0."""
    if ci == 0:
        return "0"
    return f"{ci:.{ci_decimals([ci]) if decimals is None else decimals}f}"


def fmt_mean_ci(m: float, ci: float, scale: float = 1.0, decimals: int | None = None) -> str:
    """'mean ± CI half-width': the mean to 4 decimals (the paper's precision, which the ranks compare),
    the half-width in fixed point to ``decimals`` (a column's :func:`ci_decimals`; its own by default);
    the mean alone when the half-width is not finite; both times ``scale`` (e.g. 1e3 for millimetres)."""
    if not np.isfinite(ci):
        return f"{scale * m:.4f}"
    return f"{scale * m:.4f} ± {fmt_ci(scale * ci, decimals)}"


class MeanCI(tuple):
    """A (mean, CI half-width) table cell that :func:`format_ci_columns` prints with its column."""
    __slots__ = ()

    def __new__(cls, mean: float, ci: float, scale: float = 1.0, suffix: str = ""):
        return super().__new__(cls, (float(mean), float(ci), float(scale), suffix))


def format_ci_columns(rows: list[dict]) -> list[dict]:
    """Replace every :class:`MeanCI` cell by its text, the half-widths of a column to one
    :func:`ci_decimals` (one notation per column); returns ``rows``."""
    cols = {k for r in rows for k, v in r.items() if isinstance(v, MeanCI)}
    for col in cols:
        cells = [r[col] for r in rows if isinstance(r.get(col), MeanCI)]
        d = ci_decimals([ci * sc for _, ci, sc, _ in cells])
        for r in rows:
            v = r.get(col)
            if isinstance(v, MeanCI):
                m, ci, sc, suffix = v
                r[col] = fmt_mean_ci(m, ci, sc, d) + suffix
    return rows


def paper_text(value, column: str) -> str:
    """A published value as the paper prints it: 4 decimals for RMSE, 3 for Tc/Tc_min; '---' when absent."""
    if value is None:
        return DASH
    return f"{value:.3f}" if column.startswith("tc") else f"{value:.4f}"


def config_label(name: str, gate: bool) -> str:
    """'EKF +IF', 'PF': a configuration's label."""
    return paper.LABELS[name] + (" +IF" if gate else "")


def _fmt_ours(m: float, ci: float, rank: str, tc: bool):
    if not np.isfinite(m):
        return ABSENT
    return f"{m:.3f}{SUPERSCRIPT[rank]}" if tc else MeanCI(m, ci, suffix=SUPERSCRIPT[rank])


def _fmt_paper(v, rank: str, tc: bool) -> str:
    return paper_text(v, "tc" if tc else "pos") + ("" if v is None else SUPERSCRIPT[rank])


def display_columns() -> list[str]:
    cols = ["Filter"]
    for key, _, _ in COLUMNS:
        cols += [COLUMN_TITLES[key], "paper " + COLUMN_TITLES[key].split(" [")[0]]
    return cols


def results_table(results, horizon: int) -> list[dict]:
    """Table ``horizon`` (1, 4 or 8) in the paper's layout, our cell then the paper's, as strings."""
    if horizon not in paper.TABLES:
        raise ValueError(f"horizon={horizon!r}: the paper has tables for horizons {sorted(paper.TABLES)}")
    rows = []
    for v in results_values(results, horizon):
        row = {"Filter": v["filter"]}
        for key, q, gate in COLUMNS:
            tc = q == "tc"
            if v["name"] == "pf" and gate:
                ours = DASH
            else:
                ours = _fmt_ours(v[f"{key}_mean"], v[f"{key}_ci"], v[f"{key}_rank"], tc)
            row[COLUMN_TITLES[key]] = ours
            row["paper " + COLUMN_TITLES[key].split(" [")[0]] = _fmt_paper(v[f"{key}_paper"],
                                                                         v[f"{key}_paper_rank"], tc)
        rows.append(row)
    return format_ci_columns(rows)


def _best_text(summaries: dict) -> str:
    """Our best filter of a column, or the filters tied for best (95% intervals overlapping the lowest's)."""
    from ..claims import best_group
    _, tied = best_group(summaries)
    if len(tied) == 1:
        return paper.LABELS[tied[0]]
    return f"{len(tied)} tied: " + ", ".join(paper.LABELS[n] for n in tied)


def rank_agreement(results, horizons: Sequence[int] | None = None) -> list[dict]:
    """Kendall τ (and p-value) between our means and the paper's values, per horizon and column, with our
    best filter (or the filters tied for best within their 95% intervals) and the paper's."""
    horizons = [h for h in (horizons or results.settings.horizons) if h in paper.TABLES]
    out = []
    for h in horizons:
        for v_key, _, _ in COLUMNS:
            pairs, summ = [], {}
            for n in paper.FILTER_ORDER:
                m, ci = our_value(results, n, v_key, h)
                p = paper.TABLES[h][n][v_key].value
                if p is not None and np.isfinite(m):
                    pairs.append((n, m, p))
                    summ[n] = (m, ci)
            if len(pairs) >= 2:
                res = stats.kendalltau([a for _, a, _ in pairs], [b for _, _, b in pairs])
                tau, pval = float(res.statistic), float(res.pvalue)
            else:
                tau = pval = math.nan
            out.append({"horizon": h, "column": COLUMN_TITLES[v_key], "key": v_key, "filters": len(pairs),
                        "tau": tau, "p": pval,
                        "our best": _best_text(summ) if pairs else "",
                        "paper best": paper.LABELS[min(pairs, key=lambda t: t[2])[0]] if pairs else ""})
    return out


def trajectory_table(results, horizon: int, what: str = "pos") -> list[dict]:
    """Mean ± 95% CI over runs, per trajectory (columns) and configuration (rows)."""
    from ..metrics import mean_ci
    if what not in ("pos", "head"):
        raise ValueError(f"what={what!r}: expected 'pos' or 'head'")
    trajs = results.settings.trajectories
    rows = []
    for n in paper.FILTER_ORDER:
        for gate in (True, False):
            if not _present(results, n, gate):
                continue
            v = results.rmse_by_trajectory(n, gate, horizon, what)
            m, ci = mean_ci(v, axis=1)
            row = {"configuration": paper.LABELS[n] + (" + IF" if gate else "")}
            for t, mm, cc in zip(trajs, np.atleast_1d(m), np.atleast_1d(ci)):
                row[f"trajectory {t}"] = MeanCI(mm, cc)
            rows.append(row)
    return format_ci_columns(rows)


def assumptions_table() -> list[dict]:
    """Every value the paper does not give (paperkit.params.assumptions()); each value is its own
    quantity, so it is printed for itself (4 significant digits), not with a column's notation."""
    from ..params import assumptions
    from .report import cell_text
    return [{"name": a.name, "value": cell_text(a.value) if isinstance(a.value, (int, float, str)) else str(a.value),
             "unit": a.unit, "rationale": a.rationale} for a in assumptions()]


def errata_table() -> list[dict]:
    """The paper's printed equations against the derivation (paperkit.symbolic.errata), their TeX
    marked as ``$…$`` math (:func:`paperkit.presentation.texmath.mark_math`) for the report pages."""
    from ..symbolic.errata import errata_table as _errata
    from .texmath import mark_math
    rows = _errata()
    for r in rows:
        r.update(quantity=mark_math(r["quantity"]), consequence=mark_math(r["consequence"]),
                 printed=f"${r['printed']}$", derived=f"${r['derived']}$")
    return rows


def paper_rank_check() -> list[dict]:
    """Cells where the paper's printed rank differs from the rank of its own printed values."""
    out = []
    for h, table in paper.TABLES.items():
        for key, _, _ in COLUMNS:
            vals = {n: table[n][key].value for n in paper.FILTER_ORDER}
            rk = ranks(vals, DECIMALS[_QUANTITY[key]])
            for n in paper.FILTER_ORDER:
                printed = table[n][key].rank
                if (printed and printed != rk[n]) or (not printed and rk[n] and not key.startswith("tc")):
                    out.append({"horizon": h, "column": COLUMN_TITLES[key], "filter": paper.LABELS[n],
                                "value": paper_text(vals[n], key), "printed rank": printed or "none",
                                "rank of the printed values": rk[n] or "none"})
    return out


def table_title(h: int) -> str:
    """'Table 1', 'Table 2', 'Table 3' for the paper's horizons 1, 4, 8, else 'horizon h'."""
    return {1: "Table 1", 4: "Table 2", 8: "Table 3"}.get(h, f"horizon {h}")


def write_all(results) -> dict:
    """Write every table of the study under report/tables/; returns {name: rows}. (The errata table
    is notebook 00's, which derives them: one writer, one layout.)"""
    from .report import write_table
    s = results.settings
    params = s.as_dict()
    written = {}

    def put(rows, name, caption, columns=None):
        if rows:
            write_table(rows, name, columns=columns, caption=caption, params=params)
        written[name] = rows

    for h in s.horizons:
        if h not in paper.TABLES:
            continue
        num = {1: 1, 4: 2, 8: 3}[h]
        put(results_table(results, h), f"table{num}",
            f"{table_title(h)}: {h}-frame prediction, ours (mean ± 95% CI over {len(s.trajectories)} "
            f"trajectories × {s.runs} runs, profile {s.profile}) beside the paper's. ᵃ/ᵇ/ᶜ: best, second, "
            f"third in the column (cells whose 95% intervals overlap share a rank).", display_columns())
        put(results_values(results, h), f"table{num}_values",
            f"{table_title(h)} as numbers (ours and the paper's).")
    put(rank_agreement(results), "rank_agreement",
        "Kendall τ between our means and the paper's values per column, over the filters in both.")
    for h in s.horizons:
        for what in ("pos", "head"):
            put(trajectory_table(results, h, what), f"trajectories_{what}_{h}",
                f"{'Position' if what == 'pos' else 'Heading'} RMSE per trajectory, {h}-frame prediction "
                "(mean ± 95% CI over runs).")
    put(assumptions_table(), "assumptions", "Values the paper does not give, as used here.",
        ["name", "value", "unit", "rationale"])
    put(paper_rank_check(), "paper_rank_check",
        "Cells where the paper's printed rank disagrees with its own printed values.")
    return written


# ---- the study alone (notebook 05) -------------------------------------------------------------
NOT_RUN = "—"


def study_table(results, horizon: int) -> list[dict]:
    """Our study at one horizon, per filter in the paper's order: position and heading RMSE (mean ±
    95% CI over all runs) and Tc/Tc_min, with the IF then without; '—' where the configuration was not run."""
    rows = []
    for n in paper.FILTER_ORDER:
        if n not in results.settings.filters:
            continue
        row = {"filter": paper.LABELS[n]}
        for gate, tag in ((True, "w/IF"), (False, "wo/IF")):
            cols = (f"pos {tag} [m]", f"head {tag} [rad]", f"Tc/Tcmin {tag}")
            if (n, gate) not in results.cells:
                row.update(dict.fromkeys(cols, NOT_RUN))
                continue
            row[cols[0]] = MeanCI(*results.summary(n, gate, horizon, "pos"))
            row[cols[1]] = MeanCI(*results.summary(n, gate, horizon, "head"))
            row[cols[2]] = f"{results.tc_ratio(n, gate, horizon):.3f}"
        rows.append(row)
    return format_ci_columns(rows)


def gate_table(results) -> list[dict]:
    """Per configuration: the share of the relocations and of the good frames the gate rejected, the
    covariance resets, the mean NIS of the accepted frames, and whether every estimate stayed finite."""
    rows = []
    for n, gate in results.settings.configs():
        c = results.cells[(n, gate)]
        rows.append({"configuration": config_label(n, gate),
                     "outliers rejected %": round(100 * float(c["outliers_rejected"]), 2),
                     "inliers rejected %": round(100 * float(c["inliers_rejected"]), 3),
                     "resets (all runs)": int(c["resets"].sum()),
                     "runs with resets": int((c["resets"] > 0).sum()),
                     "mean NIS (accepted)": round(float(c["nis_mean"]), 3),
                     "all finite": bool(c["finite"])})
    return rows


def timing_table(results) -> list[dict]:
    """Per configuration: Tc/Tc_min with its 95% interval and Tc [ms] per horizon (one run over a
    whole trajectory, the paper's definition), the batched µs per run-step (the study's cells), and
    the backend the timings ran on. Tc [ms] is the mean of the repeats ± its 95% interval; Tc/Tc_min
    is paired by timing round (the ratio of the geometric means, :meth:`Results.tc_ratio_interval`),
    so it is not the quotient of two Tc [ms] cells."""
    H = results.settings.horizons
    rows = []
    for n, gate in results.settings.configs():
        row = {"configuration": config_label(n, gate)}
        for h in H:
            r, lo, hi = results.tc_ratio_interval(n, gate, h)
            row[f"Tc/Tcmin h={h}"] = f"{r:.2f} [{lo:.2f}, {hi:.2f}]" if np.isfinite(lo) else f"{r:.2f}"
        row.update({f"Tc h={h} [ms]": MeanCI(results.tc_seconds(n, gate, h),
                                             results.tc_interval(n, gate, h)[2] - results.tc_seconds(n, gate, h), 1000.0)
                    for h in H})
        row["batched µs/run-step"] = round(results.batched_us_per_run_step(n, gate), 2)
        row["backend"] = str(results.timings.get((n, gate), {}).get("backend", ""))
        rows.append(row)
    return format_ci_columns(rows)


def sensitivity_table(sweep: dict, horizon: int, reference: str = "ekf") -> list[dict]:
    """One row per variant of :func:`paperkit.study.sensitivity` ({label: Results}): the mean position
    RMSE ``horizon`` frames ahead of every configuration ('' where not run), the ranking, and for the
    ``reference`` filter with the IF its rank, the IF's gain (RMSE wo/IF ÷ w/IF) and its gate's rejections."""
    from ..study import configs
    every = configs({n for r in sweep.values() for n in r.settings.filters})
    ref, lab = (reference, True), paper.LABELS[reference]
    rows = []
    for label, r in sweep.items():
        means = {c: r.summary(*c, horizon)[0] for c in r.settings.configs()}
        ranked = sorted(means, key=means.get)
        row = {"variant": label}
        row.update({config_label(*c): round(means[c], 4) if c in means else None for c in every})
        row["ranking"] = " < ".join(paper.LABELS[n] + ("+IF" if g else "") for n, g in ranked)
        if ref in means:
            row[f"{lab}+IF rank"] = ranked.index(ref) + 1
            row[f"IF gain {lab} (wo/w)"] = round(means[(reference, False)] / means[ref], 1)
            row[f"outliers rej. % ({lab}+IF)"] = round(100 * float(r.cells[ref]["outliers_rejected"]), 1)
            row[f"inliers rej. % ({lab}+IF)"] = round(100 * float(r.cells[ref]["inliers_rejected"]), 2)
        rows.append(row)
    return rows


def decoy_table(runs: dict, horizon: int) -> list[dict]:
    """The EKF with and without the IF in the decoy scenario (:func:`paperkit.decoy.run_ekf`), per
    reading of Q: decoy frames per run, the shares rejected, and the RMSE ``horizon`` frames ahead."""
    from ..metrics import mean_ci, rmse
    rows = []
    for q_mode, (sim, res_by_gate) in runs.items():
        for gate, res in res_by_gate.items():
            ep, eth = rmse(res.pred[horizon], sim.x_true, horizon)
            rows.append({"Q": q_mode, "filter": config_label("ekf", gate),
                         "decoy frames / run": round(float(sim.outlier.sum(axis=1).mean()), 1),
                         "decoy frames rejected %": round(100 * float(res.rejected[sim.outlier].mean()), 1),
                         "good frames rejected %": round(100 * float(res.rejected[~sim.outlier].mean()), 2),
                         f"pos RMSE {horizon} fr [m]": MeanCI(*mean_ci(ep)),
                         f"head RMSE {horizon} fr [rad]": MeanCI(*mean_ci(eth))})
    return format_ci_columns(rows)


def decoy_distance_table(runs: dict, bins=(0.0, 0.3, 0.4, 0.6, math.inf)) -> list[dict]:
    """EKF + IF in the decoy scenario: the share of the decoy frames rejected, by the distance of the
    jump (robot → decoy) in ``bins`` [m], per reading of Q."""
    rows = []
    for q_mode, (sim, res_by_gate) in runs.items():
        res = res_by_gate[True]
        d = np.broadcast_to(sim.distance, sim.outlier.shape)
        row = {"Q": q_mode}
        for lo, hi in zip(bins[:-1], bins[1:]):
            sel = sim.outlier & (d >= lo) & (d < hi)
            row[f"{lo:.1f}–{hi:.1f} m"] = f"{100 * res.rejected[sel].mean():.0f}% of {sel.sum()}" if sel.any() else "—"
        rows.append(row)
    return rows
