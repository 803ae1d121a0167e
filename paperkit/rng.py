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

import copy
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
        self._serve([np.random.default_rng(s) for s in seeds], chunk)

    @classmethod
    def _over(cls, generators, chunk: int) -> "BatchRNG":
        """A BatchRNG over these generators (empty buffers refilled by ``chunk``)."""
        rng = cls.__new__(cls)
        rng._serve(generators, chunk)
        return rng

    def _serve(self, generators, chunk: int) -> None:
        self.generators = generators
        self._normal = _Buffer(generators, lambda g, out: g.standard_normal(out=out), chunk)
        self._uniform = _Buffer(generators, lambda g, out: g.random(out=out), chunk)

    @property
    def runs(self) -> int:
        return len(self.generators)

    def subset(self, runs) -> "BatchRNG":
        """A BatchRNG over the generators of some runs (a boolean mask or indices), drawing from
        them directly (small buffers): what a run draws depends on its own generator only, so a
        batch still equals its single runs."""
        idx = np.flatnonzero(runs) if np.asarray(runs).dtype == bool else np.asarray(runs, int)
        return BatchRNG._over([self.generators[i] for i in idx], 1)

    def split(self, blocks) -> list:
        """One BatchRNG per block ``(a, b)`` of runs (contiguous, in order, covering every run), for
        blocks run apart (:func:`paperkit.filters.threads.run_in_threads`): each holds its runs'
        generators' copies and a copy of their buffered numbers, with this chunk, so its runs draw
        what they would draw here, and this one is untouched until :meth:`join` takes their
        generators' states and buffers back (a block that fails leaves it as it was)."""
        blocks = [(int(a), int(b)) for a, b in blocks]
        if (not blocks or [a for a, _ in blocks] != [0] + [b for _, b in blocks[:-1]]
                or blocks[-1][1] != self.runs or any(b <= a for a, b in blocks)):
            raise ValueError(f"blocks: expected contiguous non-empty (a, b) covering runs 0 … {self.runs - 1}, "
                             f"got {blocks}")
        parts = []
        for a, b in blocks:
            sub = BatchRNG._over([copy.deepcopy(g) for g in self.generators[a:b]], self._normal._chunk)
            for kind in ("_normal", "_uniform"):
                mine, buf = getattr(self, kind), getattr(sub, kind)
                buf._buf = mine._buf[a:b, mine._pos:mine._end].copy()
                buf._pos, buf._end = 0, buf._buf.shape[1]
            parts.append(sub)
        return parts

    def join(self, parts) -> None:
        """Continue from the BatchRNGs of :meth:`split` after their runs drew: their generators' states
        and unserved numbers become this one's (every block served as many of each kind, as runs in
        lockstep do)."""
        if sum(p.runs for p in parts) != self.runs:
            raise ValueError(f"parts: expected the BatchRNGs of split() on these {self.runs} runs, got "
                             f"{sum(p.runs for p in parts)} runs")
        for kind in ("_normal", "_uniform"):
            left = [getattr(p, kind)._buf[:, getattr(p, kind)._pos:getattr(p, kind)._end] for p in parts]
            if len({a.shape[1] for a in left}) > 1:
                raise RuntimeError(f"BatchRNG.join: the blocks left {[a.shape[1] for a in left]} unserved "
                                   f"{kind[1:]} numbers: their runs did not draw in lockstep")
            mine = getattr(self, kind)
            mine._buf = np.concatenate(left, axis=0)
            mine._pos, mine._end = 0, mine._buf.shape[1]
        for g, done in zip(self.generators, (g for p in parts for g in p.generators)):
            g.bit_generator.state = done.bit_generator.state

    def standard_normal(self, shape=()) -> np.ndarray:
        shape = tuple(np.atleast_1d(shape)) if np.ndim(shape) else ((shape,) if shape != () else ())
        count = int(np.prod(shape, dtype=int))
        return self._normal.take(count).reshape((self.runs,) + shape)

    def random(self, shape=()) -> np.ndarray:
        """Uniform draws on [0, 1)."""
        shape = tuple(np.atleast_1d(shape)) if np.ndim(shape) else ((shape,) if shape != () else ())
        count = int(np.prod(shape, dtype=int))
        return self._uniform.take(count).reshape((self.runs,) + shape)

    def export_pcg64(self):
        """The streams' state for a compiled kernel that draws them itself
        (:mod:`paperkit.filters.compiled_random`): ``(states, normals, uniforms, chunk)`` with the
        generators' PCG64 states (runs, 4) uint64 as (state_hi, state_lo, inc_hi, inc_lo), the
        buffered normals and uniforms not yet served (runs, ·) and the refill size; None unless
        every generator runs on PCG64. :meth:`import_pcg64` takes the kernel's result back."""
        if not all(type(g.bit_generator) is np.random.PCG64 for g in self.generators):
            return None
        mask = (1 << 64) - 1
        st = np.empty((self.runs, 4), np.uint64)
        for r, g in enumerate(self.generators):
            s = g.bit_generator.state["state"]
            st[r] = (s["state"] >> 64, s["state"] & mask, s["inc"] >> 64, s["inc"] & mask)
        n, u = self._normal, self._uniform
        assert n._chunk == u._chunk
        # C-contiguous (a view when it is one: one run, or nothing served yet): numba compiles a kernel
        # once more for every other layout; the kernels only read them
        return (st, np.ascontiguousarray(n._buf[:, n._pos:n._end]), np.ascontiguousarray(u._buf[:, u._pos:u._end]),
                n._chunk)

    def import_pcg64(self, states, normals, uniforms):
        """Continue from a kernel's :meth:`export_pcg64` result: the generators' states (runs, 4) and the
        buffered numbers not yet served (runs, ·) of each kind."""
        for r, g in enumerate(self.generators):
            s = g.bit_generator.state
            s["state"]["state"] = (int(states[r, 0]) << 64) | int(states[r, 1])
            g.bit_generator.state = s
        for b, left in ((self._normal, normals), (self._uniform, uniforms)):
            b._buf, b._pos, b._end = np.ascontiguousarray(left, dtype=float), 0, left.shape[1]

    def draws(self, plan):
        """The numbers of a sequence of calls, served with a few buffer operations instead of one per call.

        ``plan`` lists the calls in order as ``(kind, count)``: kind 0 is ``standard_normal`` of
        ``count`` numbers, kind 1 is ``random``. Returns ``((normals, i), (uniforms, j))``: the
        normals of the kind-0 calls, concatenated in order, are ``normals[:, i:i + total]`` (total:
        their count), likewise the uniforms. Every refill happens at the call that makes it, so both
        kinds keep their interleaving on each run's generator and the generators and buffers end as
        the calls would leave them. The arrays may be the buffers themselves: use them before the
        next draw and drop them (a buffer still referenced makes its next refill allocate anew).
        """
        bufs = (self._normal, self._uniform)
        total = [0, 0]
        for kind, count in plan:
            total[kind] += int(count)
        out = [None, None]           # per kind: the (runs, total) array once the draws span a refill
        at = [0, 0]                  # draws copied into out
        first = [None, None]         # the first part served, (buffer, start, count), not yet copied
        pending = [0, 0]             # draws that fit in the buffer, not yet taken

        def take(kind, count):
            if not count:
                return
            if first[kind] is not None:      # a second part: copy the first out before a refill
                arr, start, c = first[kind]
                out[kind] = np.empty((self.runs, total[kind]))
                out[kind][:, :c] = arr[:, start:start + c]
                at[kind], first[kind] = c, None
            b = bufs[kind]
            b.take(count)
            start = b._pos - count           # the served numbers are b._buf[:, start:b._pos]
            if out[kind] is None:
                first[kind] = (b._buf, start, count)
            else:
                out[kind][:, at[kind]:at[kind] + count] = b._buf[:, start:start + count]
                at[kind] += count

        for kind, count in plan:
            b = bufs[kind]
            if b._pos + pending[kind] + count <= b._end:      # served from the buffer, no refill
                pending[kind] += int(count)
            else:                                             # this call refills: first what fits
                take(kind, pending[kind])
                pending[kind] = 0
                take(kind, int(count))
        result = []
        for kind in (0, 1):
            take(kind, pending[kind])
            if out[kind] is not None:
                result.append((out[kind], 0))
            elif first[kind] is not None:
                result.append(first[kind][:2])
            else:
                result.append((np.empty((self.runs, 0)), 0))
        return tuple(result)
