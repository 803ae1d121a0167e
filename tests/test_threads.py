"""A compiled run of several runs on threads: blocks of runs, the same numbers on any number of threads.

Every kernel's runs are independent, so splitting them into blocks (one per thread) must change no
number, and the runs' random streams must end where one call on every run leaves them. These tests
would catch a kernel that reads another run's data, a block joined in the wrong order or at the
wrong offset, a BatchRNG split whose buffers do not continue the parent's, and an engine task that
runs on more than one thread (its batched time would no longer be one core's).
"""

from __future__ import annotations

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


@pytest.mark.parametrize("name,gate", KERNELS)
def test_threads_give_the_numbers_of_one_call(name, gate, restore_threads):
    """x, P, every prediction, rejections, NIS and resets of 5 runs are bit-identical on 1 thread and on
    3 (blocks of 2, 2 and 1 runs), and the runs' streams end in the same state (their next draws equal)."""
    y, u = _data()
    out = {}
    for t in (1, 3):
        threads.set_threads(t)
        flt = pk.make_filter(name, MODEL, gate=gate, **study.filter_options(name, SMOKE))
        assert flt.backend == "numba"
        rng = _rng(y.shape[0])
        res = flt.run(y, u, horizons=(1, 4), rng=rng)
        out[t] = (res, rng.standard_normal(3), rng.random(2))
    (a, an, au), (b, bn, bu) = out[1], out[3]
    for field in ("x", "P", "rejected", "nis", "resets"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    for h in (1, 4):
        np.testing.assert_array_equal(a.pred[h], b.pred[h], err_msg=f"pred[{h}]")
    np.testing.assert_array_equal(an, bn)
    np.testing.assert_array_equal(au, bu)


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
    for bad in ([(0, 2), (3, 4)], [(0, 2)], [(1, 4)], [(0, 2), (2, 5)]):
        with pytest.raises(ValueError, match="blocks: expected contiguous"):
            rng.split(bad)


def test_join_refuses_blocks_out_of_lockstep():
    rng = _rng(4)
    parts = rng.split([(0, 2), (2, 4)])
    parts[0].standard_normal(3)
    with pytest.raises(RuntimeError, match="did not draw in lockstep"):
        rng.join(parts)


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


def test_an_engine_task_runs_on_one_thread(restore_threads):
    """Every task of the study's engine (study._computed) sees one thread, and the setting is back after it."""
    threads.set_threads(4)
    code, seen = study._computed(threads.threads, ())
    assert seen == 1
    assert threads.threads() == 4
