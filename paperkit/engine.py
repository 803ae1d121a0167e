"""The engine that runs the study's independent tasks: a local process pool or a Dask cluster.

It knows nothing of filters. A :class:`Task` says how to compute one result (``fn(*args)``), where
its stored copy is (``load``/``save``) and which file locks it (``lock``); :func:`run_tasks` runs a
list of them on a backend from :func:`open_backend`:

- ``serial`` — in this process (``jobs=1``);
- ``pool`` — a ``concurrent.futures.ProcessPoolExecutor`` on this machine (the default);
- ``dask`` — a ``distributed.Client``: a ``LocalCluster`` started here, or an existing cluster at a
  scheduler address (``scheduler=`` or ``$PAPERKIT_SCHEDULER``).

Whatever the backend, the tasks return their results to this process and only this process writes
the cache: workers need no shared file system, and a cell is stored by the process that holds its lock.

Concurrency. A task runs only while this process holds its lock file (``flock``; the kernel drops it
when the process dies, so a killed study never leaves a stale lock). A task whose lock another
process holds waits: when the lock is free its stored result is reused, or — if the other process
died before storing it — computed here. Only as many tasks as there are worker slots are locked at
a time, so concurrent studies on one cache share the work instead of each computing everything.
:func:`load_lock` is a shared lock that a study holds while its tasks run and an exclusive one for
measurements that must run alone (the Tc timing).

Interrupts. Ctrl-C (or SIGTERM, from the command line) cancels the pending tasks and stops the
running ones at once (the pool's workers are terminated; Dask's tasks are cancelled), keeps every
result already stored and raises :class:`Interrupted`. Pool workers ignore SIGINT (the main process
decides) and exit by themselves when their parent dies; Dask's worker processes do the same.

Failures. A task that raises is counted as failed and the others go on; :class:`TasksFailed` lists
them at the end. A pool worker that dies takes its pool with it: a fresh pool is started and the
lost tasks are resubmitted (at most ``retries`` times). Dask reschedules the tasks of a dead worker
itself (``distributed.scheduler.allowed-failures``).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import signal
import sys
import threading
import time
import uuid
import warnings
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable
from urllib.parse import urlsplit

try:
    import fcntl
except ImportError:                     # no flock (Windows): locks are no-ops, one study per cache
    fcntl = None

__all__ = ["EXECUTORS", "SCHEDULER_ENV", "BadSetting", "Interrupted", "TasksFailed", "Task", "Outcome",
           "FileLock", "load_lock", "resolve_executor", "check_scheduler_address", "open_backend", "run_tasks",
           "Progress"]

EXECUTORS = ("pool", "dask")
SCHEDULER_ENV = "PAPERKIT_SCHEDULER"
SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
CONNECT_TIMEOUT = 10.0                  # seconds to reach a scheduler given by address
DASHBOARD = "127.0.0.1:8787"            # the LocalCluster's dashboard (another free port if taken)
POLL = 0.1                              # seconds between looks at running tasks and others' locks


class BadSetting(ValueError):
    """An argument of a run that is wrong before anything is computed; ``name`` is the argument."""

    def __init__(self, name: str, message: str):
        super().__init__(message)
        self.name = name


class Interrupted(KeyboardInterrupt):
    """The run was interrupted; the results stored so far are kept."""


class TasksFailed(RuntimeError):
    """Some tasks raised; the others finished and were stored. ``failures``: [(label, exception)]."""

    def __init__(self, failures: list, total: int, what: str = "cells"):
        self.failures = failures
        lines = "; ".join(f"{label}: {type(e).__name__}: {e}" for label, e in failures)
        super().__init__(f"{len(failures)} of {total} {what} failed (the others are cached; rerun to retry): {lines}")


# ---- arguments --------------------------------------------------------------------------------
def check_scheduler_address(address: str) -> str:
    """``address`` if it reads as a Dask scheduler address (``tcp://HOST:PORT``), else ValueError."""
    a = str(address).strip()
    parts = urlsplit(a if "://" in a else f"tcp://{a}")
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme not in SCHEMES or not parts.hostname or port is None or parts.path not in ("", "/"):
        raise ValueError(f"{address!r} is not a scheduler address: expected tcp://HOST:PORT "
                         f"(scheme one of {', '.join(SCHEMES)}, port 1-65535)")
    return a


def resolve_executor(executor: str | None, scheduler: str | None, jobs) -> tuple:
    """(executor, scheduler, jobs) checked: executor 'pool' or 'dask' (default: 'dask' when a scheduler
    is given or ``$PAPERKIT_SCHEDULER`` is set, else 'pool'); jobs None or a whole number >= 1."""
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise BadSetting("jobs", f"jobs={jobs!r} is not allowed: expected a whole number >= 1 (or None: all cores)")
    if executor is not None and executor not in EXECUTORS:
        raise BadSetting("executor", f"executor={executor!r} is not allowed: expected one of {', '.join(EXECUTORS)}")
    if scheduler is not None and executor == "pool":
        raise BadSetting("scheduler", f"scheduler={scheduler!r} needs executor='dask' (a pool runs on this machine)")
    source = "scheduler"
    if scheduler is None and executor != "pool":
        scheduler, source = os.environ.get(SCHEDULER_ENV) or None, f"${SCHEDULER_ENV}"
    if scheduler is not None:
        try:
            scheduler = check_scheduler_address(scheduler)
        except ValueError as exc:
            raise BadSetting("scheduler", f"{source}: {exc}") from None
    return (executor or ("dask" if scheduler else "pool")), scheduler, jobs


# ---- locks ------------------------------------------------------------------------------------
_HELD: dict = {}                        # fd -> path of the locks this process holds


def _forget_locks_in_child():
    # a forked child (a pool worker) inherits the fds of the parent's locks; an flock lives while any
    # copy of its fd is open, so the child closes its copies: the parent's release really releases
    for fd in list(_HELD):
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_locks_in_child)


class FileLock:
    """An advisory lock on ``path`` (flock; created if missing, never removed). Exclusive or shared;
    the kernel releases it when the process dies. Two FileLocks on one path conflict even within one
    process."""

    def __init__(self, path):
        self.path = Path(path)
        self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def try_acquire(self, shared: bool = False) -> bool:
        if self._fd is not None:
            raise RuntimeError(f"{self.path} is already locked by this FileLock")
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        if fcntl is not None:
            try:
                fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                return False
            except OSError as exc:      # a file system without locks: go on unlocked
                warnings.warn(f"cannot lock {self.path} ({exc.strerror}); concurrent studies may compute "
                              "a cell twice", RuntimeWarning, stacklevel=2)
        self._fd = fd
        _HELD[fd] = self.path
        return True

    def acquire(self, shared: bool = False, on_wait: Callable[[], None] | None = None) -> "FileLock":
        """Wait for the lock (interruptible by Ctrl-C); ``on_wait()`` is called once if it must wait."""
        waited = False
        while not self.try_acquire(shared):
            if not waited and on_wait is not None:
                on_wait()
            waited = True
            time.sleep(POLL)
        return self

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            _HELD.pop(fd, None)
            os.close(fd)                # closing the last copy of the fd releases the flock

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def load_lock(folder) -> FileLock:
    """The lock of a cache folder's load: shared while a study computes there, exclusive to measure alone."""
    return FileLock(Path(folder) / "load.lock")


# ---- backends ---------------------------------------------------------------------------------
def _watch_parent(parent: int):
    while True:
        if os.getppid() != parent:      # the parent died (we were re-parented): nobody wants our result
            os._exit(1)
        time.sleep(0.5)


def _pool_worker_init(parent: int):
    """In each pool worker: leave Ctrl-C to the main process, and exit when the main process dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)     # the main process stops a worker with SIGTERM
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="paperkit-parent-watch").start()


def dask_setup(worker):
    """Preload of the LocalCluster's workers (``preload=["paperkit.engine"]``): Ctrl-C in the terminal
    reaches the whole process group, but only the main process should act on it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _Serial:
    """In this process, one task at a time (``submit`` computes; Ctrl-C interrupts the task itself)."""

    kind = "serial"

    def slots(self) -> int:
        return 1

    def submit(self, fn, args, name):
        fut = cf.Future()
        try:
            fut.set_result(fn(*args))
        except Exception as exc:        # noqa: BLE001 -- a failed task; KeyboardInterrupt goes up
            fut.set_exception(exc)
        return fut

    def wait(self, futs, timeout):
        return [f for f in futs if f.done()]

    def lost(self, exc) -> bool:
        return False

    def differ(self, fn) -> list:
        return []

    def abort(self, futs):
        pass

    def close(self):
        pass

    def describe(self) -> str:
        return "in this process"


class _Pool:
    kind = "pool"

    def __init__(self, workers: int):
        self.workers = workers
        self._pool = self._start()

    def _start(self):
        return cf.ProcessPoolExecutor(max_workers=self.workers, initializer=_pool_worker_init,
                                      initargs=(os.getpid(),))

    def slots(self) -> int:
        return self.workers

    def submit(self, fn, args, name):
        return self._pool.submit(fn, *args)

    def wait(self, futs, timeout):
        done, _ = cf.wait(futs, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return list(done)

    def lost(self, exc) -> bool:
        return isinstance(exc, cf.process.BrokenProcessPool)

    def differ(self, fn) -> list:
        return []                       # forked from this process: the same code

    def recover(self):
        """A worker died and broke the pool: a fresh one for the lost tasks."""
        self._stop()
        self._pool = self._start()

    def _stop(self):
        procs = list((getattr(self._pool, "_processes", None) or {}).values())
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(1.0)
            if p.is_alive():
                p.kill()
                p.join(1.0)
        self._pool.shutdown(wait=True, cancel_futures=True)

    def abort(self, futs):
        self._stop()                    # running tasks are killed, pending ones cancelled

    def close(self):
        self._pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> str:
        return f"process pool, {self.workers} worker{'s' if self.workers > 1 else ''}"


def _not_the_cancel_race(record) -> bool:
    """A logging filter: False for the NameError that distributed's ``sync()`` raises when Ctrl-C lands
    before the future it waits on exists (its cancel callback reads the unassigned ``future``, and
    tornado logs that with a traceback). Harmless, since the study is leaving; any other record passes."""
    exc = record.exc_info[1] if record.exc_info else None
    return not (isinstance(exc, NameError) and "'future'" in str(exc))


class _Dask:
    kind = "dask"

    def __init__(self, workers: int | None, scheduler: str | None, dashboard: str | None):
        import logging

        import distributed
        tornado_log = logging.getLogger("tornado.application")
        if _not_the_cancel_race not in tornado_log.filters:
            tornado_log.addFilter(_not_the_cancel_race)
        self.scheduler, self.cap, self.cluster = scheduler, None, None
        if scheduler is None:
            # this machine only: scheduler, workers and dashboard on the loopback interface
            self.cluster = distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=DASHBOARD if dashboard is None else dashboard, silence_logs=logging.ERROR,
                preload=[__name__])
            self.client = distributed.Client(self.cluster, set_as_default=False)
        else:
            self.cap = workers           # --jobs with a cluster: at most this many cells at once
            try:
                self.client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise BadSetting("scheduler", f"no Dask scheduler answered at {scheduler} within "
                                 f"{CONNECT_TIMEOUT:g} s ({type(exc).__name__}: {exc})") from None
        self._slots, self._asked, self._finished = 1, 0.0, threading.Event()

    def slots(self) -> int:
        now = time.monotonic()
        if now - self._asked > 1.0:      # workers come and go: ask the scheduler at most once a second
            self._asked = now
            n = sum(self.client.nthreads().values())
            self._slots = max(1, min(n, self.cap) if self.cap else n)
        return self._slots

    def submit(self, fn, args, name):
        fut = self.client.submit(fn, *args, key=f"{name}-{uuid.uuid4().hex[:12]}", pure=False)
        fut.add_done_callback(lambda _: self._finished.set())
        return fut

    def wait(self, futs, timeout):
        done = [f for f in futs if f.done()]
        if not done:                     # woken by the done callback of submit(); checked again after
            self._finished.wait(timeout)
            self._finished.clear()
            done = [f for f in futs if f.done()]
        return done

    def lost(self, exc) -> bool:
        return False                    # the scheduler already retried a dead worker's task

    def abort(self, futs):
        import logging
        # the comms closing now is expected: distributed would log each one at INFO with a traceback
        logging.getLogger("distributed").setLevel(logging.ERROR)
        try:
            self.client.cancel(list(futs), force=True)
        except Exception:               # noqa: BLE001 -- leaving anyway
            pass
        if self.cluster is not None:    # our own worker processes: stop them now, not after their task
            for nanny in list(self.cluster.workers.values()):
                try:
                    nanny.close_gracefully()          # no restart of the worker it loses
                    if nanny.pid:
                        os.kill(nanny.pid, signal.SIGTERM)
                except Exception:       # noqa: BLE001
                    pass

    def close(self):
        try:
            self.client.close(timeout=5)
        finally:
            if self.cluster is not None:
                self.cluster.close(timeout=5)

    def differ(self, fn) -> list:
        """The workers where ``fn()`` returns something else than here (e.g. other code)."""
        here = fn()
        return sorted(w for w, v in self.client.run(fn).items() if v != here)

    def describe(self) -> str:
        n = self.client.nthreads()
        where = "LocalCluster on this machine" if self.cluster is not None else f"scheduler {self.scheduler}"
        link = self.client.dashboard_link if self.client.scheduler_info().get("services", {}).get("dashboard") else None
        return (f"Dask {where}, {len(n)} worker{'s' if len(n) != 1 else ''} ({sum(n.values())} threads)"
                + (f"; dashboard {link}" if link else ""))


class open_backend:
    """Context manager: the backend for ``executor`` ('pool'/'dask', see :func:`resolve_executor`),
    with ``jobs`` workers (default: all cores) but no more than ``tasks``."""

    def __init__(self, executor: str, jobs: int | None, scheduler: str | None = None, tasks: int | None = None,
                 dashboard: str | None = None):
        self.args = (executor, jobs, scheduler, tasks, dashboard)
        self.backend = None

    def __enter__(self):
        from .filters.threads import cores
        executor, jobs, scheduler, tasks, dashboard = self.args
        n = jobs or cores()
        if tasks:
            n = min(n, tasks)
        if executor == "dask":
            self.backend = _Dask(jobs if scheduler else n, scheduler, dashboard)
        elif n == 1:
            self.backend = _Serial()
        else:
            self.backend = _Pool(n)
        return self.backend

    def __exit__(self, *exc):
        if self.backend is not None:
            self.backend.close()


# ---- progress ---------------------------------------------------------------------------------
class Progress:
    """One status line on stderr: done, running, failed (and waiting for another study, retried)."""

    def __init__(self, total: int, label: str, stream=None):
        self.total, self.label, self.stream = total, label, stream or sys.stderr
        self.t0, self._last, self._drawn, self.closed = time.perf_counter(), None, 0.0, False
        try:
            self._tty = self.stream.isatty()
        except (AttributeError, ValueError):
            self._tty = False

    def show(self, done: int, running: int = 0, failed: int = 0, waiting: int = 0, retried: int = 0, last: str = ""):
        state = (done, running, failed, waiting, retried, last)
        now = time.perf_counter()
        if state == self._last and not (self._tty and now - self._drawn >= 1.0):
            return
        self._last, self._drawn = state, now
        width = 24
        filled = int(width * done / max(1, self.total))
        extra = ((f", {waiting} waiting for another study" if waiting else "")
                 + (f", {retried} retried" if retried else ""))
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} done, "
                          f"{running} running, {failed} failed{extra} {now - self.t0:6.1f}s  {last:<16s}")
        self.stream.flush()

    def close(self):
        if not self.closed and self._last is not None:
            self.stream.write("\n")
            self.stream.flush()
        self.closed = True


def note(message: str, stream=None):
    (stream or sys.stderr).write(message + "\n")
    (stream or sys.stderr).flush()


# ---- the loop ---------------------------------------------------------------------------------
@dataclass(eq=False)
class Task:
    """One independent piece of work: ``fn(*args)`` computes it; ``load()`` returns its stored result
    (or None), ``save(value)`` stores ``fn``'s return value and returns what to keep in memory."""

    key: Any
    label: str
    name: str                            # for the Dask dashboard: [a-z0-9-]
    args: tuple
    lock: Path
    load: Callable[[], Any]
    save: Callable[[Any], Any]
    attempts: int = 0


@dataclass
class Outcome:
    results: dict = field(default_factory=dict)   # task.key -> value
    computed: int = 0                               # here
    reused: int = 0                                 # stored meanwhile by another process
    reused_keys: set = field(default_factory=set)   # their task keys
    failures: list = field(default_factory=list)  # [(task, exception)]
    retried: int = 0


def run_tasks(fn, tasks: list, backend, progress: Progress | None = None, retries: int = 2) -> Outcome:
    """Run ``tasks`` on ``backend``; every finished result is saved (by this process) as it arrives.

    Raises :class:`Interrupted` on Ctrl-C, after cancelling what had not finished (``.outcome`` holds
    what had); a task that fails does not stop the others (see ``Outcome.failures``)."""
    out = Outcome()
    pending, waiting, inflight = deque(tasks), [], {}     # inflight: future -> (task, lock)

    def show(last="", starting=0):
        if progress is not None:
            progress.show(len(out.results), len(inflight) + starting, len(out.failures), len(waiting), out.retried,
                          last)

    def finish(task, lock, fut):
        try:
            value = fut.result()
            kept = task.save(value)
        except Exception as exc:         # noqa: BLE001 -- counted as a failed task
            out.failures.append((task, exc))
            show(task.label)
            return
        finally:
            lock.release()
        out.results[task.key], out.computed = kept, out.computed + 1
        show(task.label)

    try:
        show()
        while pending or waiting or inflight:
            # cells that another process was computing: back in line once its lock is free
            for t in list(waiting):
                probe = FileLock(t.lock)
                if probe.try_acquire():
                    probe.release()
                    waiting.remove(t)
                    pending.appendleft(t)
            # fill the free slots
            while pending and len(inflight) < backend.slots():
                t = pending.popleft()
                lock = FileLock(t.lock)
                if not lock.try_acquire():
                    waiting.append(t)
                    show()
                    continue
                try:
                    stored = t.load()    # stored meanwhile by another study?
                except Exception:        # noqa: BLE001 -- unreadable: compute it
                    stored = None
                if stored is not None:
                    lock.release()
                    out.results[t.key], out.reused = stored, out.reused + 1
                    out.reused_keys.add(t.key)
                    show(t.label)
                    continue
                if backend.kind == "serial":
                    show(starting=1)     # submit() computes it now
                try:
                    inflight[backend.submit(fn, t.args, t.name)] = (t, lock)
                except BaseException:
                    lock.release()
                    raise
                show()
            if not inflight:
                if waiting:
                    time.sleep(POLL)
                    show()
                continue
            done = backend.wait(list(inflight), POLL)
            lost = [f for f in done if f.exception() is not None and backend.lost(f.exception())]
            if lost:                     # a pool worker died: its pool is broken, every running task lost
                cf.wait(list(inflight), timeout=5)
                done = [f for f in inflight if f.done()]
            for f in done:
                t, lock = inflight.pop(f)
                exc = f.exception()
                if exc is not None and backend.lost(exc) and t.attempts < retries:
                    t.attempts += 1
                    out.retried += 1
                    lock.release()
                    pending.appendleft(t)
                else:
                    finish(t, lock, f)
            if lost:
                backend.recover()
                show()
            elif not done:
                show()                   # refresh the clock
    except KeyboardInterrupt:
        backend.abort(list(inflight))
        for _, lock in inflight.values():
            lock.release()
        inflight.clear()
        if progress is not None:
            progress.close()
        exc = Interrupted()
        exc.outcome = out
        raise exc from None
    if progress is not None:
        progress.close()
    return out
