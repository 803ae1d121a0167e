"""Outputs: figure style and saving, tables (CSV, Markdown, LaTeX) and the provenance stamp.

Notebooks write figures and tables only through this module, so every output carries provenance:
the git commit and dirty flag, a hash of the parameters, package versions, machine and
date. Figures go to ``figures/`` and tables to ``report/tables/`` under the repository root, or
under ``$PAPERKIT_OUTPUT`` when that is set.
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import io
import json
import math
import numbers
import os
import platform
import subprocess
from pathlib import Path
from typing import Any, Iterable, Sequence

from .texmath import MATH_RE

__all__ = ["root", "figures_dir", "tables_dir", "profile", "provenance", "params_hash", "notebook_durations",
           "notebook_names", "study_sources", "study_fingerprint", "fingerprint_slice", "style", "save_figure", "write_table", "markdown_table", "cell_text",
           "table_columns", "column_formatter", "table_cells", "INLINE_DPI"]

PROFILES = ("smoke", "paper")


def root() -> Path:
    env = os.environ.get("PAPERKIT_OUTPUT")
    return Path(env) if env else Path(__file__).resolve().parents[2]


def figures_dir() -> Path:
    d = root() / "figures"
    d.mkdir(parents=True, exist_ok=True)
    return d


def tables_dir() -> Path:
    d = root() / "report" / "tables"
    d.mkdir(parents=True, exist_ok=True)
    return d


def profile(default: str = "paper") -> str:
    """The run profile: ``$PAPERKIT_PROFILE`` if set, else ``default`` ('smoke' or 'paper')."""
    value = os.environ.get("PAPERKIT_PROFILE", default)
    if value not in PROFILES:
        raise ValueError(f"PAPERKIT_PROFILE={value!r} is not allowed: expected one of {PROFILES}")
    return value


def _git(*args) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=Path(__file__).resolve().parents[2], capture_output=True,
                             text=True, timeout=10)
        return out.stdout.strip() if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def _jsonable(obj):
    if hasattr(obj, "__dataclass_fields__"):
        import dataclasses
        return {k: _jsonable(v) for k, v in dataclasses.asdict(obj).items()}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return repr(obj)


def params_hash(params: Any) -> str:
    """A short stable hash of parameters (dataclasses, dicts, numbers)."""
    blob = json.dumps(_jsonable(params), sort_keys=True, default=repr).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def provenance(params: Any = None, **extra) -> dict:
    """Commit, dirty flag, parameter hash, package versions, machine and date."""
    import matplotlib
    import numpy
    import scipy
    import sympy
    # dirty = uncommitted changes to anything but the outputs the pipeline itself writes (a rerun of
    # `make report` rewrites figures/, report/ and the README's headline before it stamps the next output)
    status = _git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)figures",
                  ":(exclude)report", ":(exclude)README.md")
    info = {
        "commit": _git("rev-parse", "HEAD"),
        "dirty": bool(status) if status is not None else None,
        "params_hash": params_hash(params) if params is not None else None,
        "versions": {"python": platform.python_version(), "numpy": numpy.__version__,
                     "scipy": scipy.__version__, "sympy": sympy.__version__,
                     "matplotlib": matplotlib.__version__},
        "machine": {"platform": platform.platform(), "processor": platform.machine(),
                    "cpus": os.cpu_count()},
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    info.update(extra)
    return info


def notebook_names() -> list[str]:
    """The stems of the repository's notebooks (``notebooks/NN_*.ipynb``), in order."""
    return [p.stem for p in sorted((Path(__file__).resolve().parents[2] / "notebooks").glob("[0-9][0-9]_*.ipynb"))]


def notebook_durations(directory: Path, names: Iterable[str] | None = None,
                       current: tuple[str, float] | None = None) -> dict:
    """{notebook stem: seconds} from papermill's record in the executed notebooks of ``directory``.

    ``names``: only these stems (the notebooks of ``notebooks/``, so a stale executed notebook of an
    older layout is left out); ``current``: (stem, seconds so far) of the notebook that is running,
    whose executed copy papermill has not written yet.
    """
    out = {}
    for nb in sorted(Path(directory).glob("*.ipynb")):
        if names is not None and nb.stem not in set(names):
            continue
        try:
            d = json.loads(nb.read_text()).get("metadata", {}).get("papermill", {}).get("duration")
        except (OSError, ValueError):
            d = None
        if d is not None:
            out[nb.stem] = float(d)
    if current is not None:
        out[current[0]] = float(current[1])
    return dict(sorted(out.items()))


def _utc(ts: float) -> str:
    return _dt.datetime.fromtimestamp(ts, _dt.timezone.utc).isoformat(timespec="seconds")


def _cell_commit(path: Path) -> str | None:
    """The commit a cache file records (``__commit__``, when the study stores it), else None."""
    import numpy as np
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["__commit__"]) if "__commit__" in z.files else None
    except Exception:
        return None


def _papermill_window(nb: Path) -> tuple[float, float] | None:
    try:
        pm = json.loads(Path(nb).read_text()).get("metadata", {}).get("papermill", {})
        a, b = (_dt.datetime.fromisoformat(pm[k]).timestamp() for k in ("start_time", "end_time"))
        return a, b
    except (OSError, ValueError, KeyError, TypeError):
        return None


def study_sources(settings, since: float | None = None, cache: Path | None = None,
                  computed_by: dict | None = None) -> dict:
    """Where the study's cells came from: the code hash they are keyed on and, per cache file, the
    configuration, when it was written, whether it was loaded (written before ``since``, a Unix time)
    and the commit that computed it.

    The commit is the one the file records (``__commit__``) when the study stores it; otherwise, for a
    file written while a notebook ran (``computed_by``: {notebook stem: (executed notebook path, commit)}),
    that notebook's run and commit; otherwise None (not recorded).
    """
    from .. import study as st
    cache = Path(cache) if cache is not None else st.default_cache()
    windows = {nb: (_papermill_window(path), commit) for nb, (path, commit) in (computed_by or {}).items()}

    def entry(label, path: Path):
        e = {"configuration": label, "file": path.name, "exists": path.exists()}
        if not path.exists():
            return e
        t, commit = path.stat().st_mtime, _cell_commit(path)
        e.update(written=_utc(t), loaded=bool(since is not None and t < since), commit=commit,
                 commit_source="recorded in the cell" if commit else None)
        if e["commit"] is None:
            for nb, (w, commit) in windows.items():
                if w is not None and w[0] - 1 <= t <= w[1] + 1 and commit:
                    e.update(commit=commit, commit_source=f"written while {nb} ran")
                    break
        return e

    cells = [entry(f"{n}{' +IF' if g else ''}", st._cache_file(cache, settings, n, g, "rmse"))
             for n, g in settings.configs()]
    timing = entry("timings", st._timing_file(cache, settings)[0])
    try:
        shown = cache.resolve().relative_to(Path(__file__).resolve().parents[2]).as_posix()
    except ValueError:
        shown = str(cache)
    return {"code_hash": st.code_hash(), "cache": f"{shown}/{settings.profile}", "cells": cells, "timing": timing}


def study_fingerprint(results, run: int = 0) -> list[dict]:
    """One row per configuration of ``results``: the study's own per-run RMSEs (position and heading,
    every horizon) of run ``run`` of its first trajectory, read from the cells. A slice that
    :func:`fingerprint_slice` recomputes alone in well under a second per configuration, so a test can
    check every committed cell against the code without rerunning the study."""
    s = results.settings
    trajectory = s.trajectories[0]
    if not 0 <= run < s.runs:
        raise ValueError(f"run={run!r}: expected 0 <= run < {s.runs} (the study's runs per trajectory)")
    rows = []
    for name, gate in s.configs():
        if (name, gate) not in results.cells:
            continue
        row = {"configuration": f"{name}{' +IF' if gate else ''}", "filter": name, "gate": gate,
               "trajectory": trajectory, "run": run}
        for h in s.horizons:
            for what in ("pos", "head"):
                row[f"{what}_{h}"] = float(results.rmse_by_trajectory(name, gate, h, what)[0, run])
        rows.append(row)
    return rows


def fingerprint_slice(settings, name: str, gate: bool, trajectory: int, run: int = 0) -> dict:
    """Recompute one row of :func:`study_fingerprint`: configuration (``name``, ``gate``) on
    ``trajectory`` alone with runs 0..``run``, as the study computes it (every run has its own
    measurement and filter streams, so the run's numbers do not depend on the rest of the batch).
    Returns ``{"pos_h": …, "head_h": …}`` for every horizon of ``settings``."""
    import dataclasses

    from .. import study as st
    if trajectory not in settings.trajectories:
        raise ValueError(f"trajectory={trajectory!r}: expected one of the study's {list(settings.trajectories)}")
    cell = st.run_cell(dataclasses.replace(settings, trajectories=(trajectory,), runs=run + 1), name, gate)
    return {f"{what}_{h}": float(cell[f"{what}_{h}"][run]) for h in settings.horizons for what in ("pos", "head")}


def style() -> None:
    """The figure style of every paperkit figure."""
    import matplotlib as mpl
    mpl.rcParams.update({"figure.dpi": 110, "savefig.dpi": 150, "font.size": 9, "axes.grid": True,
                         "grid.alpha": 0.3, "axes.spines.top": False, "axes.spines.right": False,
                         "legend.frameon": False, "figure.constrained_layout.use": True})


INLINE_DPI = 80           # the copy shown in a notebook: small files, the saved PNG keeps savefig.dpi


def _show_inline(fig) -> None:
    """Display ``fig`` as a PNG in a running notebook kernel (whatever the matplotlib backend)."""
    try:
        from IPython import get_ipython
        from IPython.display import Image, display
    except ImportError:
        return
    shell = get_ipython()
    if shell is None or not hasattr(shell, "kernel"):
        return
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=INLINE_DPI)
    display(Image(data=buf.getvalue(), format="png"))


def save_figure(fig, name: str, notebook: str, params: Any = None, caption: str = "", shows: str = "") -> None:
    """Save ``fig`` as figures/<name>.png and .pdf with a provenance sidecar figures/<name>.json, show it
    in the notebook (under the cell that made it) and close it.

    ``caption`` may hold ``$…$`` math; ``shows`` says which trajectory and run the figure draws.
    """
    if not name or "/" in name:
        raise ValueError(f"name={name!r}: expected a plain file stem such as 'diff_traj'")
    d = figures_dir()
    stamp = provenance(params, notebook=notebook, figure=name, caption=caption, shows=shows,
                       parameters=_jsonable(params) if params is not None else None)
    fig.savefig(d / f"{name}.png", metadata={"Software": f"paperkit ({notebook})"})
    fig.savefig(d / f"{name}.pdf", metadata={"Creator": f"paperkit ({notebook})", "CreationDate": None})
    (d / f"{name}.json").write_text(json.dumps(stamp, indent=1, sort_keys=True) + "\n")
    _show_inline(fig)
    import matplotlib.pyplot as plt
    plt.close(fig)


def cell_text(v) -> str:
    """The text of one table cell alone: floats to 4 significant digits, dicts and lists as JSON, None empty.
    Tables format their float columns together (:func:`table_cells`)."""
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (dict, list)):
        return json.dumps(v, default=str)
    return "" if v is None else str(v)


def _is_float(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, numbers.Integral)


def column_formatter(values: Iterable):
    """One notation for the floats of a column: fixed point with the decimals that give the smallest
    non-zero magnitude 4 significant digits, or, when that needs more than 6 decimals (or a value
    reaches 10⁶), scientific with 4 significant digits for all of them."""
    mags = [abs(float(v)) for v in values if _is_float(v) and math.isfinite(v) and v != 0]
    if not mags:
        return lambda v: f"{float(v):.4g}"
    decimals = max(0, 3 - math.floor(math.log10(min(mags))))
    if decimals > 6 or max(mags) >= 1e6:
        return lambda v: f"{float(v):.3e}"
    return lambda v: f"{float(v):.{decimals}f}"


def table_cells(rows: Sequence[dict], columns: Sequence[str]) -> list[list[str]]:
    """The cell texts of ``rows`` (one list per row), each column's floats by one :func:`column_formatter`."""
    fmt = {c: column_formatter(r.get(c) for r in rows) for c in columns}
    return [[fmt[c](r.get(c)) if _is_float(r.get(c)) else cell_text(r.get(c)) for c in columns] for r in rows]


def table_columns(rows: Sequence[dict], columns: Sequence[str] | None = None) -> list[str]:
    """``columns``, else the keys of the first row."""
    rows = list(rows)
    return list(columns or (rows[0].keys() if rows else []))


_MATH = MATH_RE


def _md_text(s: str, math: str) -> str:
    if math == "github":                 # the repository host's math that Markdown escapes cannot break
        s = _MATH.sub(lambda m: f"$`{m.group(1)}`$", s)
    return s


def _md_cell(text: str, math: str = "dollar") -> str:
    return _md_text(text, math).replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: Sequence[dict], columns: Sequence[str] | None = None, math: str = "dollar") -> str:
    """The one Markdown renderer of paperkit's tables (notebooks, report/tables/*.md, the report pages).

    ``math``: ``$…$`` in cells stays as it is ("dollar", for Jupyter) or becomes ``$`…`$`` ("github")."""
    rows = list(rows)
    columns = table_columns(rows, columns)
    lines = ["| " + " | ".join(_md_cell(cell_text(c), math) for c in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_md_cell(t, math) for t in texts) + " |" for texts in table_cells(rows, columns)]
    return "\n".join(lines) + "\n"


def _latex_escape(s: str) -> str:
    """Escape LaTeX's special characters outside ``$…$``."""
    out, pos = [], 0
    for m in list(_MATH.finditer(s)) + [None]:
        part = s[pos:m.start()] if m else s[pos:]
        for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#")):
            part = part.replace(a, b)
        out.append(part)
        if m:
            out.append(m.group(0))
            pos = m.end()
    return "".join(out)


def write_table(rows: Iterable[dict], name: str, columns: Sequence[str] | None = None,
                caption: str = "", params: Any = None) -> None:
    """Write report/tables/<name>.csv, .md and .tex, with a provenance sidecar .json."""
    rows = list(rows)
    columns = table_columns(rows, columns)
    d = tables_dir()
    with open(d / f"{name}.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows({c: r.get(c) for c in columns} for r in rows)
    (d / f"{name}.md").write_text((f"{_md_text(caption, 'github')}\n\n" if caption else "")
                                  + markdown_table(rows, columns, math="github"))
    tex = [r"\begin{tabular}{" + "l" * len(columns) + "}", r"\hline",
           " & ".join(_latex_escape(c) for c in columns) + r" \\ \hline"]
    tex += [" & ".join(_latex_escape(t) for t in texts) + r" \\" for texts in table_cells(rows, columns)]
    tex += [r"\hline", r"\end{tabular}"]
    (d / f"{name}.tex").write_text("\n".join(tex) + "\n")
    stamp = provenance(params, table=name, caption=caption)
    (d / f"{name}.json").write_text(json.dumps(stamp, indent=1, sort_keys=True) + "\n")
