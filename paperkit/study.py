"""The simulation study of the paper (§4.3, §5): every configuration on every trajectory and run.

Design: the 19 configurations (10 filters; the 9 other than the PF also with the IF) × 6
trajectories × 20 runs, predictions 1, 4 and 8 frames ahead. Every filter sees the same
measurements (one stream per (trajectory, run)), and each filter draws its own samples from one
stream per (filter, trajectory, run).

One *cell* is one configuration on all trajectories and runs at once: the runs of the six
trajectories are stacked into one batch of 6 × 20 = 120 runs (each with its own voltage program),
so the filter is vectorized over all of them. Each finished cell is written to the cache, keyed by a
hash of everything that determines it (settings, profile, the source code of paperkit): a rerun
recomputes nothing, an interrupted run resumes without losing a finished cell, and a corrupted or
stale file is detected (its stored key and checksum) and recomputed. Cells run in parallel over the
machine's cores (a process pool) or on a Dask cluster (``executor='dask'``, ``scheduler=``), through
:mod:`paperkit.engine`: workers return their cells and this process writes the cache, one lock file
per cell, so concurrent studies on one cache compute each cell once.

Computation time is measured as the paper reports it: one run at a time over a whole trajectory,
for each horizon, relative to the fastest filter of the column (Tc/Tc_min), in the main process
with nothing else running; the batched throughput of the cells is kept beside it.
"""

from __future__ import annotations

import dataclasses
import gc
import hashlib
import json
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from . import engine
from . import metrics
from . import filters as _filters
from .filters import compiled, filter_class, make_filter
from .model import omni_robot
from .params import NoiseParams, RobotParams, StudyParams
from .rng import BatchRNG, spawn_streams
from .simulation import simulate

__all__ = ["PROFILES", "CONFIGS", "configs", "Settings", "settings_for", "run_cell", "run_study", "run_studies", "Results",
           "code_hash", "check_cache", "FILTER_STREAM", "SENSITIVITY_FILTERS", "sensitivity_variants",
           "sensitivity", "time_configs", "run_timings", "tc_ratio_ci"]

FILTER_STREAM = 1          # first spawn key of the filters' own streams (measurements use 0)

# The study's sizes (the first line of each profile), then the sizes of the notebooks' own
# experiments, which read them from here: the particles of the SPPF's extra row (notebook 04), the
# Monte Carlo samples of the point-set demo and the linear check's runs × steps (03), the resampling
# repetitions (04), the gate quantiles (02), the decoy runs (05), and the worker processes of the
# sensitivity sweep (05; None: one per core), the atlas's readings (06; None: all) and its replications, and the
# gate study's runs, trajectories, steps, outlier rates and fixed quantiles (paperkit.beyond_gate). Runs and steps
# of a notebook's single trajectory are the study's ``runs`` and ``steps``. The SPPF's diagnostics (04) run on the
# first ``sppf_runs`` runs of every trajectory, ``sppf_steps`` frames, and its particle sweep on the numbers
# ``sppf_sweep``, each with at most ``sppf_sweep_budget`` particle-frames (N · runs · frames: the largest N get
# fewer runs).
PROFILES = {
    "paper": dict(runs=20, trajectories=(1, 2, 3, 4, 5, 6), steps=601, particles=600, sppf_particles=20,
                  gmsppf_particles=600, timing_repeats=10,
                  sppf_particles_more=100, point_set_samples=200_000, linear_runs=10, linear_steps=300,
                  resampling_reps=20_000, gate_quantiles=(0.9, 0.99, 0.999, 0.9999), decoy_runs=20,
                  sensitivity_jobs=None, atlas_readings=None, replications=50,
                  gate_runs=10, gate_trajectories=(1, 2, 3, 4, 5, 6), gate_steps=601,
                  gate_rates=(0.001, 0.003, 0.01, 0.03, 0.1, 0.3),
                  gate_fixed_quantiles=(0.9, 0.99, 0.999, 0.9999, 0.99999), gate_check_runs=10,
                  sppf_runs=2, sppf_steps=201, sppf_sweep=(5, 10, 20, 50, 100, 300, 1000, 2000),
                  sppf_sweep_budget=2_500_000,
                  front_pf_particles=(25, 50, 100, 200, 400, 600, 1000, 2000, 4000),
                  front_pf_runs=((1000, 10), (2000, 5), (4000, 3)), front_sppf_particles=(5, 10, 20, 40),
                  front_sppf_runs=3, front_gmsppf=((100, 1), (300, 3), (600, 3)), front_gmsppf_runs=2,
                  front_variant_particles=600, front_variant_runs=5, front_timing_repeats=5,
                  front_timing_steps=201),
    "smoke": dict(runs=2, trajectories=(2, 5), steps=121, particles=100, sppf_particles=4,
                  gmsppf_particles=100, timing_repeats=3,
                  sppf_particles_more=8, point_set_samples=20_000, linear_runs=3, linear_steps=100,
                  resampling_reps=4_000, gate_quantiles=(0.99, 0.999), decoy_runs=4,
                  sensitivity_jobs=1, atlas_readings=("default", "Q x0.1", "no CRN"), replications=3,
                  gate_runs=2, gate_trajectories=(2, 5), gate_steps=121, gate_rates=(0.01, 0.3),
                  gate_fixed_quantiles=(0.99, 0.999, 0.9999), gate_check_runs=2,
                  sppf_runs=1, sppf_steps=61, sppf_sweep=(5, 20, 100), sppf_sweep_budget=12_000,
                  front_pf_particles=(25, 100, 400), front_pf_runs=((400, 1),), front_sppf_particles=(4,),
                  front_sppf_runs=1, front_gmsppf=((50, 1),), front_gmsppf_runs=1, front_variant_particles=100,
                  front_variant_runs=1, front_timing_repeats=3, front_timing_steps=61),
}



def configs(names=None) -> tuple:
    """(name, gate) of every configuration, in the registry's order: each filter with the IF (where
    the paper ran it so: ``paper_gate``) and without. ``names``: only these filters."""
    names = _filters.registered() if names is None else tuple(names)
    return tuple((n, g) for n in _filters.registered() if n in names
                 for g in ((True, False) if filter_class(n).paper_gate else (False,)))


#: The paper's 19 configurations (the PF is not combined with the IF, §5).
CONFIGS = configs()


@dataclass(frozen=True)
class Settings:
    """Everything that determines the study's numbers."""

    profile: str
    runs: int
    trajectories: tuple
    steps: int
    horizons: tuple
    seed: int
    particles: int
    sppf_particles: int
    gmsppf_particles: int
    gmsppf_components: int
    gate_probability: float
    timing_repeats: int
    robot: RobotParams = field(default_factory=RobotParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    filter_inputs: str = "known"      # 'known': the filters use the voltages; 'none': B·u = 0 (no input)
    ahead_inputs: str = "known"       # the h-frame predictions' inputs: 'known' future, 'hold' the last, 'zero'
    crn: bool = True                  # common random numbers: every filter on the same measurements
    filters: tuple = field(default_factory=lambda: _filters.registered())

    def configs(self):
        return configs(self.filters)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["trajectories"] = list(self.trajectories)
        d["horizons"] = list(self.horizons)
        d["filters"] = list(self.filters)
        return d


INPUT_READINGS = ("known", "none")
AHEAD_READINGS = ("known", "hold", "zero")


def settings_for(profile: str = "paper", *, seed: int | None = None, horizons=None, filters=None,
                 noise: NoiseParams | None = None, robot: RobotParams | None = None, filter_inputs: str = "known",
                 ahead_inputs: str = "known", crn: bool = True, **overrides) -> Settings:
    """Settings of a profile ('paper' or 'smoke'), validated before anything is computed.

    ``filter_inputs``, ``ahead_inputs`` and ``crn`` are readings of what the paper leaves unstated
    (see :class:`Settings`); ``noise`` carries the others (outlier model and rate, first frame, Q).
    """
    if profile not in PROFILES:
        raise ValueError(f"profile={profile!r} is not allowed: expected one of {', '.join(PROFILES)}")
    if filter_inputs not in INPUT_READINGS:
        raise ValueError(f"filter_inputs={filter_inputs!r} is not allowed: expected one of {INPUT_READINGS}")
    if ahead_inputs not in AHEAD_READINGS:
        raise ValueError(f"ahead_inputs={ahead_inputs!r} is not allowed: expected one of {AHEAD_READINGS}")
    if not isinstance(crn, (bool, np.bool_)):
        raise ValueError(f"crn={crn!r} is not allowed: expected True or False")
    base = StudyParams()
    p = dict(PROFILES[profile])
    p.update(overrides)
    horizons = tuple(base.horizons if horizons is None else horizons)
    filters = _filters.registered() if filters is None else tuple(filters)
    for n in filters:
        if n not in _filters.REGISTRY:
            raise ValueError(f"filter {n!r} is unknown: expected names from {', '.join(_filters.REGISTRY)}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise ValueError(f"seed={seed!r} is not allowed: expected a whole number >= 0")
    # StudyParams validates runs, horizons, trajectories and the particle counts
    StudyParams(steps=p["steps"], horizons=horizons, runs=p["runs"], trajectories=tuple(p["trajectories"]),
                particles=p["particles"], sppf_particles=p["sppf_particles"],
                gmsppf_particles=p["gmsppf_particles"])
    return Settings(profile=profile, runs=p["runs"], trajectories=tuple(p["trajectories"]), steps=p["steps"],
                    horizons=horizons, seed=base.seed if seed is None else int(seed), particles=p["particles"],
                    sppf_particles=p["sppf_particles"], gmsppf_particles=p["gmsppf_particles"],
                    gmsppf_components=base.gmsppf_components, gate_probability=base.if_probability,
                    timing_repeats=p["timing_repeats"], robot=robot or RobotParams(), noise=noise or NoiseParams(),
                    filters=filters, filter_inputs=filter_inputs, ahead_inputs=ahead_inputs, crn=bool(crn))


def filter_options(name: str, s: Settings) -> dict:
    """Keyword options of filter ``name`` under settings ``s``: its class's ``study_options``
    (option -> field of Settings, e.g. the particle counts of the profile)."""
    return {opt: getattr(s, fld) for opt, fld in filter_class(name).study_options.items()}


_CODE_HASH = None


# what does not compute a number of the study, as paths under the package (a folder stands for
# everything in it): the presentation, the claims, the paper's values, the notebooks' side experiments
_PRESENTATION = {"presentation", "claims.py", "paper.py", "decoy.py", "experiments.py", "atlas.py", "__main__.py",
                 "beyond_gate.py", "beyond_front.py"}


_SCHEDULING = {"engine.py"}    # runs the cells (pool, Dask, locks): where a cell runs does not change it


def _presents(rel: str) -> bool:
    skip = _PRESENTATION | _SCHEDULING
    return rel in skip or rel.split("/", 1)[0] in skip


def hashed_sources() -> list:
    """The source files the code hash covers, relative to the package: all of it but :data:`_PRESENTATION`."""
    pkg = Path(__file__).resolve().parent
    return sorted(p.relative_to(pkg).as_posix() for p in pkg.rglob("*.py") if not _presents(p.relative_to(pkg).as_posix()))


def code_hash() -> str:
    """sha256 of the source files that compute the study's numbers (all of paperkit but the modules
    that only present results): a change to any of them invalidates the cache."""
    global _CODE_HASH
    if _CODE_HASH is None:
        h = hashlib.sha256()
        pkg = Path(__file__).resolve().parent
        for rel in hashed_sources():
            h.update(rel.encode())
            h.update((pkg / rel).read_bytes())
        _CODE_HASH = h.hexdigest()[:16]
    return _CODE_HASH


def cell_key(s: Settings, name: str, gate: bool, kind: str = "rmse") -> str:
    """Hash of what determines one cell: the settings (less the list of filters, which does not change
    a cell's numbers, since every filter has its own streams), the configuration, the code and the
    backend 'auto' means here (:func:`~paperkit.filters.compiled.default_backend`: the GMSPPF's runs on
    the two part where its algorithm amplifies rounding)."""
    d = s.as_dict()
    d.pop("filters")
    if kind != "timing":
        d.pop("timing_repeats")
    blob = json.dumps({"settings": d, "filter": name, "gate": gate, "kind": kind,
                       "code": code_hash(), "backend": compiled.default_backend()}, sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()


# ---- data -----------------------------------------------------------------------------------
def measurement_seed(s: Settings, name: str | None = None) -> int:
    """The root seed of the measurements filter ``name`` sees: the study's seed with common random
    numbers (every filter on the same data), else one derived from the filter's stream id, as if
    each filter had been run by a separate program on data of its own."""
    if s.crn or name is None:
        return s.seed
    return int(np.random.SeedSequence([s.seed, 2, filter_class(name).stream]).generate_state(1)[0])


def stacked_data(s: Settings, name: str | None = None):
    """Measurements, inputs and references of every (trajectory, run), stacked into one batch (the
    data of filter ``name`` when the study has no common random numbers)."""
    model = omni_robot(s.robot, s.noise)
    seed = measurement_seed(s, name)
    ys, us, xs, outl = [], [], [], []
    for traj in s.trajectories:
        sim = simulate(model, traj, runs=s.runs, seed=seed, steps=s.steps)
        ys.append(sim.y)
        us.append(np.broadcast_to(sim.u, (s.runs,) + sim.u.shape))
        xs.append(sim.x_true)
        outl.append(sim.outlier)
    return model, np.concatenate(ys), np.concatenate(us), np.concatenate(xs), np.concatenate(outl)


def filter_rng(s: Settings, name: str) -> BatchRNG:
    """The filter's own streams, one per (trajectory, run), keyed by its class's fixed ``stream`` id."""
    fi = filter_class(name).stream
    return BatchRNG([spawn_streams(s.seed, FILTER_STREAM, fi, t, r) for t in s.trajectories for r in range(s.runs)],
                    chunk=1 << 14)


# ---- one cell -------------------------------------------------------------------------------
def warm_up(build, s: Settings, name: str, y, u) -> None:
    """An untimed run of a filter from ``build()`` on a few frames of the first run, on a stream of its
    own: a kernel's first call in a process loads it from numba's cache (the EKF's took 160–240 ms
    where its batched run of the study takes 65 ms), which a cell's batched time must not count."""
    rng = BatchRNG([spawn_streams(s.seed, FILTER_STREAM, filter_class(name).stream, 98, 0)])
    k = min(y.shape[1], max(s.horizons, default=0) + 2)
    build().run(y[:1, :k], u[:1, :k], horizons=s.horizons, rng=rng, store_covariance=False,
                ahead_inputs=s.ahead_inputs)


def run_cell(s: Settings, name: str, gate: bool) -> dict:
    """RMSE of one configuration on every (trajectory, run): arrays with one row per run."""
    model, y, u, x_true, outlier = stacked_data(s, name)
    if s.filter_inputs == "none":
        u = np.zeros_like(u)                       # the filter knows the free dynamics only
    def build():
        return make_filter(name, model, gate=gate, gate_probability=s.gate_probability if gate else None,
                           **filter_options(name, s))

    warm_up(build, s, name, y, u)
    flt = build()
    t0 = time.perf_counter()
    res = flt.run(y, u, horizons=s.horizons, rng=filter_rng(s, name), store_covariance=False,
                  ahead_inputs=s.ahead_inputs)
    elapsed = time.perf_counter() - t0
    out = {"elapsed": np.array(elapsed), "runs_total": np.array(y.shape[0]), "backend": np.array(flt.backend),
           "rejected": res.rejected.mean(axis=1), "resets": res.resets.astype(float),
           "lockouts": res.lockouts.astype(float),
           "outliers_rejected": np.array(res.rejected[outlier].mean() if outlier.any() else np.nan),
           "inliers_rejected": np.array(res.rejected[~outlier].mean()),
           "nis_mean": np.array(metrics.accepted_nis(res)),
           "finite": np.array(bool(np.isfinite(res.x).all()))}
    for h in s.horizons:
        ep, eth = metrics.rmse(res.pred[h], x_true, h)
        out[f"pos_{h}"], out[f"head_{h}"] = ep, eth
    ep, eth = metrics.rmse(res.x, x_true, 0)
    out["pos_0"], out["head_0"] = ep, eth
    return out


def time_config(s: Settings, name: str, gate: bool, horizon: int, repeats: int | None = None) -> np.ndarray:
    """Seconds for one run over a whole trajectory (the paper's Tc), ``repeats`` times (default
    ``timing_repeats``), on the filter's default backend. See :func:`time_configs` for the study's
    interleaved measurement of every configuration."""
    return time_configs(s, [(name, gate)], repeats)[(name, gate)][f"tc_{horizon}"]


def run_seconds(flt, y, u, horizons, rng) -> float:
    """CPU seconds of one ``flt.run`` in the calling thread, with Python's garbage collector paused (as
    :mod:`timeit` does): Tc's clock. A run is single-threaded, so this thread's time is the run's; the
    process's CPU time also counts its other threads, and in a notebook ipykernel's output thread
    sends each progress line while the next runs are timed (measured in a kernel under papermill: up
    to 0.34 ms, most of an EKF run's 0.4 ms, added to runs just after a progress line). On an idle
    machine it equals the wall time; on a shared one it leaves out the time spent waiting for a core,
    which would add a scheduler quantum (about 10 ms, 25× an EKF run) to some repeats."""
    # (a NumPy filter's run is single-threaded only with one BLAS thread, as the Makefile sets; the
    # compiled kernels, on which Tc runs wherever they exist, use no threads)
    paused = gc.isenabled()
    gc.disable()
    try:
        t0 = time.thread_time()
        flt.run(y, u, horizons=horizons, rng=rng, store_covariance=False)
        return time.thread_time() - t0
    finally:
        if paused:
            gc.enable()


#: Tc's untimed refill run before each timed one: a whole run when the configuration's run takes
#: less than this (seconds), else its first TC_REFILL_FRACTION of the steps (see time_configs)
TC_REFILL_FULL_BELOW = 0.02
TC_REFILL_FRACTION = 0.1
#: a short configuration's Tc in each round: the median of this many runs after its refill
TC_SHORT_RUNS = 5


def one_backend(build, items) -> dict:
    """``{item: build(item)}`` on one backend, for a timing that compares them: their default (compiled
    where every one has a kernel), else NumPy for all (a ratio of a compiled to a NumPy run would
    measure the interpreter, not the algorithms); ``build(item, backend="auto")``."""
    flts = {i: build(i) for i in items}
    if len({f.backend for f in flts.values()}) > 1:
        flts = {i: build(i, "numpy") for i in items}
    return flts


def time_configs(s: Settings, configs, repeats: int | None = None, progress=None) -> dict:
    """Tc of every configuration and horizon: ``{(name, gate): {"tc_h": seconds (repeats,)}}``.

    One run over the study's first trajectory, as the paper defines Tc, on one backend for every
    configuration (:func:`one_backend`). Each (configuration, horizon) runs once untimed
    (compilation, caches), then the repeats are interleaved — every configuration once per round —
    so that a change of the machine's load during the measurement falls on all of them alike; each
    timed run follows an untimed one of the same configuration, since the first run after another
    configuration (a GMSPPF's 600-particle bank, say) found cold caches and took up to 1.6× as long
    (the EKF + IF's 1-frame Tc, the first of each round, read 0.92 ± 0.23 ms against 0.50 at 4 frames);
    an untimed run at the same horizon before every timed one still matters: with one per configuration
    and round instead, the EKF's median Tc read 3–8% higher (the runs at the three horizons touch
    different arrays). The untimed run is a whole one only for a configuration whose run takes less
    than :data:`TC_REFILL_FULL_BELOW` (20 ms: the Gaussian filters), as its warm-up run says; that run
    follows a prefix run, since a kernel's first call in a process loads it from numba's cache (the
    EKF's took 160-240 ms, the UKF's 30 ms, where a run takes 0.5 and 1 ms: without the prefix the
    first configuration of each kernel at the first horizon, the EKF + IF's at 1 frame, was taken
    for a long one and timed once per round instead of by the median of five); a longer one (the particle
    filters) refills its caches with its first tenth of the steps: its cold-cache cost (well under a
    millisecond) is far inside its timing noise. Measured, two alternating trials of the PF, SPPF +
    IF and GMSPPF with and without the IF: every mean Tc within the other protocol's 95% interval
    (−3% to +5%), in 42% less time. A short configuration's sample in each round is the median of
    :data:`TC_SHORT_RUNS` runs after its refill: a run of half a millisecond is the one a
    scheduler's or another tenant's interruption can double (the EKF + IF's 1-frame Tc read
    0.58 ± 0.18 ms in one study against 0.46 ± 0.10 in the one before), and the median of five
    leaves out up to two such runs per round; the rounds stay the independent samples of the
    interval. A filter's short configurations (with and without the IF) alternate run by run, so
    that a burst of another tenant's load, a few milliseconds long, falls on both alike and cancels
    in the IF's overhead, a ratio of two runs a few percent apart (timed back to back instead, five
    runs of one and then five of the other, the EKF's 1-frame overhead read +22% [+9, +36] under
    load, where it read +3% on a quiet machine). Each round times the costliest filters first, so
    that the short runs come seconds after the previous round's progress line: in a notebook as big
    as the study's (figures in its outputs) the first configuration after it read high (the EKF +
    IF's 1-frame Tc, first of each round: its IF overhead +15% [+9, +20] in one of two trials, and
    +17% [+8, +26] in the report, where with the costliest first it read −1% [−2, 0] and −0% [−4, +3],
    and the first short filter, the UKF, +1% and −1%). The clock is :func:`run_seconds`: the runs' own thread's CPU time, the garbage collector paused.
    """
    repeats = max(1, int(s.timing_repeats if repeats is None else repeats))
    model, y, u, _, _ = stacked_data(dataclasses.replace(s, runs=1, trajectories=(s.trajectories[0],)))

    def build(c, backend="auto"):
        return make_filter(c[0], model, gate=c[1], gate_probability=s.gate_probability if c[1] else None,
                           backend=backend, **filter_options(c[0], s))

    flts = one_backend(build, configs)

    def once(c, h, rep, steps=None):
        rng = BatchRNG([spawn_streams(s.seed, FILTER_STREAM, filter_class(c[0]).stream, 99, rep)])
        yy, uu = (y, u) if steps is None else (y[:, :steps], u[:, :steps])
        return run_seconds(flts[c], yy, uu, (h,), rng)

    out = {c: {f"tc_{h}": np.empty(repeats) for h in s.horizons} for c in configs}
    refill = {}
    prefix = max(2, math.ceil(TC_REFILL_FRACTION * s.steps))
    for c in configs:
        for h in s.horizons:
            once(c, h, repeats, prefix)        # the first call in this process loads (or compiles) the kernel
            long = once(c, h, repeats) >= TC_REFILL_FULL_BELOW      # warm-up, not timed: short or long
            refill[c, h] = prefix if long else None
    groups = {}                                        # a filter's configurations (with and without the IF),
    for c in sorted(configs, key=lambda c: -filter_class(c[0]).cost):       # the costliest filters first
        groups.setdefault(c[0], []).append(c)
    for rep in range(repeats):
        for group in groups.values():
            for h in s.horizons:
                short = [c for c in group if refill[c, h] is None]
                for c in group:
                    once(c, h, rep, refill[c, h])      # caches refilled after the previous configuration
                    if refill[c, h] is not None:
                        out[c][f"tc_{h}"][rep] = once(c, h, rep)
                # short runs: the median of a few, the filter's configurations alternating run by run
                runs = {c: [] for c in short}
                for _ in range(TC_SHORT_RUNS):
                    for c in short:
                        runs[c].append(once(c, h, rep))
                for c in short:
                    out[c][f"tc_{h}"][rep] = np.median(runs[c])
        if progress:
            progress.show(rep + 1, last=f"round {rep + 1}")
    for c in configs:
        out[c]["backend"] = np.array(flts[c].backend)
    return out


# ---- cache ----------------------------------------------------------------------------------
def _checksum(arrays: dict) -> str:
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode()); h.update(str(a.dtype).encode()); h.update(str(a.shape).encode()); h.update(a.tobytes())
    return h.hexdigest()


def _cache_file(cache: Path, s: Settings, name: str, gate: bool, kind: str) -> Path:
    return cache / s.profile / f"{kind}-{name}-{'if' if gate else 'noif'}-{cell_key(s, name, gate, kind)[:20]}.npz"


def load_cell(path: Path, key: str):
    """The cached arrays, or None when missing, corrupted or stale (wrong key or checksum)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception:
        return None
    if str(data.pop("__key__", "")) != key:
        return None
    data.pop("__commit__", None)             # provenance of the computation, not part of the cell
    stored = str(data.pop("__checksum__", ""))
    return data if stored == _checksum(data) else None


_COMMIT = None


def _commit_stamp() -> str:
    """'<commit>[ dirty] <UTC date>' of the checkout computing now (stored in every cache file, so a
    report built from a cache can say which code computed its cells)."""
    global _COMMIT
    if _COMMIT is None:
        import subprocess
        root = Path(__file__).resolve().parents[1]
        try:
            sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                 timeout=10).stdout.strip() or "unknown"
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no",
                                    "paperkit"], capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            sha, dirty = "unknown", ""
        _COMMIT = sha + (" dirty" if dirty else "")
    return f"{_COMMIT} {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}"


def save_cell(path: Path, key: str, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
    try:
        np.savez(tmp, __key__=np.array(key), __checksum__=np.array(_checksum(data)),
                 __commit__=np.array(_commit_stamp()), **data)
        os.replace(tmp, path)         # atomic: an interrupted write never leaves a half file
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _computed(fn, args):
    """``(code hash, fn(*args))`` where it runs (this process, a pool worker, a Dask worker), stored by
    :func:`_store_cell`, which refuses a worker on other code. On one thread: the engine runs one task
    per core, and a cell's batched time (:meth:`Results.batched_us_per_run_step`) is one core's."""
    import warnings

    from .filters import threads
    with warnings.catch_warnings(), threads.one_thread():
        warnings.simplefilter("ignore", RuntimeWarning)
        return code_hash(), fn(*args)


def _compute_cell(s: Settings, name: str, gate: bool) -> tuple:
    """One cell where it runs (this process, a pool worker, a Dask worker): (the code hash there, the
    arrays). It writes nothing: the process that runs the study stores it."""
    return _computed(run_cell, (s, name, gate))


def _store_cell(path: Path, key: str, value: tuple) -> dict:
    """Write a cell returned by :func:`_compute_cell` and read it back (what the study keeps)."""
    code, data = value
    if code != code_hash():
        raise RuntimeError(f"the worker runs other paperkit code (code hash {code}, here {code_hash()}): "
                           "install this version of paperkit where the workers run")
    save_cell(path, key, data)
    back = load_cell(path, key)
    if back is None:
        raise RuntimeError(f"cache file {path} could not be read back after it was written")
    return back


def default_cache() -> Path:
    return Path(os.environ.get("PAPERKIT_CACHE") or Path(__file__).resolve().parents[1] / ".cache" / "study")


# ---- cached pieces of work beyond the study's cells (the front's points, the SPPF sweep) ----------------
def work_key(s: Settings, what, kind: str, *sources) -> str:
    """Hash of a cached piece of work other than a cell: the settings (less the list of filters), what it
    is, its kind, the code hash, the backend 'auto' means here (as :func:`cell_key`) and the contents
    of ``sources``, the files outside the code hash whose code computes it (e.g. the module's own
    ``__file__``)."""
    d = s.as_dict()
    d.pop("filters")
    src = [hashlib.sha256(Path(f).read_bytes()).hexdigest()[:16] for f in sources]
    blob = json.dumps({"settings": d, "what": what, "kind": kind, "code": code_hash(), "sources": src,
                       "backend": compiled.default_backend()}, sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()


def run_cached(items, fn, cache: Path, label: str, jobs: int | None = None, progress: bool = False) -> dict:
    """``{item: arrays}`` for ``items`` = [(item, name, args, path, key)]: each loaded from its cache file
    ``path`` (when its ``key`` matches) or computed as ``fn(*args)`` (a module-level function returning a
    dict of arrays) on the study's engine, ``jobs`` processes (default one per core), in the order given,
    saved as it arrives: an interrupted run keeps what had finished, and a rerun computes only the rest."""
    cells, todo = {}, []
    for item, name, args, path, key in items:
        data = load_cell(path, key)
        if data is None:
            todo.append((item, name, args, path, key))
        else:
            cells[item] = data
    if todo:
        for folder in {t[3].parent for t in todo}:
            _check_writable(folder)
        tasks = [engine.Task(key=item, label=str(getattr(item, "label", item)), name=name, args=(fn, args),
                             lock=path.with_suffix(".lock"), load=partial(load_cell, path, key),
                             save=partial(_store_cell, path, key))
                 for item, name, args, path, key in todo]
        executor, scheduler, jobs = engine.resolve_executor(None, None, jobs)
        out = _execute(tasks, _computed, cache, label, f"{len(tasks)} tasks", executor, scheduler, jobs, progress,
                       engine.note if progress else (lambda message: None))
        if out.failures:
            raise engine.TasksFailed([(t.label, e) for t, e in out.failures], len(tasks), "tasks") from out.failures[0][1]
        cells.update(out.results)
    return cells


def check_cache(cache=None) -> Path:
    """The cache folder (default :func:`default_cache`), checked before anything is computed: not empty,
    and neither it nor a folder above it is a file."""
    if cache is None:
        cache = default_cache()
    if not str(cache).strip():
        raise engine.BadSetting("cache", f"cache={str(cache)!r} is not allowed: expected a folder path "
                                "(default .cache/study or $PAPERKIT_CACHE)")
    cache = Path(cache).expanduser()
    for p in (cache, *cache.parents):
        if p.exists():
            if not p.is_dir():
                raise engine.BadSetting("cache", f"cache={str(cache)!r} is not allowed: {p} is a file, not a folder")
            break
    return cache


def _check_writable(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise engine.BadSetting("cache", f"cache folder {folder} is not writable: {exc.strerror or exc}") from None


def _label(name: str, gate: bool) -> str:
    return f"{name}{' +IF' if gate else ''}"


def _from_cache(s: Settings, cache: Path, kind: str):
    """({(name, gate): arrays} of the valid cached cells of ``kind``, [(name, gate, path, key)] still to compute)."""
    found, todo = {}, []
    for name, gate in s.configs():
        key = cell_key(s, name, gate, kind)
        path = _cache_file(cache, s, name, gate, kind)
        data = load_cell(path, key)
        if data is None:
            todo.append((name, gate, path, key))
        else:
            found[(name, gate)] = data
    return found, todo


def _execute(tasks, fn, cache: Path, label: str, what: str, executor, scheduler, jobs, progress: bool, say):
    """Run engine ``tasks`` with ``fn`` on the resolved backend, under the cache's shared load lock (a Tc
    timing holds it exclusively): say what runs where, refuse workers on other code, show progress.
    Returns the engine's Outcome; :func:`run_study` and :func:`run_cached` handle its failures."""
    with engine.load_lock(cache).acquire(shared=True, on_wait=lambda: say(
            f"{label}: waiting: another study on {cache} is timing Tc (it runs alone)")):
        with engine.open_backend(executor, jobs, scheduler, tasks=len(tasks)) as backend:
            say(f"{label}: {what} to compute; {backend.describe()}")
            stale = backend.differ(code_hash)
            if stale:
                raise engine.BadSetting("scheduler", f"the workers {', '.join(stale)} run other paperkit "
                                        f"code than this process ({code_hash()}): install this version there")
            prog = engine.Progress(len(tasks), f"{label} {what.split()[-1]}") if progress else None
            return engine.run_tasks(fn, tasks, backend, prog)


def _compute_cells(studies, cache: Path, label: str, executor, scheduler, jobs, progress: bool, say):
    """The cells of every study in ``studies`` (loaded, or computed on one backend): a list of
    ``{(name, gate): arrays}`` and one of counts, in the order of ``studies``. The cells still to
    compute form one queue, the costliest first, so that the workers stay busy across studies (one
    study at a time leaves a worker idle while the other finishes its last cell, and starts the
    workers again); a cell two studies share (the same cache file) is computed once. Ctrl-C raises
    :class:`engine.Interrupted` with ``.cells``, what each study has; failures raise
    :class:`engine.TasksFailed` after every other cell has finished."""
    found, todo, order = [], {}, []

    def spread(outcome):
        for s, n, g, p, k, idx in order:
            if p in outcome.results:
                for i in idx:
                    found[i][(n, g)] = outcome.results[p]

    try:
        for i, s in enumerate(studies):
            cells, missing = _from_cache(s, cache, "rmse")
            found.append(cells)
            for n, g, p, k in missing:
                todo.setdefault(p, (s, n, g, p, k, []))[5].append(i)
        counts = [{"loaded": len(c), "computed": 0, "reused": 0} for c in found]
        if not todo:
            return found, counts
        for folder in {p.parent for p in todo}:
            _check_writable(folder)
        order = sorted(todo.values(), key=lambda t: -filter_class(t[1]).cost)   # slowest first, for a balanced pool
        many = len(studies) > 1
        tasks = [engine.Task(key=p, label=(f"{_label(n, g)} ({i[0] + 1})" if many else _label(n, g)),
                             name=f"cell-{n}-{'if' if g else 'noif'}", args=(s, n, g), lock=p.with_suffix(".lock"),
                             load=partial(load_cell, p, k), save=partial(_store_cell, p, k))
                 for s, n, g, p, k, i in order]
        total = sum(len(s.configs()) for s in studies)
        out = _execute(tasks, _compute_cell, cache, label, f"{len(tasks)} of {total} cells", executor, scheduler,
                       jobs, progress, say)
    except KeyboardInterrupt as exc:       # while loading or computing: what each study has so far
        if hasattr(exc, "outcome"):
            spread(exc.outcome)
        for s, n, g, p, k, idx in order:   # a cell stored just as Ctrl-C came is in the cache, not the outcome
            if (n, g) not in found[idx[0]]:
                data = load_cell(p, k)
                if data is not None:
                    for i in idx:
                        found[i][(n, g)] = data
        exc.cells = found + [{} for _ in range(len(studies) - len(found))]
        raise
    spread(out)
    for s, n, g, p, k, idx in order:
        if p in out.results:
            counts[idx[0]]["computed" if p not in out.reused_keys else "reused"] += 1
            for i in idx[1:]:
                counts[i]["reused"] += 1
    if out.failures:
        raise engine.TasksFailed([(t.label, e) for t, e in out.failures], total) from out.failures[0][1]
    return found, counts


def run_study(s: Settings, cache: Path | None = None, jobs: int | None = None, timing: bool = True,
              progress: bool = True, executor: str | None = None, scheduler: str | None = None) -> "Results":
    """Run (or load from the cache) every cell, then the timings; returns :class:`Results`.

    ``executor``: 'pool' (processes on this machine, the default) or 'dask' (a ``LocalCluster`` here, or
    the cluster whose scheduler is at ``scheduler`` or ``$PAPERKIT_SCHEDULER``; either implies 'dask').
    ``jobs``: worker processes (default all cores; ``jobs=1`` with the pool: in this process; with a
    scheduler: at most this many cells at once). Every argument is checked before anything is computed
    (:class:`engine.BadSetting`, a ValueError). Ctrl-C raises :class:`engine.Interrupted` at once (a
    KeyboardInterrupt; finished cells stay cached); cells that raise do not stop the others and are
    reported together at the end (:class:`engine.TasksFailed`). The Tc timing waits until no other
    study computes on this cache and keeps them waiting while it runs.
    """
    executor, scheduler, jobs = engine.resolve_executor(executor, scheduler, jobs)
    cache = check_cache(cache)
    t_start = time.perf_counter()
    say = engine.note if progress else (lambda message: None)
    res, = _studies([s], cache, f"study[{s.profile}]", executor, scheduler, jobs, progress, say)
    if timing:
        try:
            res.timings = run_timings(s, cache, progress, say)
        except KeyboardInterrupt:
            total = len(s.configs())
            raise engine.Interrupted(f"interrupted: {len(res.cells)} of {total} cells cached, 0 of {total} timings; "
                                     "rerun to resume") from None
    res.wall = time.perf_counter() - t_start
    return res


def run_studies(studies, cache: Path | None = None, jobs: int | None = None, progress: bool = True,
                executor: str | None = None, scheduler: str | None = None, label: str = "studies") -> list:
    """:func:`run_study` without the timings for each of ``studies`` (a list of :class:`Settings`), their
    cells on one backend in one queue (:func:`_compute_cells`): the atlas's readings, its replications
    and the sensitivity sweep. Returns one :class:`Results` per study, in order (``wall`` is the whole
    call's). Arguments, interrupts and failures as :func:`run_study`."""
    studies = list(studies) if isinstance(studies, (list, tuple)) else [studies]
    bad = [x for x in studies if not isinstance(x, Settings)]
    if not studies or bad:
        raise ValueError(f"studies={bad[0] if bad else studies!r} is not allowed: expected a non-empty list of "
                         "study.Settings")
    executor, scheduler, jobs = engine.resolve_executor(executor, scheduler, jobs)
    return _studies(studies, check_cache(cache), label, executor, scheduler, jobs, progress,
                    engine.note if progress else (lambda message: None))


def _studies(studies, cache: Path, label: str, executor, scheduler, jobs, progress: bool, say) -> list:
    """The :class:`Results` (cells, no timings) of ``studies`` on checked arguments; Ctrl-C raises
    :class:`engine.Interrupted` saying how many cells are cached."""
    t_start = time.perf_counter()
    try:
        found, counts = _compute_cells(studies, cache, label, executor, scheduler, jobs, progress, say)
    except KeyboardInterrupt as exc:
        done = sum(len(c) for c in getattr(exc, "cells", []))
        total = sum(len(s.configs()) for s in studies)
        raise engine.Interrupted(f"interrupted: {done} of {total} cells cached; rerun to resume") from None
    wall = time.perf_counter() - t_start
    return [Results(settings=s, cells=c, timings={}, wall=wall, counts=n) for s, c, n in zip(studies, found, counts)]


def _timing_file(cache: Path, s: Settings) -> tuple[Path, str]:
    key = cell_key(s, ",".join(f"{n}{'+' if g else '-'}" for n, g in s.configs()), False, "timing")
    return cache / s.profile / f"timing-{key[:20]}.npz", key


def run_timings(s: Settings, cache: Path, progress: bool = True, say=None) -> dict:
    """The Tc of every configuration of ``s`` (:func:`time_configs`), measured together, in this
    process, after the cells, and cached as one table: Tc/Tc_min compares timings taken under the
    same conditions only. The measurement holds the cache's exclusive load lock, so no other study
    on this cache computes meanwhile (it waits, and so does this one for theirs)."""
    say = say or (lambda message: None)
    path, key = _timing_file(cache, s)
    data = load_cell(path, key)
    configs = s.configs()
    if data is None:
        _check_writable(cache / s.profile)
        with engine.load_lock(cache).acquire(shared=False, on_wait=lambda: say(
                f"study[{s.profile}]: waiting for the other studies on {cache} to finish their cells (Tc is timed alone)")):
            data = load_cell(path, key)                      # timed meanwhile by another study?
            if data is None:
                prog = engine.Progress(max(1, s.timing_repeats), f"study[{s.profile}] timing") if progress else None
                try:
                    table = time_configs(s, configs, progress=prog)
                finally:
                    if prog:
                        prog.close()
                data = {f"{n}|{int(g)}|{k}": v for (n, g), d in table.items() for k, v in d.items()}
                save_cell(path, key, data)
    timings = {c: {} for c in configs}
    for k, v in data.items():
        n, g, field_ = k.split("|")
        timings[(n, bool(int(g)))][field_] = v
    return timings


# ---- sensitivity to what the paper leaves unstated (notebook 05) ------------------------------
#: the cheap subset the sensitivity sweep reruns
SENSITIVITY_FILTERS = ("ekf", "ukf", "dd2", "pf")
SENSITIVITY_QUANTILES = (0.99, 0.999, 0.9999)
SENSITIVITY_OUTLIER_PROBS = (0.002, 0.05)


def sensitivity_variants() -> list[tuple]:
    """(label, q_mode, outlier_prob, gate quantile) of each variant: the gate quantile under both
    readings of Q, then the outlier rate; everything else at the study's defaults."""
    noise, gate = NoiseParams(), StudyParams().if_probability
    out = [(f"Q {q_mode}, gate {q}", q_mode, noise.outlier_prob, q)
           for q_mode in ("rate_T2", "literal") for q in SENSITIVITY_QUANTILES]
    return out + [(f"outliers {p}", noise.q_mode, p, gate) for p in SENSITIVITY_OUTLIER_PROBS]


def sensitivity(profile: str, filters=SENSITIVITY_FILTERS, jobs: int | None = None, cache: Path | None = None) -> dict:
    """Rerun ``filters`` through the cached runner under each of :func:`sensitivity_variants`, without
    the timings: {label: Results}. A filter run only without the IF (``paper_gate`` False) ignores the
    gate, so it is run at the study's gate quantile only (its other cells would repeat those)."""
    gate = StudyParams().if_probability
    labels, studies = [], []
    for label, q_mode, p_out, q in sensitivity_variants():
        names = tuple(n for n in filters if q == gate or filter_class(n).paper_gate)
        s = settings_for(profile, filters=names, noise=NoiseParams(q_mode=q_mode, outlier_prob=p_out))
        labels.append(label)
        studies.append(dataclasses.replace(s, gate_probability=q))
    return dict(zip(labels, run_studies(studies, cache=cache, jobs=jobs, progress=False,
                                        label=f"sensitivity[{profile}]")))


# ---- results --------------------------------------------------------------------------------
@dataclass
class Results:
    settings: Settings
    cells: dict          # (name, gate) -> arrays
    timings: dict        # (name, gate) -> {"tc_h": seconds}
    wall: float = float("nan")
    counts: dict = field(default_factory=dict)   # cells loaded from the cache, computed, reused from another study

    def rmse(self, name: str, gate: bool, horizon: int, what: str = "pos") -> np.ndarray:
        """Per-run RMSE (all trajectories × runs) of one configuration."""
        return self.cells[(name, gate)][f"{what}_{horizon}"]

    def rmse_by_trajectory(self, name: str, gate: bool, horizon: int, what: str = "pos") -> np.ndarray:
        v = self.rmse(name, gate, horizon, what)
        return v.reshape(len(self.settings.trajectories), self.settings.runs)

    def summary(self, name: str, gate: bool, horizon: int, what: str = "pos", confidence: float = 0.95):
        """(mean, CI half-width) over all runs: the paper's average of the per-run RMSEs."""
        m, ci = metrics.mean_ci(self.rmse(name, gate, horizon, what), confidence)
        return float(m), float(ci)

    def tc_samples(self, name: str, gate: bool, horizon: int) -> np.ndarray:
        """The repeated Tc measurements (seconds) of one configuration."""
        if (name, gate) not in self.timings:
            return np.array([np.nan])
        return np.atleast_1d(np.asarray(self.timings[(name, gate)][f"tc_{horizon}"], dtype=float))

    def tc_seconds(self, name: str, gate: bool, horizon: int) -> float:
        """Mean Tc over the repeats (seconds; NaN without timings)."""
        return float(np.mean(self.tc_samples(name, gate, horizon)))

    def tc_interval(self, name: str, gate: bool, horizon: int, confidence: float = 0.95) -> tuple:
        """(mean, lower, upper) of Tc: a t-interval over the repeats (NaN bounds with one repeat)."""
        t = self.tc_samples(name, gate, horizon)
        m, ci = metrics.mean_ci(t, confidence)
        return float(m), float(m - ci), float(m + ci)

    def tc_ratio(self, name: str, gate: bool, horizon: int) -> float:
        """Tc / Tc_min within the column (all configs with the same gate flag), as the paper."""
        return self.tc_ratio_interval(name, gate, horizon)[0]

    def tc_ratio_interval(self, name: str, gate: bool, horizon: int, confidence: float = 0.95) -> tuple:
        """(ratio, lower, upper): Tc / Tc_min of the column with a 95% interval, paired by timing round
        (:func:`tc_ratio_ci`: the ratio of the geometric means of the repeats). Tc_min is the column's
        fastest by that measure, so every ratio is at least 1, exactly 1 for the fastest itself; NaN
        bounds with one repeat."""
        if (name, gate) not in self.timings:
            return (float("nan"),) * 3
        col = [k for k in self.timings if k[1] == gate]
        fastest = min(col, key=lambda k: tc_log_mean(self.tc_samples(*k, horizon)))
        return tc_ratio_ci(self.tc_samples(name, gate, horizon), self.tc_samples(*fastest, horizon), confidence,
                           same=(name, gate) == fastest)

    def tc_pair(self, a: tuple, b: tuple, horizon: int, confidence: float = 0.95) -> tuple:
        """(ratio, lower, upper) of Tc(a)/Tc(b) for configurations a, b = (name, gate), paired by timing
        round (:func:`tc_ratio_ci`)."""
        if a not in self.timings or b not in self.timings:
            return (float("nan"),) * 3
        return tc_ratio_ci(self.tc_samples(*a, horizon), self.tc_samples(*b, horizon), confidence, same=a == b)

    def tc_apart(self, a: tuple, b: tuple, horizon: int) -> bool:
        """Is Tc(a) above Tc(b) beyond the timing noise (the paired ratio's 95% interval above 1)? With
        one repeat (no interval) the means decide."""
        r, lo, _ = self.tc_pair(a, b, horizon)
        return bool(lo > 1 if np.isfinite(lo) else r > 1)

    def batched_us_per_run_step(self, name: str, gate: bool) -> float:
        c = self.cells[(name, gate)]
        return float(1e6 * c["elapsed"] / (c["runs_total"] * (self.settings.steps - 1)))


def tc_log_mean(samples) -> float:
    """mean(ln t) of timing samples: the measure the paired ratios compare (:func:`tc_ratio_ci`), by
    which a column's fastest configuration is chosen."""
    return float(np.mean(np.log(np.asarray(samples, float))))


def tc_ratio_ci(a, b, confidence: float = 0.95, same: bool = False, paired: bool = True) -> tuple:
    """(ratio, lower, upper) of two configurations' times with a 95% (``confidence``) interval.

    ``paired`` (the default: every Tc and every timing of the front is measured in interleaved rounds,
    one sample of each configuration per round): a[i] and b[i] were timed in the same round, so the
    ratio is exp(mean ln(a_i/b_i)) with a t-interval (n − 1 degrees of freedom) on the per-round log
    ratios. A change of the machine's load between rounds moves both samples of a round alike and
    cancels in their ratio: on the study's Tc under load, the EKF's 4-frame IF overhead read
    +1% [−23, +32] unpaired and +0% [−5, +6] paired, on the same samples. Unpaired: mean(a)/mean(b)
    with the delta method on the log scale, se² = s_a²/(n_a ā²) + s_b²/(n_b b̄²), Student t with
    min(n_a, n_b) − 1 degrees of freedom. ``same``: a and b are one measurement (ratio 1)."""
    from scipy import stats
    a, b = np.atleast_1d(np.asarray(a, float)), np.atleast_1d(np.asarray(b, float))
    if same:
        return 1.0, 1.0, 1.0
    if paired and a.size != b.size:
        raise ValueError(f"paired=True needs one sample of each per round: got {a.size} and {b.size} samples "
                         "(pass paired=False for independent samples)")
    if paired and not (np.all(a > 0) and np.all(b > 0)):
        raise ValueError(f"the times must be > 0 for a ratio: got the smallest {float(min(a.min(), b.min()))!r} s "
                         "(a clock too coarse to resolve one run?)")
    n = min(a.size, b.size)
    if paired:
        d = np.log(a) - np.log(b)
        r = float(math.exp(d.mean()))
        se = float(d.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    else:
        r = float(a.mean() / b.mean())
        se = math.sqrt(a.var(ddof=1) / (a.size * a.mean() ** 2) + b.var(ddof=1) / (b.size * b.mean() ** 2)) \
            if n > 1 else math.nan
    if n < 2:
        return r, float("nan"), float("nan")
    t = stats.t.ppf(0.5 + confidence / 2, n - 1)
    return r, r * math.exp(-t * se), r * math.exp(t * se)
