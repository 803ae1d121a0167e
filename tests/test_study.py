"""The study runner (paperkit.study): cache, resume, stale and corrupted files, input checks, a cheap slice."""

import dataclasses
import math
import shutil
import time
import warnings

import numpy as np
import pytest

import paperkit as pk
from paperkit import study as st
from paperkit.filters import compiled

FAST = ("ekf", "dd1")
_REAL_RUN_CELL = st.run_cell


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


@pytest.fixture
def settings():
    return st.settings_for("smoke", filters=FAST)


def _counting(monkeypatch, fail_on=None):
    """Wrap run_cell: record the cells it computes; raise for filter ``fail_on``."""
    calls = []
    real = _REAL_RUN_CELL

    def wrapped(s, name, gate):
        calls.append((name, gate))
        if name == fail_on:
            raise RuntimeError(f"interrupted at {name}")
        return real(s, name, gate)

    monkeypatch.setattr(st, "run_cell", wrapped)
    return calls


def _refuse(*args, **kwargs):
    raise AssertionError("recomputed although the cache holds the result")


def _same(a: dict, b: dict, skip=()):
    assert set(a) == set(b)
    for k in set(a) - set(skip):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_rerun_recomputes_nothing(settings, tmp_path, monkeypatch):
    """A second run_study over the same cache computes no cell and no timing, and returns the same arrays."""
    first = st.run_study(settings, cache=tmp_path, jobs=1, progress=False)
    assert set(first.cells) == set(settings.configs()) == set(first.timings)
    monkeypatch.setattr(st, "run_cell", _refuse)
    monkeypatch.setattr(st, "time_configs", _refuse)
    second = st.run_study(settings, cache=tmp_path, jobs=1, progress=False)
    for cfg in settings.configs():
        _same(first.cells[cfg], second.cells[cfg])
        _same(first.timings[cfg], second.timings[cfg])
    assert np.isfinite(second.wall) and second.wall >= 0


def test_corrupted_file_is_recomputed(settings, tmp_path, monkeypatch):
    """Overwritten bytes in a cache file are detected and only that cell is recomputed, to the same numbers."""
    first = st.run_study(settings, cache=tmp_path, jobs=1, timing=False, progress=False)
    path = st._cache_file(tmp_path, settings, "dd1", True, "rmse")
    raw = bytearray(path.read_bytes())
    mid = len(raw) // 2
    raw[mid:mid + 64] = bytes(64)
    path.write_bytes(bytes(raw))
    assert st.load_cell(path, st.cell_key(settings, "dd1", True)) is None
    calls = _counting(monkeypatch)
    second = st.run_study(settings, cache=tmp_path, jobs=1, timing=False, progress=False)
    assert calls == [("dd1", True)]
    _same(first.cells[("dd1", True)], second.cells[("dd1", True)], skip=("elapsed",))   # wall time differs


def test_tampered_values_fail_the_checksum(settings, tmp_path):
    """A cache file whose arrays were changed but whose key is right fails the checksum."""
    st.run_study(settings, cache=tmp_path, jobs=1, timing=False, progress=False)
    path = st._cache_file(tmp_path, settings, "ekf", False, "rmse")
    key = st.cell_key(settings, "ekf", False)
    data = st.load_cell(path, key)
    with np.load(path) as z:
        stored = {k: z[k] for k in z.files}
    stored["pos_4"] = data["pos_4"] * 0.5
    np.savez(path, **stored)
    assert st.load_cell(path, key) is None


def test_stale_file_is_not_used(settings, tmp_path, monkeypatch):
    """A file of other settings (different key), even under the new file name, is not used."""
    old = st.run_study(settings, cache=tmp_path, jobs=1, timing=False, progress=False)
    other = st.settings_for("smoke", filters=FAST, seed=settings.seed + 1)
    assert st.cell_key(other, "ekf", True) != st.cell_key(settings, "ekf", True)
    for name, gate in other.configs():                     # plant the old files under the new names
        shutil.copy(st._cache_file(tmp_path, settings, name, gate, "rmse"),
                    st._cache_file(tmp_path, other, name, gate, "rmse"))
    calls = _counting(monkeypatch)
    new = st.run_study(other, cache=tmp_path, jobs=1, timing=False, progress=False)
    assert sorted(calls) == sorted(other.configs())
    assert not np.array_equal(new.cells[("ekf", True)]["pos_4"], old.cells[("ekf", True)]["pos_4"])


def test_interrupted_run_keeps_finished_cells(settings, tmp_path, monkeypatch):
    """When a cell fails mid-study, the cells finished before it stay cached and are not recomputed."""
    calls = _counting(monkeypatch, fail_on="ekf")      # dd1 runs first (cheaper filters last)
    with pytest.raises(RuntimeError, match="interrupted"):
        st.run_study(settings, cache=tmp_path, jobs=1, timing=False, progress=False)
    assert ("dd1", True) in calls and ("dd1", False) in calls
    calls = _counting(monkeypatch)
    res = st.run_study(settings, cache=tmp_path, jobs=1, timing=False, progress=False)
    assert sorted(calls) == [("ekf", False), ("ekf", True)]
    assert set(res.cells) == set(settings.configs())


def test_run_studies_equals_run_study_and_computes_a_shared_cell_once(settings, tmp_path, monkeypatch):
    """run_studies (the atlas's and the sensitivity sweep's queue) gives each study the arrays run_study
    gives it, computes a cell two studies share once (counted as reused by the second), and a rerun
    loads everything."""
    other = dataclasses.replace(settings, seed=settings.seed + 1)
    ekf_only = dataclasses.replace(settings, filters=("ekf",))     # its cells are the first study's
    calls = _counting(monkeypatch)
    got = st.run_studies([settings, other, ekf_only], cache=tmp_path / "batch", jobs=1, progress=False)
    assert sorted(calls) == sorted(settings.configs() + other.configs())
    assert [r.counts for r in got] == [{"loaded": 0, "computed": 4, "reused": 0},
                                       {"loaded": 0, "computed": 4, "reused": 0},
                                       {"loaded": 0, "computed": 0, "reused": 2}]
    for s, res in zip((settings, other, ekf_only), got):
        alone = st.run_study(s, cache=tmp_path / f"alone{s.seed}{len(s.filters)}", jobs=1, timing=False,
                             progress=False)
        assert res.settings == s and set(res.cells) == set(s.configs()) and res.timings == {}
        for cfg in s.configs():
            _same(res.cells[cfg], alone.cells[cfg], skip=("elapsed",))
    monkeypatch.setattr(st, "run_cell", _refuse)
    again = st.run_studies([settings, other], cache=tmp_path / "batch", jobs=1, progress=False)
    assert [r.counts["loaded"] for r in again] == [4, 4]


def test_run_studies_interrupted_while_loading_counts_what_it_has(settings, tmp_path, monkeypatch):
    """Ctrl-C while run_studies reads the cache (before any cell runs) reports the cells it had loaded."""
    other = dataclasses.replace(settings, seed=settings.seed + 1)
    st.run_study(settings, cache=tmp_path, jobs=1, timing=False, progress=False)
    real = st._from_cache

    def stop_at_the_second(s, cache, kind):
        if s == other:
            raise KeyboardInterrupt
        return real(s, cache, kind)
    monkeypatch.setattr(st, "_from_cache", stop_at_the_second)
    with pytest.raises(pk.engine.Interrupted, match="interrupted: 4 of 8 cells cached"):
        st.run_studies([settings, other], cache=tmp_path, jobs=1, progress=False)


@pytest.mark.parametrize("studies", [[], ["smoke"], None], ids=["empty", "not settings", "none"])
def test_run_studies_checks_its_list(studies, monkeypatch):
    monkeypatch.setattr(st, "run_cell", _refuse)
    with pytest.raises(ValueError, match="studies=.*expected a non-empty list of study.Settings"):
        st.run_studies(studies, progress=False)


@pytest.mark.parametrize("kwargs,match", [
    (dict(profile="huge"), "profile"),
    (dict(filters=("ekf", "kalman")), "kalman"),
    (dict(horizons=(0, 4)), "horizons"),
    (dict(horizons=(1, 500)), "horizons"),
    (dict(trajectories=(2, 7)), "trajectories"),
    (dict(runs=0), "runs"),
])
def test_bad_input_fails_before_computing(kwargs, match, monkeypatch):
    """An unknown filter, profile, horizon, trajectory or run count fails in settings_for, before any cell."""
    monkeypatch.setattr(st, "run_cell", _refuse)
    kwargs = dict(kwargs)
    profile = kwargs.pop("profile", "smoke")
    with pytest.raises(ValueError, match=match):
        st.settings_for(profile, **kwargs)


def test_cheap_slice_matches_cache(tmp_path):
    """EKF+IF on every run of trajectory 2: run_cell, the cached study and a direct computation agree."""
    s = st.settings_for("smoke", filters=("ekf",), trajectories=(2,))
    st.run_study(s, cache=tmp_path, jobs=1, timing=False, progress=False)
    loaded = st.run_study(s, cache=tmp_path, jobs=1, timing=False, progress=False)   # from the cache
    fresh = st.run_cell(s, "ekf", True)
    cached = loaded.cells[("ekf", True)]
    for h in (0,) + s.horizons:
        for what in ("pos", "head"):
            np.testing.assert_array_equal(fresh[f"{what}_{h}"], cached[f"{what}_{h}"])
    # an independent computation through the public API
    model = pk.omni_robot(s.robot, s.noise)
    sim = pk.simulate(model, 2, runs=s.runs, seed=s.seed, steps=s.steps)
    res = pk.make_filter("ekf", model, gate=True, gate_probability=s.gate_probability).run(
        sim.y, sim.u, horizons=s.horizons)
    for h in s.horizons:
        ep, eth = pk.metrics.rmse(res.pred[h], sim.x_true, h)
        np.testing.assert_allclose(cached[f"pos_{h}"], ep, rtol=1e-12)
        np.testing.assert_allclose(cached[f"head_{h}"], eth, rtol=1e-12)
    np.testing.assert_allclose(cached["rejected"], res.rejected.mean(axis=1))
    assert loaded.rmse_by_trajectory("ekf", True, 4).shape == (1, s.runs)
    m, ci = loaded.summary("ekf", True, 4)
    assert np.isclose(m, cached["pos_4"].mean())


def test_results_helpers(settings, tmp_path):
    """Tc/Tc_min is 1 for the fastest of a column; batched µs per run-step is positive."""
    res = st.run_study(settings, cache=tmp_path, jobs=1, progress=False)
    for gate in (True, False):
        ratios = [res.tc_ratio(n, gate, 4) for n in FAST]
        assert min(ratios) == 1.0 and all(r >= 1.0 for r in ratios)
        assert all(res.batched_us_per_run_step(n, gate) > 0 for n in FAST)


def test_tc_ratio_interval_by_hand():
    """The Tc ratio's interval, computed by hand for 3 repeats each. Unpaired: the delta method on
    log(ratio of the means). Paired (the default: one sample of each per timing round): a t-interval
    on the rounds' log ratios, so a load that moves both samples of a round cancels (here every round
    is 2.0 apart: a zero-width interval, where the unpaired one is wide). Both contain the ratio,
    shrink with more repeats, are exactly 1 for the same config and refuse unequal rounds."""
    import math
    from scipy import stats
    a, b = np.array([1.0, 1.2, 0.8]), np.array([0.5, 0.55, 0.45])
    t = stats.t.ppf(0.975, 2)
    r, lo, hi = st.tc_ratio_ci(a, b, paired=False)
    se = math.sqrt(0.04 / (3 * 1.0) + 0.0025 / (3 * 0.25))
    assert r == pytest.approx(2.0)
    assert lo == pytest.approx(2 * math.exp(-t * se)) and hi == pytest.approx(2 * math.exp(t * se))
    r2, lo2, hi2 = st.tc_ratio_ci(np.tile(a, 10), np.tile(b, 10), paired=False)
    assert lo < lo2 < r2 < hi2 < hi
    d = np.log(a / b)                                  # the rounds' log ratios
    r, lo, hi = st.tc_ratio_ci(a, b)
    se = d.std(ddof=1) / math.sqrt(3)
    assert r == pytest.approx(math.exp(d.mean()))
    assert lo == pytest.approx(r * math.exp(-t * se)) and hi == pytest.approx(r * math.exp(t * se))
    assert lo < r < hi
    r2, lo2, hi2 = st.tc_ratio_ci(np.tile(a, 10), np.tile(b, 10))
    assert lo < lo2 < r2 < hi2 < hi
    load = np.array([1.0, 1.5, 0.7])                   # the machine's load, per round
    r, lo, hi = st.tc_ratio_ci(2 * load, load)
    assert r == pytest.approx(2.0) and hi - lo < 1e-12
    assert st.tc_ratio_ci(2 * load, load, paired=False)[1] < 1.5
    for paired in (True, False):
        assert st.tc_ratio_ci(a, a, same=True, paired=paired) == (1.0, 1.0, 1.0)
        assert np.isnan(st.tc_ratio_ci(a[:1], b[:1], paired=paired)[1])
    with pytest.raises(ValueError, match="paired=True needs one sample of each per round: got 3 and 2"):
        st.tc_ratio_ci(a, b[:2])


def test_code_hash_leaves_out_the_presentation():
    """The code hash covers the computing modules and none under paperkit/presentation/ (nor claims, paper)."""
    files = st.hashed_sources()
    assert {"model.py", "study.py", "filters/ekf.py", "generated/omni_robot.py"} <= set(files)
    assert not [f for f in files if f.startswith("presentation/") or f in ("claims.py", "paper.py")]
    from paperkit.presentation import tables
    assert tables.__file__.endswith("paperkit/presentation/tables.py")


@pytest.mark.parametrize("threshold", [0.0, np.inf], ids=["every run long", "every run short"])
def test_tc_refill_runs(monkeypatch, threshold):
    """Every timed Tc run is a whole run, and follows an untimed refill run of the same configuration
    and horizon: a whole one when the configuration's warm-up run took less than
    TC_REFILL_FULL_BELOW, else its first tenth of the steps; the warm-up is a whole run after a run of
    that tenth (the kernel's first call). Would catch a timed prefix, a refill dropped, or the
    threshold read the wrong way round."""
    calls = []
    real = st.make_filter

    def recording(name, *args, **kwargs):
        flt = real(name, *args, **kwargs)
        run = flt.run

        def rec(y, u, **kw):
            calls.append((name, kw["horizons"], y.shape[1]))
            return run(y, u, **kw)
        flt.run = rec
        return flt

    monkeypatch.setattr(st, "make_filter", recording)
    monkeypatch.setattr(st, "TC_REFILL_FULL_BELOW", threshold)
    s = st.settings_for("smoke", filters=("ekf",))
    st.time_configs(s, [("ekf", True)], repeats=2)
    K, tenth = s.steps, math.ceil(st.TC_REFILL_FRACTION * s.steps)
    refill, timed = (tenth, 1) if threshold == 0.0 else (K, st.TC_SHORT_RUNS)
    want = [w for h in s.horizons for w in (("ekf", (h,), tenth), ("ekf", (h,), K))]
    for _ in range(2):
        for h in s.horizons:
            want += [("ekf", (h,), refill)] + [("ekf", (h,), K)] * timed
    assert calls[-len(want):] == want and tenth < K


def test_tc_alternates_a_filters_short_configurations(monkeypatch):
    """A filter's short configurations (with and without the IF) are timed alternately, run by run,
    after a refill of each, at each horizon in turn (so that a burst of load falls on both), and each
    round times the costliest filters first (the UKF before the EKF, whatever the order given). Would
    catch five runs of one before five of the other, or the given order kept."""
    calls = []
    real = st.make_filter

    def recording(name, *args, **kwargs):
        flt = real(name, *args, **kwargs)
        run, gate = flt.run, kwargs["gate"]

        def rec(y, u, **kw):
            calls.append((name, gate, kw["horizons"][0], y.shape[1]))
            return run(y, u, **kw)
        flt.run = rec
        return flt

    monkeypatch.setattr(st, "make_filter", recording)
    s = st.settings_for("smoke", filters=("ekf", "ukf"))
    st.time_configs(s, [("ekf", True), ("ekf", False), ("ukf", True)], repeats=1)
    K, tenth = s.steps, math.ceil(st.TC_REFILL_FRACTION * s.steps)
    want = [(n, g, h, k) for n, g in (("ekf", True), ("ekf", False), ("ukf", True)) for h in s.horizons
            for k in (tenth, K)]                                                  # a first call, a warm-up
    for h in s.horizons:
        want += [("ukf", True, h, K)] * (1 + st.TC_SHORT_RUNS)
    for h in s.horizons:
        want += [("ekf", True, h, K), ("ekf", False, h, K)] * (1 + st.TC_SHORT_RUNS)
    assert calls == want


def _scripted_clock(monkeypatch, duration):
    """Tc's filters run nothing and its clock is scripted: each run advances it by
    ``duration(name, gate, y, run_kwargs)`` seconds."""
    clock = [0.0]
    real = st.make_filter

    def scripted(name, *args, **kwargs):
        flt = real(name, *args, **kwargs)

        def run(y, u, **kw):
            clock[0] += duration(name, kwargs["gate"], y, kw)
        flt.run = run
        return flt

    class FakeTime:
        thread_time = staticmethod(lambda: clock[0])
        perf_counter = staticmethod(lambda: clock[0])

    monkeypatch.setattr(st, "make_filter", scripted)
    monkeypatch.setattr(st, "time", FakeTime)


def test_tc_of_a_short_run_is_the_median_of_its_runs_in_each_round(monkeypatch):
    """A short configuration's Tc sample of a round is the median of its TC_SHORT_RUNS timed runs, so
    that interrupted runs (here 100× as long, one and then two of the five) do not move it.
    The clock is scripted: each run takes the next duration of the list."""
    durations = iter([0.001] * 6                                   # a first call and a warm-up (3 horizons)
                     + [0.001, 0.001, 0.002, 0.1, 0.001, 0.001] * 3    # round 1: refill, then 5 runs
                     + [0.001, 0.003, 0.1, 0.002, 0.002, 0.1] * 3)     # round 2
    _scripted_clock(monkeypatch, lambda name, gate, y, kw: next(durations))
    s = st.settings_for("smoke", filters=("ekf",))
    out = st.time_configs(s, [("ekf", True)], repeats=2)
    for h in s.horizons:
        np.testing.assert_allclose(out[("ekf", True)][f"tc_{h}"], [0.001, 0.003])   # means: 0.0212, 0.0414


def test_tc_classifies_a_run_after_the_kernels_first_call(monkeypatch):
    """The first call of a kernel in a process loads it from numba's cache (the EKF's took 160-240 ms
    against a run's 0.5 ms): it must not make a short configuration long. Scripted clock: each
    (configuration, horizon)'s first run takes 0.5 s, every other 1 ms; every round must then refill
    with a whole run and time the median of TC_SHORT_RUNS. Would catch the warm-up run classifying
    the configuration with the load in it (the EKF + IF's 1-frame Tc was timed as a long one)."""
    calls, seen = [], set()

    def duration(name, gate, y, kw):
        key = (name, gate, kw["horizons"][0])
        calls.append(y.shape[1])
        first = key not in seen
        seen.add(key)
        return 0.5 if first else 0.001
    _scripted_clock(monkeypatch, duration)
    s = st.settings_for("smoke", filters=("ekf",))
    out = st.time_configs(s, [("ekf", True)], repeats=2)
    H = len(s.horizons)
    assert calls[2 * H:] == [s.steps] * (2 * H * (1 + st.TC_SHORT_RUNS))     # whole refills, 5 timed runs
    for h in s.horizons:
        np.testing.assert_allclose(out[("ekf", True)][f"tc_{h}"], [0.001, 0.001])


@pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")
def test_tc_times_every_configuration_on_one_backend_the_gmsppf_kernel_included(monkeypatch):
    """Tc/Tc_min compares like with like: with numba every configuration, the GMSPPF included, is
    timed compiled; with PAPERKIT_BACKEND=numpy all on
    NumPy. Would catch the GMSPPF falling back to NumPy alone (a ratio measuring the interpreter) or the timing
    mixing backends."""
    monkeypatch.delenv("PAPERKIT_BACKEND", raising=False)
    s = st.settings_for("smoke", filters=("ekf", "gmsppf"))
    cf = [("ekf", True), ("gmsppf", False)]
    out = st.time_configs(s, cf, repeats=1)
    assert {str(out[c]["backend"]) for c in cf} == {"numba"}
    assert all(np.all(out[c][f"tc_{h}"] > 0) for c in cf for h in s.horizons)
    monkeypatch.setenv("PAPERKIT_BACKEND", "numpy")
    out = st.time_configs(s, cf, repeats=1)
    assert {str(out[c]["backend"]) for c in cf} == {"numpy"}


def test_tc_clock_counts_the_runs_own_thread_with_the_collector_paused():
    """run_seconds (Tc's clock) counts the CPU time of the thread that runs the filter, not the process's
    other threads (in a notebook, ipykernel's output thread sending a progress line): here the run waits
    for a thread that burns 50 ms of CPU, which the process's CPU time counts and Tc must not; and the
    garbage collector is paused during the run only. Would catch the clock going back to process_time
    or the collector staying off."""
    import gc
    import threading

    def burn():
        t0 = time.thread_time()
        while time.thread_time() - t0 < 0.05:
            pass

    seen = {}

    class Flt:
        def run(self, y, u, **kw):
            seen["gc"] = gc.isenabled()
            t = threading.Thread(target=burn)
            t.start()
            t.join()

    p0 = time.process_time()
    tc = st.run_seconds(Flt(), None, None, (1,), None)
    assert time.process_time() - p0 >= 0.05 and tc < 0.02, tc
    assert seen["gc"] is False and gc.isenabled()


def test_tc_min_is_the_fastest_by_the_paired_measure():
    """Tc/Tc_min is paired by timing round, so Tc_min is the column's fastest by the geometric mean of
    its repeats: here A has the lower arithmetic mean (one slow round of B) but the higher geometric
    mean, and every ratio of the column is >= 1, exactly 1 for B. Would catch Tc_min chosen by the
    arithmetic mean (A's ratio would then be 1 and B's below 1). Times of 0 (a clock too coarse for a
    run) are refused."""
    s = st.settings_for("smoke", filters=("ekf", "ukf"))
    a = np.array([1.0, 1.1, 0.9, 1.0])                 # ekf: arithmetic 1.0, geometric 0.997
    b = np.array([0.5, 0.5, 0.5, 3.2])                 # ukf: arithmetic 1.175 > 1.0, geometric 0.795 < 1.0
    timings = {(n, g): {f"tc_{h}": t for h in s.horizons} for n, t in (("ekf", a), ("ukf", b)) for g in (True, False)}
    res = st.Results(settings=s, cells={}, timings=timings)
    for g in (True, False):
        assert res.tc_ratio_interval("ukf", g, 1) == (1.0, 1.0, 1.0)
        r, lo, hi = res.tc_ratio_interval("ekf", g, 1)
        assert r == pytest.approx(math.exp(np.mean(np.log(a / b)))) and r > 1 and lo < r < hi
        assert res.tc_seconds("ekf", g, 1) < res.tc_seconds("ukf", g, 1)
    with pytest.raises(ValueError, match=r"the times must be > 0 for a ratio: got the smallest 0\.0 s"):
        st.tc_ratio_ci(np.array([0.0, 1.0]), np.array([1.0, 1.0]))
