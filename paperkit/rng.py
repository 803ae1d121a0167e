"""Per-run random streams, drawn in a vectorized way.

The study gives every Monte Carlo run its own ``numpy.random.Generator``: one stream per
(trajectory, run) for the measurements and one per (filter, trajectory, run) for a filter's own
sampling. A batch of R runs must produce the same numbers as R single runs, so the draws of run r
may only come from run r's stream.

:class:`BatchRNG` keeps R generators and serves draws of shape ``(R, *shape)``. To keep the Python
loop over runs out of the time loop, each generator pre-draws a *chunk* of standard normals and
uniforms; the per-step call only slices the buffers, and the loop over runs happens once per chunk.
Normals and uniforms come from separate buffers, so the numbers a run sees depend only on its own
seed and on the sequence of calls, never on the batch it was run in.
"""

from __future__ import annotations

import sys

import numpy as np

__all__ = ["BatchRNG", "spawn_streams"]


def spawn_streams(seed, *keys: int) -> np.random.SeedSequence:
    """SeedSequence for ``(seed, *keys)``: independent for every distinct key tuple."""
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(seed.entropy, spawn_key=tuple(seed.spawn_key) + tuple(keys))
    return np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in keys))


class _Buffer:
    """Pre-drawn numbers per run, served in order. When they run out, every generator draws
    ``max(chunk, count)`` more (the one loop over runs). Normals and uniforms share a run's
    generator, so how many numbers a refill draws is part of the stream's definition."""

    def __init__(self, gens, draw, chunk):
        self._gens, self._draw, self._chunk = gens, draw, int(chunk)
        self._buf = np.empty((len(gens), 0))
        self._pos = self._end = 0

    def take(self, count: int) -> np.ndarray:
        buf, pos = self._buf, self._pos
        if pos + count > self._end:
            left = self._end - pos
            need = max(self._chunk, count)
            # Refill in place when no earlier draw (a view of the buffer) is still referenced:
            # a fresh R × chunk buffer costs page faults on every refill (≈ 10% of a PF step).
            if left + need <= buf.shape[1] and sys.getrefcount(buf) <= 3:
                buf[:, :left] = buf[:, pos:self._end].copy()
            else:
                fresh = np.empty((len(self._gens), left + need + count))   # room for the next leftover
                fresh[:, :left] = buf[:, pos:self._end]
                buf = self._buf = fresh
            for r, g in enumerate(self._gens):          # the one loop over runs: once per chunk
                self._draw(g, buf[r, left:left + need])
            pos, self._end = 0, left + need
        self._pos = pos + count
        return buf[:, pos:pos + count]


class BatchRNG:
    """R independent generators that serve vectorized draws of shape ``(R, *shape)``.

    Parameters
    ----------
    seeds : sequence of SeedSequence or int
        One seed per run.
    chunk : int
        How many numbers each run pre-draws at a time (per kind: normal, uniform).
    """

    def __init__(self, seeds, chunk: int = 1 << 15):
        seeds = list(seeds)
        if not seeds:
            raise ValueError("seeds: need at least one seed (one per run), got none")
        self.generators = [np.random.default_rng(s) for s in seeds]
        self._normal = _Buffer(self.generators, lambda g, out: g.standard_normal(out=out), chunk)
        self._uniform = _Buffer(self.generators, lambda g, out: g.random(out=out), chunk)

    @property
    def runs(self) -> int:
        return len(self.generators)

    def subset(self, runs) -> "BatchRNG":
        """A BatchRNG over the generators of some runs (a boolean mask or indices), drawing from
        them directly (small buffers): what a run draws depends on its own generator only, so a
        batch still equals its single runs."""
        idx = np.flatnonzero(runs) if np.asarray(runs).dtype == bool else np.asarray(runs, int)
        sub = BatchRNG.__new__(BatchRNG)
        sub.generators = [self.generators[i] for i in idx]
        sub._normal = _Buffer(sub.generators, lambda g, out: g.standard_normal(out=out), 1)
        sub._uniform = _Buffer(sub.generators, lambda g, out: g.random(out=out), 1)
        return sub

    def standard_normal(self, shape=()) -> np.ndarray:
        shape = tuple(np.atleast_1d(shape)) if np.ndim(shape) else ((shape,) if shape != () else ())
        count = int(np.prod(shape, dtype=int))
        return self._normal.take(count).reshape((self.runs,) + shape)

    def random(self, shape=()) -> np.ndarray:
        """Uniform draws on [0, 1)."""
        shape = tuple(np.atleast_1d(shape)) if np.ndim(shape) else ((shape,) if shape != () else ())
        count = int(np.prod(shape, dtype=int))
        return self._uniform.take(count).reshape((self.runs,) + shape)
