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
machine's cores (``concurrent.futures.ProcessPoolExecutor``).

Computation time is measured as the paper reports it: one run at a time over a whole trajectory,
for each horizon, relative to the fastest filter of the column (Tc/Tc_min), in the main process
with nothing else running; the batched throughput of the cells is kept beside it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import metrics
from . import filters as _filters
from .filters import filter_class, make_filter
from .model import omni_robot
from .params import NoiseParams, RobotParams, StudyParams
from .rng import BatchRNG, spawn_streams
from .simulation import simulate

__all__ = ["PROFILES", "CONFIGS", "configs", "Settings", "settings_for", "run_cell", "run_study", "Results",
           "code_hash", "FILTER_STREAM"]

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


def code_hash() -> str:
    """sha256 of the source files that compute the study's numbers (all of paperkit but the modules
    that only present results): a change to any of them invalidates the cache."""
    global _CODE_HASH
    if _CODE_HASH is None:
        h = hashlib.sha256()
        pkg = Path(__file__).resolve().parent
        for f in sorted(p for p in pkg.rglob("*.py") if p.relative_to(pkg).as_posix() not in _PRESENTATION):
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
    np.savez(tmp, __key__=np.array(key), __checksum__=np.array(_checksum(data)), **data)
    os.replace(tmp, path)             # atomic: an interrupted write never leaves a half file


def _compute_and_save(s: Settings, name: str, gate: bool, path: str, key: str) -> tuple:
    import warnings
    warnings.simplefilter("ignore", RuntimeWarning)
    data = run_cell(s, name, gate)
    save_cell(Path(path), key, data)
    return name, gate


class _Progress:
    def __init__(self, total: int, stream=sys.stderr, label="study"):
        self.total, self.done, self.stream, self.label, self.t0 = total, 0, stream, label, time.perf_counter()

    def step(self, what: str):
        self.done += 1
        width = 24
        filled = int(width * self.done / max(1, self.total))
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} "
                          f"{time.perf_counter() - self.t0:6.1f}s  {what:<22s}")
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()


def default_cache() -> Path:
    return Path(os.environ.get("PAPERKIT_CACHE", Path(__file__).resolve().parents[1] / ".cache" / "study"))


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


def run_study(s: Settings, cache: Path | None = None, jobs: int | None = None, timing: bool = True,
              progress: bool = True) -> "Results":
    """Run (or load from the cache) every cell, then the timings; returns :class:`Results`."""
    cache = Path(cache) if cache is not None else default_cache()
    t_start = time.perf_counter()
    cells, todo = _from_cache(s, cache, "rmse")
    prog = _Progress(len(todo), label=f"study[{s.profile}] cells") if (progress and todo) else None
    todo.sort(key=lambda t: -filter_class(t[0]).cost)      # slowest first, for a balanced pool
    jobs = jobs or os.cpu_count() or 1
    if todo:
        if jobs == 1:
            for name, gate, path, key in todo:
                _compute_and_save(s, name, gate, str(path), key)
                if prog:
                    prog.step(_label(name, gate))
        else:
            with ProcessPoolExecutor(max_workers=min(jobs, len(todo))) as pool:
                futs = [pool.submit(_compute_and_save, s, n, g, str(p), k) for n, g, p, k in todo]
                for fut in as_completed(futs):
                    name, gate = fut.result()
                    if prog:
                        prog.step(_label(name, gate))
        for name, gate, path, key in todo:
            data = load_cell(path, key)
            if data is None:
                raise RuntimeError(f"cache file {path} could not be read back after it was written")
            cells[(name, gate)] = data
    timings = {}
    if timing:
        timings, tkey_todo = _from_cache(s, cache, "timing")
        tprog = _Progress(len(tkey_todo), label=f"study[{s.profile}] timing") if (progress and tkey_todo) else None
        for name, gate, path, key in tkey_todo:        # serial, in this process, nothing else running
            data = {f"tc_{h}": np.array(time_config(s, name, gate, h)) for h in s.horizons}
            save_cell(path, key, data)
            timings[(name, gate)] = data
            if tprog:
                tprog.step(_label(name, gate))
    return Results(settings=s, cells=cells, timings=timings, wall=time.perf_counter() - t_start)


# ---- results --------------------------------------------------------------------------------
@dataclass
class Results:
    settings: Settings
    cells: dict          # (name, gate) -> arrays
    timings: dict        # (name, gate) -> {"tc_h": seconds}
    wall: float = float("nan")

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
