"""For the tests that signal or kill a study while it runs (test_study_cli, test_study_dask): a pause
before every cell, in every process of the study, and what they watch the study by.

The compiled smoke study's 19 cells take about a second in all (1.6 s on the pool, 4.4 s on Dask
measured), so a test that waits for a state and then signals can find the study finished (one did, in a
fresh clone, for another reason). :func:`pause_folder` writes a ``sitecustomize.py`` that Python
loads at start-up from ``PYTHONPATH``, in the study's own process and in its pool's and its Dask
cluster's workers alike: it replaces ``study.run_cell`` by a wrapper under the same name (so that the
task still pickles by reference) that sleeps :data:`CELL_PAUSE` seconds first, about a paper-scale
cell's length.
"""

import os
import time
from pathlib import Path

import psutil

from paperkit import study as st

#: seconds every cell sleeps before it computes
CELL_PAUSE = 0.5

SOURCE = f'''
import functools, time
import paperkit.study as _study
_run_cell = _study.run_cell

@functools.wraps(_run_cell)
def run_cell(*args, **kwargs):
    time.sleep({CELL_PAUSE})
    return _run_cell(*args, **kwargs)

_study.run_cell = run_cell
'''


def pause_folder(path: Path) -> Path:
    """``path`` (created) with the hook's ``sitecustomize.py`` in it."""
    path.mkdir(parents=True, exist_ok=True)
    (path / "sitecustomize.py").write_text(SOURCE)
    return path


def pythonpath(hook: Path) -> str:
    """``PYTHONPATH`` with the hook's folder first."""
    return os.pathsep.join(p for p in (str(hook), os.environ.get("PYTHONPATH")) if p)


def valid_cells(cache: Path, s) -> int:
    """How many of the cells of settings ``s`` the cache holds, valid (as the study would load them)."""
    return sum(st.load_cell(st._cache_file(cache, s, n, g, "rmse"), st.cell_key(s, n, g)) is not None
               for n, g in s.configs())


def cmdline(p) -> str:
    """p's command line, or "" for a child that has just ended (the study's process runs git to stamp
    the cells it stores: a zombie for a moment)."""
    try:
        return " ".join(p.cmdline())
    except (psutil.ZombieProcess, psutil.NoSuchProcess):
        return ""


def wait_for(cond, timeout: float, what: str = "the condition") -> None:
    """Poll ``cond`` every 50 ms; AssertionError after ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)
