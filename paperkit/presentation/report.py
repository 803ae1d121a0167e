"""Outputs: figure style and saving, tables (CSV, Markdown, LaTeX) and the provenance stamp.

Notebooks write figures and tables only through this module, so every output carries provenance
(DESIGN.md): the git commit and dirty flag, a hash of the parameters, package versions, machine and
date. Figures go to ``figures/`` and tables to ``report/tables/`` under the repository root, or
under ``$PAPERKIT_OUTPUT`` when that is set.
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import json
import os
import platform
import subprocess
from pathlib import Path
from typing import Any, Iterable, Sequence

__all__ = ["root", "figures_dir", "tables_dir", "profile", "provenance", "params_hash", "notebook_durations",
           "style", "save_figure", "write_table", "markdown_table", "cell_text", "table_columns"]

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


def notebook_durations(directory: Path) -> dict:
    """{notebook stem: seconds} from papermill's record in the executed notebooks of ``directory``."""
    out = {}
    for nb in sorted(Path(directory).glob("*.ipynb")):
        try:
            d = json.loads(nb.read_text()).get("metadata", {}).get("papermill", {}).get("duration")
        except (OSError, ValueError):
            d = None
        if d is not None:
            out[nb.stem] = float(d)
    return out


def style() -> None:
    """The figure style of every paperkit figure."""
    import matplotlib as mpl
    mpl.rcParams.update({"figure.dpi": 110, "savefig.dpi": 150, "font.size": 9, "axes.grid": True,
                         "grid.alpha": 0.3, "axes.spines.top": False, "axes.spines.right": False,
                         "legend.frameon": False, "figure.constrained_layout.use": True})


def save_figure(fig, name: str, notebook: str, params: Any = None, caption: str = "") -> dict:
    """Save ``fig`` as figures/<name>.png and .pdf with a provenance sidecar figures/<name>.json."""
    if not name or "/" in name:
        raise ValueError(f"name={name!r}: expected a plain file stem such as 'diff_traj'")
    d = figures_dir()
    stamp = provenance(params, notebook=notebook, figure=name, caption=caption,
                       parameters=_jsonable(params) if params is not None else None)
    fig.savefig(d / f"{name}.png", metadata={"Software": f"paperkit ({notebook})"})
    fig.savefig(d / f"{name}.pdf", metadata={"Creator": f"paperkit ({notebook})", "CreationDate": None})
    (d / f"{name}.json").write_text(json.dumps(stamp, indent=1, sort_keys=True) + "\n")
    return stamp


def cell_text(v) -> str:
    """The text of one table cell: floats to 4 significant digits, dicts and lists as JSON, None empty."""
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (dict, list)):
        return json.dumps(v, default=str)
    return "" if v is None else str(v)


def table_columns(rows: Sequence[dict], columns: Sequence[str] | None = None) -> list[str]:
    """``columns``, else the keys of the first row."""
    rows = list(rows)
    return list(columns or (rows[0].keys() if rows else []))


def _md_cell(v) -> str:
    return cell_text(v).replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: Sequence[dict], columns: Sequence[str] | None = None) -> str:
    """The one Markdown renderer of paperkit's tables (notebooks, report/tables/*.md, the report pages)."""
    rows = list(rows)
    columns = table_columns(rows, columns)
    lines = ["| " + " | ".join(_md_cell(c) for c in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_md_cell(r.get(c)) for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _latex_escape(s: str) -> str:
    if s.startswith("$") and s.endswith("$"):
        return s
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#")):
        s = s.replace(a, b)
    return s


def write_table(rows: Iterable[dict], name: str, columns: Sequence[str] | None = None,
                caption: str = "", params: Any = None) -> dict:
    """Write report/tables/<name>.csv, .md and .tex, with a provenance sidecar .json."""
    rows = list(rows)
    columns = table_columns(rows, columns)
    d = tables_dir()
    with open(d / f"{name}.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows({c: r.get(c) for c in columns} for r in rows)
    (d / f"{name}.md").write_text((f"{caption}\n\n" if caption else "") + markdown_table(rows, columns))
    tex = [r"\begin{tabular}{" + "l" * len(columns) + "}", r"\hline",
           " & ".join(_latex_escape(c) for c in columns) + r" \\ \hline"]
    tex += [" & ".join(_latex_escape(cell_text(r.get(c))) for c in columns) + r" \\" for r in rows]
    tex += [r"\hline", r"\end{tabular}"]
    (d / f"{name}.tex").write_text("\n".join(tex) + "\n")
    stamp = provenance(params, table=name, caption=caption)
    (d / f"{name}.json").write_text(json.dumps(stamp, indent=1, sort_keys=True) + "\n")
    return stamp
