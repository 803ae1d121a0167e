"""The report's bottom line and the sections a reader looks for, computed from the study, the claims'
verdicts and the atlas.

Nothing here is typed prose about results: every sentence of :func:`bottom_line` is built from the
claims' verdicts and numbers (:func:`paperkit.claims.evaluate`), the study's means and intervals and,
when given, the atlas's distances and the replication experiment (:mod:`paperkit.atlas`), so a changed
result rewrites it. The qualitative words ("reproduces", "does not") follow the verdicts.

:func:`optional_sections` is the place for sections that other notebooks produce: "The SPPF result"
(tables ``sppf_*`` of notebook 04) and "Beyond the paper" (tables ``beyond_*`` of notebooks 07 and 08); each is
rendered when its tables exist and skipped silently otherwise.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path
from typing import Sequence

import numpy as np

from .. import paper
from .report_html import Section, Table, Text

__all__ = ["bottom_line", "tied_filters", "claim_phrase", "atlas_sections", "sensitivity_section",
           "consistency_table", "consistency_section", "trajectories_table", "optional_sections", "load_tables",
           "links_text", "durations_markdown", "DURATIONS_START", "DURATIONS_END", "SPPF_PREFIX", "BEYOND_PREFIX", "load_findings"]

L = paper.LABELS
SPPF_PREFIX, BEYOND_PREFIX = "sppf_", "beyond_"
#: a reading is "near the paper" when its typical cell is within this factor of the paper's (d < ln 1.5)
FACTOR_NEAR = 1.5
#: the measurement is the pose (x^w, y^w, θ): a consistent filter's NIS has this mean (χ² with 3 degrees of freedom)
MEASUREMENT_DIM = 3



def tied_filters(results, horizon: int, gate: bool = True, what: str = "pos") -> list[str]:
    """The filters tied for the lowest ``what`` RMSE at ``horizon`` among the configurations with
    (``gate``) the IF: the lowest and every one whose 95% interval overlaps it."""
    from ..claims import best_group
    keys = {k: results.summary(*k, horizon, what) for k in results.cells if k[1] == gate}
    if not keys:
        return []
    return [k[0] for k in best_group(keys)[1]]


# ---- one phrase per claim, with its numbers -------------------------------------------------------
def _num(c, key, default=math.nan):
    return c.get("numbers", {}).get(key, default)


def claim_phrase(c: dict, results) -> str:
    """A short phrase with the numbers for claim row ``c`` (what the claim is about, in our numbers);
    the claim's own text when no phrase is defined for its id."""
    i, s = c["id"], results.settings
    h4 = 4 if 4 in s.horizons else s.horizons[0]
    try:
        if i == "if_improves_gaussian":
            m1 = results.summary("ekf", False, h4)[0]
            m2 = results.summary("ekf", True, h4)[0]
            n = c["numbers"]
            return (f"the IF's effect ({n['pairs_lower']} of {n['pairs']} (filter, horizon) pairs lower with it, "
                    f"{n['pairs_significant']} significantly; at {h4} frames the EKF's position RMSE falls "
                    f"from {m1:.4f} m to {m2:.4f} m with it)")
        if i == "ekf_if_tradeoff":
            ranks = "/".join(str(_num(c, f"pos_rank_{h}")) for h in (1, 4, 8) if f"pos_rank_{h}" in c["numbers"])
            return f"EKF + IF as the trade-off (position rank {ranks} at 1/4/8 frames, the fastest with the IF)"
        if i == "sppf_gmsppf_costliest":
            return f"the cost ordering ({c['we find']})"
        if i == "pf_5x_ekf_if":
            return f"the PF's cost against the EKF + IF ({_num(c, 'ratio_1'):.1f}× per single run at 1 frame)"
        if i == "pf_best_1_4":
            tied = tied_filters(results, h4)
            return (f"the PF's lead (at {h4} frames the PF's {_num(c, f'pf_{h4}'):.4f} m against "
                    f"{_num(c, f'best_other_{h4}'):.4f} m for the best other configuration"
                    + (f"; {len(tied)} filters with the IF are tied for best" if len(tied) > 1 else "") + ")")
        if i == "sppf_if_best_8":
            return (f"SPPF + IF at 8 frames (ours {_num(c, 'sppf_if_8'):.4f} m against the PF's "
                    f"{_num(c, 'pf_8'):.4f} m)")
        if i == "sppf_gmsppf_heading":
            return (f"GMSPPF and SPPF predicting the heading worse than CDKF/SR-UKF/SR-CDKF (our ratios "
                    f"{_num(c, 'ratio_min_if'):.3f}–{_num(c, 'ratio_max_if'):.3f}× against the paper's "
                    f"{_num(c, 'paper_ratio_min'):.1f}–{_num(c, 'paper_ratio_max'):.1f}×)")
        if i == "pf_not_smooth":
            if c["verdict"] == "not testable":
                return "the PF's roughness"
            return f"the PF's roughness ({c['reason'].split(' (reproduced')[0]})"
        if i == "ekf_realtime":
            return f"the EKF in real time ({c['we find'].split(' per step')[0]} per step)"
        if i.startswith("if_overhead"):
            return f"the IF's overhead on the {'EKF' if i.endswith('ekf') else 'SPPF'}"
    except (KeyError, TypeError, ValueError, IndexError):
        pass
    return c["claim"].rstrip(".")


def _spread_sentence(results) -> str | None:
    """How far apart the Gaussian filters with the IF are, ours against the paper's, at each horizon."""
    from ..claims import GAUSSIAN_FILTERS
    parts, tied_all = [], True
    for h in (1, 4, 8):
        if h not in results.settings.horizons:
            continue
        ours = [results.summary(n, True, h)[0] for n in GAUSSIAN_FILTERS if (n, True) in results.cells]
        theirs = [paper.value(h, n, "pos_if") for n in GAUSSIAN_FILTERS if (n, True) in results.cells]
        if len(ours) < 2:
            return None
        tied = [n for n in tied_filters(results, h) if n in GAUSSIAN_FILTERS]
        tied_all &= len(tied) == len(ours)
        parts.append(f"{h} frame{'s' if h > 1 else ''}: ours {max(ours) / min(ours):.3f}×, the paper's {max(theirs) / min(theirs):.1f}×")
    if not parts:
        return None
    n = sum((g, True) in results.cells for g in GAUSSIAN_FILTERS)
    head = (f"the differences between the filters: all {n} Gaussian filters with the IF are tied within their 95% "
            "intervals at every horizon" if tied_all else "the differences between the filters")
    return head + " (range max/min of the position RMSE with the IF — " + "; ".join(parts) + ")"


def bottom_line(results, claim_rows: Sequence[dict], atlas_rows: Sequence[dict] | None = None,
                closest: str | None = None, replication_verdict: str | None = None) -> str:
    """The report's first paragraphs: what reproduces, what does not, why, and the closest reading —
    every number from ``results``, the claims' rows and the atlas's rows (:meth:`paperkit.atlas.Atlas.rows`)."""
    counts = {v: sum(c["verdict"] == v for c in claim_rows) for v in ("reproduced", "partly", "not reproduced",
                                                                        "not testable")}
    good = [claim_phrase(c, results) for c in claim_rows if c["verdict"] == "reproduced"]
    part = [claim_phrase(c, results) for c in claim_rows if c["verdict"] == "partly"]
    bad = [claim_phrase(c, results) for c in claim_rows if c["verdict"] == "not reproduced"]
    untested = [claim_phrase(c, results) for c in claim_rows if c["verdict"] == "not testable"]
    spread = _spread_sentence(results)
    if spread and "tied" in spread:
        bad = [spread] + bad
    out = [f"**Bottom line.** Of the {len(claim_rows)} statements of §5–§6 checked here, {counts['reproduced']} "
           f"reproduce, {counts['partly']} partly, {counts['not reproduced']} do not and {counts['not testable']} "
           "cannot be tested with these data."]
    if good:
        out.append("**What reproduces:** " + "; ".join(good) + ".")
    if part:
        out.append("**Partly:** " + "; ".join(part) + ".")
    if bad:
        out.append("**What does not reproduce:** " + "; ".join(bad) + ".")
    if untested:
        out.append("**Not testable here:** " + "; ".join(untested) + " (the reasons are in the claims' table).")
    why = []
    if atlas_rows:
        d = {r["reading"]: r["d"] for r in atlas_rows}
        best = closest or min(d, key=d.get)
        d0 = d.get("default", math.nan)
        w = (f"over {len(d)} readings of what the paper leaves unstated, the closest is **{best}** "
             f"(d = {d[best]:.2f}: a typical cell a factor {math.exp(d[best]):.1f} from the paper's)")
        w += (", the default itself" if best == "default" else
              f", against d = {d0:.2f} (a factor {math.exp(d0):.1f}) for the default reading")
        if min(d.values()) > math.log(FACTOR_NEAR):
            w += f"; no reading brings the tables within a factor {FACTOR_NEAR:g}"
        why.append(w)
    if replication_verdict:
        why.append(f"the replication experiment is {replication_verdict}")
    if why:
        out.append("**Why:** " + "; ".join(why) + ".")
    return "\n\n".join(out)


def links_text(notebooks: Sequence[str], tables: Sequence[str], base: str = "") -> str:
    """Where everything comes from: the executed notebooks, the CSV tables and the claims' checks, as
    links relative to ``report/`` (``base`` is put in front of each)."""
    nb = ", ".join(f"[{n}]({base}notebooks/{n}.ipynb)" for n in notebooks)
    tb = ", ".join(f"[{t}]({base}tables/{t}.csv)" for t in tables)
    return (f"The executed notebooks: {nb}.\n\nEvery table as CSV: {tb}.\n\nThe claims' checks and their thresholds: "
            f"[paperkit/claims.py]({base}../paperkit/claims.py).")


# ---- the atlas and the replication ----------------------------------------------------------------
def atlas_sections(atlas_rows: Sequence[dict], atlas_claims: Sequence[dict] | None = None,
                   replication_rows: Sequence[dict] | None = None, replication_verdict: str | None = None,
                   figures: dict | None = None, closest: str | None = None) -> list[Section]:
    """'The atlas' (readings × distance, claims × readings) and 'The replication experiment', with their
    figures from ``figures`` ({name: Figure}) when present."""
    figures = figures or {}
    secs = []
    if atlas_rows:
        d = {r["reading"]: r["d"] for r in atlas_rows}
        best = closest or min(d, key=d.get)
        items = [Text("Each reading is one choice for everything the paper leaves unstated; $d$ is the median over the "
                      "RMSE cells of tables 1–3 of $|\\ln(\\mathrm{ours}/\\mathrm{paper})|$ (0: identical; "
                      f"{math.log(2):.2f}: a factor 2). The closest reading is **{best}** (d = {d[best]:.2f})"
                      + (", the default itself." if best == "default" else
                         f"; the default has d = {d.get('default', math.nan):.2f}.")),
                 Table(atlas_rows, caption="Readings × distance to the paper (notebook 06).")]
        items += [figures[n] for n in ("atlas_distance", "atlas_ours_vs_paper") if n in figures]
        if atlas_claims:
            items += [Text("The verdict of every claim under every reading (the particle filters run only under the "
                           "default, so their claims are not testable under the others):"),
                      Table(atlas_claims, caption="Claims × readings.")]
        secs.append(Section("The atlas: every reading of what the paper leaves unstated", items))
    if replication_rows:
        items = [Text("Is the paper's spread between filters run-to-run variation? Each filter on measurements of its "
                      "own, the study repeated; the paper's statistic against the distribution of the replications.")]
        items.append(Table(replication_rows, caption="Replications against the paper's spread (notebook 06)."))
        if replication_verdict:
            items.append(Text(f"**Verdict:** {replication_verdict}."))
        if "atlas_replication" in figures:
            items.append(figures["atlas_replication"])
        secs.append(Section("The replication experiment", items))
    return secs


# ---- sensitivity, consistency, the reference trajectories -------------------------------------------
def sensitivity_section(sweep_rows: Sequence[dict], literal_ekf_if: float | None = None,
                        horizon: int = 4) -> Section:
    """The sensitivity sweep of notebook 05 (:func:`paperkit.presentation.tables.sensitivity_table`), with
    the EKF + IF under Q taken literally against the paper's value."""
    items = [Text("The study's filters under each reading of Q and gate quantile, and two outlier rates; "
                  f"mean position RMSE {horizon} frames ahead [m].")]
    if literal_ekf_if is not None and np.isfinite(literal_ekf_if):
        items.append(Text(f"With Q taken literally (gate 0.999) the EKF + IF gives {literal_ekf_if:.4f} m at {horizon} "
                          f"frames, against the paper's {paper.value(horizon, 'ekf', 'pos_if'):.4f} m."))
    items.append(Table(sweep_rows, caption="Sensitivity (notebook 05)."))
    return Section("Sensitivity to the readings of Q, the gate and the outlier rate", items)


def consistency_table(results) -> list[dict]:
    """Per configuration: the mean NIS of the accepted frames against its expected value (the measurement
    dimension, 3), the share of outliers and of good frames the gate rejected, the covariance resets and
    the gate lock-outs (runs in which the gate rejected every frame from some step on)."""
    from .tables import config_label
    m = MEASUREMENT_DIM
    rows = []
    for n, gate in results.settings.configs():
        if (n, gate) not in results.cells:
            continue
        c = results.cells[(n, gate)]
        nis = float(c["nis_mean"]) if "nis_mean" in c else math.nan
        rows.append({"configuration": config_label(n, gate), "mean NIS (accepted)": round(nis, 3),
                     "expected": m, "NIS / expected": round(nis / m, 3),
                     "outliers rejected %": round(100 * float(c.get("outliers_rejected", math.nan)), 2),
                     "good frames rejected %": round(100 * float(c.get("inliers_rejected", math.nan)), 3),
                     "resets (all runs)": int(np.sum(c.get("resets", 0))),
                     "lock-outs (runs)": int(np.sum(c.get("lockouts", 0)))})
    return rows


def consistency_section(results, nees_rows: Sequence[dict] | None = None) -> Section:
    """Consistency: the NIS per configuration against χ²₃'s mean, the gate's rejections and lock-outs, and,
    when given, NEES rows."""
    rows = consistency_table(results)
    text = (f"A consistent filter's normalized innovation squared (NIS) of the frames it accepts averages the "
            f"measurement dimension, {MEASUREMENT_DIM}.")
    for tag, label in (("+IF", "With the IF"), ("", "Without it")):
        nis = [r["mean NIS (accepted)"] for r in rows if ("+IF" in r["configuration"]) == bool(tag)
               and np.isfinite(r["mean NIS (accepted)"])]
        if nis:
            text += f" {label} the mean NIS ranges from {min(nis):.2f} to {max(nis):.2f}"
            text += (f" (the gate locked {sum(r['lock-outs (runs)'] for r in rows if '+IF' in r['configuration'])} "
                     "runs out in all)." if tag else " (every outlier enters the innovations).")
    items = [Text(text), Table(rows, caption="NIS, gate rejections and lock-outs per configuration (the study's cells).")]
    if nees_rows:
        inside = [r for r in nees_rows if r["steps inside %"] >= 90]
        items.append(Text(f"The NEES of the pose, $e^T P^{{-1}} e$ with 3 degrees of freedom, needs the covariances: one "
                          f"trajectory rerun with the study's measurements. {len(inside)} of the {len(nees_rows)} "
                          "configurations keep the run-averaged NEES inside its 95% bounds at 90% of the steps or more."))
        items.append(Table(nees_rows, caption="NEES (pose) and NIS per configuration, one trajectory."))
    return Section("Consistency: NIS, the gate's rejections and lock-outs", items)


def trajectories_table() -> list[dict]:
    """The six reference trajectories as assumptions: the paper shows them only as plots."""
    from ..trajectories import TRAJECTORIES
    return [{"trajectory": t.number, "name": t.name, "start (x, y, θ)": ", ".join(f"{v:.2f}" for v in t.start),
             "description": re.sub(r"\b([xy])\^w\b", r"$\1^w$", t.description)} for t in TRAJECTORIES.values()]


# ---- sections other notebooks produce ----------------------------------------------------------------
def load_tables(directory: Path, prefix: str) -> dict:
    """{name: (rows, caption)} of the CSV tables ``<prefix>*.csv`` in ``directory`` (the caption from the
    first line of the Markdown copy); empty when there are none."""
    out = {}
    for p in sorted(Path(directory).glob(f"{prefix}*.csv")):
        with open(p, newline="") as fh:
            rows = list(csv.DictReader(fh))
        md = p.with_suffix(".md")
        cap = ""
        if md.exists():
            first = md.read_text().split("\n", 1)[0]
            cap = "" if first.startswith("|") else first.strip()
        out[p.stem] = (rows, cap)
    return out


def load_findings(directory: Path, prefix: str) -> dict:
    """{name: text} of the verdicts ``<prefix>*.md`` that notebooks kept with :func:`report.finding`."""
    out = {}
    for p in sorted(Path(directory).glob(f"{prefix}*.md")):
        lines = p.read_text().splitlines()
        out[p.stem] = "\n".join(lines[1:] if lines and lines[0].startswith("<!--") else lines).strip()
    return out


def optional_sections(sppf: dict | None = None, beyond: dict | None = None, figures: dict | None = None,
                      findings: dict | None = None) -> list[Section]:
    """'The SPPF result' (tables ``sppf_*``, notebook 04) and 'Beyond the paper' (tables ``beyond_*``,
    notebooks 07 and 08): ``{name: (rows, caption)}`` as :func:`load_tables` gives; a section without tables is
    skipped. ``figures`` ({name: Figure}) and ``findings`` ({name: text}, :func:`load_findings`) with the
    section's prefix come first: the notebooks' computed verdicts, then their figures, then the tables."""
    secs = []
    for title, tabs, prefix, nb in (("The SPPF result", sppf, SPPF_PREFIX, "04"),
                                    ("Beyond the paper", beyond, BEYOND_PREFIX, "07 and 08")):
        if not tabs:
            continue
        items = [Text(t) for n, t in sorted((findings or {}).items()) if n.startswith(prefix) and t]
        items += [f for n, f in sorted((figures or {}).items()) if n.startswith(prefix)]
        items += [Text(f"Tables of notebook{'s' if 'and' in nb else ''} {nb}.")]
        items += [Table(rows, caption=cap or name) for name, (rows, cap) in tabs.items() if rows]
        secs.append(Section(title, items))
    return secs


# ---- the README's durations -------------------------------------------------------------------------
DURATIONS_START = "<!-- durations:start (written by notebooks/09_report.ipynb from report/provenance.json; do not edit) -->"
DURATIONS_END = "<!-- durations:end -->"


def _minutes(sec: float) -> str:
    return f"{sec / 60:.1f} minutes" if sec >= 90 else f"{sec:.0f} s"


def durations_markdown(prov: dict) -> str:
    """The README's sentence on how long ``make report`` takes, from the last run's provenance
    (``notebook_durations_s``, ``machine``)."""
    dur = prov.get("notebook_durations_s") or {}
    if not dur:
        return "The last run recorded no notebook durations."
    total = sum(dur.values())
    top = sorted(dur.items(), key=lambda kv: -kv[1])[:3]
    cpus = (prov.get("machine") or {}).get("cpus", "?")
    return (f"The last `make report` ({prov.get('date', 'date not recorded')}, profile `{prov.get('profile', '?')}`, "
            f"{cpus} CPUs) spent {_minutes(total)} in the notebooks, most in "
            + ", ".join(f"{nb} ({_minutes(s)})" for nb, s in top)
            + _cached_cells(prov, total)
            + "; a rerun loads the study's cells from its cache (`report/provenance.json` has every duration).")


def _cached_cells(prov: dict, total: float) -> str:
    """', with N of the study's cells loaded from an earlier run's cache' when the provenance shows cells
    written before this run began (its end minus the notebooks' durations), else ''."""
    import datetime as dt
    cells = ((prov.get("study_sources") or {}).get("cells")) or []
    try:
        start = dt.datetime.fromisoformat(prov["date"]) - dt.timedelta(seconds=total)
        old = [c for c in cells if c.get("written") and dt.datetime.fromisoformat(c["written"]) < start]
    except (KeyError, TypeError, ValueError):
        return ""
    if not old:
        return ""
    commits = sorted({str(c.get("commit", "")).split()[0][:10] for c in old} - {""})
    return (f", with {len(old)} of the study's {len(cells)} cells loaded from an earlier run's cache"
            + (f" (commit {', '.join(commits)})" if commits else "") + ", whose computing is not in these times")
