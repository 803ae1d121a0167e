r"""Beyond the paper: the accuracy–cost front of the particle filters.

The paper closes by noting that the PF's cost "could be decreased by sacrificing accuracy if the
number of particles is reduced". This module measures that trade. A *point* is one filter with its
options (the PF with N particles, the SPPF with N particles, the GMSPPF with N particles and G
components, a resampling scheme or the likelihood floor switched off, or a Gaussian filter); each
point gets two coordinates:

* **accuracy**: the position RMSE 4 frames ahead, the paper's average over runs of the per-run RMSE,
  on the study's data (same measurements, same random streams, so the PF with the study's N is the
  study's cell bit for bit);
* **cost**, three ways: the median over interleaved repeats of one run's time per step (the paper's
  Tc divided by the steps), the paper's ratio Tc/Tc_min with its interval
  (:func:`paperkit.study.tc_ratio_ci`), and the batched time per run and step of the accuracy run.

A point is on the **Pareto front** when no other point is at most as costly *and* at most as
inaccurate, and strictly better in one of the two (:func:`pareto_front`). A point on fewer runs is
placed on the scale of all runs by its paired difference from the reference (:meth:`Front.common`):
one bad run among the first runs, or missing from them, must not move it on the front.

**When does the PF match the EKF + IF?** Per run r, the difference
:math:`d_r = \mathrm{RMSE}_r^{PF} - \mathrm{RMSE}_r^{EKF+IF}` on the same measurements (common random
numbers); the PF *matches* when the 95 % t-interval of :math:`\bar d` reaches zero or below, i.e. the
PF is not significantly less accurate (:func:`matches`; without common random numbers the interval
is Welch's, of the difference of the two means). The smallest matching N is the smallest N of the
grid from which every larger N matches as well (:func:`smallest_match`), so one lucky small N does
not decide it.

Sizes come from :data:`paperkit.study.PROFILES` (the ``front_*`` keys). The particle filters cost
most: the largest N, the SPPF, the GMSPPF and the variants run on fewer runs per trajectory (the first
runs of each trajectory, so their comparisons use the same runs of the reference), and one run's time
is taken over the first ``front_timing_steps`` frames of the study's first trajectory, in CPU time, on
one backend for every point of a timing group (compiled when every point has a kernel, else NumPy, as
the study's Tc): the front's points form one group, the resampling/floor variants another (their
table compares them with each other; every scheme has a kernel, so both groups are timed compiled).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import atlas, engine, metrics, study
from .filters import REGISTRY, filter_class, make_filter, registered
from .rng import BatchRNG, spawn_streams
from .validation import fail, is_bool, is_int

__all__ = ["Point", "HORIZON", "front_points", "gaussian_points", "run_point", "time_points", "pareto_front",
           "matches", "smallest_match", "Front", "run_front", "shared_timing", "cached_timing"]

#: the horizon (frames ahead) of the front's accuracy axis
HORIZON = 4


# ---- points -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Point:
    """One filter configuration on the front: registry ``name``, the IF (``gate``), the filter
    ``options`` beyond the study's (sorted (key, value) pairs), ``runs`` per trajectory (None: the
    study's), and its ``group`` (the filter, or 'variant' for the resampling and floor options)."""

    name: str
    gate: bool = False
    options: tuple = ()
    runs: int | None = None
    group: str = ""

    def __post_init__(self):
        cls = filter_class(self.name)
        if not is_bool(self.gate):
            fail("gate", self.gate, "True or False")
        opts = dict(self.options)
        unknown = sorted(set(opts) - set(cls.OPTIONS))
        if unknown:
            raise ValueError(f"options: {unknown[0]!r} is not an option of {self.name!r}: expected names from "
                             f"{', '.join(cls.OPTIONS)}")
        for k, v in opts.items():
            if not cls.OPTIONS[k].check(v):
                fail(k, v, cls.OPTIONS[k].allowed)
        if self.runs is not None and not is_int(self.runs):
            fail("runs", self.runs, "None or an integer >= 1 (runs per trajectory)")
        object.__setattr__(self, "options", tuple(sorted(opts.items())))
        object.__setattr__(self, "group", self.group or self.name)

    def option(self, key, default=None):
        return dict(self.options).get(key, default)

    @property
    def label(self) -> str:
        cls = REGISTRY[self.name]
        parts = [cls.label + (" +IF" if self.gate else "")]
        o = dict(self.options)
        if "particles" in o:
            parts.append(f"N={o['particles']}")
        if "components" in o:
            parts.append(f"G={o['components']}")
        if "resampling" in o or self.group == "variant":      # a variant names its scheme, the default's too
            parts.append(o.get("resampling", cls.OPTIONS["resampling"].default))
        if o.get("floor") is False:
            parts.append("no floor")
        return " ".join(parts)

    def key(self) -> dict:
        return {"name": self.name, "gate": self.gate, "options": [list(kv) for kv in self.options], "runs": self.runs}


def _runs_for(rule, n: int) -> int | None:
    """Runs per trajectory for N particles under ``rule`` ((N_from, runs), ...): the last entry with
    N_from <= n, else None (all the study's runs)."""
    runs = None
    for n_from, r in sorted(rule):
        if n >= n_from:
            runs = r
    return runs


def front_points(profile: str, groups=("pf", "sppf", "gmsppf", "variant")) -> list[Point]:
    """The particle-filter points of ``profile`` (its ``front_*`` sizes), for ``groups``: the PF without
    the IF, the SPPF and the GMSPPF with it (:func:`_gated`)."""
    z = study.PROFILES[profile]
    out = []
    if "pf" in groups:
        out += [Point("pf", options=(("particles", n),), runs=_runs_for(z["front_pf_runs"], n))
                for n in z["front_pf_particles"]]
    if "sppf" in groups:
        out += [Point("sppf", gate=_gated("sppf"), options=(("particles", n),), runs=z["front_sppf_runs"])
                for n in z["front_sppf_particles"]]
    if "gmsppf" in groups:
        out += [Point("gmsppf", gate=_gated("gmsppf"), options=(("particles", n), ("components", g)),
                      runs=z["front_gmsppf_runs"]) for n, g in z["front_gmsppf"]]
    if "variant" in groups:
        n, runs = z["front_variant_particles"], z["front_variant_runs"]
        default = filter_class("pf").OPTIONS["resampling"].default
        out.append(Point("pf", options=(("particles", n),), runs=runs, group="variant"))
        out += [Point("pf", options=(("particles", n), ("resampling", sch)), runs=runs, group="variant")
                for sch in _schemes() if sch != default]
        out.append(Point("pf", options=(("particles", n), ("floor", False)), runs=runs, group="variant"))
    return out


def _gated(name: str) -> bool:
    """The SPPF and the GMSPPF run with the IF where the paper ran them so (without it, an outlier
    relocated across the court drags them metres away: they are off the front's scale); the PF runs
    without, as in the paper (its likelihood floor is an implicit gate)."""
    return filter_class(name).paper_gate


def _schemes():
    from .filters.resampling import SCHEMES
    return SCHEMES


def gaussian_points() -> list[Point]:
    """Every configuration of the Gaussian filters (with and without the IF), on all the study's runs."""
    return [Point(n, gate=g, group="gaussian") for n, g in study.configs(registered("gaussian"))]


# ---- running a point ----------------------------------------------------------------------------
def point_settings(s: study.Settings, p: Point) -> study.Settings:
    """The settings ``p`` runs under: the study's, with its runs per trajectory."""
    return s if p.runs is None else dataclasses.replace(s, runs=min(p.runs, s.runs))


def run_point(s: study.Settings, p: Point) -> dict:
    """Per-run RMSE of point ``p`` on the study's data (the code path of :func:`paperkit.study.run_cell`,
    with the point's options on top of the study's): pos_h/head_h per run, the batched wall time."""
    s = point_settings(s, p)
    model, y, u, x_true, _ = study.stacked_data(s, p.name)
    if s.filter_inputs == "none":
        u = np.zeros_like(u)
    opts = {**study.filter_options(p.name, s), **dict(p.options)}

    def build():
        return make_filter(p.name, model, gate=p.gate, gate_probability=s.gate_probability if p.gate else None, **opts)

    study.warm_up(build, s, p.name, y, u)
    flt = build()
    t0 = time.perf_counter()
    res = flt.run(y, u, horizons=s.horizons, rng=study.filter_rng(s, p.name), store_covariance=False,
                  ahead_inputs=s.ahead_inputs)
    elapsed = time.perf_counter() - t0
    out = {"elapsed": np.array(elapsed), "runs_total": np.array(y.shape[0]), "backend": np.array(flt.backend),
           "lockouts": res.lockouts.astype(float), "finite": np.array(bool(np.isfinite(res.x).all()))}
    for h in s.horizons:
        out[f"pos_{h}"], out[f"head_{h}"] = metrics.rmse(res.pred[h], x_true, h)
    return out


def _key(s: study.Settings, what, kind: str) -> str:
    return study.work_key(s, what, kind, __file__)


def _point_file(cache: Path, s: study.Settings, p: Point) -> tuple[Path, str]:
    key = _key(s, p.key(), "front")
    return cache / s.profile / f"front-{p.name}-{key[:20]}.npz", key


_NONE = object()


def run_points(s: study.Settings, points, cache: Path | None = None, jobs: int | None = None,
               progress: bool = False) -> dict:
    """{point: arrays of :func:`run_point`}, each loaded from the study's cache or computed there (in a
    process pool of ``jobs`` workers, default one per core), slowest first; a point with the study's
    runs and options (the Gaussian points, the PF at the study's N) is the study's cell
    (:func:`study.run_study`)."""
    cache = study.check_cache(cache)
    points = list(points)
    # a point with the study's options and runs is a cell of the study (run_point is run_cell's code path
    # on the same data and streams): it is the study's cell, loaded from the cache the study filled
    as_cells = [p for p in points if p.runs is None and (p.name, p.gate) in study.configs((p.name,)) and all(
        study.filter_options(p.name, s).get(k, _NONE) == v for k, v in p.options)]
    rest = [p for p in points if p not in as_cells]
    slowest = sorted(rest, key=lambda p: -filter_class(p.name).cost * p.option("particles", 1) * (p.runs or s.runs))
    items = [(p, f"front-{p.name}-{i}", (s, p)) + _point_file(cache, s, p) for i, p in enumerate(slowest)]
    cells = study.run_cached(items, run_point, cache, f"front[{s.profile}]", jobs=jobs, progress=progress)
    if as_cells:
        names = tuple(dict.fromkeys(p.name for p in as_cells))
        res = study.run_study(dataclasses.replace(s, filters=names), cache=cache, jobs=jobs, timing=False,
                              progress=progress)
        cells.update({p: res.cells[(p.name, p.gate)] for p in as_cells})
    return {p: cells[p] for p in points}


# ---- timing -------------------------------------------------------------------------------------
def time_points(s: study.Settings, points, repeats: int, steps: int) -> dict:
    """One run's time over the first ``steps`` frames of the study's first trajectory, ``repeats``
    times, interleaved (every point once per round, after one untimed warm-up run each), predicting
    :data:`HORIZON` frames ahead: {"seconds": {point: (repeats,)}, "backend": str, "steps": int}.
    As the study's Tc (:func:`paperkit.study.time_configs`): every point on one backend (compiled when
    every point has a kernel, else NumPy), on its clock
    (:func:`paperkit.study.run_seconds`)."""
    if not is_int(repeats):
        fail("repeats", repeats, "an integer >= 1")
    if not is_int(steps, 2):
        fail("steps", steps, "an integer >= 2")
    model, y, u, _, _ = study.stacked_data(dataclasses.replace(s, runs=1, trajectories=(s.trajectories[0],)))
    y, u = y[:, :steps], u[:, :steps]

    def build(p, backend="auto"):
        opts = {**study.filter_options(p.name, s), **dict(p.options)}
        return make_filter(p.name, model, gate=p.gate, gate_probability=s.gate_probability if p.gate else None,
                           backend=backend, **opts)

    flts = study.one_backend(build, points)       # as the study's Tc

    def once(p, rep):
        rng = BatchRNG([spawn_streams(s.seed, study.FILTER_STREAM, filter_class(p.name).stream, 99, rep)])
        return study.run_seconds(flts[p], y, u, (HORIZON,), rng)

    out = {p: np.empty(repeats) for p in points}
    for p in points:
        once(p, repeats)
    for rep in range(repeats):
        for p in points:
            out[p][rep] = once(p, rep)
    return {"seconds": out, "backend": next(iter(flts.values())).backend if flts else "", "steps": steps}


def cached_timing(s: study.Settings, points, repeats: int, steps: int, cache: Path | None = None) -> dict:
    """:func:`time_points`, cached in the study's cache and measured holding its exclusive load lock
    (no other study on the cache computes meanwhile)."""
    cache = study.check_cache(cache)
    key = _key(s, {"points": [p.key() for p in points], "repeats": repeats, "steps": steps}, "front-timing")
    path = cache / s.profile / f"front-timing-{key[:20]}.npz"
    data = study.load_cell(path, key)
    if data is None:
        study._check_writable(cache / s.profile)
        with engine.load_lock(cache).acquire(shared=False):
            data = study.load_cell(path, key)
            if data is None:
                t = time_points(s, points, repeats, steps)
                data = {f"t{i}": t["seconds"][p] for i, p in enumerate(points)}
                data.update(backend=np.array(t["backend"]), steps=np.array(steps))
                study.save_cell(path, key, data)
    return {"seconds": {p: data[f"t{i}"] for i, p in enumerate(points)}, "backend": str(data["backend"]),
            "steps": int(data["steps"])}


def shared_timing(s: study.Settings, point_lists, repeats: int, steps: int, cache: Path | None = None) -> dict:
    """:func:`cached_timing` of each list of points (a *timing group*: interleaved together, on one
    backend), merged: {"seconds": {point: (repeats,)}, "backend": {point: str}, "group": {point: i},
    "steps": int}. Cost ratios are taken within a group only."""
    timing = {"seconds": {}, "backend": {}, "group": {}, "steps": steps}
    for i, points in enumerate(point_lists):
        if not points:
            continue
        t = cached_timing(s, points, repeats, steps, cache=cache)
        timing["seconds"].update(t["seconds"])
        timing["backend"].update({p: t["backend"] for p in points})
        timing["group"].update({p: i for p in points})
    return timing


# ---- statistics ---------------------------------------------------------------------------------
def pareto_front(costs, errors) -> np.ndarray:
    """Boolean mask of the non-dominated points: no other point has cost <= and error <= with one of
    the two strictly smaller. NaN coordinates are never on the front (and dominate nothing)."""
    c, e = np.asarray(costs, float), np.asarray(errors, float)
    if c.shape != e.shape or c.ndim != 1:
        raise ValueError(f"costs and errors: expected two 1-D arrays of one length, got shapes {c.shape} and {e.shape}")
    ok = np.isfinite(c) & np.isfinite(e)
    mask = ok.copy()
    for i in np.flatnonzero(ok):
        others = ok & (c <= c[i]) & (e <= e[i]) & ((c < c[i]) | (e < e[i]))
        if others.any():
            mask[i] = False
    return mask


def matches(a, b, paired: bool = True, confidence: float = 0.95) -> dict:
    """Does ``a`` (per-run RMSE) match ``b``? The mean difference mean(a) − mean(b) with its
    ``confidence`` interval: paired (the t-interval of the per-run differences, same measurements)
    or Welch's (independent samples). ``matches``: the interval reaches 0 or below (a is not
    significantly worse); ``verdict``: 'better', 'tie' or 'worse'."""
    from scipy import stats
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    if paired and a.shape != b.shape:
        raise ValueError(f"paired=True needs one value per run in both: got {a.size} and {b.size} runs")
    if a.size < 2 or b.size < 2:
        raise ValueError(f"a and b: expected at least 2 runs each, got {a.size} and {b.size}")
    if paired:
        diff, half = metrics.mean_ci(a - b, confidence)
        diff, half = float(diff), float(half)
    else:
        va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
        diff = float(a.mean() - b.mean())
        se = math.sqrt(va + vb)
        dof = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1)) if se > 0 else a.size + b.size - 2
        half = float(stats.t.ppf(0.5 + confidence / 2, dof) * se)
    lo, hi = diff - half, diff + half
    verdict = "better" if hi < 0 else "worse" if lo > 0 else "tie"
    return {"diff": diff, "lo": lo, "hi": hi, "matches": bool(lo <= 0), "verdict": verdict,
            "rule": "paired" if paired else "Welch"}


def smallest_match(ns, matched) -> int | None:
    """The smallest N of ``ns`` from which every larger N matches (``matched``: one bool per N), or None."""
    order = np.argsort(ns)
    ns, matched = np.asarray(ns)[order], np.asarray(matched, bool)[order]
    best = None
    for n, m in zip(ns[::-1], matched[::-1]):
        if not m:
            break
        best = int(n)
    return best


# ---- the front ----------------------------------------------------------------------------------
@dataclass
class Front:
    """The front under one reading: the points, their accuracy runs and the shared timing."""

    reading: str
    settings: study.Settings
    points: list
    cells: dict                  # point -> arrays of run_point
    timing: dict = field(default_factory=dict)       # cached_timing's dict (may lack points)
    reference: Point = Point("ekf", gate=True, group="gaussian")
    confidence: float = 0.95

    # -- accuracy
    def runs_of(self, p: Point) -> int:
        return point_settings(self.settings, p).runs

    def rmse(self, p: Point, horizon: int = HORIZON) -> np.ndarray:
        return np.asarray(self.cells[p][f"pos_{horizon}"], float)

    def on_runs_of(self, ref: Point, p: Point, horizon: int = HORIZON) -> np.ndarray:
        """``ref``'s per-run RMSE on the runs ``p`` ran (the first runs of each trajectory)."""
        T = len(self.settings.trajectories)
        v = self.rmse(ref, horizon).reshape(T, self.runs_of(ref))
        return v[:, :self.runs_of(p)].ravel()

    def summary(self, p: Point) -> tuple:
        m, ci = metrics.mean_ci(self.rmse(p), self.confidence)
        return float(m), float(ci)

    def common(self, p: Point) -> tuple:
        """(mean, CI half-width) of ``p``'s RMSE on the scale of all the study's runs, so that points
        on fewer runs compare with the others. With common random numbers: the reference's mean over
        all runs plus ``p``'s paired difference from it on ``p``'s runs (a control variate: the runs'
        shared variation cancels; on all runs this is ``p``'s own mean), with the half-width of the
        paired interval, i.e. the uncertainty *relative to the reference* (the reference itself: its
        own interval). Without common random numbers: ``p``'s own mean and interval on its runs."""
        if p == self.reference or not self.settings.crn:
            return self.summary(p)
        c = self.compare(p)
        return self.summary(self.reference)[0] + c["diff"], (c["hi"] - c["lo"]) / 2

    def compare(self, p: Point, ref: Point | None = None) -> dict:
        """:func:`matches` of ``p`` against ``ref`` (default the EKF + IF) on ``p``'s runs."""
        ref = ref or self.reference
        return matches(self.rmse(p), self.on_runs_of(ref, p), paired=self.settings.crn, confidence=self.confidence)

    def best_gaussian(self) -> Point:
        """The Gaussian configuration with the smallest mean RMSE at :data:`HORIZON` frames."""
        gs = [p for p in self.points if p.group == "gaussian"]
        return min(gs, key=lambda p: self.common(p)[0])

    def shown(self, groups=("pf", "sppf", "gmsppf"), gaussian: bool = True) -> list:
        """The points the front draws: those of ``groups`` and (``gaussian``) the EKF + IF, the UKF + IF
        and the best Gaussian configuration. The variants are a group of their own (timed apart)."""
        singles = [Point("ekf", gate=True, group="gaussian"), Point("ukf", gate=True, group="gaussian"), self.best_gaussian()]
        out = [p for p in self.points if p.group in groups]
        return out + ([p for i, p in enumerate(singles) if p in self.cells and p not in singles[:i]] if gaussian else [])

    # -- cost
    def seconds(self, p: Point) -> np.ndarray:
        return np.asarray(self.timing.get("seconds", {}).get(p, [np.nan]), float)

    def single_us(self, p: Point) -> float:
        """Median over the repeats of one run's time per step (µs)."""
        return float(1e6 * np.median(self.seconds(p)) / (self.timing.get("steps", 2) - 1)) if p in self.timing.get(
            "seconds", {}) else math.nan

    def single_backend(self, p: Point) -> str:
        """The backend of ``p``'s single-run timing ('' when not timed)."""
        return self.timing.get("backend", {}).get(p, "")

    def fastest(self, p: Point) -> Point:
        """The fastest point timed with ``p`` (same timing group, hence the same backend): Tc_min."""
        group = self.timing["group"][p]
        timed = [q for q in self.timing["seconds"] if self.timing["group"][q] == group]
        return min(timed, key=lambda q: study.tc_log_mean(self.seconds(q)))

    def tc_ratio(self, p: Point, ref: Point | None = None) -> tuple:
        """(Tc/Tc_ref, lower, upper): against ``ref`` (default the fastest point timed with ``p``, the
        paper's Tc_min); NaN when either is untimed or they were timed apart (other backends)."""
        seconds = self.timing.get("seconds", {})
        ref = ref or (self.fastest(p) if p in seconds else None)
        if p not in seconds or ref not in seconds or self.timing["group"][p] != self.timing["group"][ref]:
            return (math.nan,) * 3
        return study.tc_ratio_ci(self.seconds(p), self.seconds(ref), self.confidence, same=p == ref)

    def batched_us(self, p: Point) -> float:
        c = self.cells[p]
        return float(1e6 * c["elapsed"] / (c["runs_total"] * (self.settings.steps - 1)))

    def on_front(self, cost: str = "single", groups=("pf", "sppf", "gmsppf"), gaussian: bool = True) -> list:
        """The points of :meth:`shown` on the Pareto front of (cost, RMSE); cost 'single' or 'batched'."""
        if cost not in ("single", "batched"):
            fail("cost", cost, "'single' or 'batched'")
        pts = self.shown(groups, gaussian)
        c = [self.single_us(p) if cost == "single" else self.batched_us(p) for p in pts]
        mask = pareto_front(c, [self.common(p)[0] for p in pts])
        return [p for p, m in zip(pts, mask) if m]

    # -- the question
    def pf_match(self, margin: float = 0.01) -> dict:
        """The PF's grid against the EKF + IF: one row per N, the smallest matching N with the cost
        ratios there (Tc with its interval, and batched), and, as a practical reading beside the
        statistical one, the smallest N from which every larger N is *within* ``margin`` of the
        reference (the upper end of the interval of the difference at most ``margin`` × the
        reference's mean on the same runs), with its cost ratios (keys ``within_*``)."""
        if not (isinstance(margin, (int, float)) and not isinstance(margin, bool) and 0 < margin < 1):
            fail("margin", margin, "a number in (0, 1) (a fraction of the reference's RMSE)")
        pfs = sorted((p for p in self.points if p.group == "pf"), key=lambda p: p.option("particles"))
        rows = [dict(point=p, N=p.option("particles"), ref_mean=float(self.on_runs_of(self.reference, p).mean()),
                     **self.compare(p)) for p in pfs]
        n_star = smallest_match([r["N"] for r in rows], [r["matches"] for r in rows])
        for r in rows:
            r["within"] = bool(r["hi"] <= margin * r["ref_mean"])
        n_within = smallest_match([r["N"] for r in rows], [r["within"] for r in rows])
        out = {"rows": rows, "N": n_star, "rule": rows[0]["rule"] if rows else "", "reference": self.reference,
               "margin": margin, "within_N": n_within}
        for prefix, n in (("", n_star), ("within_", n_within)):
            if n is None:
                continue
            p = next(r["point"] for r in rows if r["N"] == n)
            r, lo, hi = self.tc_ratio(p, self.reference)
            out.update({f"{prefix}point": p, f"{prefix}tc_ratio": r, f"{prefix}tc_lo": lo, f"{prefix}tc_hi": hi,
                        f"{prefix}batched_ratio": self.batched_us(p) / self.batched_us(self.reference),
                        f"{prefix}tc_testable": not (np.isfinite(lo) and lo <= 1.0 <= hi)})
        return out


def run_front(profile: str = "smoke", reading: str = "default", groups=("pf", "sppf", "gmsppf", "variant"),
              cache: Path | None = None, jobs: int | None = None, timing: dict | None = None,
              progress: bool = False) -> Front:
    """The front of ``profile`` under ``reading`` (a name of :data:`paperkit.atlas.READINGS`): the
    particle-filter points of ``groups`` and every Gaussian configuration, run (or loaded from the
    study's cache), and one run's time of every point under the default reading, measured once and
    cached (a filter's cost does not depend on the reading's data) unless ``timing`` is given."""
    if reading not in atlas.READINGS:
        raise ValueError(f"reading={reading!r} is unknown: expected one of {', '.join(atlas.READINGS)}")
    unknown = sorted(set(groups) - {"pf", "sppf", "gmsppf", "variant"})
    if unknown:
        raise ValueError(f"groups: {unknown[0]!r} is not allowed: expected names from pf, sppf, gmsppf, variant")
    s = atlas.settings_of(profile, atlas.READINGS[reading], filters=registered())
    points = front_points(profile, groups) + gaussian_points()
    cells = run_points(s, points, cache=cache, jobs=jobs, progress=progress)
    front = Front(reading=reading, settings=s, points=points, cells=cells)
    if timing is None:
        z = study.PROFILES[profile]
        s0 = atlas.settings_of(profile, atlas.READINGS["default"], filters=registered())
        # every group, whatever ``groups``: one timing serves every call; the variants, compared with
        # each other, are a timing group of their own
        timing = shared_timing(s0, [front_points(profile, ("pf", "sppf", "gmsppf")) + gaussian_points(),
                                    front_points(profile, ("variant",))],
                               z["front_timing_repeats"], min(z["front_timing_steps"], s0.steps), cache=cache)
    front.timing = timing
    return front
