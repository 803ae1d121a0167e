"""The statements of the paper's §5 and §6, checked against a study.

Each claim of :data:`paperkit.paper.TEXT_CLAIMS` has a check here that reads a
:class:`paperkit.study.Results` and returns a verdict with the numbers behind it:

* ``reproduced`` — our numbers support the statement as written;
* ``partly`` — they support part of it (some horizons, some filters, the right order of magnitude);
* ``not reproduced`` — they contradict it;
* ``not testable`` — a filter, a horizon, the timings or the predictions it needs are missing.

The thresholds are stated in each check's docstring and in the reason it returns. Comparisons of
RMSE use our means over all trajectories × runs (the paper's statistic) with their 95% intervals:

* **ties are ties** — two configurations differ only when their 95% intervals do not overlap
  (:func:`differs`); the lowest configuration and every one whose interval overlaps it are *tied*
  for best (:func:`best_group`), and then no single one is named best;
* **effects must be of the paper's size** — "A is worse than B" holds for a pair only when the
  difference is significant *and* our ratio A/B reaches at least :data:`EFFECT_SHARE` of the
  paper's ratio on the log scale (our ratio ≥ paper ratio ** EFFECT_SHARE) and at least
  :data:`MIN_EFFECT_RATIO` (:func:`effect_holds`);
* timing differences inside the Tc intervals are *not testable at this resolution*.

"Best of all configurations" means of the configurations present in the study; the reason says how
many that is when fewer than 19.
"""

from __future__ import annotations

import math
from decimal import ROUND_HALF_UP, Decimal
from typing import Callable

import numpy as np

from . import paper
from .filters import REGISTRY
from .metrics import mean_ci

__all__ = ["VERDICTS", "CHECKS", "evaluate", "roughness", "smoothness_predictions", "GAUSSIAN_FILTERS",
           "REAL_TIME_MS", "EFFECT_SHARE", "MIN_EFFECT_RATIO", "ROUGH_REPRODUCED", "ROUGH_PARTLY", "differs",
           "best_group", "effect_holds", "PF_RATIO_REPRODUCED", "PF_RATIO_PARTLY", "consistency_runs"]

VERDICTS = ("reproduced", "partly", "not reproduced", "not testable")
GAUSSIAN_FILTERS = tuple(n for n in paper.FILTER_ORDER if REGISTRY[n].family == "gaussian")
REAL_TIME_MS = 1000.0 / 30.0          # the frame period, 33.3 ms
ALL_CONFIGS = sum(1 + REGISTRY[n].paper_gate for n in paper.FILTER_ORDER)   # 19
L = paper.LABELS
_V, _T = paper.value, paper.text_value        # the published numbers: tables, text (paper.py)

#: an effect counts when our ratio reaches the paper's ratio to this power (on the log scale, this share
#: of the paper's effect): with the paper's 4× gap, ours must be at least 2×
EFFECT_SHARE = 0.5
#: and in any case at least this ratio (a 10% difference), however small the paper's effect
MIN_EFFECT_RATIO = 1.1
#: the PF's predictions are "not smooth" when their roughness is this many times the comparison's
ROUGH_REPRODUCED, ROUGH_PARTLY = 2.0, 1.2
#: our Tc(PF)/Tc(EKF + IF) agrees with the paper's within this factor (reproduced), or this (partly)
PF_RATIO_REPRODUCED, PF_RATIO_PARTLY = 2.0, 4.0


def differs(a: tuple, b: tuple) -> bool:
    """Two (mean, 95% CI half-width) differ when their intervals do not overlap (a NaN width counts as 0)."""
    (ma, ca), (mb, cb) = a, b
    ca, cb = (c if np.isfinite(c) else 0.0 for c in (ca, cb))
    return ma + ca < mb - cb or mb + cb < ma - ca


def best_group(summaries: dict) -> tuple:
    """(the key of the lowest finite mean, the keys tied with it): every key whose interval overlaps the
    lowest's, the lowest first, then by mean. ``summaries``: {key: (mean, CI half-width)}."""
    fin = {k: v for k, v in summaries.items() if np.isfinite(v[0])}
    k0 = min(fin, key=lambda k: fin[k][0])
    tied = sorted((k for k in fin if not differs(fin[k], fin[k0])), key=lambda k: (k != k0, fin[k][0]))
    return k0, tied


def effect_holds(ours_hi: tuple, ours_lo: tuple, paper_ratio: float) -> tuple[bool, bool, float]:
    """Is the first (mean, CI) significantly above the second, with an effect of the paper's order?
    Returns (significant, large enough, our ratio); large enough: ratio ≥ max(MIN_EFFECT_RATIO,
    paper_ratio ** EFFECT_SHARE)."""
    r = ours_hi[0] / ours_lo[0]
    need = max(MIN_EFFECT_RATIO, paper_ratio ** EFFECT_SHARE if paper_ratio > 1 else MIN_EFFECT_RATIO)
    sig = differs(ours_hi, ours_lo) and ours_hi[0] > ours_lo[0]
    return sig, r >= need, r


def _group_text(results, tied, h, what="pos", unit="m") -> str:
    """'best UKF + IF 0.0068 m' or 'tied for best: 7 configurations (EKF + IF, …) at 0.0068 m'."""
    m = results.summary(*tied[0], h, what)[0]
    if len(tied) == 1:
        return f"best {_cfg(*tied[0])} {m:.4f} {unit}"
    names = ", ".join(_cfg(*k) for k in tied[:4]) + (", …" if len(tied) > 4 else "")
    return f"tied for best: {len(tied)} configurations ({names}) within their 95% intervals of {m:.4f} {unit}"


def _printed(v: float, places: int) -> str:
    """A published value rounded half up to ``places`` decimals, as a reader rounds the printed digits
    (0.125 -> 0.13, where formatting the float gives 0.12)."""
    return str(Decimal(repr(v)).quantize(Decimal(1).scaleb(-places), rounding=ROUND_HALF_UP))


def _cfg(name: str, gate: bool) -> str:
    return L[name] + (" + IF" if gate else "")


def _out(verdict: str, we_find: str, reason: str, numbers: dict | None = None, paper_says: str = "") -> dict:
    assert verdict in VERDICTS
    return {"verdict": verdict, "we find": we_find, "reason": reason, "numbers": numbers or {},
            "paper says": paper_says}


def _untestable(reason: str, paper_says: str = "") -> dict:
    return _out("not testable", "—", reason, {}, paper_says)


def _missing(results, configs) -> list[str]:
    return [_cfg(n, g) for n, g in configs if (n, g) not in results.cells]


def _need(results, configs=(), horizons=(), timing=False):
    """The reason a check cannot run, or None."""
    miss = _missing(results, configs)
    if miss:
        return f"not in this study: {', '.join(miss)}"
    hs = [h for h in horizons if h not in results.settings.horizons]
    if hs:
        return f"horizon(s) {hs} not in this study"
    if timing:
        tmiss = [_cfg(n, g) for n, g in configs if (n, g) not in results.timings]
        if not results.timings or tmiss:
            return "no timings for " + (", ".join(tmiss) if tmiss else "this study") + " (run_study(timing=True))"
    return None


def _pos(results, name, gate, h, what="pos"):
    return results.summary(name, gate, h, what)


def _subset_note(results) -> str:
    n = len(results.cells)
    return "" if n >= ALL_CONFIGS else f" (only {n} of the {ALL_CONFIGS} configurations were run)"


def _best(results, h, what="pos"):
    """(configuration key, mean) of the lowest finite mean at horizon h."""
    means = {k: _pos(results, *k, h, what)[0] for k in results.cells}
    means = {k: v for k, v in means.items() if np.isfinite(v)}
    k = min(means, key=means.get)
    return k, means


def _tc(results, name, gate, h) -> float:
    return results.tc_seconds(name, gate, h)


# ---- the checks -------------------------------------------------------------------------------
def pf_best_1_4(results, predictions=None) -> dict:
    """At 1 and at 4 frames: is our PF the lowest position RMSE of all configurations, significantly
    (its 95% interval below every other's)? A horizon where the PF is tied with the lowest (the
    intervals overlap) counts as half. Reproduced if the PF is significantly lowest at both, partly if
    it is lowest or tied at one at least, else not reproduced."""
    says = f"PF lowest position RMSE: {_V(1, 'pf', 'pos'):.4f} m (1 frame), {_V(4, 'pf', 'pos'):.4f} m (4 frames)"
    why = _need(results, [("pf", False)], (1, 4))
    if why:
        return _untestable(why, says)
    nums, wins, ties, parts = {}, 0, 0, []
    for h in (1, 4):
        _, means = _best(results, h)
        k0, tied = best_group({k: _pos(results, *k, h) for k in means})
        pf = means.get(("pf", False), math.nan)
        second = min((v for kk, v in means.items() if kk != ("pf", False)), default=math.nan)
        nums[f"pf_{h}"], nums[f"best_other_{h}"], nums[f"tied_{h}"] = pf, second, len(tied)
        win = tied == [("pf", False)]
        tie = not win and ("pf", False) in tied
        wins, ties = wins + win, ties + tie
        state = "significantly lowest" if win else "tied for best" if tie else "not lowest"
        parts.append(f"{h} frame{'s' if h > 1 else ''}: PF {pf:.4f} m ({state}); {_group_text(results, tied, h)}")
    verdict = "reproduced" if wins == 2 else "partly" if wins + ties else "not reproduced"
    return _out(verdict, "; ".join(parts),
                f"the PF is significantly the lowest at {wins} of the 2 horizons and tied for best at {ties} "
                f"(ties: 95% intervals overlap){_subset_note(results)}.", nums, says)


def sppf_if_best_8(results, predictions=None) -> dict:
    """Reproduced if SPPF + IF has significantly the lowest mean position RMSE of all configurations at
    8 frames; partly if it is tied for best or significantly below the PF; else not reproduced."""
    says = f"8 frames: SPPF + IF {_V(8, 'sppf', 'pos_if'):.4f} m < PF {_V(8, 'pf', 'pos'):.4f} m"
    why = _need(results, [("sppf", True), ("pf", False)], (8,))
    if why:
        return _untestable(why, says)
    _, means = _best(results, 8)
    k, tied = best_group({kk: _pos(results, *kk, 8) for kk in means})
    s_, p_ = _pos(results, "sppf", True, 8), _pos(results, "pf", False, 8)
    s, p = s_[0], p_[0]
    nums = {"sppf_if_8": s, "pf_8": p, "best": _cfg(*k), "best_8": means[k], "tied": [_cfg(*t) for t in tied]}
    find = f"SPPF + IF {s:.4f} m, PF {p:.4f} m; {_group_text(results, tied, 8)}"
    if tied == [("sppf", True)]:
        return _out("reproduced", find, f"SPPF + IF is significantly the lowest at 8 frames{_subset_note(results)}.",
                    nums, says)
    if ("sppf", True) in tied:
        return _out("partly", find, "SPPF + IF is tied for best (95% intervals overlap).", nums, says)
    if differs(s_, p_) and s < p:
        return _out("partly", find, "SPPF + IF is significantly below the PF, but not the lowest.", nums, says)
    return _out("not reproduced", find, "SPPF + IF is not significantly better than the PF at 8 frames.", nums, says)


def ekf_if_tradeoff(results, predictions=None) -> dict:
    """Per horizon two conditions: EKF + IF within the three lowest position RMSE of the w/IF column
    (paper: 2nd/2nd/3rd; ranks with ties by the 95% intervals, :func:`paperkit.presentation.tables.ranks`)
    and the fastest of the w/IF column (tied with its fastest: its Tc/Tc_min interval, paired by timing
    round, reaches 1). Reproduced if all hold, partly if some, else not reproduced."""
    rk = "/".join(paper.TABLES[h]["ekf"]["pos_if"].rank for h in (1, 4, 8))
    says = f"EKF + IF position rank {rk} at 1/4/8 frames, Tc/Tcmin = {_V(1, 'ekf', 'tc_if'):g} (fastest)"
    hs = [h for h in (1, 4, 8) if h in results.settings.horizons]
    why = _need(results, [("ekf", True)], timing=True) or (None if hs else "none of the horizons 1, 4, 8 was run")
    if why:
        return _untestable(why, says)
    from .presentation.tables import ranks
    nums, parts, ok = {}, [], 0
    gated = [k for k in results.cells if k[1]]
    for h in hs:
        summ = {k: _pos(results, *k, h) for k in gated}
        rk = ranks({k: v[0] for k, v in summ.items()}, 4, cis={k: v[1] for k, v in summ.items()})[("ekf", True)] or ">c"
        tied_at = sum(1 for k in gated if k != ("ekf", True) and not differs(summ[k], summ[("ekf", True)]))
        ratio = {k: results.tc_ratio_interval(*k, h) for k in gated if k in results.timings}    # Tc/Tc_min
        fastest = min(ratio, key=lambda k: ratio[k][0])
        fast_tied = sorted((k for k, (r, lo, _) in ratio.items() if (lo <= 1 if np.isfinite(lo) else r <= 1)),
                           key=lambda k: (k != fastest, ratio[k][0]))
        is_fast = ("ekf", True) in fast_tied
        nums[f"pos_rank_{h}"], nums[f"fastest_{h}"] = rk, _cfg(*fastest)
        nums[f"pos_tied_{h}"], nums[f"fastest_tied_{h}"] = tied_at, [_cfg(*k) for k in fast_tied]
        ok += (rk in "abc") + is_fast
        parts.append(f"{h}: rank {rk}" + (f" (tied with {tied_at} others)" if tied_at else "")
                     + (f", fastest {_cfg(*fastest)}" if len(fast_tied) == 1
                        else f", fastest tied: {', '.join(_cfg(*k) for k in fast_tied)}"))
    total = 2 * len(hs)
    verdict = "reproduced" if ok == total else "partly" if ok else "not reproduced"
    return _out(verdict, "; ".join(parts),
                f"{ok} of {total} conditions hold (top-3 position RMSE among the w/IF configurations, ties by the "
                f"95% intervals; fastest w/IF, ties by the Tc intervals){_subset_note(results)}.", nums, says)


def _paired(results, name, h):
    """Mean and 95% CI of the per-run difference (w/IF − wo/IF) of position RMSE (common numbers)."""
    d = results.rmse(name, True, h, "pos") - results.rmse(name, False, h, "pos")
    m, ci = mean_ci(d)
    return float(m), float(ci)


def if_improves_gaussian(results, predictions=None) -> dict:
    """For every Gaussian filter present and every horizon, the paired per-run difference of position
    RMSE (w/IF − wo/IF). A pair counts as improved if its mean is < 0 and significantly so if the
    95% CI lies below 0. Reproduced if all pairs improve significantly, partly if at least half
    improve, else not reproduced."""
    present = [n for n in GAUSSIAN_FILTERS if (n, True) in results.cells and (n, False) in results.cells]
    paper_pairs = [(n, h) for n in GAUSSIAN_FILTERS for h in (1, 4, 8)]
    p_better = sum(paper.value(h, n, "pos_if") < paper.value(h, n, "pos") for n, h in paper_pairs)
    says = f"IF improves every Gaussian filter (the paper's tables: {p_better} of {len(paper_pairs)} pairs lower w/IF)"
    if not present:
        return _untestable("no Gaussian filter with and without the IF in this study", says)
    nums, better, signif, worse = {}, 0, 0, []
    for n in present:
        for h in results.settings.horizons:
            m, ci = _paired(results, n, h)
            nums[f"{n}_{h}"] = m
            better += m < 0
            signif += (m + ci) < 0 if np.isfinite(ci) else False
            if m >= 0:
                worse.append(f"{L[n]} at {h}")
    total = len(present) * len(results.settings.horizons)
    verdict = "reproduced" if signif == total else "partly" if better >= total / 2 else "not reproduced"
    shown = list(nums.items())
    nums.update(pairs=total, pairs_lower=better, pairs_significant=signif)
    missing = [L[n] for n in GAUSSIAN_FILTERS if n not in present]
    reason = (f"{better} of {total} (filter, horizon) pairs are lower with the IF, {signif} significantly"
              + (f"; not lower: {', '.join(worse)}" if worse else "")
              + (f"; not run: {', '.join(missing)}" if missing else "") + ".")
    return _out(verdict, "mean change of position RMSE with the IF: "
                + ", ".join(f"{k} {v:+.4f}" for k, v in shown[:6]) + (" …" if len(shown) > 6 else ""),
                reason, nums, says)


def pf_5x_ekf_if(results, predictions=None) -> dict:
    """Tc(PF) / Tc(EKF + IF) at 1 frame, single run (the paper's Tc: one run over a whole trajectory,
    the study's timings) with its 95% interval, against the text's "about N times"
    (``pf_over_ekf_if_per_period``): reproduced within a factor PF_RATIO_REPRODUCED, partly within
    PF_RATIO_PARTLY, else not reproduced; not testable at this resolution when the interval spans both
    sides of a boundary. Beside it: the batched ratio (µs per run-step of the study's cells, R runs at
    once), which the paper's claim is not about, and the columns the paper's tables mix: table 1's
    Tc/Tcmin of the PF is against the EKF *without* the IF (the wo/IF column's Tc_min). The ratios
    are paired by timing round (:meth:`paperkit.study.Results.tc_pair`)."""
    text = _T("pf_over_ekf_if_per_period")
    table = _V(1, "pf", "tc")
    says = (f"Tc(PF)/Tc(EKF + IF) ≈ {text:g} (text, §6); table 1's {table:.3f} is Tc(PF)/Tc(EKF) without the IF "
            f"(tables 2, 3: {_V(4, 'pf', 'tc'):.1f}, {_V(8, 'pf', 'tc'):.1f})")
    why = _need(results, [("pf", False), ("ekf", True)], (1,), timing=True)
    if why:
        return _untestable(why, says)
    nums = {}
    for h in results.settings.horizons:
        r, lo, hi = results.tc_pair(("pf", False), ("ekf", True), h)
        nums[f"ratio_{h}"], nums[f"ratio_ci_{h}"] = r, (lo, hi)
    if ("ekf", False) in results.timings:
        nums["ratio_noif_1"] = results.tc_pair(("pf", False), ("ekf", False), 1)[0]
    cells = results.cells
    if all("elapsed" in cells[k] and "runs_total" in cells[k] for k in (("pf", False), ("ekf", True))):
        nums["batched_ratio"] = (results.batched_us_per_run_step("pf", False)
                                 / results.batched_us_per_run_step("ekf", True))
    r, (lo, hi) = nums["ratio_1"], nums["ratio_ci_1"]
    f = max(r / text, text / r)

    def band(x):
        g = max(x / text, text / x)
        return 0 if g <= PF_RATIO_REPRODUCED else 1 if g <= PF_RATIO_PARTLY else 2
    find = ("single run (the paper's Tc): " + ", ".join(
        f"{h} frame(s) {nums[f'ratio_{h}']:.1f}×" for h in results.settings.horizons)
        + (f" [1 frame: {lo:.1f}, {hi:.1f}]" if np.isfinite(lo) else "")
        + (f"; against the EKF without the IF (table 1's columns) {nums['ratio_noif_1']:.1f}×" if "ratio_noif_1" in nums else "")
        + (f"; batched (µs per run-step, the study's cells) {nums['batched_ratio']:.1f}×" if "batched_ratio" in nums else ""))
    if np.isfinite(lo) and np.isfinite(hi) and not band(lo) == band(r) == band(hi):
        return _out("not testable", find, f"not testable at this resolution: the 95% interval [{lo:.1f}, {hi:.1f}] of "
                    f"the single-run ratio spans the boundary of a verdict (factor {PF_RATIO_REPRODUCED:g}/"
                    f"{PF_RATIO_PARTLY:g} from {text:g}).", nums, says)
    verdict = ("reproduced", "partly", "not reproduced")[band(r)]
    return _out(verdict, find,
                f"the claim is about the single-run Tc; at 1 frame our ratio is {r:.1f}, a factor {f:.1f} from the "
                f"text's {text:g} (reproduced within {PF_RATIO_REPRODUCED:g}, partly within {PF_RATIO_PARTLY:g})."
                + (_why_pf_costs(results, nums) if r > text * PF_RATIO_PARTLY else ""), nums, says)


def _on_kernels(results, configs) -> bool:
    """Whether every configuration of ``configs`` was timed on the compiled kernels, where a filter costs
    its arithmetic (the explanations below hold there; NumPy's single runs cost per-call overhead)."""
    return {str(results.timings[c].get("backend", "")) for c in configs} == {"numba"}


def _why_pf_costs(results, nums) -> str:
    """Why the compiled PF costs far more than the text's ratio (attached only to a ratio above its 'partly'
    band): its work is per particle, and its h-frame prediction moves the whole cloud (with fresh process
    noise under ``predict_noise``); 'grows with the horizon' only where the ratio rises from each horizon to
    the next beyond the timing noise (the intervals apart)."""
    s, hs = results.settings, results.settings.horizons
    noisy = REGISTRY["pf"].OPTIONS["predict_noise"].default
    if not _on_kernels(results, (("pf", False), ("ekf", True))):
        return ""
    rises = len(hs) > 1 and all(nums[f"ratio_ci_{a}"][1] < nums[f"ratio_ci_{b}"][0] for a, b in zip(hs, hs[1:]))
    grows = (f" and grows with the horizon ({nums[f'ratio_{hs[0]}']:.0f}× at {hs[0]} frame(s), "
             f"{nums[f'ratio_{hs[-1]}']:.0f}× at {hs[-1]})" if rises else "")
    return (f" Here each filter costs its arithmetic (compiled kernels): per frame the PF moves its {s.particles} particles "
            "through f with process noise and weighs them, and its h-frame prediction moves the whole cloud h frames "
            "ahead" + (" with fresh noise" if noisy else "") + ", where the EKF + IF updates one mean and covariance and "
            f"iterates f on one mean, so the ratio is of the order of the number of particles{grows}. The paper's "
            "ratio fits timings dominated by a fixed cost per call (Matlab 7), which a vectorized PF pays about as "
            "often per frame as the EKF.")


def sppf_gmsppf_costliest(results, predictions=None) -> dict:
    """In each Tc column (w/IF, wo/IF) at each horizon, are the GMSPPF and SPPF the two costliest
    filters, each above the third beyond the timing noise (its Tc ratio to the third's, paired by timing
    round, with a 95% interval wholly above 1)? A column whose order the intervals do not resolve is not
    testable at this resolution and left out; not testable when no column is resolved. Reproduced if
    in every resolved column, partly if in some or if one of them is the costliest in every column,
    else not reproduced."""
    costly = [_V(h, n, c) for h in (1, 4, 8) for n in ("gmsppf", "sppf") for c in ("tc_if", "tc")]
    others = [v for h in (1, 4, 8) for n in paper.FILTER_ORDER if n not in ("gmsppf", "sppf")
              for c in ("tc_if", "tc") if (v := _V(h, n, c)) is not None]
    says = (f"GMSPPF and SPPF: Tc/Tcmin {min(costly):.0f}–{max(costly):.0f}, "
            f"all others ≤ {math.ceil(max(others))}")
    why = _need(results, [("sppf", True), ("sppf", False), ("gmsppf", True), ("gmsppf", False)], timing=True)
    if why:
        return _untestable(why, says)
    cols, top2, top1, resolved, nums = 0, 0, 0, 0, {}
    for h in results.settings.horizons:
        for gate in (True, False):
            keys = [k for k in results.timings if k[1] == gate]
            order = sorted(keys, key=lambda k: -results.tc_ratio(*k, h))
            ok = len(order) < 3 or all(results.tc_apart(k, order[2], h) for k in order[:2])
            cols += 1
            is_top2 = {k[0] for k in order[:2]} == {"sppf", "gmsppf"}
            top1 += order[0][0] in ("sppf", "gmsppf")
            nums[f"costliest_{h}_{'if' if gate else 'noif'}"] = [_cfg(*k) for k in order[:3]]
            if is_top2 and not ok:
                continue                      # the right order, but inside the noise
            resolved += 1
            top2 += is_top2
    if not resolved:
        return _out("not testable", f"one of them is the costliest in {top1} of {cols} columns",
                    "not testable at this resolution: in every column the Tc intervals of the two costliest "
                    "overlap the third's.", nums, says)
    verdict = "reproduced" if top2 == resolved else "partly" if (top2 or top1 == cols) else "not reproduced"
    return _out(verdict, f"the two costliest are GMSPPF and SPPF, apart from the third, in {top2} of {resolved} "
                f"resolved columns ({cols - resolved} inside the noise); one of them is the costliest in {top1} of {cols}",
                f"checked every Tc column and horizon with the Tc intervals{_subset_note(results)}.", nums, says)


def _overhead(results, name, paper_pct: dict, says: str) -> dict:
    """IF overhead Tc(w/IF)/Tc(wo/IF) − 1 per horizon, with its 95% interval over the timing repeats
    (:meth:`paperkit.study.Results.tc_pair`, paired by timing round), against the paper's percentage.
    A horizon whose interval contains 0 and is wider than the paper's effect is *not testable at this
    resolution*; the others agree if the overhead is of the paper's size, paper / 2 ≤ ours ≤ 2 × paper (a
    resolved overhead a tenth of the paper's does not). Not testable when no horizon is resolved; reproduced if
    every resolved horizon agrees; partly if some agree or every overhead is below 25% (the IF is
    cheap, the size differs); else not reproduced."""
    why = _need(results, [(name, True), (name, False)], timing=True)
    if why:
        return _untestable(why, says)
    nums, agree, small, resolved = {}, 0, 0, 0
    hs = results.settings.horizons
    parts = []
    for h in hs:
        r, lo, hi = results.tc_pair((name, True), (name, False), h)
        o, olo, ohi = 100 * (r - 1), 100 * (lo - 1), 100 * (hi - 1)
        nums[f"overhead_pct_{h}"], nums[f"overhead_ci_{h}"] = o, (olo, ohi)
        p = paper_pct.get(h, paper_pct.get(None))
        unresolved = np.isfinite(olo) and olo <= 0 <= ohi and (ohi - olo) > (p or 0)
        parts.append(f"{h} frame(s): {o:+.1f}% [{olo:+.1f}, {ohi:+.1f}]" if np.isfinite(olo) else f"{h} frame(s): {o:+.1f}%")
        if unresolved:
            continue
        resolved += 1
        agree += p is not None and p / 2 <= o <= 2 * p
        small += o < 25
    if not resolved:
        return _out("not testable", "; ".join(parts), "not testable at this resolution: at every horizon the 95% "
                    "interval of the overhead contains 0 and is wider than the paper's effect." + _why_cheap(results, name),
                    nums, says)
    verdict = "reproduced" if agree == resolved else "partly" if (agree or small == resolved) else "not reproduced"
    return _out(verdict, "; ".join(parts),
                f"{resolved} of {len(hs)} horizons resolved by the timing repeats; of those, {agree} within a factor 2 "
                f"of the paper's and {small} below 25%." + (_why_cheap(results, name) if small == resolved else ""),
                nums, says)


def _why_cheap(results, name) -> str:
    """Why the IF costs next to nothing in the compiled kernels (when both configurations were timed on
    them; attached where every resolved overhead is small, or none is resolved): the Mahalanobis distance
    it tests is computed on every measured frame with or without it (the NIS), so it adds one comparison,
    and skips the measurement update on the frames it rejects (their share over the study's frames, from
    the gated cell, when recorded)."""
    if not _on_kernels(results, ((name, True), (name, False))):
        return ""
    rejected = results.cells[(name, True)].get("rejected")
    share = "" if rejected is None else f" ({100 * float(np.mean(rejected)):.1f}% of the study's frames)"
    return (f" Here the {L[name]} computes the innovation's Mahalanobis distance on every measured frame, with the IF or "
            "without it (it is the NIS of the consistency checks): the IF adds only its comparison with the threshold, "
            f"and skips the measurement update on the frames it rejects{share}, so an overhead near zero, or below it, "
            "is what this implementation predicts; the work the paper's percentage measures, computing that distance, "
            "is paid here by both configurations.")


def if_overhead_ekf(results, predictions=None) -> dict:
    """See :func:`_overhead`; the paper's percentages at 1, 4 and 8 frames (paper.TEXT_VALUES)."""
    pct = {h: _T(f"if_overhead_ekf_{h}") for h in (1, 4, 8)}
    return _overhead(results, "ekf", pct, "IF overhead on the EKF: " + ", ".join(f"{v:g}%" for v in pct.values()))


def if_overhead_sppf(results, predictions=None) -> dict:
    """See :func:`_overhead`; the paper gives one percentage for every horizon (paper.TEXT_VALUES)."""
    pct = _T("if_overhead_sppf")
    return _overhead(results, "sppf", {None: pct}, f"IF overhead on the SPPF: about {pct:g}%")


def roughness(pred: np.ndarray) -> float:
    """Mean squared second difference of the predicted positions, ‖p_(k+1) − 2p_k + p_(k−1)‖² [m²],
    averaged over runs and the steps where it is defined (NaN predictions past the end skipped)."""
    p = np.asarray(pred, dtype=float)[..., :2]
    d2 = p[:, 2:] - 2 * p[:, 1:-1] + p[:, :-2]
    return float(np.nanmean(np.sum(d2**2, axis=-1)))


def smoothness_predictions(settings, trajectory: int = 2, runs: int | None = None, horizon: int = 4) -> dict:
    """4-frame predictions of the PF and the EKF with and without the IF on one trajectory (the paper's
    figures PF_4fr, EKF_wIF, EKF_woIF), with the study's measurements, particle counts and filter
    streams: {(name, gate): pred, 'truth': x}."""
    import dataclasses
    from . import study
    from .filters import make_filter
    s = dataclasses.replace(settings, trajectories=(trajectory,), runs=runs or min(settings.runs, 5))
    model, y, u, x_true, _ = study.stacked_data(s)
    out = {"truth": x_true}
    for name, gate in (("pf", False), ("ekf", True), ("ekf", False)):
        flt = make_filter(name, model, gate=gate, gate_probability=s.gate_probability if gate else None,
                          **study.filter_options(name, s))
        out[(name, gate)] = flt.run(y, u, horizons=(horizon,), rng=study.filter_rng(s, name)).pred[horizon]
    return out


def consistency_runs(settings, trajectory: int = 2, runs: int | None = None, configs=None) -> list[dict]:
    """NEES of the pose (x^w, y^w, θ; 3 degrees of freedom) and NIS of every configuration on one
    trajectory, with the study's measurements, options and filter streams and the covariances the
    study's cells do not store: per configuration the mean NEES, the 95% bounds of a run-average of
    χ²₃ and the share of steps whose run-average lies inside them, and the mean NIS of the accepted
    frames (:func:`paperkit.metrics.consistency`, :func:`paperkit.metrics.accepted_nis`)."""
    import dataclasses
    from . import metrics, study
    from .filters import make_filter
    s = dataclasses.replace(settings, trajectories=(trajectory,), runs=runs or min(settings.runs, 5))
    rows = []
    for name, gate in (configs or s.configs()):
        model, y, u, x_true, _ = study.stacked_data(s, name)
        flt = make_filter(name, model, gate=gate, gate_probability=s.gate_probability if gate else None,
                          **study.filter_options(name, s))
        res = flt.run(y, u, horizons=(), rng=study.filter_rng(s, name), store_covariance=True)
        e = metrics.nees(res.x, res.P, x_true, components=(0, 1, 2))
        c = metrics.consistency(e, 3)
        rows.append({"configuration": _cfg(name, gate), "mean NEES (pose)": round(c["mean"], 3), "expected": 3,
                     "95% bounds (run-average)": f"{c['lower']:.2f}–{c['upper']:.2f}",
                     "steps inside %": round(100 * c["inside"], 1),
                     "mean NIS (accepted)": round(float(metrics.accepted_nis(res)), 3)})
    return rows


def pf_not_smooth(results, predictions=None) -> dict:
    """Roughness (:func:`roughness`) of the PF's 4-frame predictions over that of the EKF + IF (figure
    EKF_wIF) and, where given, of the EKF without the IF (figure EKF_woIF, the paper's text compares
    PF_4fr with it); the true trajectory's roughness is reported beside them. Reproduced if the PF is
    at least ROUGH_REPRODUCED times as rough as every comparison given, partly if at least ROUGH_PARTLY
    times as rough as one of them, else not reproduced. Needs ``predictions`` (:func:`smoothness_predictions`)."""
    says = ("the PF's 4-frame prediction is not smooth (figure PF_4fr against EKF_woIF in the text; EKF_wIF "
            "is the smooth one)")
    if predictions is None or ("pf", False) not in predictions or ("ekf", True) not in predictions:
        return _untestable("needs the PF's and the EKF + IF's predicted trajectories "
                           "(claims.smoothness_predictions), not given here", says)
    rp = roughness(predictions[("pf", False)])
    nums = {"roughness_pf": rp, "roughness_ekf_if": roughness(predictions[("ekf", True)])}
    if ("ekf", False) in predictions:
        nums["roughness_ekf_noif"] = roughness(predictions[("ekf", False)])
    if "truth" in predictions:
        nums["roughness_truth"] = roughness(predictions["truth"])
    ratios = {"EKF + IF": rp / nums["roughness_ekf_if"]}
    if "roughness_ekf_noif" in nums:
        ratios["EKF"] = rp / nums["roughness_ekf_noif"]
    nums["ratio"] = ratios["EKF + IF"]
    if "EKF" in ratios:
        nums["ratio_noif"] = ratios["EKF"]
    verdict = ("reproduced" if min(ratios.values()) >= ROUGH_REPRODUCED
               else "partly" if max(ratios.values()) >= ROUGH_PARTLY else "not reproduced")
    find = (f"mean squared second difference of the 4-frame predictions: PF {rp:.3g} m², EKF + IF "
            f"{nums['roughness_ekf_if']:.3g} m²" + (f", EKF {nums['roughness_ekf_noif']:.3g} m²" if "roughness_ekf_noif" in nums else "")
            + (f"; the true trajectory {nums['roughness_truth']:.3g} m²" if "roughness_truth" in nums else ""))
    reason = ("the PF's predictions are " + ", ".join(f"{v:.3g}× as rough as the {k}'s" for k, v in ratios.items())
              + (f"; every prediction is {min(nums['roughness_ekf_if'], rp) / nums['roughness_truth']:.0f}× or more "
                 "as rough as the truth (the measurement noise passes into all of them)" if nums.get("roughness_truth") else "")
              + f" (reproduced from {ROUGH_REPRODUCED:g}× against every comparison, partly from {ROUGH_PARTLY:g}× "
              "against one).")
    return _out(verdict, find, reason, nums, says)


def sppf_gmsppf_heading(results, predictions=None) -> dict:
    """At 4 and 8 frames, with the IF, each of GMSPPF and SPPF against each of CDKF, SR-UKF, SR-CDKF
    (12 pairs). A pair holds when our heading RMSE of the particle filter is significantly higher
    (95% intervals apart) *and* by an effect of the paper's order (:func:`effect_holds`: our ratio ≥
    max(MIN_EFFECT_RATIO, the paper's ratio ** EFFECT_SHARE)). Reproduced if every pair holds, partly if
    at least half, else not reproduced. The same count without the IF is reported beside it."""
    a, b = ("gmsppf", "sppf"), ("cdkf", "srukf", "srcdkf")
    ref = [_V(h, n, "head_if") for n in b for h in (4, 8)]
    says = ("4, 8 frames w/IF: " + ", ".join(
        f"{L[n]} {_printed(_V(4, n, 'head_if'), 3)}/{_printed(_V(8, n, 'head_if'), 3)}" for n in a)
        + f" rad vs {', '.join(L[n] for n in b)} {_printed(min(ref), 2)}–{_printed(max(ref), 2)} rad")
    hs = [h for h in (4, 8) if h in results.settings.horizons]
    if not hs:
        return _untestable("horizons 4 and 8 not in this study", says)
    counts, ratios, small = {}, {}, {}
    for gate in (True, False):
        col = "head_if" if gate else "head"
        pa = [n for n in a if (n, gate) in results.cells]
        pb = [n for n in b if (n, gate) in results.cells]
        pairs = [(x, y, h) for x in pa for y in pb for h in hs]
        held, sig_small = 0, 0
        for x, y, h in pairs:
            sig, big, r = effect_holds(_pos(results, x, gate, h, "head"), _pos(results, y, gate, h, "head"),
                                       _V(h, x, col) / _V(h, y, col))
            held += sig and big
            sig_small += sig and not big
            ratios.setdefault(gate, []).append(r)
        counts[gate], small[gate] = (held, len(pairs)), sig_small
    w, n = counts[True]
    if n == 0:
        return _untestable("needs GMSPPF or SPPF and CDKF, SR-UKF or SR-CDKF with the IF; " +
                           _need(results, [(x, True) for x in a + b]), says)
    pr = [_V(h, x, "head_if") / _V(h, y, "head_if") for x in a for y in b for h in hs]
    verdict = "reproduced" if w == n else "partly" if w >= n / 2 else "not reproduced"
    full = n == 2 * 3 * len(hs)
    rr = ratios[True]
    return _out(verdict, f"heading worse by an effect of the paper's order in {w} of {n} pairs w/IF "
                f"({small[True]} more significant but small), {counts[False][0]} of {counts[False][1]} wo/IF; "
                f"our ratios {min(rr):.3f}–{max(rr):.3f}× against the paper's {min(pr):.1f}–{max(pr):.1f}×",
                "counted (particle filter, Gaussian filter, horizon) pairs with the IF"
                + ("" if full else " among the filters present")
                + f"; a pair holds when the intervals are apart and our ratio reaches {MIN_EFFECT_RATIO:g} and the "
                f"paper's ratio to the power {EFFECT_SHARE:g}.",
                {"worse_if": w, "pairs_if": n, "worse_noif": counts[False][0], "pairs_noif": counts[False][1],
                 "significant_small_if": small[True], "ratio_min_if": min(rr), "ratio_max_if": max(rr),
                 "paper_ratio_min": min(pr), "paper_ratio_max": max(pr)}, says)


def ekf_realtime(results, predictions=None) -> dict:
    """Our EKF time per step of a 4-frame prediction (with and without the IF) against the 33.3 ms
    frame period: reproduced if both are below it."""
    says = f"EKF 4-frame prediction: {_T('ekf_ms_per_cycle'):g} ms per cycle (Matlab 7), < {_T('frame_period_ms'):.1f} ms"
    h = 4 if 4 in results.settings.horizons else max(results.settings.horizons)
    present = [g for g in (True, False) if ("ekf", g) in results.timings]
    if not present:
        return _untestable(_need(results, [("ekf", True)], timing=True) or "no EKF timing", says)
    steps = results.settings.steps
    nums = {f"ms_per_step_{'if' if g else 'noif'}": 1000 * _tc(results, "ekf", g, h) / steps for g in present}
    worst = max(nums.values())
    verdict = "reproduced" if worst < REAL_TIME_MS else "not reproduced"
    return _out(verdict, ", ".join(f"{'with' if k.endswith('_if') else 'without'} IF {v:.3f} ms" for k, v in nums.items())
                + f" per step ({h}-frame prediction, {steps} steps)",
                f"{worst:.3f} ms {'<' if worst < REAL_TIME_MS else '≥'} {REAL_TIME_MS:.1f} ms; the paper's "
                f"{_T('ekf_ms_per_cycle'):g} ms is Matlab on a 2006 laptop.", nums, says)


CHECKS: dict[str, Callable] = {
    "pf_best_1_4": pf_best_1_4,
    "sppf_if_best_8": sppf_if_best_8,
    "ekf_if_tradeoff": ekf_if_tradeoff,
    "if_improves_gaussian": if_improves_gaussian,
    "pf_5x_ekf_if": pf_5x_ekf_if,
    "sppf_gmsppf_costliest": sppf_gmsppf_costliest,
    "if_overhead_ekf": if_overhead_ekf,
    "if_overhead_sppf": if_overhead_sppf,
    "pf_not_smooth": pf_not_smooth,
    "sppf_gmsppf_heading": sppf_gmsppf_heading,
    "ekf_realtime": ekf_realtime,
}


def evaluate(results, predictions: dict | None = None) -> list[dict]:
    """One dict per claim of paper.TEXT_CLAIMS: id, claim, paper says, we find, verdict, reason, numbers."""
    out = []
    for cid, text in paper.TEXT_CLAIMS.items():
        check = CHECKS.get(cid)
        if check is None:
            r = _untestable("no check is implemented for this claim")
        else:
            try:
                r = check(results, predictions)
            except Exception as exc:          # a broken check must not hide the others
                r = _untestable(f"the check failed: {type(exc).__name__}: {exc}")
        out.append({"id": cid, "claim": text, "paper says": r["paper says"], "we find": r["we find"],
                    "verdict": r["verdict"], "reason": r["reason"], "numbers": r["numbers"]})
    return out
