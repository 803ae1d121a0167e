"""Render the report: one self-contained HTML page and a Markdown page for a repository host.

A report is a list of :class:`Section`, each holding :class:`Text`, :class:`Table`,
:class:`Figure` and :class:`Code` items. :func:`render_html` inlines the CSS, embeds every
figure as a base64 PNG and renders math to inline SVG (:mod:`.texmath`), so ``report/index.html``
opens anywhere, offline, with nothing beside it (no external script, style sheet, font or image).
:func:`render_markdown` links the figures instead (``../figures/NAME.png`` from ``report/README.md``)
so that a repository host shows them, and leaves the math to it (``$`…`$``).

Text items, captions and table cells understand four inline marks: ```code```, ``**bold**``,
``$math$`` and links ``[text](address)``. Numbers never wrap: table cells that hold numbers do not break, and ``±`` binds to
its neighbours.
"""

from __future__ import annotations

import base64
import html
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from . import captions as _captions
from .report import _md_text, markdown_table, table_cells, table_columns
from .texmath import MathRenderer, split_math

__all__ = ["Section", "Text", "Table", "Figure", "Code", "figures_from", "order_figures", "render_html",
           "render_markdown", "report_sections", "provenance_rows", "study_rows", "VERDICT_CLASS"]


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
    caption: str = ""             # ours
    name: str = ""
    shows: str = ""               # which trajectory and run it draws
    notebook: str = ""            # the notebook that made it
    paper: _captions.PaperFigure | None = None     # the paper's figure of the same name, if any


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
th{background:#f3f4f6}tr:nth-child(even) td{background:#fafafa}td.num{white-space:nowrap}
td.ok{background:#dff3e3!important}td.partly{background:#fff4d6!important}td.bad{background:#fbe0e0!important}
td.na{background:#eee!important;color:#666}
figure{margin:1em 0 2.2em}figure img{max-width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:.9em;color:#333}.caps{display:grid;grid-template-columns:1fr 1fr;gap:.4em 1.2em;margin:.3em 0}
.caps h4{margin:0;font-size:.85em;color:#666;font-weight:600}.caps p{margin:0}.shows{color:#555;margin:.3em 0 0}
code,pre{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:.88em}
pre{background:#f6f8fa;padding:.8em;overflow-x:auto;border-radius:4px}svg.math{overflow:visible}.nw{white-space:nowrap}
"""


def _figure_meta(path: Path) -> dict:
    side = Path(path).with_suffix(".json")
    try:
        return json.loads(side.read_text()) if side.exists() else {}
    except (OSError, ValueError):
        return {}


def figures_from(directory: Path, names: Sequence[str] | None = None) -> list[Figure]:
    """The PNG figures of ``directory`` (in ``names`` order, else sorted), with the caption, the run
    shown and the notebook from their JSON sidecars, and the paper's figure of the same name."""
    directory = Path(directory)
    paths = [directory / f"{n}.png" for n in names] if names is not None else sorted(directory.glob("*.png"))
    out = []
    for p in paths:
        if not p.exists():
            continue
        meta = _figure_meta(p)
        out.append(Figure(p, meta.get("caption", "") or "", p.stem, meta.get("shows", "") or "",
                          meta.get("notebook", "") or "", _captions.by_label(p.stem)))
    return out


def order_figures(figures: Sequence[Figure]) -> tuple[list[Figure], list[Figure]]:
    """(the paper's figures in the paper's order, the others by notebook then name)."""
    by_name = {f.name: f for f in figures}
    paper = [by_name[p.label] for p in _captions.REPRODUCED if p.label in by_name]
    rest = sorted((f for f in figures if f not in paper), key=lambda f: (f.notebook, f.name))
    return paper, rest


# ---- HTML ----------------------------------------------------------------------------------------
_NUMERIC = re.compile(r"^[\s\d.,:;+\-−–±×%()\[\]<>=/~eE^ᵃᵇᶜ*—µ]*\d[\s\d.,:;+\-−–±×%()\[\]<>=/~eE^ᵃᵇᶜ*—µ]*$|^(?:n/a|---|—)$")


_LINK = re.compile(r"\[([^\]\n]+)\]\(([^)\s]+)\)")
_DATE = re.compile(r"\d{4}-\d\d-\d\d(?:T[\d:.]+(?:[+\-]\d\d:\d\d|Z)?)?")     # ISO dates never break


class _Html:
    """One page's renderer: the math renderer collects the glyphs the page uses."""

    def __init__(self):
        self.math = MathRenderer()

    def inline(self, s: str) -> str:
        parts = _LINK.split(str(s))
        if len(parts) > 1:                  # [text](address): text, then (text, address) pairs
            out = [self._inline(parts[0])]
            for i in range(1, len(parts), 3):
                out.append(f'<a href="{html.escape(parts[i + 1], quote=True)}">{self._inline(parts[i])}</a>')
                out.append(self._inline(parts[i + 2]))
            return "".join(out)
        return self._inline(s)

    def _inline(self, s: str) -> str:
        out = []
        for code_part, piece in _split_code(str(s)):
            if code_part:
                out.append(f"<code>{html.escape(piece)}</code>")
                continue
            for is_math, p in split_math(piece):
                if is_math:
                    out.append(self.math.svg(p))
                else:
                    t = html.escape(p).replace(" ± ", "\u00a0±\u00a0")
                    t = _DATE.sub(r'<span class="nw">\g<0></span>', t)
                    out.append(re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", t))
        return "".join(out)

    def table(self, t: Table) -> str:
        cols = table_columns(t.rows, t.columns)
        out = ["<table>"]
        if t.caption:
            out.append(f"<caption>{self.inline(t.caption)}</caption>")
        out.append("<thead><tr>" + "".join(f"<th>{self.inline(c)}</th>" for c in cols) + "</tr></thead><tbody>")
        for texts in table_cells(t.rows, cols):
            tds = []
            for text in texts:
                cls = VERDICT_CLASS.get(text) or ("num" if _NUMERIC.match(text) else None)
                tds.append((f'<td class="{cls}">' if cls else "<td>") + self.inline(text) + "</td>")
            out.append("<tr>" + "".join(tds) + "</tr>")
        out.append("</tbody></table>")
        return "\n".join(out)

    def figure(self, f: Figure) -> str:
        data = base64.b64encode(Path(f.path).read_bytes()).decode("ascii")
        alt = html.escape(_plain(f.caption or f.name), quote=True)
        head = (f"Figure {f.paper.number} of the paper (<code>{html.escape(f.name)}</code>)" if f.paper
                else f"<code>{html.escape(f.name)}</code>") + (f", notebook {html.escape(f.notebook)}" if f.notebook else "")
        if f.paper:
            caps = (f'<div class="caps"><h4>The paper</h4><h4>Here</h4><p>{self.inline(f.paper.text)}</p>'
                    f"<p>{self.inline(f.caption)}</p></div>")
        else:
            caps = f"<p>{self.inline(f.caption)}</p>" if f.caption else ""
        shows = f'<p class="shows">Shows: {self.inline(f.shows)}</p>' if f.shows else ""
        return (f'<figure id="fig-{html.escape(f.name, quote=True)}"><img alt="{alt}" src="data:image/png;base64,{data}">'
                f"<figcaption><strong>{head}</strong>{caps}{shows}</figcaption></figure>")


def _split_code(s: str) -> list[tuple[bool, str]]:
    parts = re.split(r"`([^`]+)`", s)
    return [(i % 2 == 1, p) for i, p in enumerate(parts) if p]


def _plain(s: str) -> str:
    """Text without marks, for alt text: math as its Unicode reading."""
    from .texmath import unicode_fallback
    return "".join(unicode_fallback(p) if m else p for m, p in split_math(s)).replace("`", "")


def render_html(sections: Sequence[Section], title: str = "paperkit report", subtitle: str = "") -> str:
    """A self-contained HTML page: inline CSS, figures as base64 PNG, math as inline SVG, tables as HTML."""
    w = _Html()
    body = [f"<h1>{w.inline(title)}</h1>"]
    if subtitle:
        body.append(f'<p class="subtitle">{w.inline(subtitle)}</p>')
    body.append("<nav><ol>" + "".join(f'<li><a href="#{s.anchor}">{w.inline(s.title)}</a></li>'
                                      for s in sections) + "</ol></nav>")
    for s in sections:
        body.append(f'<section id="{s.anchor}"><h2>{w.inline(s.title)}</h2>')
        for it in s.items:
            if isinstance(it, Text):
                body += [f"<p>{w.inline(p.strip())}</p>" for p in it.text.split("\n\n") if p.strip()]
            elif isinstance(it, Table):
                body.append(w.table(it))
            elif isinstance(it, Figure):
                body.append(w.figure(it))
            elif isinstance(it, Code):
                body.append(f"<pre>{html.escape(it.text)}</pre>")
            else:
                raise TypeError(f"report item {it!r}: expected Text, Table, Figure or Code")
        body.append("</section>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{html.escape(_plain(title))}</title><style>{_CSS}</style></head>\n<body>\n"
            + w.math.defs() + "\n" + "\n".join(body) + "\n</body></html>\n")


# ---- Markdown ----------------------------------------------------------------------------------
def _md_table(t: Table) -> str:
    lines = [f"*{_md_text(t.caption, 'github')}*", ""] if t.caption else []
    return "\n".join(lines + [markdown_table(t.rows, t.columns, math="github").rstrip("\n")])


def _md_figure(f: Figure, link: str) -> list[str]:
    out = [f"![{_plain(f.caption or f.name)}]({link})", ""]
    where = f"`{f.name}`" + (f", notebook {f.notebook}" if f.notebook else "")
    if f.paper:
        out += [markdown_table([{f"The paper, figure {f.paper.number}": f.paper.text, f"Here ({where})": f.caption}],
                               math="github").rstrip("\n"), ""]
    else:
        out += [f"**{where}**" + (f". {_md_text(f.caption, 'github')}" if f.caption else ""), ""]
    if f.shows:
        out += [f"Shows: {_md_text(f.shows, 'github')}", ""]
    return out


def render_markdown(sections: Sequence[Section], title: str = "paperkit report", subtitle: str = "",
                    figure_link: Callable[[Figure], str] | None = None) -> str:
    """Markdown for a repository host; figures are linked (default ``../figures/NAME.png``), math is ``$`…`$``."""
    link = figure_link or (lambda f: f"../figures/{Path(f.path).name}")
    out = [f"# {title}", ""]
    if subtitle:
        out += [subtitle, ""]
    out += [f"{i}. [{s.title}](#{s.anchor})" for i, s in enumerate(sections, 1)] + [""]
    for s in sections:
        out += [f"## {s.title}", ""]
        for it in s.items:
            if isinstance(it, Text):
                out += [_md_text(it.text.strip(), "github"), ""]
            elif isinstance(it, Table):
                out += [_md_table(it), ""]
            elif isinstance(it, Figure):
                out += _md_figure(it, link(it))
            elif isinstance(it, Code):
                out += ["```", it.text.rstrip(), "```", ""]
            else:
                raise TypeError(f"report item {it!r}: expected Text, Table, Figure or Code")
    return "\n".join(out).rstrip() + "\n"


# ---- the standard report ----------------------------------------------------------------------
def _short(commit) -> str:
    """'2329b61b86' of a commit hash, keeping a ' (dirty)' after it; 'not recorded' without one."""
    if not commit:
        return "not recorded"
    head, _, rest = str(commit).partition(" ")
    return head[:10] + (f" {rest}" if rest else "")


def provenance_rows(prov: dict) -> list[dict]:
    """A short key/value summary of a provenance stamp (paperkit.presentation.report.provenance)."""
    rows = [{"item": k, "value": prov.get(k)} for k in ("commit", "dirty", "params_hash", "date")]
    m = prov.get("machine") or {}
    rows.append({"item": "machine", "value": f"{m.get('platform', '')} ({m.get('cpus', '?')} CPUs)"})
    v = prov.get("versions") or {}
    rows.append({"item": "versions", "value": ", ".join(f"{k} {x}" for k, x in v.items())})
    src = prov.get("study_sources")
    if src:
        cells = [c for c in src["cells"] if c.get("exists")]
        loaded = sum(bool(c.get("loaded")) for c in cells)
        when = sorted(c["written"] for c in cells)
        rows.append({"item": "study cells", "value": f"{loaded} of {len(src['cells'])} loaded from the cache "
                     f"`{src['cache']}`, {len(cells) - loaded} computed by this notebook"
                     + (f"; written {when[0]} to {when[-1]}" if when else "")})
        rows.append({"item": "study code hash", "value": f"`{src['code_hash']}` (every cell's cache key includes it: "
                     "the cells were computed by the code of this commit's study engine)"})
        commits = {}
        for c in cells:
            commits.setdefault((_short(c.get("commit")), c.get("commit_source") or "the cache files do not store it"),
                               []).append(c["configuration"])
        rows.append({"item": "study cells computed at commit", "value": "; ".join(
            f"{k} ({why}): {len(v)} cells" for (k, why), v in commits.items()) or "—"})
        t = src.get("timing") or {}
        if t.get("exists"):
            rows.append({"item": "study timings", "value": f"{'loaded from' if t.get('loaded') else 'measured into'} "
                         f"`{t['file']}`, written {t['written']}, commit {_short(t.get('commit'))}"})
    if prov.get("study_filter_time_s") is not None:
        rows.append({"item": "study: filter time summed over the cells (when computed)",
                     "value": f"{prov['study_filter_time_s']:.1f} s"})
    if prov.get("study_load_s") is not None:
        rows.append({"item": "study: run_study in the report notebook", "value": f"{prov['study_load_s']:.1f} s"})
    current = prov.get("current_notebook")
    for nb, sec in (prov.get("notebook_durations_s") or {}).items():
        rows.append({"item": f"notebook {nb}", "value": f"{sec:.1f} s"
                     + (" (this notebook, until the report was written)" if nb == current else "")})
    return rows


def study_rows(prov: dict) -> list[dict]:
    """One row per study cell of ``prov['study_sources']``: its cache file, when it was written, whether
    it was loaded, and the commit that computed it (with where that is known from)."""
    src = prov.get("study_sources") or {}
    out = []
    for c in list(src.get("cells", [])) + ([src["timing"]] if src.get("timing") else []):
        out.append({"configuration": c["configuration"], "cache file": f"`{c['file']}`",
                    "written (UTC)": c.get("written", "missing"),
                    "loaded": "yes" if c.get("loaded") else ("no" if c.get("exists") else "—"),
                    "commit": _short(c.get("commit")), "commit from": c.get("commit_source") or "—"})
    return out


def report_sections(results, claim_rows: Sequence[dict], figures: Sequence[Figure] = (),
                    prov: dict | None = None, headline: int = 4, trajectories: bool = True,
                    summary: str | None = None,
                    summary_figures: Sequence[str] = ("ours_vs_paper", "atlas_ours_vs_paper"),
                    links: str | None = None, sections: Sequence[Section] = (),
                    claim_figures: Sequence[str] = ("smoothness_zoom",)) -> list[Section]:
    """The report's sections: the summary (the bottom line ``summary``, :func:`paperkit.presentation.summary.
    bottom_line`, with the figures named in ``summary_figures``), headline table, claims, the other
    tables, ``sections`` (the atlas, the replication, sensitivity, consistency, the optional ones), the
    figures named in ``claim_figures`` beside the claims,
    figures, assumptions (with the reference trajectories), errata, provenance and ``links``."""
    from . import tables
    from .summary import trajectories_table
    s = results.settings
    counts = {v: sum(r["verdict"] == v for r in claim_rows) for v in VERDICT_CLASS}
    hs = [h for h in s.horizons if h in (1, 4, 8)]
    head = headline if headline in hs else (hs[0] if hs else None)
    num = {1: 1, 4: 2, 8: 3}
    by_name = {f.name: f for f in figures}
    used = {f.name for sec in sections for f in sec.items if isinstance(f, Figure)}
    top = [Text(summary)] if summary else []
    top += [by_name[n] for n in summary_figures if n in by_name and summary]
    used |= {n for n in summary_figures if n in by_name and summary}
    beside_claims = [by_name[n] for n in claim_figures if n in by_name]
    used |= {f.name for f in beside_claims}
    secs = [Section("Summary", top + [Text(
        f"Profile `{s.profile}`: {len(results.cells)} configurations "
        f"({', '.join(tables.paper.LABELS[n] for n in tables.paper.FILTER_ORDER if n in s.filters)}), "
        f"{len(s.trajectories)} trajectories × {s.runs} runs of {s.steps} steps, horizons {list(s.horizons)}, "
        f"seed {s.seed}. Our cells: mean ± 95% CI over all runs; ᵃ/ᵇ/ᶜ = best, second, third in the column "
        "(lower is better; cells whose 95% intervals overlap share a rank). The paper's value and printed rank "
        "sit beside each of ours.\n\n"
        "Claims of §5–§6: " + ", ".join(f"{n} {v}" for v, n in counts.items()) + ".")]
        + ([Text(links)] if links else []))]
    if head is not None:
        secs.append(Section(f"Table {num[head]} ({head} frames) beside the paper", [
            Table(tables.results_table(results, head), tables.display_columns(),
                  f"Table {num[head]}: {head}-frame prediction. 'n/a': filter not run; '---': the PF has no IF.")]))
    secs.append(Section("Claims of §5 and §6", [
        Table(claim_rows, ["claim", "paper says", "we find", "verdict", "reason"]),
        Text("Verdict thresholds are stated in `paperkit.claims` (each check's docstring and its named constants): "
             "differences inside the 95% intervals are ties, an effect must reach the paper's order, timing "
             "differences inside the Tc intervals are not testable at this resolution."), *beside_claims]))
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
    secs += list(sections)
    if trajectories:
        secs.append(Section("Per trajectory", [
            Table(tables.trajectory_table(results, h, "pos"), caption=f"Position RMSE [m], {h} frames, mean ± 95% CI over runs.")
            for h in s.horizons]))
    if figures:
        paper_figs, other_figs = order_figures(figures)
        other_figs = [f for f in other_figs if f.name not in used]
        missing = [f"{p.number} ({p.label})" for p in _captions.REPRODUCED if p not in [f.paper for f in paper_figs]]
        intro = ("The paper's figures in its order, each with the paper's caption beside ours and the trajectory and "
                 "run it shows. Figures 1–4 of the paper are drawings of the robot and a diagram of the team's system, "
                 "with nothing to reproduce.")
        if missing:
            intro += " Not made in this run: figure " + ", ".join(missing) + "."
        secs.append(Section("Figures of the paper", [Text(intro), *paper_figs]))
        if other_figs:
            secs.append(Section("Other figures", [Text("Figures the paper does not have, by notebook."), *other_figs]))
    secs.append(Section("Assumptions", [Text("Every value the paper does not give, as used here."),
                                        Table(tables.assumptions_table(), ["name", "value", "unit", "rationale"]),
                                        Text("The six reference trajectories: the paper shows them only as plots "
                                             "(figure diff_traj) and names the kinds of motion they cover; these are "
                                             "ours."),
                                        Table(trajectories_table())]))
    secs.append(Section("Errata", [Text("The paper's printed equations against the derivation (notebook 00)."),
                                   Table(tables.errata_table(), ["label", "quantity", "verdict", "consequence"])]))
    if prov is not None:
        items = [Table(provenance_rows(prov))]
        if prov.get("study_sources"):
            items += [Text("Where each cell of the study came from (the cache files are keyed on the settings and "
                           "the code hash; a cell written before this notebook started was loaded):"),
                      Table(study_rows(prov))]
        secs.append(Section("Provenance", items))
    return secs


HEADLINE_START = "<!-- headline:start (written by notebooks/09_report.ipynb; do not edit) -->"
HEADLINE_END = "<!-- headline:end -->"


def headline_markdown(results, claim_rows: Sequence[dict], horizon: int = 4, summary: str | None = None) -> str:
    """The repository README's headline: the bottom line ``summary`` (when given), table 2 (4 frames) in
    brief, beside the paper, and the verdicts."""
    from . import tables
    from ..paper import LABELS
    rows = []
    for r in tables.results_values(results, horizon):
        row = {"filter": LABELS.get(r["filter"], r["filter"])}
        for col, title in (("pos_if", "position w/IF [m]"), ("pos", "position wo/IF [m]"), ("tc_if", "Tc/Tcmin w/IF")):
            m, ci, paper = r.get(f"{col}_mean"), r.get(f"{col}_ci"), r.get(f"{col}_paper")
            if m is None or m != m:
                row[title] = "—"
            else:
                row[title] = f"{m:.3f}" if col.startswith("tc") else tables.MeanCI(m, ci)
            row[f"paper {title.split(' [')[0]}"] = "—" if paper is None or paper != paper else tables.paper_text(paper, col)
        rows.append(row)
    tables.format_ci_columns(rows)
    counts = {}
    for c in claim_rows:
        counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
    s = results.settings
    lines = ([_md_text(summary, "github"), ""] if summary else []) + [f"**{horizon}-frame prediction** ({len(s.trajectories)} trajectories × {s.runs} runs, profile "
             f"`{s.profile}`; ours: mean ± 95% CI over runs; the paper's value beside it):", "",
             markdown_table(rows).rstrip("\n"), "",
             "Claims of §5–§6: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) +
             ". Everything else — tables 1–3, every figure, the claims with their numbers, the assumptions and the "
             "errata — is in [report/README.md](report/README.md) (and `report/index.html`)."]
    return "\n".join(lines)


def update_readme(path: Path, block: str, start: str = HEADLINE_START, end: str = HEADLINE_END) -> bool:
    """Replace the text between the markers ``start`` and ``end`` (the headline's by default) of ``path``;
    False when the markers are absent."""
    path = Path(path)
    text = path.read_text() if path.exists() else ""
    if start not in text or end not in text:
        return False
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    path.write_text(head + start + "\n" + block.strip() + "\n" + end + tail)
    return True
