"""Render the report: one self-contained HTML page and a Markdown page for a repository host.

A report is a list of :class:`Section`, each holding :class:`Text`, :class:`Table`,
:class:`Figure` and :class:`Code` items. :func:`render_html` inlines the CSS and embeds every
figure as a base64 PNG, so ``report/index.html`` opens anywhere, offline, with nothing beside it
(no external script, style sheet, font or image). :func:`render_markdown` links the figures instead
(``../figures/NAME.png`` from ``report/README.md``) so that a repository host shows them.

Text items understand two inline marks only: ```code``` and ``**bold**``.
"""

from __future__ import annotations

import base64
import html
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from .report import cell_text, markdown_table, table_columns

__all__ = ["Section", "Text", "Table", "Figure", "Code", "figures_from", "render_html", "render_markdown",
           "report_sections", "provenance_rows",
           "VERDICT_CLASS"]


@dataclass
class Text:
    text: str                     # paragraphs separated by blank lines


@dataclass
class Table:
    rows: Sequence[dict]
    columns: Sequence[str] | None = None
    caption: str = ""


@dataclass
class Figure:
    path: Path                    # a PNG file
    caption: str = ""
    name: str = ""


@dataclass
class Code:
    text: str


@dataclass
class Section:
    title: str
    items: list = field(default_factory=list)

    @property
    def anchor(self) -> str:
        return re.sub(r"[^a-z0-9]+", "-", self.title.lower()).strip("-") or "section"


VERDICT_CLASS = {"reproduced": "ok", "partly": "partly", "not reproduced": "bad", "not testable": "na"}

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;margin:0 auto;
max-width:1200px;padding:1.5em 2em;color:#1d1d1f;line-height:1.45;font-size:15px}
h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.25em;border-bottom:1px solid #ddd;padding-bottom:.2em;
margin-top:2em}.subtitle{color:#555;margin-top:0}nav ol{columns:2;font-size:.92em}
table{border-collapse:collapse;margin:.6em 0 1.4em;font-size:.84em;display:block;overflow-x:auto}
caption{caption-side:top;text-align:left;font-style:italic;color:#444;padding:.3em 0}
th,td{border:1px solid #d0d0d0;padding:.25em .5em;text-align:left;vertical-align:top}
th{background:#f3f4f6}tr:nth-child(even) td{background:#fafafa}
td.ok{background:#dff3e3!important}td.partly{background:#fff4d6!important}td.bad{background:#fbe0e0!important}
td.na{background:#eee!important;color:#666}
figure{margin:1em 0 2em}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.9em;color:#444}code,pre{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:.88em}
pre{background:#f6f8fa;padding:.8em;overflow-x:auto;border-radius:4px}
"""


def figures_from(directory: Path, names: Sequence[str] | None = None) -> list[Figure]:
    """The PNG figures of ``directory`` (in ``names`` order, else sorted), captions from their JSON sidecars."""
    directory = Path(directory)
    paths = [directory / f"{n}.png" for n in names] if names is not None else sorted(directory.glob("*.png"))
    out = []
    for p in paths:
        if not p.exists():
            continue
        caption = ""
        side = p.with_suffix(".json")
        if side.exists():
            try:
                caption = json.loads(side.read_text()).get("caption", "") or ""
            except (OSError, ValueError):
                caption = ""
        out.append(Figure(p, caption, p.stem))
    return out


def _inline_html(s: str) -> str:
    s = html.escape(str(s))
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", s)


def _html_table(t: Table) -> str:
    cols = table_columns(t.rows, t.columns)
    out = ["<table>"]
    if t.caption:
        out.append(f"<caption>{_inline_html(t.caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{_inline_html(c)}</th>" for c in cols) + "</tr></thead><tbody>")
    for r in t.rows:
        tds = []
        for c in cols:
            text = cell_text(r.get(c))
            cls = VERDICT_CLASS.get(text)
            tds.append(f'<td class="{cls}">' if cls else "<td>")
            tds[-1] += html.escape(text) + "</td>"
        out.append("<tr>" + "".join(tds) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def _html_figure(f: Figure) -> str:
    data = base64.b64encode(Path(f.path).read_bytes()).decode("ascii")
    alt = html.escape(f.caption or f.name, quote=True)
    cap = f"<figcaption><strong>{html.escape(f.name)}</strong>" + (f". {_inline_html(f.caption)}" if f.caption else "")
    return f'<figure id="fig-{html.escape(f.name, quote=True)}"><img alt="{alt}" src="data:image/png;base64,{data}">' \
           f"{cap}</figcaption></figure>"


def render_html(sections: Sequence[Section], title: str = "paperkit report", subtitle: str = "") -> str:
    """A self-contained HTML page: inline CSS, figures as base64 PNG, tables as HTML."""
    body = [f"<h1>{_inline_html(title)}</h1>"]
    if subtitle:
        body.append(f'<p class="subtitle">{_inline_html(subtitle)}</p>')
    body.append("<nav><ol>" + "".join(f'<li><a href="#{s.anchor}">{_inline_html(s.title)}</a></li>'
                                      for s in sections) + "</ol></nav>")
    for s in sections:
        body.append(f'<section id="{s.anchor}"><h2>{_inline_html(s.title)}</h2>')
        for it in s.items:
            if isinstance(it, Text):
                body += [f"<p>{_inline_html(p.strip())}</p>" for p in it.text.split("\n\n") if p.strip()]
            elif isinstance(it, Table):
                body.append(_html_table(it))
            elif isinstance(it, Figure):
                body.append(_html_figure(it))
            elif isinstance(it, Code):
                body.append(f"<pre>{html.escape(it.text)}</pre>")
            else:
                raise TypeError(f"report item {it!r}: expected Text, Table, Figure or Code")
        body.append("</section>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{html.escape(title)}</title><style>{_CSS}</style></head>\n<body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def _md_table(t: Table) -> str:
    lines = [f"*{t.caption}*", ""] if t.caption else []
    return "\n".join(lines + [markdown_table(t.rows, t.columns).rstrip("\n")])


def render_markdown(sections: Sequence[Section], title: str = "paperkit report", subtitle: str = "",
                    figure_link: Callable[[Figure], str] | None = None) -> str:
    """Markdown for a repository host; figures are linked (default ``../figures/NAME.png``)."""
    link = figure_link or (lambda f: f"../figures/{Path(f.path).name}")
    out = [f"# {title}", ""]
    if subtitle:
        out += [subtitle, ""]
    out += [f"{i}. [{s.title}](#{s.anchor})" for i, s in enumerate(sections, 1)] + [""]
    for s in sections:
        out += [f"## {s.title}", ""]
        for it in s.items:
            if isinstance(it, Text):
                out += [it.text.strip(), ""]
            elif isinstance(it, Table):
                out += [_md_table(it), ""]
            elif isinstance(it, Figure):
                cap = f"**{it.name}**" + (f". {it.caption}" if it.caption else "")
                out += [f"![{it.caption or it.name}]({link(it)})", "", cap, ""]
            elif isinstance(it, Code):
                out += ["```", it.text.rstrip(), "```", ""]
            else:
                raise TypeError(f"report item {it!r}: expected Text, Table, Figure or Code")
    return "\n".join(out).rstrip() + "\n"


# ---- the standard report ----------------------------------------------------------------------
def provenance_rows(prov: dict) -> list[dict]:
    """A short key/value summary of a provenance stamp (paperkit.presentation.report.provenance)."""
    rows = [{"item": k, "value": prov.get(k)} for k in ("commit", "dirty", "params_hash", "date")]
    m = prov.get("machine") or {}
    rows.append({"item": "machine", "value": f"{m.get('platform', '')} ({m.get('cpus', '?')} CPUs)"})
    v = prov.get("versions") or {}
    rows.append({"item": "versions", "value": ", ".join(f"{k} {x}" for k, x in v.items())})
    if prov.get("study_filter_time_s") is not None:
        rows.append({"item": "study: filter time summed over the 19 cells (when computed)",
                     "value": f"{prov['study_filter_time_s']:.1f} s"})
    if prov.get("study_load_s") is not None:
        rows.append({"item": "study: run_study in the report notebook (cache loads)", "value": f"{prov['study_load_s']:.1f} s"})
    for nb, sec in (prov.get("notebook_durations_s") or {}).items():
        rows.append({"item": f"notebook {nb}", "value": f"{sec:.1f} s"})
    return rows


def report_sections(results, claim_rows: Sequence[dict], figures: Sequence[Figure] = (),
                    prov: dict | None = None, headline: int = 4, trajectories: bool = True) -> list[Section]:
    """The report's sections: headline table, claims, the other tables, figures, assumptions,
    errata, provenance."""
    from . import tables
    s = results.settings
    counts = {v: sum(r["verdict"] == v for r in claim_rows) for v in VERDICT_CLASS}
    hs = [h for h in s.horizons if h in (1, 4, 8)]
    head = headline if headline in hs else (hs[0] if hs else None)
    num = {1: 1, 4: 2, 8: 3}
    secs = [Section("Summary", [Text(
        f"Profile `{s.profile}`: {len(results.cells)} configurations "
        f"({', '.join(tables.paper.LABELS[n] for n in tables.paper.FILTER_ORDER if n in s.filters)}), "
        f"{len(s.trajectories)} trajectories × {s.runs} runs of {s.steps} steps, horizons {list(s.horizons)}, "
        f"seed {s.seed}. Our cells: mean ± 95% CI over all runs; ᵃ/ᵇ/ᶜ = best, second, third in the column "
        "(lower is better). The paper's value and printed rank sit beside each of ours.\n\n"
        "Claims of §5–§6: " + ", ".join(f"{n} {v}" for v, n in counts.items()) + ".")])]
    if head is not None:
        secs.append(Section(f"Table {num[head]} ({head} frames) beside the paper", [
            Table(tables.results_table(results, head), tables.display_columns(),
                  f"Table {num[head]}: {head}-frame prediction. 'n/a': filter not run; '---': the PF has no IF.")]))
    secs.append(Section("Claims of §5 and §6", [
        Table(claim_rows, ["claim", "paper says", "we find", "verdict", "reason"]),
        Text("Verdict thresholds are stated in `paperkit.claims` (each check's docstring).")]))
    others = [h for h in hs if h != head]
    if others:
        secs.append(Section("Tables " + " and ".join(str(num[h]) for h in others), [
            Table(tables.results_table(results, h), tables.display_columns(), f"Table {num[h]}: {h}-frame prediction.")
            for h in others]))
    secs.append(Section("Rank agreement with the paper", [
        Table(tables.rank_agreement(results), ["horizon", "column", "filters", "tau", "p", "our best", "paper best"],
              "Kendall τ-b between our means and the paper's values over the filters in both."),
        Text("The paper's printed ranks against its own printed values (cells where they disagree):"),
        Table(tables.paper_rank_check())]))
    if trajectories:
        secs.append(Section("Per trajectory", [
            Table(tables.trajectory_table(results, h, "pos"), caption=f"Position RMSE [m], {h} frames, mean ± 95% CI over runs.")
            for h in s.horizons]))
    if figures:
        secs.append(Section("Figures", list(figures)))
    secs.append(Section("Assumptions", [Text("Every value the paper does not give, as used here."),
                                        Table(tables.assumptions_table(), ["name", "value", "unit", "rationale"])]))
    secs.append(Section("Errata", [Text("The paper's printed equations against the derivation (notebook 00)."),
                                   Table(tables.errata_table(), ["label", "quantity", "verdict", "consequence"])]))
    if prov is not None:
        secs.append(Section("Provenance", [Table(provenance_rows(prov))]))
    return secs


HEADLINE_START = "<!-- headline:start (written by notebooks/07_report.ipynb; do not edit) -->"
HEADLINE_END = "<!-- headline:end -->"


def headline_markdown(results, claim_rows: Sequence[dict], horizon: int = 4) -> str:
    """The repository README's headline: table 2 (4 frames) in brief, beside the paper, and the verdicts."""
    from . import tables
    from ..paper import LABELS
    rows = []
    for r in tables.results_values(results, horizon):
        def cell(col):
            m, ci, paper = r.get(f"{col}_mean"), r.get(f"{col}_ci"), r.get(f"{col}_paper")
            ours = "—" if m is None or m != m else (f"{m:.3f}" if col.startswith("tc") else tables.fmt_mean_ci(m, ci))
            return ours, "—" if paper is None or paper != paper else f"{paper:g}"
        row = {"filter": LABELS.get(r["filter"], r["filter"])}
        for col, title in (("pos_if", "position w/IF [m]"), ("pos", "position wo/IF [m]"), ("tc_if", "Tc/Tcmin w/IF")):
            ours, paper = cell(col)
            row[f"{title}"] = ours
            row[f"paper {title.split(' [')[0]}"] = paper
        rows.append(row)
    counts = {}
    for c in claim_rows:
        counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
    s = results.settings
    lines = [f"**{horizon}-frame prediction** ({len(s.trajectories)} trajectories × {s.runs} runs, profile "
             f"`{s.profile}`; ours: mean ± 95% CI over runs; the paper's value beside it):", "",
             markdown_table(rows).rstrip("\n"), "",
             "Claims of §5–§6: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) +
             ". Everything else — tables 1–3, every figure, the claims with their numbers, the assumptions and the "
             "errata — is in [report/README.md](report/README.md) (and `report/index.html`)."]
    return "\n".join(lines)


def update_readme(path: Path, block: str) -> bool:
    """Replace the text between the headline markers of ``path``; False when the markers are absent."""
    path = Path(path)
    text = path.read_text() if path.exists() else ""
    if HEADLINE_START not in text or HEADLINE_END not in text:
        return False
    head, rest = text.split(HEADLINE_START, 1)
    _, tail = rest.split(HEADLINE_END, 1)
    path.write_text(head + HEADLINE_START + "\n" + block.strip() + "\n" + HEADLINE_END + tail)
    return True
