"""Command line: ``python -m paperkit {generate,study,bench} ...``."""

from __future__ import annotations

import argparse
import runpy
import sys
from pathlib import Path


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


def _study(args) -> int:
    from . import study
    filters = tuple(f for f in args.filters.split(",") if f) if args.filters else None
    horizons = tuple(int(h) for h in args.horizons.split(",")) if args.horizons else None
    try:
        s = study.settings_for(args.profile, seed=args.seed, horizons=horizons, filters=filters)
    except ValueError as exc:                 # bad input fails before any computation
        print(f"error: {exc}", file=sys.stderr)
        return 2
    res = study.run_study(s, cache=args.cache, jobs=args.jobs, timing=not args.no_timing)
    print(f"study[{s.profile}]: {len(res.cells)} configurations, {len(s.trajectories)} trajectories × {s.runs} runs, "
          f"{res.wall:.1f} s")
    for name, gate in s.configs():
        cells = " ".join(f"h={h}: {res.summary(name, gate, h)[0]:.4f} m" for h in s.horizons)
        print(f"  {name:7s} {'+IF' if gate else '   '}  {cells}")
    return 0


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
    s.add_argument("--profile", default="paper", help="paper (the full design) or smoke (small)")
    s.add_argument("--filters", default=None, help="comma-separated subset of the filters")
    s.add_argument("--horizons", default=None, help="comma-separated prediction horizons (default 1,4,8)")
    s.add_argument("--seed", type=int, default=None)
    s.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    s.add_argument("--cache", default=None, help="cache folder (default .cache/study or $PAPERKIT_CACHE)")
    s.add_argument("--no-timing", action="store_true", help="skip the Tc timing runs")
    s.set_defaults(func=_study)
    b = sub.add_parser("bench", help="speed benchmarks (benchmarks/run.py)")
    b.add_argument("rest", nargs=argparse.REMAINDER)
    b.set_defaults(func=_bench)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
