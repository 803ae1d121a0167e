"""A compiled run of several runs on threads: blocks of runs, the same numbers on any number of threads.

Every kernel's runs are independent, so splitting them into blocks (one per thread) must change no
number, and the runs' random streams must end where one call on every run leaves them. These tests
would catch a kernel that reads another run's data, a block joined in the wrong order or at the
wrong offset, a BatchRNG split whose buffers do not continue the parent's, and an engine task that
runs on more than one thread (its batched time would no longer be one core's).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

import paperkit as pk
from paperkit import filters, study
from paperkit.filters import compiled, threads
from paperkit.rng import BatchRNG, spawn_streams

MODEL = pk.omni_robot()
SMOKE = study.settings_for("smoke")
pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")

#: every configuration with a kernel, the GMSPPF without the IF included (chaotic between backends,
#: but a run's arithmetic is the same in any block)
KERNELS = [(n, g) for n in filters.registered() for g in (False, True)
           if pk.make_filter(n, MODEL, gate=g, **study.filter_options(n, SMOKE)).compiled_unavailable() is None]


@pytest.fixture
def restore_threads():
    yield
    threads.set_threads(None)


def _data(R=5, steps=50):
    sim = pk.simulate(MODEL, 2, runs=R, seed=3, steps=steps)
    y = sim.y.copy()
    y[1, 7] = np.nan                       # a missing frame in one run only
    y[3, 20:23] = y[3, 20:23] + 0.8        # three outliers in a row: the gate's lock-out path
    return y, sim.u


def _rng(R):
    return BatchRNG([spawn_streams(7, 1, r) for r in range(R)], chunk=1 << 12)


def _same_on_1_and_3_threads(name, gate, horizons=(1, 4), store_covariance=True, rng_of=None):
    """x, P, every prediction, rejections, NIS and resets of 5 runs, bit-identical on 1 thread and on 3
    (blocks of 2, 2 and 1 runs), and the runs' streams left in the same state (their next draws equal)."""
    y, u = _data()
    out = {}
    for t in (1, 3):
        threads.set_threads(t)
        flt = pk.make_filter(name, MODEL, gate=gate, **study.filter_options(name, SMOKE))
        assert flt.backend == "numba"
        rng = (rng_of or _rng)(y.shape[0])
        res = flt.run(y, u, horizons=horizons, rng=rng, store_covariance=store_covariance)
        out[t] = (res, rng.standard_normal(3), rng.random(2))
    (a, an, au), (b, bn, bu) = out[1], out[3]
    for field in ("x", "P", "rejected", "nis", "resets"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert sorted(a.pred) == sorted(b.pred) == sorted(horizons)
    for h in horizons:
        np.testing.assert_array_equal(a.pred[h], b.pred[h], err_msg=f"pred[{h}]")
    np.testing.assert_array_equal(an, bn)
    np.testing.assert_array_equal(au, bu)


@pytest.mark.parametrize("name,gate", KERNELS)
def test_threads_give_the_numbers_of_one_call(name, gate, restore_threads):
    """Every kernel, with and without the IF: the same numbers and streams on 1 and 3 threads."""
    _same_on_1_and_3_threads(name, gate)


SAMPLING = [n for n in filters.registered() if filters.filter_class(n).uses_rng]


@pytest.mark.parametrize("name", SAMPLING)
def test_threads_with_the_draws_served_from_python(name, restore_threads, monkeypatch):
    """The sampling filters with their numbers served by BatchRNG.draws in blocks of steps (GENERATE off:
    what generators other than PCG64 get), whose block length depends on the runs in the call."""
    from paperkit.filters import compiled_particle
    monkeypatch.setattr(compiled_particle, "GENERATE", False)
    _same_on_1_and_3_threads(name, True)


@pytest.mark.parametrize("name", ["pf", "ukf"])
def test_threads_without_predictions_or_covariances(name, restore_threads):
    _same_on_1_and_3_threads(name, False, horizons=(), store_covariance=False)


def test_threads_with_streams_of_a_subset(restore_threads):
    """An rng made by BatchRNG.subset (buffers of one number) splits and joins like any other."""
    _same_on_1_and_3_threads("pf", True, rng_of=lambda R: _rng(R + 3).subset(np.arange(1, R + 1)))


def test_a_failed_run_leaves_the_streams_untouched(restore_threads):
    """When a block fails, the runs' generators and buffers are where they were before the call: the
    blocks draw from copies, which only a complete run hands back."""
    threads.set_threads(2)
    rng, ref = _rng(4), _rng(4)
    for r in (rng, ref):
        r.standard_normal(10)

    def run(a, b, part):
        part.standard_normal(5000)          # past the buffered numbers: the generators draw
        if a:
            raise FloatingPointError("late block")
        return (np.zeros((b - a, 2, 1)), None, {}, np.zeros((b - a, 2)), np.zeros((b - a, 2)), np.zeros(b - a))

    with pytest.raises(FloatingPointError):
        threads.run_in_threads(run, 4, rng)
    np.testing.assert_array_equal(rng.standard_normal(5000), ref.standard_normal(5000))


def test_run_blocks_cover_the_runs_in_order(restore_threads):
    threads.set_threads(3)
    assert threads.run_blocks(7) == [(0, 2), (2, 4), (4, 7)]
    assert threads.run_blocks(2) == [(0, 1), (1, 2)]
    assert threads.run_blocks(1) == [(0, 1)]
    threads.set_threads(1)
    assert threads.run_blocks(120) == [(0, 120)]


def test_a_block_that_fails_raises_in_the_caller(restore_threads):
    threads.set_threads(2)

    def run(a, b, rng):
        if a:
            raise FloatingPointError(f"block {a}-{b}")
        return (np.zeros((b - a, 2, 1)), None, {}, np.zeros((b - a, 2)), np.zeros((b - a, 2)), np.zeros(b - a))

    with pytest.raises(FloatingPointError, match="block 2-4"):
        threads.run_in_threads(run, 4)


def test_split_and_join_continue_the_streams():
    """Draws of the blocks of a split, joined back, equal the draws of the whole BatchRNG, before and
    after a refill, and the joined one goes on as the whole one would."""
    whole, parted = _rng(5), _rng(5)
    for r in (whole, parted):
        r.standard_normal(100)               # buffers partly served
        r.random(7)
    blocks = [(0, 2), (2, 3), (3, 5)]
    parts = parted.split(blocks)
    n_whole, u_whole = whole.standard_normal(5000), whole.random(4100)       # both refill (chunk 4096)
    for (a, b), p in zip(blocks, parts):
        np.testing.assert_array_equal(p.standard_normal(5000), n_whole[a:b])
        np.testing.assert_array_equal(p.random(4100), u_whole[a:b])
    parted.join(parts)
    np.testing.assert_array_equal(parted.standard_normal(300), whole.standard_normal(300))
    np.testing.assert_array_equal(parted.random(9000), whole.random(9000))


def test_split_refuses_blocks_that_do_not_cover_the_runs():
    rng = _rng(4)
    for bad in ([(0, 2), (3, 4)], [(0, 2)], [(1, 4)], [(0, 2), (2, 5)], [(0, 3), (3, 2), (2, 4)], [(0, 0), (0, 4)], []):
        with pytest.raises(ValueError, match="blocks: expected contiguous"):
            rng.split(bad)


def test_join_refuses_blocks_out_of_lockstep_or_of_other_runs():
    rng = _rng(4)
    parts = rng.split([(0, 2), (2, 4)])
    parts[0].standard_normal(3)
    with pytest.raises(RuntimeError, match="did not draw in lockstep"):
        rng.join(parts)
    with pytest.raises(ValueError, match="parts: expected the BatchRNGs"):
        rng.join(rng.split([(0, 2), (2, 4)])[:1])


def test_thread_settings_are_checked(monkeypatch, restore_threads):
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads"):
            threads.set_threads(bad)
    monkeypatch.setenv(threads.THREADS_ENV, "two")
    with pytest.raises(ValueError, match=r"\$PAPERKIT_THREADS.*'two'.*whole number >= 1"):
        threads.threads()
    monkeypatch.setenv(threads.THREADS_ENV, "0")
    with pytest.raises(ValueError, match=r"\$PAPERKIT_THREADS"):
        threads.threads()
    monkeypatch.setenv(threads.THREADS_ENV, "3")
    assert threads.threads() == 3
    threads.set_threads(2)                    # set_threads wins over the environment
    assert threads.threads() == 2


def test_every_core_means_the_same_everywhere(monkeypatch, restore_threads):
    """One definition of "every core" (the process's CPU affinity, threads.cores) sets a run's default
    threads, the engine's default workers and the kernels' warm-up processes: a process pinned to
    fewer cores than the machine has uses those only."""
    from paperkit import engine
    monkeypatch.delenv(threads.THREADS_ENV, raising=False)
    threads.set_threads(None)
    monkeypatch.setattr(threads, "cores", lambda: 1)
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    assert threads.threads() == 1
    with engine.open_backend("pool", None) as backend:
        assert backend.slots() == 1                 # one core: tasks run in this process
    seen = []
    monkeypatch.setattr(compiled, "_warm_filter", seen.append)
    compiled.warm()                                 # one process: every filter warmed here, in order
    assert seen == list(filters.registered())


def test_an_engine_task_runs_on_one_thread(restore_threads):
    """Every task of the study's engine (study._computed) sees one thread, and the setting is back after it."""
    threads.set_threads(4)
    code, seen = study._computed(threads.threads, ())
    assert seen == 1
    assert threads.threads() == 4
