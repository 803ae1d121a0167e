"""`python -m paperkit study`: every argument checked before any computation; Ctrl-C, SIGTERM and kill -9.

The interrupt tests run the real command in a subprocess (its own session, like a terminal's job)
and signal it: Ctrl-C (SIGINT to the process group) must stop it within about a second, keep the
finished cells and exit 130; kill -9 of the main process must not leave workers behind.
"""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import study_process as sp
import psutil
import pytest

from paperkit import engine
from paperkit import study as st
from paperkit.__main__ import main

ROOT = Path(__file__).resolve().parents[1]


def _refuse(*args, **kwargs):
    raise AssertionError("computed a cell although an argument was bad")


@pytest.fixture
def no_compute(monkeypatch):
    monkeypatch.setattr(st, "run_cell", _refuse)
    monkeypatch.setattr(st, "time_config", _refuse)
    monkeypatch.setattr(engine, "run_tasks", _refuse)
    monkeypatch.delenv(engine.SCHEDULER_ENV, raising=False)


def _fails(argv, capsys, name):
    """``argv`` exits 2 before computing, with argparse's one-line error naming ``--name``."""
    with pytest.raises(SystemExit) as exc:
        main(["study", "--profile", "smoke", *argv])
    assert exc.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith(f"python -m paperkit study: error: argument --{name}"), last
    return last


@pytest.mark.parametrize("argv,name", [
    (["--seed", "-1"], "seed"),
    (["--seed", "abc"], "seed"),
    (["--horizons", "abc"], "horizons"),
    (["--horizons", "1.5"], "horizons"),
    (["--horizons", ","], "horizons"),
    (["--horizons", "0,4"], "horizons"),
    (["--horizons", "1,500"], "horizons"),          # beyond the smoke profile's 120 steps
    (["--jobs", "0"], "jobs"),
    (["--jobs", "-1"], "jobs"),
    (["--jobs", "two"], "jobs"),
    (["--profile", "huge"], "profile"),
    (["--filters", "ekf,kalman"], "filters"),
    (["--filters", ""], "filters"),
    (["--executor", "spark"], "executor"),
    (["--scheduler", "nonsense"], "scheduler"),
    (["--scheduler", "tcp://127.0.0.1"], "scheduler"),
    (["--scheduler", "tcp://127.0.0.1:99999"], "scheduler"),
    (["--executor", "pool", "--scheduler", "tcp://127.0.0.1:8786"], "scheduler"),
    (["--cache", ""], "cache"),
])
def test_bad_argument_fails_first(argv, name, capsys, no_compute):
    """Each bad argument: exit 2, one line naming it and what is allowed, nothing computed."""
    _fails(argv, capsys, name)


def test_cache_that_is_a_file(tmp_path, capsys, no_compute):
    """--cache at a plain file, or at a folder under one, fails before any cell."""
    f = tmp_path / "plain"
    f.write_text("not a folder")
    assert "is a file" in _fails(["--cache", str(f)], capsys, "cache")
    assert "is a file" in _fails(["--cache", str(f / "sub")], capsys, "cache")
    assert f.read_text() == "not a folder"


def test_cache_not_writable(tmp_path, capsys, no_compute):
    """An unwritable cache folder fails before any cell (as root, a folder in /proc stands for one)."""
    if os.geteuid() == 0:
        target = Path("/proc/paperkit-cache")
        if not Path("/proc").is_dir():
            pytest.skip("needs /proc when run as root")
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        target = ro / "cache"
    assert "not writable" in _fails(["--cache", str(target)], capsys, "cache")


def test_bad_scheduler_from_the_environment(monkeypatch, capsys, no_compute):
    monkeypatch.setenv(engine.SCHEDULER_ENV, "not an address")
    assert engine.SCHEDULER_ENV in _fails([], capsys, "scheduler")


def test_scheduler_that_does_not_answer(monkeypatch, tmp_path, capsys, no_compute):
    """A well-formed address where no scheduler listens: exit 2 after the connect timeout, nothing computed."""
    import socket
    with socket.socket() as sock:                   # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    monkeypatch.setattr(engine, "CONNECT_TIMEOUT", 1.0)
    monkeypatch.setattr(engine, "run_tasks", _refuse)
    last = _fails(["--cache", str(tmp_path), "--no-timing", "--scheduler", f"tcp://127.0.0.1:{port}"], capsys,
                  "scheduler")
    assert "no Dask scheduler answered" in last


@pytest.mark.parametrize("kwargs,name", [
    (dict(jobs=0), "jobs"), (dict(jobs=-1), "jobs"), (dict(jobs=1.5), "jobs"),
    (dict(executor="spark"), "executor"), (dict(scheduler="nonsense"), "scheduler"),
    (dict(executor="pool", scheduler="tcp://127.0.0.1:8786"), "scheduler"), (dict(cache=""), "cache"),
])
def test_run_study_checks_its_arguments(kwargs, name, tmp_path, no_compute):
    """The library checks the same before computing (BadSetting is a ValueError naming the argument)."""
    kwargs.setdefault("cache", tmp_path)
    with pytest.raises(engine.BadSetting) as exc:
        st.run_study(st.settings_for("smoke", filters=("ekf",)), timing=False, progress=False, **kwargs)
    assert exc.value.name == name and isinstance(exc.value, ValueError)


def test_settings_reject_a_negative_seed():
    with pytest.raises(ValueError, match="seed"):
        st.settings_for("smoke", seed=-1)


# ---- signals --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pause_hook(tmp_path_factory) -> Path:
    """The folder of a sitecustomize.py that makes every cell of the study pause first (study_process.py)."""
    return sp.pause_folder(tmp_path_factory.mktemp("pause_hook"))


def _start(cache: Path, hook: Path, *extra):
    """The study as a terminal's job: its own session, and SIGINT at its default. A test process started
    by a script's background job (``cmd &``) has SIGINT ignored, which a child inherits, and Python then
    leaves Ctrl-C ignored (a fresh clone's make test, started so, failed both Ctrl-C tests: the study
    ran to the end and exited 0); a handler of this process's own is reset to the default in the child."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = sp.pythonpath(hook)
    env.pop(engine.SCHEDULER_ENV, None)
    ignored = signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    if ignored:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen([sys.executable, "-m", "paperkit", "study", "--profile", "smoke", "--cache",
                                 str(cache), "--no-timing", *extra], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
    finally:
        if ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def _alive(procs):
    return [p for p in procs if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


@pytest.mark.parametrize("executor,how,code", [
    ("pool", "ctrl-c", 130),        # SIGINT to the whole process group, as a terminal sends it
    ("pool", "sigterm", 143),       # kill PID
    ("dask", "ctrl-c", 130),
])
def test_interrupt_stops_within_a_second(executor, how, code, tmp_path, pause_hook):
    """With 2 of 19 cells cached: the study stops at once, keeps them, says so, exits 130 (143 for
    SIGTERM), leaves no worker behind; the cells it reports cached are valid files."""
    s = st.settings_for("smoke")
    proc = _start(tmp_path, pause_hook, "--executor", executor)
    try:
        sp.wait_for(lambda: sp.valid_cells(tmp_path, s) >= 2 or proc.poll() is not None, 90, "2 cached cells")
        kids = psutil.Process(proc.pid).children(recursive=True)
        t0 = time.monotonic()
        if how == "ctrl-c":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == code, err[-2000:]
    assert took < 3.0, f"took {took:.1f} s to stop"      # about a second; slack for a loaded machine
    m = re.search(r"interrupted: (\d+) of 19 cells cached; rerun to resume", err)
    assert m, err[-2000:]
    assert "Traceback" not in err, err[-3000:]
    n = int(m.group(1))
    assert 2 <= n < 19 and n == sp.valid_cells(tmp_path, s)
    assert not list(tmp_path.rglob("*.tmp*")), "a half-written file was left"
    sp.wait_for(lambda: not _alive(kids), 5, "the workers to exit")


@pytest.mark.parametrize("executor", ["pool", "dask"])
def test_kill_9_leaves_no_orphan_workers(executor, tmp_path, pause_hook):
    """kill -9 of the main process: its workers exit by themselves within a few seconds."""
    s = st.settings_for("smoke")
    proc = _start(tmp_path, pause_hook, "--executor", executor, "--jobs", "2")
    kids = []
    try:
        def workers():
            return [k for k in psutil.Process(proc.pid).children(recursive=True)
                    if (c := sp.cmdline(k)) and "resource_tracker" not in c]
        # a cached cell: the workers have started (a Dask worker's start-up takes seconds) and compute
        sp.wait_for(lambda: (len(workers()) >= 2 and sp.valid_cells(tmp_path, s) >= 1) or proc.poll() is not None,
                  90, "two workers and a cached cell")
        assert proc.poll() is None, "the study ended before it could be killed"
        kids = workers()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        sp.wait_for(lambda: not _alive(kids), 10, f"the orphaned workers {[k.pid for k in _alive(kids)]} to exit")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for k in _alive(kids):                         # nothing of ours may survive the test
            k.kill()


def test_failed_cells_do_not_stop_the_others(tmp_path, monkeypatch):
    """On the pool, a cell that raises is reported at the end; every other cell is computed and cached."""
    real = st.run_cell

    def flaky(s, name, gate):
        if name == "dd1":
            raise RuntimeError("broken filter")
        return real(s, name, gate)

    monkeypatch.setattr(st, "run_cell", flaky)         # the pool's workers are forked: they see it
    s = st.settings_for("smoke", filters=("ekf", "dd1"))
    with pytest.raises(engine.TasksFailed, match="2 of 4 cells failed.*broken filter") as exc:
        st.run_study(s, cache=tmp_path, jobs=2, timing=False, progress=False)
    assert sorted(label for label, _ in exc.value.failures) == ["dd1", "dd1 +IF"]
    assert sp.valid_cells(tmp_path, s) == 2
    np.testing.assert_array_equal(
        st.load_cell(st._cache_file(tmp_path, s, "ekf", True, "rmse"), st.cell_key(s, "ekf", True))["pos_4"],
        real(s, "ekf", True)["pos_4"])
