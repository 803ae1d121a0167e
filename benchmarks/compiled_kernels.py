"""Per run-step time of the compiled kernels against the NumPy filters, in one run (not a test).

For each filter, single runs (R=1) and batches (R=120), without and with h-frame predictions, K
steps of trajectory 2: the median over repeats of the wall-clock time and of the process's CPU time
(the machine is shared: a process waiting for a core inflates the wall time, not the CPU time),
with the plain single-run NumPy PF of ``benchmarks/run.py`` as the baseline measured in this run,
every run on one thread (``benchmarks/run.py`` also times a batch on every core).
For the PF it also times the random numbers alone: the kernel's own draws (the same stream through
:mod:`paperkit.filters.compiled_random`) and NumPy's (:meth:`BatchRNG.draws`).

    python benchmarks/compiled_kernels.py [--filters pf,cdkf] [--repeats 5] [--pf-batch-repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import run as bench  # noqa: E402  (the baselines)

import paperkit as pk  # noqa: E402
from paperkit.filters import compiled_particle as cp  # noqa: E402
from paperkit.filters import filter_class, threads  # noqa: E402
from paperkit.rng import BatchRNG, spawn_streams  # noqa: E402

K = bench.K


def _timed(fn, repeats):
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu)


def _rng(R, seed=0):
    return BatchRNG([spawn_streams(seed, 1, r) for r in range(R)])


def pf_rng_only(R, horizons, generate):
    """The PF's random numbers for R runs, K steps, alone: drawn as the kernel draws them, or by NumPy."""
    import numba
    from paperkit.filters import compiled_random as cr
    N, n, H = 600, 6, max(horizons) if horizons else 0

    @numba.njit
    def draws(st, nleft, uleft, chunk, K, H):
        R = st.shape[0]
        nbuf = np.empty(max(nleft.shape[1], N * n - 1 + max(chunk, N * n)))
        ubuf = np.empty(max(uleft.shape[1], N - 1 + max(chunk, N)))
        tot = 0.0
        for r in range(R):
            npos, nend, upos, uend = 0, nleft.shape[1], 0, uleft.shape[1]
            nbuf[:nend] = nleft[r]
            ubuf[:uend] = uleft[r]
            for k in range(K):
                o, npos, nend = cr.take(nbuf, npos, nend, N * n, chunk, st[r], True)
                tot += nbuf[o]
                if k:
                    o, upos, uend = cr.take(ubuf, upos, uend, N, chunk, st[r], False)
                    tot += ubuf[o]
                for _ in range(min(k + H, K - 1) - k):
                    o, npos, nend = cr.take(nbuf, npos, nend, N * n, chunk, st[r], True)
                    tot += nbuf[o]
        return tot

    def run():
        rng = _rng(R)
        if generate:
            st, nleft, uleft, chunk = rng.export_pcg64()
            draws(st, nleft, uleft, chunk, K, H)
        else:
            block = max(1, cp.BLOCK_DRAWS // (R * (N * n * (1 + H) + N)))
            for k0 in range(0, K, block):
                served = rng.draws(cp.plan(k0, min(K, k0 + block), N, n, K, H, True, "residual"))
                del served
    if generate:
        st, nleft, uleft, chunk = _rng(1).export_pcg64()
        draws(st, nleft, uleft, chunk, 3, H)
    return run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--filters", default="pf,cdkf,srcdkf,dd1,dd2")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--pf-batch-repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, default=120)
    args = ap.parse_args(argv)
    threads.set_threads(1)        # per core: both backends on one thread (paperkit's default is every core)
    model = pk.omni_robot()
    sim = pk.simulate(model, 2, runs=args.batch, seed=0)
    steps = K - 1
    print(f"K = {K}; medians of {args.repeats} repeats ({args.pf_batch_repeats} for the PF at R={args.batch}); "
          "us per run-step, wall / CPU\n")
    base_w, base_c = _timed(bench.numpy_pf(model, sim), args.repeats)
    print(f"baseline numpy-pf600 (single run): {1e6 * base_w / steps:8.1f} / {1e6 * base_c / steps:8.1f}\n")
    print(f"{'filter':8s} {'R':>4s} {'horizons':9s} {'numpy':>19s} {'numba':>17s} {'speed-up (CPU)':>15s}")
    for name in args.filters.split(","):
        cls = filter_class(name)
        for R in (1, args.batch):
            for hz in ((), (1, 4, 8)):
                rep = args.pf_batch_repeats if (cls.uses_rng and R > 1) else args.repeats
                row = {}
                for backend in ("numpy", "numba"):
                    flt = pk.make_filter(name, model, backend=backend)
                    flt.run(sim.y[:1, :20], sim.u[:20], horizons=(1,), rng=_rng(1) if cls.uses_rng else None)
                    row[backend] = _timed(lambda: flt.run(sim.y[:R], sim.u, horizons=hz,
                                                          rng=_rng(R) if cls.uses_rng else None), rep)
                (nw, nc), (cw, cc) = row["numpy"], row["numba"]
                f = 1e6 / (steps * R)
                vs_base = (f"   (vs numpy-pf600: {base_c / steps / (cc / (steps * R)):.2f}x)"
                           if cls.uses_rng and R > 1 and not hz else "")
                print(f"{name:8s} {R:4d} {str(hz or '()'):9s} {nw * f:9.1f} / {nc * f:7.1f} {cw * f:7.2f} / "
                      f"{cc * f:7.2f} {nc / cc:10.1f}x" + vs_base)
        if cls.uses_rng:
            for hz in ((), (1, 4, 8)):
                for generate in (True, False):
                    R = args.batch
                    w, c = _timed(pf_rng_only(R, hz, generate), args.pf_batch_repeats)
                    print(f"  PF random numbers alone, R={R}, horizons={hz or '()'}, "
                          f"{'kernel draws' if generate else 'NumPy draws (BatchRNG.draws)'}: "
                          f"{1e6 * w / (steps * R):.1f} / {1e6 * c / (steps * R):.1f}")
    base_w2, base_c2 = _timed(bench.numpy_pf(model, sim), args.repeats)
    print(f"\nbaseline numpy-pf600 again: {1e6 * base_w2 / steps:8.1f} / {1e6 * base_c2 / steps:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
