"""The statements of the paper's §5 and §6, checked against a study.

Each claim of :data:`paperkit.paper.TEXT_CLAIMS` has a check here that reads a
:class:`paperkit.study.Results` and returns a verdict with the numbers behind it:

* ``reproduced`` — our numbers support the statement as written;
* ``partly`` — they support part of it (some horizons, some filters, the right order of magnitude);
* ``not reproduced`` — they contradict it;
* ``not testable`` — a filter, a horizon, the timings or the predictions it needs are missing.

The thresholds are stated in each check's docstring and in the reason it returns. Comparisons of
RMSE use our means over all trajectories × runs (the paper's statistic); where a difference is
smaller than the 95% intervals, the reason says so. "Best of all configurations" means of the
configurations present in the study; the reason says how many that is when fewer than 19.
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
           "REAL_TIME_MS"]

VERDICTS = ("reproduced", "partly", "not reproduced", "not testable")
GAUSSIAN_FILTERS = tuple(n for n in paper.FILTER_ORDER if REGISTRY[n].family == "gaussian")
REAL_TIME_MS = 1000.0 / 30.0          # the frame period, 33.3 ms
ALL_CONFIGS = sum(1 + REGISTRY[n].paper_gate for n in paper.FILTER_ORDER)   # 19
L = paper.LABELS
_V, _T = paper.value, paper.text_value        # the published numbers: tables, text (paper.py)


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
    """Reproduced if our PF has the lowest mean position RMSE of all configurations at 1 and at 4
    frames, partly if at one of them, else not reproduced."""
    says = f"PF lowest position RMSE: {_V(1, 'pf', 'pos'):.4f} m (1 frame), {_V(4, 'pf', 'pos'):.4f} m (4 frames)"
    why = _need(results, [("pf", False)], (1, 4))
    if why:
        return _untestable(why, says)
    nums, wins, parts = {}, [], []
    for h in (1, 4):
        k, means = _best(results, h)
        pf = means.get(("pf", False), math.nan)
        second = min((v for kk, v in means.items() if kk != ("pf", False)), default=math.nan)
        nums[f"pf_{h}"], nums[f"best_other_{h}"] = pf, second
        wins.append(k == ("pf", False))
        parts.append(f"{h} frame{'s' if h > 1 else ''}: PF {pf:.4f} m, best {_cfg(*k)} {means[k]:.4f} m")
    n = sum(wins)
    verdict = "reproduced" if n == 2 else "partly" if n == 1 else "not reproduced"
    return _out(verdict, "; ".join(parts),
                f"the PF is the lowest at {n} of the 2 horizons{_subset_note(results)}.", nums, says)


def sppf_if_best_8(results, predictions=None) -> dict:
    """Reproduced if SPPF + IF has the lowest mean position RMSE of all configurations at 8 frames;
    partly if it beats the PF but another configuration is lower; else not reproduced."""
    says = f"8 frames: SPPF + IF {_V(8, 'sppf', 'pos_if'):.4f} m < PF {_V(8, 'pf', 'pos'):.4f} m"
    why = _need(results, [("sppf", True), ("pf", False)], (8,))
    if why:
        return _untestable(why, says)
    k, means = _best(results, 8)
    s, p = means.get(("sppf", True), math.nan), means.get(("pf", False), math.nan)
    nums = {"sppf_if_8": s, "pf_8": p, "best": _cfg(*k), "best_8": means[k]}
    find = f"SPPF + IF {s:.4f} m, PF {p:.4f} m, best {_cfg(*k)} {means[k]:.4f} m"
    if k == ("sppf", True):
        return _out("reproduced", find, f"SPPF + IF is the lowest at 8 frames{_subset_note(results)}.", nums, says)
    if s < p:
        return _out("partly", find, f"SPPF + IF beats the PF, but {_cfg(*k)} is lower still.", nums, says)
    return _out("not reproduced", find, "SPPF + IF is not better than the PF at 8 frames.", nums, says)


def ekf_if_tradeoff(results, predictions=None) -> dict:
    """Per horizon two conditions: EKF + IF within the three lowest position RMSE of the w/IF column
    (paper: 2nd/2nd/3rd) and the fastest of the w/IF column (Tc). Reproduced if all hold, partly if
    some, else not reproduced."""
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
        rk = ranks({k: _pos(results, *k, h)[0] for k in gated}, 4)[("ekf", True)] or ">c"
        fastest = min((k for k in gated if k in results.timings), key=lambda k: _tc(results, *k, h))
        nums[f"pos_rank_{h}"], nums[f"fastest_{h}"] = rk, _cfg(*fastest)
        ok += (rk in "abc") + (fastest == ("ekf", True))
        parts.append(f"{h}: rank {rk}, fastest {_cfg(*fastest)}")
    total = 2 * len(hs)
    verdict = "reproduced" if ok == total else "partly" if ok else "not reproduced"
    return _out(verdict, "; ".join(parts),
                f"{ok} of {total} conditions hold (top-3 position RMSE among the w/IF configurations, "
                f"fastest w/IF){_subset_note(results)}.", nums, says)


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
    missing = [L[n] for n in GAUSSIAN_FILTERS if n not in present]
    reason = (f"{better} of {total} (filter, horizon) pairs are lower with the IF, {signif} significantly"
              + (f"; not lower: {', '.join(worse)}" if worse else "")
              + (f"; not run: {', '.join(missing)}" if missing else "") + ".")
    return _out(verdict, f"mean change of position RMSE with the IF: "
                + ", ".join(f"{k} {v:+.4f}" for k, v in list(nums.items())[:6]) + (" …" if len(nums) > 6 else ""),
                reason, nums, says)


def pf_5x_ekf_if(results, predictions=None) -> dict:
    """Our Tc(PF) / Tc(EKF + IF) at 1 frame against the paper's (table 1's Tc/Tcmin of the PF):
    reproduced within a factor 2, partly within a factor 4, else not reproduced."""
    ref = _V(1, "pf", "tc")
    says = (f"Tc(PF)/Tc(EKF + IF) ≈ {_T('pf_over_ekf_if_per_period'):g} (table 1: {ref:.3f}; tables 2, 3: "
            f"{_V(4, 'pf', 'tc'):.1f}, {_V(8, 'pf', 'tc'):.1f})")
    why = _need(results, [("pf", False), ("ekf", True)], (1,), timing=True)
    if why:
        return _untestable(why, says)
    nums = {f"ratio_{h}": _tc(results, "pf", False, h) / _tc(results, "ekf", True, h) for h in results.settings.horizons}
    r = nums["ratio_1"]
    f = max(r / ref, ref / r)
    verdict = "reproduced" if f <= 2 else "partly" if f <= 4 else "not reproduced"
    return _out(verdict, ", ".join(f"{k.split('_')[1]} frame(s): {v:.1f}×" for k, v in nums.items()),
                f"at 1 frame our ratio is {r:.1f}, a factor {f:.1f} from the paper's {ref:.1f} "
                "(reproduced within 2, partly within 4).", nums, says)


def sppf_gmsppf_costliest(results, predictions=None) -> dict:
    """In each Tc column (w/IF, wo/IF) at each horizon, are the GMSPPF and SPPF the two costliest
    filters? Reproduced if in every column, partly if in some or if one of them is the costliest in
    every column, else not reproduced."""
    costly = [_V(h, n, c) for h in (1, 4, 8) for n in ("gmsppf", "sppf") for c in ("tc_if", "tc")]
    others = [v for h in (1, 4, 8) for n in paper.FILTER_ORDER if n not in ("gmsppf", "sppf")
              for c in ("tc_if", "tc") if (v := _V(h, n, c)) is not None]
    says = (f"GMSPPF and SPPF: Tc/Tcmin {min(costly):.0f}–{max(costly):.0f}, "
            f"all others ≤ {math.ceil(max(others))}")
    why = _need(results, [("sppf", True), ("sppf", False), ("gmsppf", True), ("gmsppf", False)], timing=True)
    if why:
        return _untestable(why, says)
    cols, top2, top1, nums = 0, 0, 0, {}
    for h in results.settings.horizons:
        for gate in (True, False):
            keys = [k for k in results.timings if k[1] == gate]
            order = sorted(keys, key=lambda k: -_tc(results, *k, h))
            cols += 1
            top2 += {k[0] for k in order[:2]} == {"sppf", "gmsppf"}
            top1 += order[0][0] in ("sppf", "gmsppf")
            nums[f"costliest_{h}_{'if' if gate else 'noif'}"] = [_cfg(*k) for k in order[:3]]
    verdict = "reproduced" if top2 == cols else "partly" if (top2 or top1 == cols) else "not reproduced"
    return _out(verdict, f"the two costliest are GMSPPF and SPPF in {top2} of {cols} columns; one of them is "
                f"the costliest in {top1}", f"checked every Tc column and horizon{_subset_note(results)}.", nums, says)


def _overhead(results, name, paper_pct: dict, says: str) -> dict:
    """IF overhead Tc(w/IF)/Tc(wo/IF) − 1 per horizon, with its 95% interval over the timing repeats
    (:func:`paperkit.study.tc_ratio_ci`), against the paper's percentage. A horizon whose interval
    contains 0 and is wider than the paper's effect is *not testable at this resolution*; the
    others agree if 0 < ours ≤ 2 × paper. Not testable when no horizon is resolved; reproduced if
    every resolved horizon agrees; partly if some agree or every overhead is below 25% (the IF is
    cheap, the size differs); else not reproduced."""
    from .study import tc_ratio_ci
    why = _need(results, [(name, True), (name, False)], timing=True)
    if why:
        return _untestable(why, says)
    nums, agree, small, resolved = {}, 0, 0, 0
    hs = results.settings.horizons
    parts = []
    for h in hs:
        r, lo, hi = tc_ratio_ci(results.tc_samples(name, True, h), results.tc_samples(name, False, h))
        o, olo, ohi = 100 * (r - 1), 100 * (lo - 1), 100 * (hi - 1)
        nums[f"overhead_pct_{h}"], nums[f"overhead_ci_{h}"] = o, (olo, ohi)
        p = paper_pct.get(h, paper_pct.get(None))
        unresolved = np.isfinite(olo) and olo <= 0 <= ohi and (ohi - olo) > (p or 0)
        parts.append(f"{h} frame(s): {o:+.1f}% [{olo:+.1f}, {ohi:+.1f}]" if np.isfinite(olo) else f"{h} frame(s): {o:+.1f}%")
        if unresolved:
            continue
        resolved += 1
        agree += p is not None and 0 < o <= 2 * p
        small += o < 25
    if not resolved:
        return _out("not testable", "; ".join(parts), "not testable at this resolution: at every horizon the 95% "
                    "interval of the overhead contains 0 and is wider than the paper's effect", nums, says)
    verdict = "reproduced" if agree == resolved else "partly" if (agree or small == resolved) else "not reproduced"
    return _out(verdict, "; ".join(parts),
                f"{resolved} of {len(hs)} horizons resolved by the timing repeats; of those, {agree} within (0, 2× the "
                f"paper's] and {small} below 25%.", nums, says)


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
    """4-frame predictions of the PF and the EKF + IF on one trajectory (the paper's figure PF_4fr),
    with the study's measurements, particle counts and filter streams: {(name, gate): pred, 'truth': x}."""
    import dataclasses
    from . import study
    from .filters import make_filter
    s = dataclasses.replace(settings, trajectories=(trajectory,), runs=runs or min(settings.runs, 5))
    model, y, u, x_true, _ = study.stacked_data(s)
    out = {"truth": x_true}
    for name, gate in (("pf", False), ("ekf", True)):
        flt = make_filter(name, model, gate=gate, gate_probability=s.gate_probability if gate else None,
                          **study.filter_options(name, s))
        out[(name, gate)] = flt.run(y, u, horizons=(horizon,), rng=study.filter_rng(s, name)).pred[horizon]
    return out


def pf_not_smooth(results, predictions=None) -> dict:
    """Roughness (:func:`roughness`) of the PF's 4-frame predictions over that of the EKF + IF:
    reproduced if ≥ 2, partly if ≥ 1.2 (clearly rougher), else not reproduced. Needs ``predictions``
    (:func:`smoothness_predictions`)."""
    says = "the PF's 4-frame prediction is not smooth, unlike the EKF + IF's (figures PF_4fr, EKF_wIF)"
    if predictions is None or ("pf", False) not in predictions or ("ekf", True) not in predictions:
        return _untestable("needs the PF's and the EKF + IF's predicted trajectories "
                           "(claims.smoothness_predictions), not given here", says)
    rp, re = roughness(predictions[("pf", False)]), roughness(predictions[("ekf", True)])
    nums = {"roughness_pf": rp, "roughness_ekf_if": re, "ratio": rp / re}
    if "truth" in predictions:
        nums["roughness_truth"] = roughness(predictions["truth"])
    ratio = rp / re
    verdict = "reproduced" if ratio >= 2 else "partly" if ratio >= 1.2 else "not reproduced"
    return _out(verdict, f"mean squared second difference: PF {rp:.3g} m², EKF + IF {re:.3g} m²"
                + (f", reference {nums['roughness_truth']:.3g} m²" if "truth" in nums else ""),
                f"the PF's predictions are {ratio:.2f}× as rough as the EKF + IF's (reproduced from 2×, partly from 1.2×).", nums, says)


def sppf_gmsppf_heading(results, predictions=None) -> dict:
    """At 4 and 8 frames, with the IF, each of GMSPPF and SPPF against each of CDKF, SR-UKF, SR-CDKF
    (12 pairs): reproduced if the heading RMSE is higher in every pair, partly if in at least half,
    else not reproduced. The same count without the IF is reported beside it."""
    a, b = ("gmsppf", "sppf"), ("cdkf", "srukf", "srcdkf")
    ref = [_V(h, n, "head_if") for n in b for h in (4, 8)]
    says = ("4, 8 frames w/IF: " + ", ".join(
        f"{L[n]} {_printed(_V(4, n, 'head_if'), 3)}/{_printed(_V(8, n, 'head_if'), 3)}" for n in a)
        + f" rad vs {', '.join(L[n] for n in b)} {_printed(min(ref), 2)}–{_printed(max(ref), 2)} rad")
    hs = [h for h in (4, 8) if h in results.settings.horizons]
    if not hs:
        return _untestable("horizons 4 and 8 not in this study", says)
    counts = {}
    for gate in (True, False):
        pa = [n for n in a if (n, gate) in results.cells]
        pb = [n for n in b if (n, gate) in results.cells]
        pairs = [(x, y, h) for x in pa for y in pb for h in hs]
        worse = sum(_pos(results, x, gate, h, "head")[0] > _pos(results, y, gate, h, "head")[0] for x, y, h in pairs)
        counts[gate] = (worse, len(pairs))
    w, n = counts[True]
    if n == 0:
        return _untestable("needs GMSPPF or SPPF and CDKF, SR-UKF or SR-CDKF with the IF; " +
                           _need(results, [(x, True) for x in a + b]), says)
    verdict = "reproduced" if w == n else "partly" if w >= n / 2 else "not reproduced"
    full = n == 2 * 3 * len(hs)
    return _out(verdict, f"heading worse in {w} of {n} pairs w/IF, {counts[False][0]} of {counts[False][1]} wo/IF",
                f"counted (particle filter, Gaussian filter, horizon) pairs with the IF"
                + ("" if full else " among the filters present") + ".",
                {"worse_if": w, "pairs_if": n, "worse_noif": counts[False][0], "pairs_noif": counts[False][1]}, says)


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
