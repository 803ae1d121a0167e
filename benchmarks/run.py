"""Speed benchmarks (``make bench``): per run-step time of every filter, single and batched,
against baselines measured in the same run (FilterPy's EKF and UKF, a hand-written NumPy PF).

Times are medians over repeats, in µs per run-step (one filter step of one Monte Carlo run);
ratios are against the baselines of *this* run, since the machine is shared and noisy. No
assertion is made: this is a measurement, not a test.

    python benchmarks/run.py [--quick] [--filters ekf,ukf] [--batch 120] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import paperkit as pk
from paperkit.filters import FILTERS, filter_class

K = pk.PAPER["steps"]


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def filterpy_ekf(model, sim):
    from filterpy.kalman import ExtendedKalmanFilter
    H = model.H

    def resid(a, b):
        d = a - b
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        return d

    def run():
        ekf = ExtendedKalmanFilter(dim_x=6, dim_z=3)
        ekf.x = model.x0(sim.y[0, 0]).copy(); ekf.P = model.P0.copy(); ekf.Q = model.Q; ekf.R = model.R
        for k in range(1, K):
            ekf.F = model.F(ekf.x, sim.u[k - 1])
            ekf.x = model.f(ekf.x, sim.u[k - 1])
            ekf.P = ekf.F @ ekf.P @ ekf.F.T + ekf.Q
            ekf.update(sim.y[0, k], HJacobian=lambda x: H, Hx=lambda x: H @ x, residual=resid)
    return run


def filterpy_ukf(model, sim):
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    def resid(a, b):
        d = a - b
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        return d

    def run():
        pts = MerweScaledSigmaPoints(6, alpha=1.0, beta=2.0, kappa=0.0)
        ukf = UnscentedKalmanFilter(dim_x=6, dim_z=3, dt=model.T, hx=lambda x: x[:3],
                                    fx=lambda x, dt, u: model.f(x, u), points=pts, residual_z=resid)
        ukf.x = model.x0(sim.y[0, 0]).copy(); ukf.P = model.P0.copy(); ukf.Q = model.Q; ukf.R = model.R
        for k in range(1, K):
            ukf.predict(u=sim.u[k - 1])
            ukf.update(sim.y[0, k])
    return run


def numpy_pf(model, sim, N=600, seed=0):
    """A plain single-run SIR particle filter in NumPy (the kind of code a user would write)."""
    rng = np.random.default_rng(seed)
    Lq = np.linalg.cholesky(model.Q)
    Rinv = np.linalg.inv(model.R)

    def run():
        x = model.x0(sim.y[0, 0]) + rng.standard_normal((N, 6)) @ np.linalg.cholesky(model.P0).T
        for k in range(1, K):
            x = model.f(x, sim.u[k - 1]) + rng.standard_normal((N, 6)) @ Lq.T
            d = sim.y[0, k] - x[:, :3]
            d[:, 2] = (d[:, 2] + np.pi) % (2 * np.pi) - np.pi
            ll = -0.5 * np.einsum("ni,ij,nj->n", d, Rinv, d)
            w = np.exp(ll - ll.max()); w /= w.sum()
            idx = np.searchsorted(np.cumsum(w), (rng.random() + np.arange(N)) / N)
            x = x[np.minimum(idx, N - 1)]
    return run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and a smaller batch for the slow filters")
    ap.add_argument("--filters", default=",".join(FILTERS))
    ap.add_argument("--batch", type=int, default=120)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    names = [n for n in args.filters.split(",") if n]
    for n in names:
        if n not in FILTERS:
            ap.error(f"--filters: unknown filter {n!r}; expected names from {', '.join(FILTERS)}")
    if args.batch < 1:
        ap.error("--batch: expected an integer >= 1")

    model = pk.omni_robot()
    sim = pk.simulate(model, 2, runs=args.batch, seed=0)
    rep = 3 if args.quick else 7
    rows = []
    print(f"paperkit benchmark — {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"numpy {np.__version__}; K = {K} steps, trajectory 2; median of {rep} repeats (µs per run-step)\n")

    base = {}
    for label, make in (("filterpy-ekf", filterpy_ekf), ("filterpy-ukf", filterpy_ukf), ("numpy-pf600", numpy_pf)):
        t = _median_time(make(model, sim), max(1, rep // 2 if label != "filterpy-ekf" else rep))
        base[label] = 1e6 * t / (K - 1)
        print(f"  baseline {label:14s} {base[label]:9.1f} µs/step (single run)")
    print()

    header = f"{'filter':10s} {'IF':3s} {'R=1 µs':>9s} {'R=%d µs' % args.batch:>11s}   vs FilterPy EKF (R=1, R=%d)" % args.batch
    print(header)
    for name in names:
        try:
            filter_class(name)
        except (ImportError, AttributeError) as exc:
            print(f"{name:10s}  not available ({exc})")
            continue
        slow = name in ("pf", "sppf", "gmsppf")
        for gate in (False, True):
            flt = pk.make_filter(name, model, gate=gate)
            R_big = args.batch if not (slow and args.quick) else max(1, args.batch // 6)
            r1 = _median_time(lambda: flt.run(sim.y[:1], sim.u, horizons=()), 2 if slow else rep)
            rb = _median_time(lambda: flt.run(sim.y[:R_big], sim.u, horizons=()), 1 if slow else max(2, rep // 2))
            us1 = 1e6 * r1 / (K - 1)
            usb = 1e6 * rb / ((K - 1) * R_big)
            rows.append({"filter": name, "gate": gate, "R1_us": us1, "Rbatch": R_big, "Rbatch_us": usb,
                         "speedup_vs_filterpy_ekf_R1": base["filterpy-ekf"] / us1,
                         "speedup_vs_filterpy_ekf_batch": base["filterpy-ekf"] / usb})
            print(f"{name:10s} {'yes' if gate else 'no':3s} {us1:9.1f} {usb:11.2f}   "
                  f"{base['filterpy-ekf'] / us1:6.1f}x {base['filterpy-ekf'] / usb:8.1f}x")
    by = {(r["filter"], r["gate"]): r for r in rows}
    print()
    if ("ekf", False) in by:
        e = by[("ekf", False)]
        print(f"EKF single run vs FilterPy EKF: {base['filterpy-ekf'] / e['R1_us']:.1f}x faster; "
              f"batched {e['Rbatch_us']:.2f} µs/run-step (goal ≤ 1)")
        if ("ekf", True) in by:
            g = by[("ekf", True)]
            print(f"IF overhead on the EKF: single run {100 * (g['R1_us'] / e['R1_us'] - 1):+.1f}%, "
                  f"batched {100 * (g['Rbatch_us'] / e['Rbatch_us'] - 1):+.1f}%")
    if ("ukf", False) in by:
        u = by[("ukf", False)]
        print(f"UKF single run vs FilterPy UKF: {base['filterpy-ukf'] / u['R1_us']:.1f}x faster; "
              f"batched {u['Rbatch_us']:.2f} µs/run-step (goal ≤ 2.5)")
    if ("pf", False) in by:
        p = by[("pf", False)]
        print(f"PF-600 batched {p['Rbatch_us']:.1f} µs/run-step (goal ≤ 60) vs hand-written NumPy PF "
              f"{base['numpy-pf600']:.0f} µs/step: {base['numpy-pf600'] / p['Rbatch_us']:.1f}x")
        if ("ekf", True) in by:
            print(f"PF / EKF-with-IF per run-step (batched): {p['Rbatch_us'] / by[('ekf', True)]['Rbatch_us']:.1f}")
    for n in ("sppf", "gmsppf"):
        if (n, False) in by and ("ekf", False) in by:
            print(f"{n.upper()} / EKF per run-step (batched): {by[(n, False)]['Rbatch_us'] / by[('ekf', False)]['Rbatch_us']:.0f}")
    if args.json:
        args.json.write_text(json.dumps({"baselines_us": base, "rows": rows, "K": K,
                                         "machine": platform.platform()}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
