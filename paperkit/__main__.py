"""Command line: ``python -m paperkit {generate,study,report,bench} ...``."""

from __future__ import annotations

import argparse
import sys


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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m paperkit")
    sub = parser.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", help="regenerate paperkit/generated from the sympy derivation")
    g.add_argument("--check", action="store_true", help="only check that the committed file is fresh")
    g.set_defaults(func=_generate)
    try:
        from . import cli_extra
        cli_extra.register(sub)
    except ImportError:
        pass
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
