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
import hashlib
import json
import os
import platform
import tempfile
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from . import engine
from . import metrics
from . import filters as _filters
from .filters import filter_class, make_filter
from .model import omni_robot
from .params import NoiseParams, RobotParams, StudyParams
from .rng import BatchRNG, spawn_streams
from .simulation import simulate

__all__ = ["PROFILES", "CONFIGS", "configs", "Settings", "settings_for", "run_cell", "run_study", "Results",
           "code_hash", "check_cache", "FILTER_STREAM"]

FILTER_STREAM = 1          # first spawn key of the filters' own streams (measurements use 0)

PROFILES = {
    "paper": dict(runs=20, trajectories=(1, 2, 3, 4, 5, 6), steps=601, particles=600, sppf_particles=20,
                  gmsppf_particles=600, timing_repeats=3),
    "smoke": dict(runs=2, trajectories=(2, 5), steps=121, particles=100, sppf_particles=4,
                  gmsppf_particles=100, timing_repeats=1),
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
    filters: tuple = field(default_factory=lambda: _filters.registered())

    def configs(self):
        return configs(self.filters)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["trajectories"] = list(self.trajectories)
        d["horizons"] = list(self.horizons)
        d["filters"] = list(self.filters)
        return d


def settings_for(profile: str = "paper", *, seed: int | None = None, horizons=None, filters=None,
                 noise: NoiseParams | None = None, robot: RobotParams | None = None, **overrides) -> Settings:
    """Settings of a profile ('paper' or 'smoke'), validated before anything is computed."""
    if profile not in PROFILES:
        raise ValueError(f"profile={profile!r} is not allowed: expected one of {', '.join(PROFILES)}")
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
                    filters=filters)


def filter_options(name: str, s: Settings) -> dict:
    """Keyword options of filter ``name`` under settings ``s``: its class's ``study_options``
    (option -> field of Settings, e.g. the particle counts of the profile)."""
    return {opt: getattr(s, fld) for opt, fld in filter_class(name).study_options.items()}


_CODE_HASH = None


# modules that only present results: editing them does not change a number of the study
_PRESENTATION = {"tables.py", "claims.py", "report_html.py", "report.py", "paper.py", "plots.py",
                 "plots_filters.py", "decoy.py", "__main__.py"}
_SCHEDULING = {"engine.py"}    # runs the cells (pool, Dask, locks): where a cell runs does not change it


def code_hash() -> str:
    """sha256 of the source files that compute the study's numbers (all of paperkit but the modules
    that only present results): a change to any of them invalidates the cache."""
    global _CODE_HASH
    if _CODE_HASH is None:
        h = hashlib.sha256()
        pkg = Path(__file__).resolve().parent
        skip = _PRESENTATION | _SCHEDULING
        for f in sorted(p for p in pkg.rglob("*.py") if p.relative_to(pkg).as_posix() not in skip):
            h.update(str(f.relative_to(pkg)).encode())
            h.update(f.read_bytes())
        _CODE_HASH = h.hexdigest()[:16]
    return _CODE_HASH


def cell_key(s: Settings, name: str, gate: bool, kind: str = "rmse") -> str:
    """Hash of what determines one cell: the settings (less the list of filters, which does not change
    a cell's numbers, since every filter has its own streams), the configuration and the code."""
    d = s.as_dict()
    d.pop("filters")
    if kind != "timing":
        d.pop("timing_repeats")
    blob = json.dumps({"settings": d, "filter": name, "gate": gate, "kind": kind,
                       "code": code_hash()}, sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()


# ---- data -----------------------------------------------------------------------------------
def stacked_data(s: Settings):
    """Measurements, inputs and references of every (trajectory, run), stacked into one batch."""
    model = omni_robot(s.robot, s.noise)
    ys, us, xs, outl = [], [], [], []
    for traj in s.trajectories:
        sim = simulate(model, traj, runs=s.runs, seed=s.seed, steps=s.steps)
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
def run_cell(s: Settings, name: str, gate: bool) -> dict:
    """RMSE of one configuration on every (trajectory, run): arrays with one row per run."""
    model, y, u, x_true, outlier = stacked_data(s)
    flt = make_filter(name, model, gate=gate, gate_probability=s.gate_probability if gate else None,
                      **filter_options(name, s))
    t0 = time.perf_counter()
    res = flt.run(y, u, horizons=s.horizons, rng=filter_rng(s, name), store_covariance=False)
    elapsed = time.perf_counter() - t0
    out = {"elapsed": np.array(elapsed), "runs_total": np.array(y.shape[0]),
           "rejected": res.rejected.mean(axis=1), "resets": res.resets.astype(float),
           "outliers_rejected": np.array(res.rejected[outlier].mean() if outlier.any() else np.nan),
           "inliers_rejected": np.array(res.rejected[~outlier].mean()),
           "nis_mean": np.array(np.nanmean(np.where(res.rejected, np.nan, res.nis)) if np.isfinite(res.nis).any() else np.nan),
           "finite": np.array(bool(np.isfinite(res.x).all()))}
    for h in s.horizons:
        ep, eth = metrics.rmse(res.pred[h], x_true, h)
        out[f"pos_{h}"], out[f"head_{h}"] = ep, eth
    ep, eth = metrics.rmse(res.x, x_true, 0)
    out["pos_0"], out["head_0"] = ep, eth
    return out


def time_config(s: Settings, name: str, gate: bool, horizon: int) -> float:
    """Seconds for one run over a whole trajectory, median of ``timing_repeats`` (the paper's Tc)."""
    model, y, u, _, _ = stacked_data(dataclasses.replace(s, runs=1, trajectories=(s.trajectories[0],)))
    flt = make_filter(name, model, gate=gate, gate_probability=s.gate_probability if gate else None,
                      **filter_options(name, s))
    times = []
    for rep in range(max(1, s.timing_repeats)):
        rng = BatchRNG([spawn_streams(s.seed, FILTER_STREAM, filter_class(name).stream, 99, rep)])
        t0 = time.perf_counter()
        flt.run(y, u, horizons=(horizon,), rng=rng)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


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
    stored = str(data.pop("__checksum__", ""))
    return data if stored == _checksum(data) else None


def save_cell(path: Path, key: str, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
    try:
        np.savez(tmp, __key__=np.array(key), __checksum__=np.array(_checksum(data)), **data)
        os.replace(tmp, path)         # atomic: an interrupted write never leaves a half file
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _compute_cell(s: Settings, name: str, gate: bool) -> tuple:
    """One cell where it runs (this process, a pool worker, a Dask worker): (the code hash there, the
    arrays). It writes nothing: the process that runs the study stores it."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return code_hash(), run_cell(s, name, gate)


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


def _run_timings(s: Settings, cache: Path, timings: dict, progress: bool, say) -> None:
    """Fill ``timings`` from the cache and time the rest: serially, here, under the cache's exclusive
    load lock (after the other studies' cells, and before any more of them)."""
    timings.update(_from_cache(s, cache, "timing")[0])
    if len(timings) == len(s.configs()):
        return
    _check_writable(cache / s.profile)
    with engine.load_lock(cache).acquire(shared=False, on_wait=lambda: say(
            f"study[{s.profile}]: waiting for the other studies on {cache} to finish their cells (Tc is timed alone)")):
        found, todo = _from_cache(s, cache, "timing")            # timed meanwhile by another study?
        timings.update(found)
        prog = engine.Progress(len(todo), f"study[{s.profile}] timing") if (progress and todo) else None
        try:
            for i, (name, gate, path, key) in enumerate(todo):
                if prog:
                    prog.show(i, 1, 0, last=_label(name, gate))
                data = {f"tc_{h}": np.array(time_config(s, name, gate, h)) for h in s.horizons}
                save_cell(path, key, data)
                timings[(name, gate)] = data
            if prog:
                prog.show(len(todo), 0, 0)
        finally:
            if prog:
                prog.close()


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
    total = len(s.configs())
    cells, todo = _from_cache(s, cache, "rmse")
    counts = {"loaded": len(cells), "computed": 0, "reused": 0}
    timings = {}
    say = engine.note if progress else (lambda message: None)
    timing_phase = False
    try:
        if todo:
            _check_writable(cache / s.profile)
            todo.sort(key=lambda t: -filter_class(t[0]).cost)      # slowest first, for a balanced pool
            tasks = [engine.Task(key=(n, g), label=_label(n, g), name=f"cell-{n}-{'if' if g else 'noif'}",
                                 args=(s, n, g), lock=p.with_suffix(".lock"), load=partial(load_cell, p, k),
                                 save=partial(_store_cell, p, k)) for n, g, p, k in todo]
            with engine.load_lock(cache).acquire(shared=True, on_wait=lambda: say(
                    f"study[{s.profile}]: waiting: another study on {cache} is timing Tc (it runs alone)")):
                with engine.open_backend(executor, jobs, scheduler, tasks=len(tasks)) as backend:
                    say(f"study[{s.profile}]: {len(tasks)} of {total} cells to compute; {backend.describe()}")
                    stale = backend.differ(code_hash)
                    if stale:
                        raise engine.BadSetting("scheduler", f"the workers {', '.join(stale)} run other paperkit "
                                                f"code than this process ({code_hash()}): install this version there")
                    prog = engine.Progress(len(tasks), f"study[{s.profile}] cells") if progress else None
                    out = engine.run_tasks(_compute_cell, tasks, backend, prog)
            cells.update(out.results)
            counts.update(computed=out.computed, reused=out.reused)
            if out.failures:
                raise engine.TasksFailed([(t.label, e) for t, e in out.failures], total) from out.failures[0][1]
        if timing:
            timing_phase = True
            _run_timings(s, cache, timings, progress, say)
    except KeyboardInterrupt as exc:
        if isinstance(exc, engine.Interrupted) and hasattr(exc, "outcome"):
            cells.update(exc.outcome.results)
        timed = f", {len(timings)} of {total} timings" if timing_phase else ""
        raise engine.Interrupted(f"interrupted: {len(cells)} of {total} cells cached{timed}; "
                                 "rerun to resume") from None
    return Results(settings=s, cells=cells, timings=timings, wall=time.perf_counter() - t_start, counts=counts)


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

    def tc_ratio(self, name: str, gate: bool, horizon: int) -> float:
        """Tc / Tc_min within the column (all configs with the same gate flag), as the paper."""
        if (name, gate) not in self.timings:
            return float("nan")
        col = [v[f"tc_{horizon}"] for (n, g), v in self.timings.items() if g == gate]
        return float(self.timings[(name, gate)][f"tc_{horizon}"] / min(col))

    def tc_seconds(self, name: str, gate: bool, horizon: int) -> float:
        return float(self.timings[(name, gate)][f"tc_{horizon}"]) if (name, gate) in self.timings else float("nan")

    def batched_us_per_run_step(self, name: str, gate: bool) -> float:
        c = self.cells[(name, gate)]
        return float(1e6 * c["elapsed"] / (c["runs_total"] * (self.settings.steps - 1)))
