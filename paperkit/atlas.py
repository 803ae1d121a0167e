r"""The reproduction atlas: the study under every reading of what the paper leaves unstated, and a
replication experiment on where the paper's spread between filters comes from.

A *reading* is a choice for each thing the paper does not say (:data:`READINGS`): which inputs the
filters know, which inputs the h-frame predictions use, the outlier model and its rate, whether the
first frame may be an outlier, the reading and scale of Q, and whether the filters share their
measurements (common random numbers). :func:`run_atlas` runs the study's configurations under each
reading on the study's engine and cache (a reading already computed is never recomputed), and
measures how far each lands from the paper:

.. math:: d = \operatorname{median}_{\text{cells}} \bigl|\ln(\text{ours}/\text{paper})\bigr|

over the position and heading RMSE with and without the IF at 1, 4 and 8 frames of every filter run
(also per column), with Kendall τ per column, the verdict of every claim of §5–§6 and the gate
lock-outs. :func:`replicate` tests the hypothesis that the paper's differences between filters are
run-to-run variation: each filter on data of its own, the 120-run study repeated many times.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import claims, paper, study
from .filters import REGISTRY, registered
from .params import NoiseParams

__all__ = ["Reading", "READINGS", "SLOW", "settings_of", "run_atlas", "distance", "Atlas", "replicate",
           "Replication", "fragility", "study_spread", "paper_spread"]

#: the particle filters run only under the readings marked ``slow=True`` (the default: they cost most of a
#: study, and the paper profile's atlas must stay within minutes on a 2-core machine)
SLOW = tuple(n for n in registered() if REGISTRY[n].cost >= 50)


@dataclass(frozen=True)
class Reading:
    """One reading: overrides of NoiseParams and of the study's reading options, and a description."""

    name: str
    doc: str
    noise: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)      # filter_inputs, ahead_inputs, crn
    slow: bool = False                               # also run the SLOW filters

    def changes(self) -> str:
        parts = [f"{k}={v!r}" for k, v in {**self.noise, **self.options}.items()]
        return ", ".join(parts) or "—"


def _r(name, doc, slow=False, **kw):
    opts = {k: kw.pop(k) for k in ("filter_inputs", "ahead_inputs", "crn") if k in kw}
    return Reading(name, doc, noise=kw, options=opts, slow=slow)


#: the default reading, each option changed alone, and combinations near the paper
READINGS = {r.name: r for r in (
    _r("default", "the study's reading (every Assumption at its default)", slow=True),
    _r("inputs none", "the filters do not know the voltages (B·u = 0)", filter_inputs="none"),
    _r("ahead hold", "predictions hold the last applied input", ahead_inputs="hold"),
    _r("ahead zero", "predictions with zero input", ahead_inputs="zero"),
    _r("outliers local", "outliers are 0.3 m jumps near the robot", outlier_model="local"),
    _r("outliers decoy", "outliers report a team-mate's pose", outlier_model="decoy"),
    _r("outliers 0.002", "outlier rate 0.2%", outlier_prob=0.002),
    _r("outliers 0.05", "outlier rate 5%", outlier_prob=0.05),
    _r("first frame any", "frame 0 may be an outlier too", first_frame_clean=False),
    _r("Q literal", "Q taken literally per frame", q_mode="literal"),
    _r("Q x0.01", "the filters' Q scaled by 0.01", q_scale=0.01),
    _r("Q x0.1", "the filters' Q scaled by 0.1", q_scale=0.1),
    _r("Q x10", "the filters' Q scaled by 10", q_scale=10.0),
    _r("no CRN", "each filter on measurements of its own", crn=False),
    _r("near: Q x0.1, 5%, no CRN", "combination: small Q, frequent outliers, separate data",
       q_scale=0.1, outlier_prob=0.05, crn=False),
    _r("near: Q x0.1, 5%, any first frame, no CRN", "combination: as above, frame 0 may be an outlier",
       q_scale=0.1, outlier_prob=0.05, first_frame_clean=False, crn=False),
)}


def settings_of(profile: str, reading: Reading, filters=None, **kw) -> study.Settings:
    """The study's settings of ``profile`` under ``reading``."""
    noise = dataclasses.replace(NoiseParams(), **reading.noise)
    if filters is None:
        filters = tuple(n for n in registered() if reading.slow or n not in SLOW)
    return study.settings_for(profile, noise=noise, filters=filters, **reading.options, **kw)


# ---- distance to the paper ----------------------------------------------------------------------
_D_COLUMNS = (("pos_if", "pos", True), ("head_if", "head", True), ("pos", "pos", False), ("head", "head", False))


def distance(results, horizons=(1, 4, 8)) -> dict:
    """d = median |ln(ours / paper)| over the RMSE cells of tables 1–3 present in ``results``, overall
    and per column (pos_if, head_if, pos, head), with the number of cells."""
    logs = {k: [] for k, _, _ in _D_COLUMNS}
    for h in horizons:
        if h not in results.settings.horizons or h not in paper.TABLES:
            continue
        for n in paper.FILTER_ORDER:
            for key, what, gate in _D_COLUMNS:
                v = paper.TABLES[h][n][key].value
                if v is None or (n, gate) not in results.cells:
                    continue
                ours = results.summary(n, gate, h, what)[0]
                if ours > 0 and np.isfinite(ours):
                    logs[key].append(abs(math.log(ours / v)))
    every = [x for v in logs.values() for x in v]
    out = {"d": float(np.median(every)) if every else math.nan, "cells": len(every)}
    out.update({f"d_{k}": float(np.median(v)) if v else math.nan for k, v in logs.items()})
    return out


def _taus(results) -> dict:
    from .presentation.tables import rank_agreement
    out = {}
    for row in rank_agreement(results):
        if row["key"] in ("pos_if", "head_if", "pos", "head"):
            out[f"tau {row['key']} h={row['horizon']}"] = row["tau"]
    return out


def _lockouts(results) -> int:
    return int(sum(np.sum(c["lockouts"]) for (n, g), c in results.cells.items() if g and "lockouts" in c))


@dataclass
class Atlas:
    """The atlas: {reading name: Results}, and the rows of its two tables."""

    profile: str
    results: dict
    readings: dict

    def rows(self) -> list[dict]:
        """readings × (changes, configurations run, d overall and per column, mean τ, lock-outs)."""
        out = []
        for name, res in self.results.items():
            d, taus = distance(res), _taus(res)
            row = {"reading": name, "changes": self.readings[name].changes(),
                   "configurations": len(res.cells), "d": round(d["d"], 3)}
            row.update({f"d {k}": round(d[f"d_{k}"], 3) for k, _, _ in _D_COLUMNS})
            finite = [t for t in taus.values() if np.isfinite(t)]
            row["mean tau"] = round(float(np.mean(finite)), 2) if finite else math.nan
            row["lock-outs (runs, with IF)"] = _lockouts(res)
            out.append(row)
        return out

    def closest(self) -> str:
        return min(self.results, key=lambda n: distance(self.results[n])["d"])

    def biggest_single_move(self) -> tuple[str, float]:
        """The single-option reading that moves d the most from the default, and by how much."""
        d0 = distance(self.results["default"])["d"]
        singles = [n for n in self.results if n != "default" and not n.startswith("near")]
        best = max(singles, key=lambda n: abs(distance(self.results[n])["d"] - d0))
        return best, distance(self.results[best])["d"] - d0

    def claim_rows(self) -> list[dict]:
        """claims × readings: the verdict of every claim of §5–§6 under every reading."""
        table = {}
        for name, res in self.results.items():
            for c in claims.evaluate(res):
                table.setdefault(c["id"], {"claim": c["id"]})[name] = c["verdict"]
        return list(table.values())


def run_atlas(profile: str = "smoke", readings=None, cache: Path | None = None, jobs: int | None = None,
              progress: bool = True, **engine) -> Atlas:
    """Run the study's configurations under each reading (names of :data:`READINGS`, default all) on
    the study's engine and cache, every reading's cells in one queue (:func:`study.run_studies`). The
    Tc timings are measured once, under the default reading, after the cells, and shared by every
    reading (the cost of a filter does not depend on the reading's data)."""
    names = list(READINGS) if readings is None else list(readings)
    unknown = [n for n in names if n not in READINGS]
    if unknown:
        raise ValueError(f"readings: unknown {unknown[0]!r}; expected names from {', '.join(READINGS)}")
    if "default" not in names:
        names.insert(0, "default")
    studies = [settings_of(profile, READINGS[name]) for name in names]
    found = study.run_studies(studies, cache=cache, jobs=jobs, progress=progress, label=f"atlas[{profile}]", **engine)
    out = dict(zip(names, found))
    # Tc once, under the default reading, after every reading's cells (it is timed alone; its cells load)
    out["default"].timings = study.run_study(out["default"].settings, cache=cache, jobs=jobs, progress=progress,
                                             **engine).timings
    for name, res in out.items():
        if name != "default":
            res.timings = {c: t for c, t in out["default"].timings.items() if c in res.cells}
    return Atlas(profile=profile, results=out, readings={n: READINGS[n] for n in names})


# ---- where the paper's spread comes from ----------------------------------------------------------
def _spread(means: dict, filters, horizons=(1, 4, 8)) -> dict:
    """The statistics the paper's tables show: the range (max/min) across ``filters`` of the position
    RMSE with the IF per horizon, and how many rows (with / without the IF) are not monotone in h."""
    out = {}
    for h in horizons:
        v = [means[(n, True, h)] for n in filters if (n, True, h) in means]
        out[f"range_{h}"] = max(v) / min(v) if v else math.nan
    for gate in (True, False):
        rows = [[means.get((n, gate, h)) for h in horizons] for n in filters]
        rows = [r for r in rows if all(x is not None for x in r)]
        out[f"non_monotone_{'if' if gate else 'noif'}"] = sum(not (r[0] <= r[1] <= r[2]) for r in rows)
        out[f"rows_{'if' if gate else 'noif'}"] = len(rows)
    return out


def paper_spread(filters) -> dict:
    """:func:`_spread` of the paper's own tables (position RMSE, tables 1–3) over ``filters``."""
    means = {}
    for h in (1, 4, 8):
        for n in filters:
            for key, gate in (("pos_if", True), ("pos", False)):
                v = paper.TABLES[h][n][key].value
                if v is not None:
                    means[(n, gate, h)] = v
    return _spread(means, filters)


def study_spread(results, filters=None) -> dict:
    """:func:`_spread` of a study's own mean position RMSEs over ``filters`` (default: the Gaussian ones),
    the statistics :func:`paper_spread` gives for the paper's tables."""
    filters = tuple(registered("gaussian") if filters is None else filters)
    s = results.settings
    means = {(n, g, h): results.summary(n, g, h)[0] for n, g in s.configs()
             if n in filters and (n, g) in results.cells for h in s.horizons}
    return _spread(means, filters)


@dataclass
class Replication:
    """The replication experiment: per replication the spread statistics, and the paper's."""

    filters: tuple
    stats: list            # one dict of _spread per replication
    paper: dict
    settings: study.Settings

    def distribution(self, key: str) -> np.ndarray:
        return np.array([s[key] for s in self.stats], dtype=float)

    def percentile(self, key: str) -> float:
        """Where the paper's value falls in the replications' distribution (% of replications below)."""
        v = self.distribution(key)
        return float(100 * np.mean(v < self.paper[key]))

    def rows(self) -> list[dict]:
        out = []
        for key in self.paper:
            if key.startswith("rows_"):
                continue
            v = self.distribution(key)
            out.append({"statistic": key, "paper": round(self.paper[key], 3), "median": round(float(np.median(v)), 3),
                        "2.5%": round(float(np.percentile(v, 2.5)), 3), "97.5%": round(float(np.percentile(v, 97.5)), 3),
                        "max": round(float(v.max()), 3), "paper's percentile": round(self.percentile(key), 1)})
        return out

    def verdict(self) -> str:
        """'consistent' if every range statistic of the paper lies inside the replications' central
        95%, else 'not consistent', with the numbers."""
        outside = [k for k in self.paper if k.startswith("range_") and not (
            np.percentile(self.distribution(k), 2.5) <= self.paper[k] <= np.percentile(self.distribution(k), 97.5))]
        n = len(self.stats)
        if not outside:
            return (f"consistent: in {n} replications with each filter on its own data, the paper's ranges "
                    "across the Gaussian filters lie inside the central 95% of run-to-run variation")
        parts = ", ".join(f"{k.split('_')[1]} frames: paper {self.paper[k]:.1f}x, replications up to "
                          f"{self.distribution(k).max():.2f}x" for k in outside)
        return (f"not consistent: in {n} replications with each filter on its own data, run-to-run variation "
                f"spreads the Gaussian filters' position RMSE with the IF far less than the paper ({parts})")


def replicate(profile: str = "smoke", replications: int = 50, filters=None, cache: Path | None = None,
              jobs: int | None = None, progress: bool = True, **engine) -> Replication:
    """Repeat the study ``replications`` times, each filter on measurements of its own (no common random
    numbers; replication i uses the study's seed + i), for ``filters`` (default: the Gaussian ones),
    every replication's cells in one queue (:func:`study.run_studies`), and collect the spread statistics the paper's tables show (:func:`paper_spread`)."""
    if isinstance(replications, bool) or not isinstance(replications, (int, np.integer)) or replications < 2:
        raise ValueError(f"replications={replications!r} is not allowed: expected an integer >= 2")
    filters = tuple(registered("gaussian") if filters is None else filters)
    base = study.settings_for(profile, filters=filters, crn=False)
    studies = [dataclasses.replace(base, seed=base.seed + i) for i in range(replications)]
    stats = []
    for s, res in zip(studies, study.run_studies(studies, cache=cache, jobs=jobs, progress=progress,
                                                 label=f"replications[{profile}]", **engine)):
        means = {(n, g, h): res.summary(n, g, h)[0] for n, g in s.configs() for h in s.horizons}
        stats.append(_spread(means, filters))
    return Replication(filters=filters, stats=stats, paper=paper_spread(filters), settings=base)


def fragility(results) -> list[dict]:
    """Per configuration: the mean and the median over runs of the 4-frame position RMSE, the largest
    run and the share of the sum it carries, and the lock-outs: how much one run can move a mean."""
    out = []
    for n, g in results.settings.configs():
        if (n, g) not in results.cells or 4 not in results.settings.horizons:
            continue
        v = results.rmse(n, g, 4)
        c = results.cells[(n, g)]
        out.append({"configuration": paper.LABELS[n] + (" +IF" if g else ""), "mean": round(float(v.mean()), 4),
                    "median": round(float(np.median(v)), 4), "largest run": round(float(v.max()), 4),
                    "share of the largest run": round(float(v.max() / v.sum()), 3),
                    "lock-outs": int(np.sum(c.get("lockouts", 0)))})
    return out
