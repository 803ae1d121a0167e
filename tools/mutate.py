"""Mutation testing of paperkit with mutmut (`make mutate`; not part of `make test`).

    python tools/mutate.py [--tests "tests/test_a.py tests/test_b.py"] [--jobs N] PATH [PATH ...]

PATH is a module or a folder under paperkit/ (e.g. paperkit/metrics.py, paperkit/filters). The run
happens in a scratch copy, build/mutate/ (paperkit/, tests/, pyproject.toml and a generated
setup.cfg with the [mutmut] section), so the work tree is never rewritten and PATH can be any
subset. mutmut runs, for every mutant, only the selected tests that call the mutated function.

Prints the score, killed / (killed + survived), with the mutants no test covers counted as survived,
and the diff of every surviving mutant. Exit status 0 whatever the score (it is a report).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / "build" / "mutate"

# the fast tests: all of tests/ but those that need files outside the copy (the committed report,
# shared/ beside the clone) or only check the sympy derivation (slow, and it mutates nothing here)
DEFAULT_TESTS = ["tests/"]
DEFAULT_IGNORE = ["tests/test_committed_outputs.py", "tests/test_paper_transcription.py", "tests/test_symbolic.py"]

DETECTED = {"killed", "timeout", "segfault", "caught by type check"}
UNDETECTED = {"survived", "no tests", "suspicious"}


def _patterns(paths: list[str]) -> list[str]:
    out = []
    for p in paths:
        rel = Path(p).resolve().relative_to(ROOT).as_posix() if Path(p).exists() else p
        if not rel.startswith("paperkit/"):
            raise SystemExit(f"mutate: {p!r} is not under paperkit/")
        out.append(rel.rstrip("/") + "/*" if (ROOT / rel).is_dir() else rel)
    return out


def _setup_cfg(patterns: list[str], tests: list[str], ignore: list[str]) -> str:
    sel = tests + [f"--ignore={t}" for t in ignore]
    lines = ["[mutmut]", "source_paths=paperkit", "only_mutate="]
    lines += [f"    {p}" for p in patterns]
    lines += ["pytest_add_cli_args_test_selection="] + [f"    {s}" for s in sel]
    lines += ["pytest_add_cli_args=", "    -p", "    no:cacheprovider", "    -q", ""]
    return "\n".join(lines)


def _copy_tree():
    if WORK.exists():
        shutil.rmtree(WORK)
    WORK.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis")
    for name in ("paperkit", "tests"):
        shutil.copytree(ROOT / name, WORK / name, ignore=ignore)
    shutil.copy2(ROOT / "pyproject.toml", WORK / "pyproject.toml")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="+", help="modules or folders under paperkit/ to mutate")
    ap.add_argument("--tests", default="", help="test files or folders to run (default: the fast tests)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args(argv)

    patterns = _patterns(args.paths)
    tests = args.tests.split() if args.tests.strip() else DEFAULT_TESTS
    ignore = [] if args.tests.strip() else DEFAULT_IGNORE
    _copy_tree()
    (WORK / "setup.cfg").write_text(_setup_cfg(patterns, tests, ignore))
    mutmut = [sys.executable, "-m", "mutmut"]
    env = dict(os.environ, PAPERKIT_PROFILE="smoke")
    log = WORK / "mutmut.log"
    print(f"mutate: {' '.join(patterns)} with {' '.join(tests)}"
          + (f" (less {', '.join(ignore)})" if ignore else "") + f"; mutmut's log: {log.relative_to(ROOT)}",
          flush=True)
    with open(log, "w") as fh:
        rc = subprocess.call(mutmut + ["run", "--max-children", str(args.jobs)], cwd=WORK, env=env,
                             stdout=fh, stderr=subprocess.STDOUT)
    if rc != 0:
        tail = log.read_text(errors="replace").replace("\r", "\n").splitlines()[-30:]
        print("\n".join(tail))
        print(f"mutate: mutmut run failed (exit {rc}); see {log}")
        return rc

    out = subprocess.run(mutmut + ["results", "--all", "true"], cwd=WORK, env=env, capture_output=True, text=True)
    status = {}
    for line in out.stdout.splitlines():
        m = re.match(r"\s*(\S+): (.+?)\s*$", line)
        if m:
            status[m.group(1)] = m.group(2)
    counts = Counter(status.values())
    detected = sum(counts[s] for s in DETECTED)
    undetected = sum(counts[s] for s in UNDETECTED)
    total = detected + undetected
    print("mutate: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())))
    if total:
        print(f"mutate: score {detected}/{total} = {100 * detected / total:.1f}% "
              f"(killed or timed out / all but the skipped)")
    # functions that no selected test calls: one line each (their mutants all survive)
    uncovered = Counter(_function(n) for n, s in status.items() if s == "no tests")
    if uncovered:
        print("mutate: not reached by the selected tests: "
              + ", ".join(f"{f} ({k})" for f, k in sorted(uncovered.items())))
    for name, s in status.items():
        if s in UNDETECTED - {"no tests"}:
            diff = subprocess.run(mutmut + ["show", name], cwd=WORK, env=env, capture_output=True, text=True).stdout
            body = [ln for ln in diff.splitlines() if ln[:1] in "+-" and not ln.startswith(("+++", "---"))]
            print(f"\n{name}: {s}")
            print("\n".join("    " + ln for ln in body), flush=True)
    return 0


def _function(mutant: str) -> str:
    """paperkit.filters.base.xǁFilterǁrun__mutmut_3 -> paperkit.filters.base.Filter.run"""
    mod, _, rest = mutant.rpartition(".")
    rest = rest.split("__mutmut_")[0]
    if rest.startswith("xǁ"):                  # a method: xǁClassǁname
        return mod + "." + rest[2:].replace("ǁ", ".")
    return mod + "." + rest[2:] if rest.startswith("x_") else mutant      # a function: x_name


if __name__ == "__main__":
    sys.exit(main())
