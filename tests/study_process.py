"""A pause before every cell of a study, in every process of it, for the tests that signal or kill a
study while it runs.

The compiled smoke study's 19 cells take about a second in all (1.6 s on the pool, 4.4 s on Dask
measured), so a test that waits for a state and then signals can find the study finished (one did, in a
fresh clone: exit 0 where 130 was expected). :func:`folder` writes a ``sitecustomize.py`` that Python
loads at start-up from ``PYTHONPATH``, in the study's own process and in its pool's and its Dask
cluster's workers alike: it replaces ``study.run_cell`` by a wrapper under the same name (so that the
task still pickles by reference) that sleeps :data:`CELL_PAUSE` seconds first, about a paper-scale
cell's length.
"""

import os
from pathlib import Path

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


def folder(path: Path) -> Path:
    """``path`` (created) with the hook's ``sitecustomize.py`` in it."""
    path.mkdir(parents=True, exist_ok=True)
    (path / "sitecustomize.py").write_text(SOURCE)
    return path


def pythonpath(hook: Path) -> str:
    """``PYTHONPATH`` with the hook's folder first."""
    return os.pathsep.join(p for p in (str(hook), os.environ.get("PYTHONPATH")) if p)
