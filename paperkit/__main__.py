"""Command line: ``python -m paperkit {generate,study,bench} ...``."""

from __future__ import annotations

import argparse
import runpy
import signal
import sys
import traceback
from pathlib import Path

from . import engine


def _generate(args) -> int:
    from .symbolic import codegen
    if args.check:
        if codegen.check():
            print(f"{codegen.TARGET.name} is up to date (hash {codegen.source_hash()})")
            return 0
        print(f"{codegen.TARGET} is stale: run `make generate` and commit it", file=sys.stderr)
        return 1
    print(f"wrote {codegen.write()}")
    return 0


# ---- argument types: each names what it allows (argparse prints "argument --NAME: ..." and exits 2)
def _whole(minimum: int, what: str):
    def parse(value: str) -> int:
        try:
            n = int(value, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{value!r} is not a whole number: expected {what}") from None
        if n < minimum:
            raise argparse.ArgumentTypeError(f"{n} is not allowed: expected {what}")
        return n
    return parse


def _horizons(value: str) -> tuple:
    items = [h.strip() for h in value.split(",")]
    if not all(h.isdigit() and int(h) >= 1 for h in items):
        raise argparse.ArgumentTypeError(f"{value!r} is not allowed: expected comma-separated whole numbers >= 1, "
                                         "e.g. 1,4,8")
    return tuple(int(h) for h in items)


def _filters(value: str) -> tuple:
    from .filters import REGISTRY
    names = tuple(f.strip() for f in value.split(","))
    bad = [n for n in names if n not in REGISTRY]
    if bad:
        raise argparse.ArgumentTypeError(f"invalid choice: {', '.join(map(repr, bad))} (comma-separated names "
                                         f"from {', '.join(REGISTRY)})")
    return names


def _profile(value: str) -> str:
    from .study import PROFILES
    if value not in PROFILES:
        raise argparse.ArgumentTypeError(f"invalid choice: {value!r} (choose from {', '.join(PROFILES)})")
    return value


def _cache(value: str) -> str:
    if not value.strip():
        raise argparse.ArgumentTypeError("'' is not allowed: expected a folder path")
    return value


def _scheduler(value: str) -> str:
    try:
        return engine.check_scheduler_address(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class _Terminated(KeyboardInterrupt):
    pass


def _on_sigterm(signum, frame):
    raise _Terminated()


def _study(args) -> int:
    from . import study
    try:
        s = study.settings_for(args.profile, seed=args.seed, horizons=args.horizons, filters=args.filters)
    except ValueError as exc:                 # what depends on the profile (the horizons' range)
        args.parser.error(f"argument --horizons: {exc}" if "horizons" in str(exc) else str(exc))
    previous = signal.signal(signal.SIGTERM, _on_sigterm)   # kill PID: the same clean stop as Ctrl-C
    try:
        res = study.run_study(s, cache=args.cache, jobs=args.jobs, timing=not args.no_timing,
                              executor=args.executor, scheduler=args.scheduler)
    except engine.BadSetting as exc:          # checked before any computation
        args.parser.error(f"argument --{exc.name}: {exc}")
    except engine.TasksFailed as exc:
        for label, err in exc.failures:
            print(f"---- {label}", file=sys.stderr)
            traceback.print_exception(err, file=sys.stderr)
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        print(str(exc) or "interrupted", file=sys.stderr)
        while exc is not None and not isinstance(exc, _Terminated):
            exc = exc.__context__        # the study re-raises the interrupt with its count of cached cells
        return 143 if exc is not None else 130      # 128 + the signal's number
    finally:
        signal.signal(signal.SIGTERM, previous)
    c = res.counts
    print(f"study[{s.profile}]: {len(res.cells)} configurations, {len(s.trajectories)} trajectories × {s.runs} runs, "
          f"{res.wall:.1f} s (cells: {c.get('computed', 0)} computed, {c.get('loaded', 0)} loaded from the cache, "
          f"{c.get('reused', 0)} reused from another study)")
    for name, gate in s.configs():
        cells = " ".join(f"h={h}: {res.summary(name, gate, h)[0]:.4f} m" for h in s.horizons)
        print(f"  {name:7s} {'+IF' if gate else '   '}  {cells}")
    return 0


def _atlas(args) -> int:
    from . import atlas
    from .presentation import report
    try:
        at = atlas.run_atlas(args.profile, readings=args.readings, cache=args.cache, jobs=args.jobs,
                             executor=args.executor, scheduler=args.scheduler)
    except engine.BadSetting as exc:
        args.parser.error(f"argument --{exc.name}: {exc}")
    except ValueError as exc:
        args.parser.error(str(exc))
    except KeyboardInterrupt as exc:
        print(str(exc) or "interrupted", file=sys.stderr)
        return 130
    rows = at.rows()
    print(report.markdown_table(rows, ["reading", "configurations", "d", "d pos_if", "d pos", "mean tau",
                                       "lock-outs (runs, with IF)"]))
    mover, delta = at.biggest_single_move() if len(at.results) > 1 else ("—", 0.0)
    print(f"closest reading: {at.closest()}; the single option that moves d the most: {mover} ({delta:+.2f})")
    return 0


def _readings(text: str):
    from . import atlas
    names = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [n for n in names if n not in atlas.READINGS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(f"unknown reading {unknown[0] if unknown else text!r}; expected "
                                         f"comma-separated names from: {', '.join(atlas.READINGS)}")
    return names


def _bench(args) -> int:
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "run.py"
    if not script.exists():
        print("benchmarks/run.py is not there (it lives in the repository, not in the package)", file=sys.stderr)
        return 2
    sys.argv = [str(script), *args.rest]
    runpy.run_path(str(script), run_name="__main__")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m paperkit")
    sub = parser.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", help="regenerate paperkit/generated from the sympy derivation")
    g.add_argument("--check", action="store_true", help="only check that the committed file is fresh")
    g.set_defaults(func=_generate)
    s = sub.add_parser("study", help="run the simulation study (cached; resumes where it stopped)")
    s.add_argument("--profile", type=_profile, default="paper", help="paper (the full design) or smoke (small)")
    s.add_argument("--filters", type=_filters, default=None, help="comma-separated subset of the filters")
    s.add_argument("--horizons", type=_horizons, default=None,
                   help="comma-separated prediction horizons (default 1,4,8)")
    s.add_argument("--seed", type=_whole(0, "a whole number >= 0"), default=None)
    s.add_argument("--jobs", type=_whole(1, "a whole number >= 1 (worker processes)"), default=None,
                   help="worker processes (default: all cores; 1: in this process). With --scheduler: at most "
                        "this many cells at once")
    s.add_argument("--cache", type=_cache, default=None, help="cache folder (default .cache/study or $PAPERKIT_CACHE)")
    s.add_argument("--executor", choices=engine.EXECUTORS, default=None,
                   help="pool: processes on this machine (default); dask: a Dask LocalCluster here, or the "
                        "cluster of --scheduler")
    s.add_argument("--scheduler", type=_scheduler, default=None, metavar="tcp://HOST:PORT",
                   help=f"an existing Dask scheduler (implies --executor dask; default ${engine.SCHEDULER_ENV})")
    s.add_argument("--no-timing", action="store_true", help="skip the Tc timing runs")
    s.set_defaults(func=_study, parser=s)
    a = sub.add_parser("atlas", help="the study under every reading of what the paper leaves unstated")
    a.add_argument("--profile", type=_profile, default="paper", help="paper or smoke")
    a.add_argument("--readings", type=_readings, default=None, help="comma-separated reading names (default all)")
    a.add_argument("--jobs", type=_whole(1, "a whole number >= 1 (worker processes)"), default=None)
    a.add_argument("--cache", type=_cache, default=None, help="cache folder (default .cache/study or $PAPERKIT_CACHE)")
    a.add_argument("--executor", choices=engine.EXECUTORS, default=None, help="pool (default) or dask")
    a.add_argument("--scheduler", type=_scheduler, default=None, metavar="tcp://HOST:PORT",
                   help=f"an existing Dask scheduler (implies --executor dask; default ${engine.SCHEDULER_ENV})")
    a.set_defaults(func=_atlas, parser=a)
    b = sub.add_parser("bench", help="speed benchmarks (benchmarks/run.py)")
    b.add_argument("rest", nargs=argparse.REMAINDER)
    b.set_defaults(func=_bench)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
