"""Speed benchmarks (``make bench``): per run-step time of every filter, single and batched,
against baselines measured in the same run (FilterPy's EKF and UKF, a hand-written NumPy PF).

Times are medians over repeats of the process's CPU time, in µs per run-step (one filter step of one Monte Carlo run);
ratios are against the baselines of *this* run, since the machine is shared and noisy. Every goal (the EKF
and UKF against FilterPy, PF-600 against a plain NumPy PF, SPPF and GMSPPF against their NumPy
implementations) is a ratio of interleaved pairs, with a 95% interval (:func:`paired_times`). The goals are
judged per core. A compiled batch also runs on every core (its runs in blocks, one per thread:
paperkit's default for a call on many runs), timed by the wall clock against the baselines' wall time
on their one core, and printed beside. No assertion is made: this is a measurement, not a test.

    python benchmarks/run.py [--quick] [--filters ekf,ukf] [--batch 120] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import paperkit as pk
from paperkit.filters import FILTERS, filter_class, threads
from paperkit.study import tc_ratio_ci

K = pk.PAPER["steps"]
#: the SPPF's and GMSPPF's compiled-vs-NumPy goal ("vs today's implementation") is timed in PAIRS
#: interleaved pairs (NumPy, then compiled) on the batch's first SEGMENT frames: a NumPy GMSPPF batch of
#: 120 runs over all 601 frames takes 40 s, so it was timed once, and that one time moved its ratio
#: between 4.7x and 6.3x from run to run (a NumPy baseline of 515-683 µs a run-step); per run-step, the
#: first 120 steps cost what the whole trajectory does (the compiled GMSPPF's 116 µs against 115, once)
PAIRED = ("sppf", "gmsppf")
SEGMENT = 121
PAIRS = 5
#: the goals against FilterPy pair one FilterPy run with our single runs repeated to at least SINGLE_S
#: seconds (PAIRS + 2 pairs): timed as two medians minutes apart, one slow window moved the EKF's
#: single-run ratio from 120x to 43x
SINGLE_S = 0.005


def _median_time(fn, repeats: int, wall: bool = False):
    """Median CPU time of the process over ``repeats`` calls: a run on one thread, so on a shared
    machine this leaves out the waits for a core that wall time would add. ``wall``: (CPU, wall)
    medians, for a run on several threads (whose CPU time adds up its threads')."""
    cpu, clock = [], []
    for _ in range(repeats):
        t0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - t0)
        clock.append(time.perf_counter() - w0)
    return (statistics.median(cpu), statistics.median(clock)) if wall else statistics.median(cpu)


def paired_times(slow, fast, pairs: int) -> dict:
    """CPU and wall seconds of ``pairs`` calls of each of two functions, interleaved: each pair times
    ``slow`` and then ``fast``, so that a change of the machine's load between pairs falls on both
    (their ratio: :func:`paperkit.study.tc_ratio_ci`, paired). On one thread."""
    out = {k: np.empty(pairs) for k in ("slow", "fast", "slow_wall", "fast_wall")}
    threads.set_threads(1)
    for i in range(pairs):
        for key, fn in (("slow", slow), ("fast", fast)):
            t0, w0 = time.process_time(), time.perf_counter()
            fn()
            out[key][i], out[key + "_wall"][i] = time.process_time() - t0, time.perf_counter() - w0
    threads.set_threads(None)
    return out


def paired_goal(paired: dict, target: float) -> dict:
    """A goal's ratio from ``paired`` = {"slow": the baseline's µs, "fast": ours}, one each per pair of
    :func:`paired_times`: the geometric mean of the pairs' ratios with its 95% interval
    (:func:`paperkit.study.tc_ratio_ci`), "met" when the ratio reaches ``target``, "met_95" (met beyond
    the timing noise) when the interval's lower end does."""
    r, lo, hi = tc_ratio_ci(paired["slow"], paired["fast"])
    return {"ratio": r, "ratio_ci": [lo, hi], "met": r >= target, "met_95": lo >= target,
            "pairs": int(np.size(paired["slow"])),
            "pairs_us": {"baseline": np.asarray(paired["slow"]).tolist(), "ours": np.asarray(paired["fast"]).tolist()}}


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


def tracker_latency(model, sim, robots=(1, 5, 10), frames=200, repeats=3) -> list[dict]:
    """Per-frame pk.Tracker.update time (median over frames, best of repeats) for EKF + IF, UKF + IF and
    the PF-600, for 1, 5 and 10 robots, against the 33.3 ms frame and FilterPy's EKF stepped once per robot."""
    from filterpy.kalman import ExtendedKalmanFilter
    H = model.H
    rows = []

    def resid(a, b):
        d = a - b
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        return d

    for R in robots:
        y = np.repeat(sim.y[:1], R, axis=0) if sim.runs < R else sim.y[:R]
        u = np.broadcast_to(sim.u, (R,) + sim.u.shape)
        for name, gate in (("ekf", True), ("ukf", True), ("pf", False)):
            best = np.inf
            for _ in range(repeats):
                trk = pk.Tracker(name, model, robots=R, gate=gate, horizons=(4,))
                trk.update(y[:, 0])
                ts = []
                for k in range(1, frames):
                    t0 = time.perf_counter()
                    trk.update(y[:, k], u[:, k - 1])
                    ts.append(time.perf_counter() - t0)
                best = min(best, statistics.median(ts))
            rows.append({"tracker": f"{name}{'+IF' if gate else ''}", "robots": R, "ms_per_frame": 1e3 * best,
                         "frame_budget_share": 1e3 * best / (1000 / 30)})
        ekfs = []
        for r in range(R):
            e = ExtendedKalmanFilter(dim_x=6, dim_z=3)
            e.x = model.x0(y[r, 0]).copy(); e.P = model.P0.copy(); e.Q = model.Q; e.R = model.R
            ekfs.append(e)
        ts = []
        for k in range(1, frames):
            t0 = time.perf_counter()
            for r, e in enumerate(ekfs):
                e.F = model.F(e.x, u[r, k - 1]); e.x = model.f(e.x, u[r, k - 1]); e.P = e.F @ e.P @ e.F.T + e.Q
                e.update(y[r, k], HJacobian=lambda x: H, Hx=lambda x: H @ x, residual=resid)
            ts.append(time.perf_counter() - t0)
        rows.append({"tracker": "filterpy-ekf (one per robot)", "robots": R, "ms_per_frame": 1e3 * statistics.median(ts),
                     "frame_budget_share": 1e3 * statistics.median(ts) / (1000 / 30)})
    return rows


def _versions() -> dict:
    import importlib.metadata as md
    out = {"python": platform.python_version()}
    for pkg in ("numpy", "scipy", "numba", "filterpy"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def _study_wall(profile: str) -> float:
    """Wall time of the whole study (cells and Tc) from an empty cache."""
    import tempfile
    from paperkit import study
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        study.run_study(study.settings_for(profile), cache=Path(tmp), progress=True)
        return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, and the particle filters on a batch of a sixth (both backends)")
    ap.add_argument("--filters", default=",".join(FILTERS))
    ap.add_argument("--batch", type=int, default=120)
    ap.add_argument("--study", action="store_true", help="also time the whole paper-profile study from an empty cache")
    ap.add_argument("--json", type=Path, default=Path(__file__).with_name("latest.json"),
                    help="where to write the results (default benchmarks/latest.json)")
    args = ap.parse_args(argv)
    names = [n for n in args.filters.split(",") if n]
    for n in names:
        if n not in pk.REGISTRY:
            ap.error(f"--filters: unknown filter {n!r}; expected names from {', '.join(pk.REGISTRY)}")
    if args.batch < 1:
        ap.error("--batch: expected an integer >= 1")

    model = pk.omni_robot()
    sim = pk.simulate(model, 2, runs=args.batch, seed=0)
    rep = 3 if args.quick else 7
    rows = []
    print(f"paperkit benchmark — {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"numpy {np.__version__}; K = {K} steps, trajectory 2; median of {rep} repeats (µs per run-step)\n")

    base, base_wall = {}, {}
    for label, make in (("filterpy-ekf", filterpy_ekf), ("filterpy-ukf", filterpy_ukf), ("numpy-pf600", numpy_pf)):
        # every baseline on the full repeats: a single run of each takes 0.05-0.2 s, and a ratio's noise is
        # its baseline's as much as ours (times taken once moved by 15-25% between runs on this machine)
        t, w = _median_time(make(model, sim), rep, wall=True)
        base[label], base_wall[label] = 1e6 * t / (K - 1), 1e6 * w / (K - 1)
        print(f"  baseline {label:14s} {base[label]:9.1f} µs/step (single run; wall {base_wall[label]:.1f})")
    print()

    T = threads.threads()
    pairs = {}
    built = {}

    def warmed(name, gate=False, backend="numba"):
        """The filter of a row or a goal, built and warmed up once (a kernel's first call loads it from
        numba's cache); ValueError where the configuration has no kernel."""
        if (name, gate, backend) not in built:
            flt = pk.make_filter(name, model, gate=gate, backend=backend)
            flt.run(sim.y[:1, :20], sim.u[:20], horizons=())
            built[name, gate, backend] = flt
        return built[name, gate, backend]

    print(f"{'filter':8s} {'IF':3s} {'backend':7s} {'R=1 µs':>9s} {'R=%d µs' % args.batch:>11s} "
          f"{'R=%d, %d threads, wall µs' % (args.batch, T):>26s}")
    for name in names:
        cls = filter_class(name)
        slow = cls.family == "particle"
        for gate in (False, True):
            for backend in ("numpy", "numba"):
                try:
                    flt = warmed(name, gate, backend)
                except ValueError:           # no kernel for this configuration: NumPy's row only
                    continue
                # --quick: the particle filters' batch smaller on BOTH backends, so that their ratio compares
                # like with like (NumPy's cost per run-step falls as the batch grows: the SPPF's 227 µs at
                # R = 20 against 181 at R = 120 in one run)
                R_big = args.batch if not (slow and args.quick) else max(1, args.batch // 6)
                r1 = _median_time(lambda: flt.run(sim.y[:1], sim.u, horizons=()), 2 if slow and backend == "numpy" else rep)
                note = "" if R_big == args.batch else f"  (R={R_big})"
                try:
                    fast = warmed(name, gate) if backend == "numpy" and name in PAIRED else None
                except ValueError:           # no kernel here: the NumPy batch timed alone, no goal
                    fast = None
                if fast is not None:
                    # the batch timed in pairs with the compiled filter, on the first SEGMENT frames
                    y, u = sim.y[:R_big, :SEGMENT], sim.u[:SEGMENT]
                    pt = paired_times(lambda: flt.run(y, u, horizons=()), lambda: fast.run(y, u, horizons=()),  # noqa: B023
                                      max(3, PAIRS - 2) if args.quick else PAIRS)
                    steps = SEGMENT - 1
                    pairs[name, gate] = {k: 1e6 * pt[k] / (steps * R_big) for k in ("slow", "fast")}
                    rb, rb_wall, rbw = np.median(pt["slow"]), np.median(pt["slow_wall"]), None
                    note += f"  (first {SEGMENT} frames, {pt['slow'].size} pairs with numba)"
                else:
                    batch = lambda: flt.run(sim.y[:R_big], sim.u, horizons=())  # noqa: E731
                    rb_rep = 1 if slow and backend == "numpy" else max(2, rep // 2)
                    threads.set_threads(1)                    # one core: CPU time per run-step
                    rb, rb_wall = _median_time(batch, rb_rep, wall=True)
                    threads.set_threads(None)                 # every core (a NumPy filter runs on one either way)
                    rbw = _median_time(batch, rb_rep, wall=True)[1] if backend == "numba" and T > 1 else None
                    steps = K - 1
                us1, usb = 1e6 * r1 / (K - 1), 1e6 * rb / (steps * R_big)
                usw = None if rbw is None else 1e6 * rbw / (steps * R_big)
                rows.append({"filter": name, "gate": gate, "backend": backend, "R1_us": us1, "Rbatch": R_big,
                             "Rbatch_steps": steps, "Rbatch_us": usb,
                             "Rbatch_wall_1thread_us": 1e6 * rb_wall / (steps * R_big),
                             "threads": T if usw is not None else 1, "Rbatch_wall_us": usw})
                print(f"{name:8s} {'yes' if gate else 'no':3s} {backend:7s} {us1:9.2f} {usb:11.3f} "
                      f"{'' if usw is None else f'{usw:26.3f}'}" + note)
    by = {(r["filter"], r["gate"], r["backend"]): r for r in rows}

    def best(name, gate=False):
        return by.get((name, gate, "numba")) or by.get((name, gate, "numpy"))

    goals = []

    def goal(what, paired, target, threaded=None):
        """A goal from ``paired`` = {"slow": the baseline's µs, "fast": ours} per pair of
        :func:`paired_times` (:func:`paired_goal`; ours_us and baseline_us their medians), judged per core
        (ours and the baseline each on one core, CPU time): the implementations compared, not the
        machine's cores. ``threaded``: (our wall µs on every core, the baseline's wall µs, on its one core)
        for a batch, or None: what a call on many runs gives, beside it."""
        row = {"what": what, "ours_us": float(np.median(paired["fast"])), "baseline_us": float(np.median(paired["slow"])),
               "goal": target, **paired_goal(paired, target)}
        if threaded is not None and threaded[0] is not None:
            row.update(threads=T, ours_wall_us=threaded[0], baseline_wall_us=threaded[1],
                       ratio_all_cores=threaded[1] / threaded[0])
        goals.append(row)

    def wall(n, gate=False):
        return (by.get((n, gate, "numba")) or {}).get("Rbatch_wall_us")

    n_pairs = max(3, PAIRS - 2) if args.quick else PAIRS + 2

    def against(what, name, baseline, target, base_runs=1, batch=None, rounds=n_pairs, threaded=None):
        """A goal against single runs of ``baseline`` (``base_runs`` of them a pair), timed in ``rounds``
        interleaved pairs with ours: a batch of ``batch`` runs, or single runs repeated to SINGLE_S seconds (one of
        0.3 ms is too short to time alone); both per (run-)step, on our row's backend."""
        row = best(name)
        flt = warmed(name, False, row["backend"])
        if batch:
            runs = batch
            ours = lambda: flt.run(sim.y[:batch], sim.u, horizons=())  # noqa: E731
        else:
            runs = max(1, math.ceil(SINGLE_S / (1e-6 * row["R1_us"] * (K - 1))))
            ours = lambda: [flt.run(sim.y[:1], sim.u, horizons=()) for _ in range(runs)]  # noqa: E731
        pt = paired_times(lambda: [baseline() for _ in range(base_runs)], ours, rounds)
        goal(what, {"slow": 1e6 * pt["slow"] / (base_runs * (K - 1)), "fast": 1e6 * pt["fast"] / (runs * (K - 1))},
             target, threaded)

    if best("ekf"):
        fp_ekf = filterpy_ekf(model, sim)
        against("EKF, one run, per step, vs FilterPy's EKF", "ekf", fp_ekf, 10)
        against(f"EKF batched R={args.batch}, per run-step, vs the FilterPy step", "ekf", fp_ekf, 60, batch=args.batch,
                threaded=(wall("ekf"), base_wall["filterpy-ekf"]))
    if best("ukf"):
        against("UKF, one run, vs FilterPy's UKF", "ukf", filterpy_ukf(model, sim), 30)
    if best("pf"):
        # a pair: 5 of the baseline's runs of 0.1-0.2 s (one of them interrupted moves them less), then our
        # batch (the ratio of two medians measured minutes apart read 4.3x against a goal of 4x)
        R_pf = best("pf")["Rbatch"]
        against(f"PF-600 batched R={R_pf}, per run-step, vs a plain NumPy SIR PF", "pf", numpy_pf(model, sim), 4,
                base_runs=5, batch=R_pf, rounds=PAIRS + 2, threaded=(wall("pf"), base_wall["numpy-pf600"]))
    for n in PAIRED:
        for gate in (False, True):
            if (n, gate) in pairs and (n, gate, "numba") in by:
                goal(f"{n.upper()}{' + IF' if gate else ''} per run-step (batched), compiled vs NumPy", pairs[n, gate], 5,
                     (wall(n, gate), by[(n, gate, "numpy")]["Rbatch_wall_1thread_us"]))
    print("\ntracker latency (pk.Tracker.update per frame, median; 33.3 ms frame):")
    latency = tracker_latency(model, sim, frames=100 if args.quick else 300)
    for r in latency:
        print(f"  {r['tracker']:30s} {r['robots']:3d} robots {r['ms_per_frame']:8.3f} ms  "
              f"({100 * r['frame_budget_share']:.2f}% of the frame)")
    study_wall = _study_wall("paper") if args.study else None
    print("\ngoals (ratios against baselines of this run):")
    for g in goals:
        on = (f"; {g['ratio_all_cores']:.1f}x on {T} threads" if "threads" in g else "")
        ci = ""
        if "ratio_ci" in g:
            lo, hi = g["ratio_ci"]
            ci = f" [{lo:.1f}, {hi:.1f}], {g['pairs']} pairs"
            on += ("; its 95% interval above the goal" if g["met_95"] else
                   "; inside the timing noise: its 95% interval reaches below the goal")
        print(f"  {g['what']:62s} {g['ratio']:7.1f}x{ci}  (goal >= {g['goal']}x: {'met' if g['met'] else 'NOT met'}"
              f"{on})")
    if any("ratio_ci" in g for g in goals):
        print(f"  (every goal: ours and the baseline timed in interleaved pairs, the SPPF's and GMSPPF's "
              f"batches on the first {SEGMENT} frames, our single runs repeated to {1e3 * SINGLE_S:g} ms a pair; "
              "the ratio is the pairs' geometric mean, with its 95% interval)")
    if any("threads" in g for g in goals):
        print(f"  (goals per core; on {T} threads: a batch's wall time on every core against the baseline's on its one)")
    if study_wall is not None:
        print(f"  {'full paper-scale study from an empty cache, wall time':62s} {study_wall:7.1f} s  (goal <= 60 s)")
    if args.json:
        args.json.write_text(json.dumps({"date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "K": K,
                                         "machine": {"platform": platform.platform(), "processor": platform.processor(),
                                                     "cpus": __import__("os").cpu_count()},
                                         "versions": _versions(), "repeats": rep, "baselines_us": base,
                                         "baselines_wall_us": base_wall, "threads": T,
                                         "rows": rows, "goals": goals, "tracker_latency": latency,
                                         "study_wall_s": study_wall}, indent=1))
        print(f"\nwritten {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
