"""The tables of the accuracy–cost front (notebook 08, :mod:`paperkit.beyond_front`).

Each function takes a :class:`paperkit.beyond_front.Front` and returns a list of dicts, one per row,
for :func:`paperkit.presentation.report.markdown_table` and ``write_table``; means ± 95 % CIs are
printed with one number of decimals per column (:func:`.tables.format_ci_columns`).
"""

from __future__ import annotations

import math

import numpy as np

from .tables import MeanCI, format_ci_columns

__all__ = ["front_table", "match_table", "variant_table", "interval_text", "ratio_text"]


def _num(x, digits: int = 3):
    """A number to ``digits`` significant digits (NaN stays NaN)."""
    x = float(x)
    if not math.isfinite(x) or x == 0:
        return x
    return round(x, max(0, digits - 1 - int(math.floor(math.log10(abs(x))))))


def _sig(x, digits: int = 3) -> str:
    """``x`` to ``digits`` significant digits as text ('—' for NaN)."""
    return f"{_num(x, digits):g}" if np.isfinite(x) else "—"


def _mm(x) -> str:
    """A difference of RMSEs (given in metres) in millimetres, signed, to 1 µm."""
    return f"{1e3 * x:+.3f}" if np.isfinite(x) else "—"


def interval_text(lo: float, hi: float, digits: int = 3) -> str:
    """'[lo, hi]' to ``digits`` significant digits, or '—' without an interval."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "—"
    return f"[{_num(lo, digits):g}, {_num(hi, digits):g}]"


def ratio_text(r: tuple) -> str:
    """A (ratio, lower, upper) cost ratio as 'r [lo, hi]', with 'not testable' when the interval holds 1."""
    ratio, lo, hi = r
    if not np.isfinite(ratio):
        return "—"
    text = f"{_num(ratio):g} {interval_text(lo, hi)}"
    if np.isfinite(lo) and lo <= 1.0 <= hi and not (lo == hi == 1.0):
        text += " (not testable)"
    return text


def _runs(front, p) -> int:
    return front.runs_of(p) * len(front.settings.trajectories)


def front_table(front) -> list[dict]:
    """Every point the front draws: its RMSE 4 frames ahead (mean ± 95 % CI over its runs, and on the
    scale of all runs with the interval of the paired difference from the EKF + IF,
    :meth:`~paperkit.beyond_front.Front.common`, which the front uses), the three
    costs (median single-run time per step with the repeats' range, Tc/Tc_min with its interval, the
    batched time per run and step with its backend) and whether it is on the Pareto front of either."""
    on_single, on_batched = set(front.on_front("single")), set(front.on_front("batched"))
    timing_backend = front.single_backend(front.reference)
    steps = front.timing.get("steps", 2) - 1
    rows = []
    for p in front.shown():
        t = 1e6 * front.seconds(p) / steps
        rows.append({"point": p.label, "group": p.group, "runs": _runs(front, p),
                     "pos RMSE 4 frames [m]": MeanCI(*front.summary(p)),
                     "on all runs' scale [m] (± paired)": MeanCI(*front.common(p)),
                     f"single run [µs/step] ({timing_backend})": _sig(front.single_us(p)),
                     "range of repeats": interval_text(np.min(t), np.max(t)) if np.isfinite(t).all() else "—",
                     "Tc/Tc_min": ratio_text(front.tc_ratio(p)),
                     "batched [µs/run-step]": _sig(front.batched_us(p)), "batched backend": str(front.cells[p]["backend"]),
                     "front (single)": "yes" if p in on_single else "", "front (batched)": "yes" if p in on_batched else ""})
    return format_ci_columns(rows)


def match_table(front) -> list[dict]:
    """The PF's grid against the reference (the EKF + IF) on the PF's runs: the difference of the mean
    RMSEs with its 95 % interval (paired with common random numbers, else Welch's), relative to the
    reference's mean on those runs, the verdict, and
    the cost ratios PF / reference (single run with its interval, batched)."""
    m = front.pf_match()
    ref = m["reference"]
    rows = []
    for r in m["rows"]:
        p = r["point"]
        rows.append({"N": r["N"], "runs": _runs(front, p), "pos RMSE 4 frames [m]": MeanCI(*front.summary(p)),
                     f"minus {ref.label} [mm]": _mm(r["diff"]),
                     "95% interval [mm]": f"[{_mm(r['lo'])}, {_mm(r['hi'])}]",
                     "relative": f"{100 * r['diff'] / r['ref_mean']:+.2f}%",
                     "verdict": r["verdict"], "matches": "yes" if r["matches"] else "no",
                     f"within {100 * m['margin']:g}%": "yes" if r["within"] else "no",
                     f"Tc / Tc({ref.label})": ratio_text(front.tc_ratio(p, ref)),
                     f"batched / {ref.label}": _sig(front.batched_us(p) / front.batched_us(ref))})
    return format_ci_columns(rows)


def variant_table(front) -> list[dict]:
    """The resampling schemes and the likelihood floor at one N: each variant's RMSE, its difference
    from the default variant (residual resampling with the floor) on the same runs, and its costs
    against the default's."""
    variants = [p for p in front.points if p.group == "variant"]
    if not variants:
        return []
    base = variants[0]
    backend = front.single_backend(base)
    rows = []
    for p in variants:
        c = front.compare(p, base) if p != base else None
        rows.append({"variant": p.label, "runs": _runs(front, p), "pos RMSE 4 frames [m]": MeanCI(*front.summary(p)),
                     "minus default [mm]": _mm(c["diff"]) if c else "—",
                     "95% interval [mm]": f"[{_mm(c['lo'])}, {_mm(c['hi'])}]" if c else "—",
                     "verdict": c["verdict"] if c else "reference",
                     f"single run / default ({backend})": ratio_text(front.tc_ratio(p, base)) if p != base else "1",
                     "batched [µs/run-step]": _sig(front.batched_us(p)),
                     "batched backend": str(front.cells[p]["backend"])})
    return format_ci_columns(rows)
