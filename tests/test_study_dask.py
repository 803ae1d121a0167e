"""The study on Dask: a LocalCluster, a scheduler and workers started by hand, and a worker that dies.

Every result is compared bit for bit with the process pool's. Clusters listen on 127.0.0.1 only
and are shut down by each test.
"""

import os
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import study_process as sp
import psutil
import pytest

distributed = pytest.importorskip("distributed")

from paperkit import engine  # noqa: E402
from paperkit import study as st  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _quiet(monkeypatch):
    monkeypatch.delenv(engine.SCHEDULER_ENV, raising=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


@pytest.fixture(scope="module")
def pool_cells(tmp_path_factory):
    """Every cell of the smoke study, computed by the process pool."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = st.run_study(st.settings_for("smoke"), cache=tmp_path_factory.mktemp("pool"), jobs=2,
                           timing=False, progress=False)
    return res.cells


def _same_as_pool(cells, pool_cells):
    assert cells
    for cfg, data in cells.items():
        ref = pool_cells[cfg]
        assert set(data) == set(ref)
        for k in data:
            if k != "elapsed":                                         # wall time
                np.testing.assert_array_equal(data[k], ref[k], err_msg=f"{cfg} {k}")


def test_local_cluster_is_bit_identical_to_the_pool_and_survives_a_dead_worker(pool_cells, tmp_path, capfd,
                                                                             monkeypatch):
    """--executor dask with 2 worker processes (a LocalCluster on 127.0.0.1), one of them killed (-9)
    while it computes a cell: the scheduler retries that cell elsewhere, the study finishes, and every
    cell of the smoke study equals the pool's, bit for bit. The progress line counts done, running, failed.
    The workers' cells pause first (study_process.py, through PYTHONPATH, which the spawned workers inherit),
    so that the kill finds a worker inside a cell, not between two of the compiled smoke study's short ones."""
    monkeypatch.setenv("PYTHONPATH", sp.pythonpath(sp.pause_folder(tmp_path / "pause_hook")))
    s = st.settings_for("smoke")
    before = {p.pid for p in psutil.Process().children()}
    t, box = _run_in_thread(s=s, cache=tmp_path, jobs=2, executor="dask", progress=True)

    def workers():          # the LocalCluster's worker processes (their nannies run in this process)
        return [p for p in psutil.Process().children() if p.pid not in before and "spawn_main" in sp.cmdline(p)]
    sp.wait_for(lambda: sp.valid_cells(tmp_path, s) >= 1 or not t.is_alive(), 120)
    assert len(workers()) == 2, box
    victim = workers()[0]
    victim.kill()                                   # it was computing the next cell
    t.join(180)
    assert "exc" not in box, box.get("exc")
    res = box["res"]
    assert not victim.is_running() or victim.status() == psutil.STATUS_ZOMBIE
    assert set(res.cells) == set(s.configs()) and res.counts["computed"] == 19
    _same_as_pool(res.cells, pool_cells)
    err = capfd.readouterr().err
    assert "Dask LocalCluster on this machine, 2 workers (2 threads)" in err
    assert "19/19 done, 0 running, 0 failed" in err and "2 running" in err


def _free_port():
    import socket
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def test_scheduler_and_workers_started_by_hand(pool_cells, tmp_path, monkeypatch):
    """`dask scheduler` and `dask worker` (2 processes) started here by hand; the study connects with
    --scheduler (command line) and with $PAPERKIT_SCHEDULER (library); the cells equal the pool's.
    Workers that run other paperkit code are refused before anything is computed."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env.pop(engine.SCHEDULER_ENV, None)
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        procs.append(subprocess.Popen(dask + ["worker", address, "--nworkers", "2", "--nthreads", "1", "--host",
                                              "127.0.0.1", "--no-dashboard", "--memory-limit", "0"],
                                      cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True))
        with distributed.Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        cmd = [sys.executable, "-m", "paperkit", "study", "--profile", "smoke", "--filters", "ukf,ekf",
               "--no-timing", "--cache", str(tmp_path), "--scheduler", address]
        run = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=180)
        assert run.returncode == 0, run.stderr[-3000:]
        assert f"Dask scheduler {address}, 2 workers (2 threads)" in run.stderr
        assert "cells: 4 computed" in run.stdout
        s = st.settings_for("smoke", filters=("ukf", "ekf"))
        loaded = st.run_study(s, cache=tmp_path, timing=False, progress=False, executor="pool")
        assert loaded.counts == {"loaded": 4, "computed": 0, "reused": 0}
        _same_as_pool(loaded.cells, pool_cells)
        monkeypatch.setenv(engine.SCHEDULER_ENV, address)             # the library, via the environment
        res = st.run_study(st.settings_for("smoke", filters=("dd1",)), cache=tmp_path, timing=False, progress=False)
        assert res.counts["computed"] == 2
        _same_as_pool(res.cells, pool_cells)
        monkeypatch.setattr(st, "_CODE_HASH", "0" * 16)                 # as if this process ran other code
        with pytest.raises(engine.BadSetting, match="run other paperkit code"):
            st.run_study(st.settings_for("smoke", filters=("dd2",)), cache=tmp_path, timing=False, progress=False)
    finally:
        _stop(procs[::-1])


def _run_in_thread(**kwargs):
    box = {}
    kwargs.setdefault("progress", False)

    def target():
        try:
            box["res"] = st.run_study(timing=False, **kwargs)
        except BaseException as exc:                                  # noqa: BLE001
            box["exc"] = exc

    t = threading.Thread(target=target)
    t.start()
    return t, box


def test_dead_pool_worker_has_its_task_retried(tmp_path, monkeypatch, capfd):
    """kill -9 of a pool worker while it computes a cell: the broken pool is replaced, its cells are
    resubmitted (the progress line counts the retry), the study finishes, with the cells of an undisturbed run.
    Each cell announces its worker and pauses first, so the kill cannot come after the study has ended
    (a fixed sleep before it could: the compiled smoke cells end in a third of a second)."""
    marks = tmp_path / "running"
    marks.mkdir()
    real = st.run_cell

    def announced(s_, name, gate):                     # the pool's workers are forked: they run this
        (marks / str(os.getpid())).touch()
        time.sleep(1.0)
        return real(s_, name, gate)

    monkeypatch.setattr(st, "run_cell", announced)
    s = st.settings_for("smoke", filters=("gmsppf", "ekf"))
    t, box = _run_in_thread(s=s, cache=tmp_path / "cache", jobs=2, executor="pool", progress=True)
    sp.wait_for(lambda: any(marks.iterdir()) or not t.is_alive(), 60)
    assert t.is_alive(), box
    psutil.Process(int(next(marks.iterdir()).name)).kill()     # in its cell's pause
    t.join(120)
    monkeypatch.setattr(st, "run_cell", real)
    assert "exc" not in box, box.get("exc")
    assert box["res"].counts["computed"] == 4
    assert "retried" in capfd.readouterr().err
    ref = st.run_study(s, cache=tmp_path / "undisturbed", jobs=1, timing=False, progress=False)
    _same_as_pool(box["res"].cells, ref.cells)


def test_the_cancel_race_of_distributed_is_not_logged_and_other_errors_are():
    """The filter the Dask backend puts on tornado's logger drops only the NameError of distributed's
    sync() cancel callback (a Ctrl-C before its future exists: the dask Ctrl-C test saw its traceback
    once in a fresh clone); every other record still passes."""
    import logging

    from paperkit.engine import _not_the_cancel_race

    def record(exc):
        try:
            raise exc
        except Exception:
            import sys
            return logging.LogRecord("tornado.application", logging.ERROR, __file__, 1, "Exception in callback",
                                     None, sys.exc_info())
    race = NameError("cannot access free variable 'future' where it is not associated with a value in enclosing scope")
    assert not _not_the_cancel_race(record(race))
    assert _not_the_cancel_race(record(NameError("name 'x' is not defined")))
    assert _not_the_cancel_race(record(RuntimeError("'future' lost")))
    assert _not_the_cancel_race(logging.LogRecord("t", logging.ERROR, __file__, 1, "plain", None, None))
