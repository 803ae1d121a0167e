"""Concurrent studies on one cache: each cell computed once, Tc timed alone, no lock outlives its holder."""

import multiprocessing
import os
import re
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from paperkit import engine
from paperkit import study as st

ROOT = Path(__file__).resolve().parents[1]
FAST = ("ekf", "dd1")


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def _sleep(started, seconds):
    started.set()
    time.sleep(seconds)


def test_lock_conflicts_and_dies_with_its_holder(tmp_path):
    """Two FileLocks on one path exclude each other (also within a process); shared ones coexist;
    a forked child does not keep its parent's lock alive; a killed holder's lock is free."""
    path = tmp_path / "x.lock"
    a, b = engine.FileLock(path), engine.FileLock(path)
    assert a.try_acquire() and not b.try_acquire()
    ctx = multiprocessing.get_context("fork")
    started = ctx.Event()
    child = ctx.Process(target=_sleep, args=(started, 20))
    child.start()                                      # inherits a's fd
    try:
        assert started.wait(10)
        a.release()
        assert b.try_acquire(), "the forked child kept the parent's lock"
        b.release()
    finally:
        child.kill()
        child.join()
    s1, s2 = engine.FileLock(path), engine.FileLock(path)
    assert s1.try_acquire(shared=True) and s2.try_acquire(shared=True) and not a.try_acquire()
    s1.release(), s2.release()
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'w'); "
                               "fcntl.flock(f, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)", str(path)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held" and not a.try_acquire()
    finally:
        holder.kill()
        holder.wait()
    assert a.try_acquire()
    a.release()


def test_concurrent_studies_compute_each_cell_once_and_time_alone(tmp_path, monkeypatch):
    """Two studies on one cache at once (threads; locks are per open file, so they exclude each other
    like processes): every cell and every timing is computed once, both get identical arrays, and no
    Tc measurement overlaps a cell being computed by the other study."""
    log, guard = [], threading.Lock()
    real_cell, real_time = st.run_cell, st.time_configs

    def cell(s, name, gate):
        t0 = time.monotonic()
        time.sleep(0.3)                                 # long enough for the studies to overlap
        out = real_cell(s, name, gate)
        with guard:
            log.append(("cell", threading.current_thread().name, (name, gate), t0, time.monotonic()))
        return out

    def timing(s, configs, repeats=None, progress=None):
        t0 = time.monotonic()
        out = real_time(s, configs, repeats, progress)
        with guard:
            log.append(("tc", threading.current_thread().name, tuple(configs), t0, time.monotonic()))
        return out

    monkeypatch.setattr(st, "run_cell", cell)
    monkeypatch.setattr(st, "time_configs", timing)
    s = st.settings_for("smoke", filters=FAST)
    results, errors = {}, []

    def study(tag):
        try:
            results[tag] = st.run_study(s, cache=tmp_path, jobs=1, progress=False)
        except BaseException as exc:                     # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=study, args=(t,), name=t) for t in ("A", "B")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not errors, errors
    cells = [e for e in log if e[0] == "cell"]
    tcs = [e for e in log if e[0] == "tc"]
    assert sorted(e[2] for e in cells) == sorted(s.configs())                    # each cell once
    assert [e[2] for e in tcs] == [s.configs()]               # the Tc table is measured once, all together
    assert {e[1] for e in cells} == {"A", "B"}, "the two studies did not share the cells"
    for _, who, _, t0, t1 in tcs:
        for _, other, _, c0, c1 in cells:
            assert other == who or t1 <= c0 or c1 <= t0, "Tc was timed while the other study computed"
    a, b = results["A"], results["B"]
    assert a.counts["computed"] + b.counts["computed"] == len(s.configs())
    for cfg in s.configs():
        for k in a.cells[cfg]:
            np.testing.assert_array_equal(a.cells[cfg][k], b.cells[cfg][k], err_msg=k)
        for k in a.timings[cfg]:
            np.testing.assert_array_equal(a.timings[cfg][k], b.timings[cfg][k], err_msg=k)


def test_cell_of_a_dead_study_is_computed(tmp_path):
    """A cell locked by another process waits; when that process dies without storing it, it is computed here."""
    s = st.settings_for("smoke", filters=("ekf",))
    path = st._cache_file(tmp_path, s, "ekf", True, "rmse")
    path.parent.mkdir(parents=True)
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'w'); "
                               "fcntl.flock(f, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)",
                               str(path.with_suffix(".lock"))], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        done = []
        t = threading.Thread(target=lambda: done.append(st.run_study(s, cache=tmp_path, jobs=1, timing=False,
                                                                     progress=False)))
        t.start()
        _wait(lambda: st.load_cell(st._cache_file(tmp_path, s, "ekf", False, "rmse"),
                                   st.cell_key(s, "ekf", False)) is not None, 30)
        time.sleep(0.3)
        assert t.is_alive() and not done, "did not wait for the locked cell"
        holder.send_signal(signal.SIGKILL)
        t.join(30)
        assert done and done[0].counts == {"loaded": 0, "computed": 2, "reused": 0}
    finally:
        holder.kill()
        holder.wait()


def _wait(cond, timeout):
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.05)


def test_two_command_line_studies_share_one_cache(tmp_path):
    """Two `python -m paperkit study` processes (process pools) started together on one cache compute
    each cell once between them."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env.pop(engine.SCHEDULER_ENV, None)
    cmd = [sys.executable, "-m", "paperkit", "study", "--profile", "smoke", "--filters", "sppf,ukf,ekf,dd1",
           "--cache", str(tmp_path), "--no-timing", "--jobs", "2"]
    procs = [subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=180) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [e[-2000:] for _, e in outs]
    counts = []
    for out, _ in outs:
        m = re.search(r"cells: (\d+) computed, (\d+) loaded from the cache, (\d+) reused from another study", out)
        assert m, out
        counts.append(tuple(map(int, m.groups())))
    assert sum(c[0] for c in counts) == 8 and all(sum(c) == 8 for c in counts), counts
