"""Threads over runs: a compiled run of many runs split into blocks of runs, one per thread.

The kernels release the GIL and every run is independent (its own arithmetic, its own random
stream), so a block's runs give the numbers they give in one call on every run, bit for bit
(``tests/test_threads.py``). The study's engine parallelizes over processes instead (one task per
core), and its tasks run on one thread (:class:`one_thread`); a single run (Tc, a tracker) is
never split.
"""

from __future__ import annotations

import os
import threading

import numpy as np

from ..validation import check_int, fail

__all__ = ["THREADS_ENV", "cores", "threads", "set_threads", "one_thread", "run_blocks", "run_in_threads"]

#: the environment variable that sets :func:`threads` (default: every core this process may use)
THREADS_ENV = "PAPERKIT_THREADS"
_threads_set: int | None = None
_local = threading.local()              # a task's own limit (engine tasks run on one thread)


def cores() -> int:
    """The cores this process may use (its CPU affinity; the count of CPUs where that is not known):
    what "every core" means for the threads of a run, the engine's workers and the kernels' warm-up."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):    # pragma: no cover - not Linux
        return os.cpu_count() or 1


def threads() -> int:
    """How many threads a compiled run of several runs uses: :func:`set_threads`'s value, else
    ``$PAPERKIT_THREADS``, else every core this process may use. Inside a task of the study's engine
    it is 1 (:class:`one_thread`): the engine runs one task per core already."""
    local = getattr(_local, "threads", None)
    if local is not None:
        return local
    if _threads_set is not None:
        return _threads_set
    env = os.environ.get(THREADS_ENV, "").strip()
    if not env:
        return cores()
    if not (env.isdigit() and int(env) >= 1):
        fail(f"${THREADS_ENV}", env, "a whole number >= 1 (threads for a compiled run of several runs)")
    return int(env)


def set_threads(n: int | None) -> None:
    """Threads for a compiled run of several runs (``n`` >= 1), or None: back to ``$PAPERKIT_THREADS``
    or every core. The runs are split into contiguous blocks, one per thread; each run's numbers are
    the same on any number of threads (its arithmetic and its random stream are its own)."""
    global _threads_set
    if n is not None:
        n = check_int("threads", n)
    _threads_set = n


class one_thread:
    """Context manager: compiled runs in this thread use one thread (an engine task: its process is
    one of the engine's workers, one per core, and a cell's batched time is one core's)."""

    def __enter__(self):
        self._before = getattr(_local, "threads", None)
        _local.threads = 1
        return self

    def __exit__(self, *exc):
        _local.threads = self._before


def run_blocks(R: int) -> list:
    """The runs 0 … R−1 as contiguous blocks ``[(a, b)]``, one per thread (:func:`threads`), sizes
    differing by at most one; one block when R or the threads are 1."""
    t = max(1, min(threads(), R))
    edges = [R * i // t for i in range(t + 1)]
    return list(zip(edges[:-1], edges[1:]))


def run_in_threads(run, R: int, rng=None):
    """``run(a, b, rng_ab)`` (a kernel's whole run on runs a … b−1, returning the tuple of
    ``Filter._run_compiled``: x, P or None, pred {h: array}, rejected, nis, resets) on the blocks of
    :func:`run_blocks`, one per thread (the kernels release the GIL), the results joined along the runs.
    ``rng``: the runs' :class:`~paperkit.rng.BatchRNG`, split by block (the blocks draw from copies)
    and joined back when every block has ended, so that it ends where one call on every run would
    leave it. The first block runs in this thread. On an error or a Ctrl-C the call leaves at once,
    ``rng`` as it was before the call; the other blocks are daemon threads and end with their block."""
    blocks = run_blocks(R)
    if len(blocks) == 1:
        return run(0, R, rng)
    rngs = rng.split(blocks) if rng is not None else [None] * len(blocks)
    out, errors = [None] * len(blocks), [None] * len(blocks)

    def work(i):
        try:
            out[i] = run(*blocks[i], rngs[i])
        except Exception as exc:         # noqa: BLE001 -- raised again in the calling thread
            errors[i] = exc

    workers = [threading.Thread(target=work, args=(i,), daemon=True, name=f"paperkit-runs-{i}")
               for i in range(1, len(blocks))]
    for t in workers:
        t.start()
    out[0] = run(*blocks[0], rngs[0])    # an error or a Ctrl-C here leaves at once
    for t in workers:
        while t.is_alive():
            t.join(0.05)
    for exc in errors:
        if exc is not None:
            raise exc
    if rng is not None:
        rng.join(rngs)
    xs, Ps, pred, rejected, nis, resets = zip(*out)
    cat = lambda parts: np.concatenate(parts, axis=0)  # noqa: E731
    return (cat(xs), None if Ps[0] is None else cat(Ps), {h: cat([p[h] for p in pred]) for h in pred[0]},
            cat(rejected), cat(nis), cat(resets))
