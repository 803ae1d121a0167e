"""The report pages and notebooks as a reader sees them: math rendered (not raw LaTeX), the paper's
figures in its order with its captions, figures inline in the executed notebooks, where the study's
cells came from, every notebook's duration. (The browser's view: test_report_browser.py.)"""

import json
import os
import re
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from paperkit import study as st
from paperkit.presentation import captions, report, report_html, tables, texmath
from test_paper_transcription import _tex_path

ROOT = Path(__file__).resolve().parents[1]
REPORT = Path(os.environ.get("PAPERKIT_REPORT_ROOT", ROOT)) / "report"


def _visible_text(page: str) -> str:
    """The page's text without tags, attributes, styles or the hidden glyph outlines."""
    page = re.sub(r"<style>.*?</style>|<svg.*?</svg>|<code>.*?</code>", " ", page, flags=re.S)
    return re.sub(r"<[^>]+>", " ", page)


# ---- math --------------------------------------------------------------------------------------
def test_errata_math_renders_without_fallback():
    """Every quantity, printed and derived matrix and consequence of the errata renders with mathtext
    (matrices laid out here), none falls back to the Unicode reading."""
    r = texmath.MathRenderer()
    pieces = 0
    for row in tables.errata_table():
        for col in ("quantity", "printed", "derived", "consequence"):
            for is_math, p in texmath.split_math(row[col]):
                if is_math:
                    assert r.svg(p).startswith("<svg"), p
                    pieces += 1
    assert pieces > 40 and r.failures == []
    assert r.defs().count("<path id=") > 20


def test_matrix_layout_is_a_grid():
    """A 2×2 matrix is wider than either row alone and taller than one row; the brackets are drawn."""
    r = texmath.MathRenderer()
    one, row = r.box("a"), r.box(r"a\ b")
    m = r.box(r"\left[\begin{matrix}a & b\\c & d\end{matrix}\right]")
    assert m.width > row.width and m.ascent + m.descent > 2 * (one.ascent + one.descent)
    assert len(m.uses) == 4 and len(m.strokes) == 2


def test_delimit_and_mark_math():
    """Undelimited TeX in a text gets $…$; equation labels with underscores stay text."""
    d = texmath.delimit_math
    assert d("so A_22 and B_2 are unaffected") == "so $A_22$ and $B_2$ are unaffected"
    assert d("dyn_lcs and dyn_lcs2 carry it; mot_dyn1") == "dyn_lcs and dyn_lcs2 carry it; mot_dyn1"
    assert d(r"P_1^T P_1 = \left[\begin{matrix}1 & 0\\0 & 1\end{matrix}\right], so") == \
        r"$P_1^T P_1 = \left[\begin{matrix}1 & 0\\0 & 1\end{matrix}\right]$, so"
    assert d("a_3 I^{-1} P_1^T without the H^{-1}") == "$a_3 I^{-1} P_1^T$ without the $H^{-1}$"
    m = texmath.mark_math
    assert m(r"\dot\theta\,\mathbf z^r\times\mathbf v^r_p") == r"$\dot\theta\,\mathbf z^r\times\mathbf v^r_p$"
    assert m("B_2, row 2") == "$B_2$, row 2" and m("discretization") == "discretization"
    assert m(r"B_2\ \text{prefactor}") == r"$B_2\ \text{prefactor}$"
    assert texmath.split_math("costs $5 and $x^w$") == [(False, "costs $5 and "), (True, "x^w")]


def test_pages_render_math_not_latex():
    """The HTML page shows the errata and a caption's $x^w$ as SVG (no TeX in its text); the Markdown
    page hands the TeX to the repository host as $`…`$ (a '|' inside it escaped for the table)."""
    secs = [report_html.Section("Errata", [report_html.Table(tables.errata_table(), ["label", "quantity", "consequence"])]),
            report_html.Section("T", [report_html.Text("Components $x^w$ and $y^w$, and `code_x^2` kept.")])]
    page = report_html.render_html(secs)
    text = _visible_text(page)
    assert not re.search(r"\\[A-Za-z]+|[_^]\{|\$", text), re.findall(r".{30}(?:\\[A-Za-z]+|[_^]\{|\$).{30}", text)[:5]
    assert page.count('<svg class="math"') > 30 and "<code>code_x^2</code>" in page
    md = report_html.render_markdown(secs)
    assert "$`x^w`$" in md and r"$`\sigma_{\ddot\theta}`$" in md
    assert r"$`P(y_k\|\hat y_k,S_k)\ \text{normalization}`$" in md


def test_write_table_keeps_math_in_every_format(tmp_path, monkeypatch):
    """report/tables: the Markdown has $`…`$, the LaTeX keeps $…$ while escaping the text around it;
    write_table returns nothing (a notebook cell ending with it prints no stamp)."""
    monkeypatch.setenv("PAPERKIT_OUTPUT", str(tmp_path))
    assert report.write_table([{"q": "$x_1$", "note": "rate_T2 at 5%"}], "t") is None
    d = tmp_path / "report" / "tables"
    assert "$`x_1`$" in (d / "t.md").read_text()
    assert r"$x_1$ & rate\_T2 at 5\%" in (d / "t.tex").read_text()


# ---- figures -----------------------------------------------------------------------------------
def test_captions_match_the_papers_latex():
    """Each caption in captions.PAPER_FIGURES is the paper's \\caption before its \\label, in the paper's
    numbering (skipped when the LaTeX source is not next to the repository)."""
    p = _tex_path()
    if p is None:
        pytest.skip("the paper's LaTeX source is not next to the repository")
    tex = p.read_text(encoding="utf-8", errors="replace")
    found = re.findall(r"\\caption\{(.*?)\}\s*\\label\{fig:([^}]*)\}", tex)
    assert [(f.latex, f.label) for f in captions.PAPER_FIGURES] == found
    assert [f.number for f in captions.PAPER_FIGURES] == list(range(1, len(found) + 1))


def test_caption_text_resolves_references():
    assert captions.by_label("Ntrj").text.endswith("second column of fig.\u00a05 for different noise realizations.")
    assert "Table\u00a02" in captions.by_label("robot_forces").text


def _fake_figures(directory: Path, names):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    directory.mkdir(parents=True, exist_ok=True)
    for i, n in enumerate(names):
        fig, ax = plt.subplots(figsize=(2, 1.5))
        ax.plot([0, 1], [0, i])
        fig.savefig(directory / f"{n}.png", dpi=40)
        plt.close(fig)
        (directory / f"{n}.json").write_text(json.dumps({"caption": f"ours for {n}, $x^w$", "notebook": f"0{i % 3}_nb",
                                                         "shows": f"trajectory 2, run {i + 1}"}))


def test_figures_in_the_papers_order_with_both_captions(tmp_path):
    """The paper's figures first, in its order, each with the paper's caption beside ours and the run it
    shows; the other figures after them."""
    _fake_figures(tmp_path, ["zeta_extra", "PF_4fr", "diff_traj", "alpha_extra", "Ntrj"])
    figs = report_html.figures_from(tmp_path)
    paper, rest = report_html.order_figures(figs)
    assert [f.name for f in paper] == ["diff_traj", "Ntrj", "PF_4fr"]
    assert [f.paper.number for f in paper] == [5, 6, 11] and {f.name for f in rest} == {"zeta_extra", "alpha_extra"}
    secs = [report_html.Section("Figures of the paper", paper), report_html.Section("Other figures", rest)]
    page = report_html.render_html(secs)
    assert page.index('id="fig-diff_traj"') < page.index('id="fig-Ntrj"') < page.index('id="fig-PF_4fr"') < \
        page.index('id="fig-alpha_extra"')
    assert "Figure 5 of the paper" in page and "Six different reference trajectories employed in the simulations." in page
    assert "Shows: trajectory 2, run 3" in page
    md = report_html.render_markdown(secs)
    assert "| The paper, figure 5 | Here (`diff_traj`, notebook 02_nb) |" in md
    assert "| Six different reference trajectories employed in the simulations. | ours for diff_traj, $`x^w`$ |" in md


def test_save_figure_shows_the_figure_inline_and_returns_nothing(tmp_path, monkeypatch):
    """In a notebook kernel save_figure displays a moderate-dpi PNG under the cell, closes the figure and
    returns None (no provenance dict printed); it records the run the figure shows."""
    import IPython
    import IPython.display
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    shown = []
    monkeypatch.setattr(IPython, "get_ipython", lambda: SimpleNamespace(kernel=object()))
    monkeypatch.setattr(IPython.display, "display", lambda obj: shown.append(obj))
    monkeypatch.setenv("PAPERKIT_OUTPUT", str(tmp_path))
    fig, ax = plt.subplots(figsize=(5, 2.5))
    ax.plot([0, 1])
    assert report.save_figure(fig, "demo", "00_test", caption="c", shows="trajectory 2, run 1") is None
    assert not plt.fignum_exists(fig.number)
    assert len(shown) == 1 and shown[0].format == "png" and shown[0].data[:4] == b"\x89PNG"
    assert json.loads((tmp_path / "figures" / "demo.json").read_text())["shows"] == "trajectory 2, run 1"
    w = int.from_bytes(shown[0].data[16:20], "big")
    assert w <= 5 * report.INLINE_DPI + 2


# ---- the executed notebooks that readers open --------------------------------------------------
def _executed():
    d = REPORT / "notebooks"
    return [d / f"{n}.ipynb" for n in report.notebook_names() if (d / f"{n}.ipynb").exists()]


def _save_figure_calls(nb: dict) -> int:
    src = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    return len(re.findall(r"report\.save_figure\(", src))


@pytest.mark.parametrize("path", _executed(), ids=lambda p: p.stem)
def test_committed_notebooks_show_their_figures(path):
    """Every figure a notebook saves appears inline in its executed copy (report/notebooks), and no cell
    prints a provenance dict."""
    nb = json.loads(path.read_text())
    outputs = [o for c in nb["cells"] if c["cell_type"] == "code" for o in c.get("outputs", [])]
    images = sum("image/png" in o.get("data", {}) for o in outputs)
    assert images >= _save_figure_calls(nb), f"{images} inline images for {_save_figure_calls(nb)} figures"
    stray = [o for o in outputs if o.get("output_type") == "execute_result"
             and "".join(o.get("data", {}).get("text/plain", "")).startswith("{'commit'")]
    assert stray == []


def test_committed_notebooks_are_the_current_ones():
    """report/notebooks holds an executed copy of each notebook and nothing else (no stale layout)."""
    d = REPORT / "notebooks"
    assert sorted(p.stem for p in d.glob("*.ipynb")) == report.notebook_names()


# ---- provenance ----------------------------------------------------------------------------------
def test_notebook_durations_cover_the_running_notebook(tmp_path):
    """Durations from papermill's record, only of the given notebooks, plus the running one's."""
    for stem, dur in (("00_a", 1.5), ("06_report", 9.0)):
        (tmp_path / f"{stem}.ipynb").write_text(json.dumps({"metadata": {"papermill": {"duration": dur}}}))
    d = report.notebook_durations(tmp_path, ["00_a", "07_report"], current=("07_report", 2.25))
    assert d == {"00_a": 1.5, "07_report": 2.25}
    rows = report_html.provenance_rows({"notebook_durations_s": d, "current_notebook": "07_report"})
    assert {"item": "notebook 07_report", "value": "2.2 s (this notebook, until the report was written)"} in rows


def test_study_sources_say_where_the_cells_came_from(tmp_path):
    """Each configuration's cache file, when it was written and whether it was loaded; the commit from the
    cell when it records one, else from the notebook whose run wrote it."""
    s = st.settings_for("smoke", filters=("ekf",))
    t_before = time.time() - 1
    st.run_study(s, cache=tmp_path, timing=False, progress=False)
    executed = tmp_path / "05.ipynb"
    now = time.time()
    from datetime import datetime, timezone
    iso = lambda t: datetime.fromtimestamp(t, timezone.utc).isoformat()    # noqa: E731
    executed.write_text(json.dumps({"metadata": {"papermill": {"start_time": iso(t_before), "end_time": iso(now + 1)}}}))
    src = report.study_sources(s, since=time.time() + 5, cache=tmp_path, computed_by={"05": (executed, "abc123")})
    assert src["code_hash"] == st.code_hash() and [c["configuration"] for c in src["cells"]] == ["ekf +IF", "ekf"]
    # the study records the computing commit in every cache file, which wins over the notebook's window
    assert all(c["exists"] and c["loaded"] and c["commit"] and c["commit_source"] == "recorded in the cell"
               for c in src["cells"])
    assert src["timing"]["exists"] is False
    # a cell that records its commit (when the study stores one) is believed first
    path = tmp_path / "smoke" / src["cells"][0]["file"]
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "__commit__"}
    np.savez(path, __commit__=np.array("f00d"), **arrays)
    again = report.study_sources(s, since=t_before, cache=tmp_path, computed_by={"05": (executed, "abc123")})
    assert again["cells"][0]["commit"] == "f00d" and again["cells"][0]["commit_source"] == "recorded in the cell"
    assert not again["cells"][0]["loaded"]
    rows = report_html.study_rows({"study_sources": again})
    assert rows[0]["commit"] == "f00d" and rows[1]["commit from"] == "recorded in the cell"
    summary = {r["item"]: r["value"] for r in report_html.provenance_rows({"study_sources": again})}
    assert summary["study code hash"].startswith(f"`{st.code_hash()}`")


# ---- the bottom line, the new sections, links, the README's durations (issue 12) ----------------------
def _summary_pages(tmp_path, links=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from paperkit import claims
    from paperkit.presentation import summary
    from test_tables_claims import fake_results, good_head, good_pos, good_tc
    for name in ("atlas_ours_vs_paper", "atlas_distance", "smoothness_zoom"):
        fig, ax = plt.subplots(figsize=(1, 1))
        ax.plot([0, 1])
        fig.savefig(tmp_path / f"{name}.png")
        plt.close(fig)
    res = fake_results(good_pos, good_head, good_tc)
    rows = claims.evaluate(res)
    figs = report_html.figures_from(tmp_path)
    atlas_rows = [{"reading": "default", "d": 1.1}, {"reading": "Q x10", "d": 0.9}]
    extra = summary.atlas_sections(atlas_rows, None, None, None, {f.name: f for f in figs})
    bottom = summary.bottom_line(res, rows, atlas_rows)
    secs = report_html.report_sections(res, rows, figs, summary=bottom, links=links, sections=extra)
    return secs, bottom


def test_summary_comes_first_with_the_bottom_line_and_its_figure(tmp_path):
    """The first section holds the computed bottom line and the ours-against-the-paper figure; the atlas
    section follows the claims; a figure shown in a section is not repeated under 'Other figures'."""
    secs, bottom = _summary_pages(tmp_path)
    titles = [s.title for s in secs]
    assert titles[0] == "Summary" and secs[0].items[0].text == bottom and bottom.startswith("**Bottom line.**")
    assert secs[0].items[1].name == "atlas_ours_vs_paper"
    assert titles.index("The atlas: every reading of what the paper leaves unstated") > titles.index("Claims of §5 and §6")
    assert "Other figures" not in titles          # every figure is shown in its section
    claims_sec = secs[titles.index("Claims of §5 and §6")]
    assert [f.name for f in claims_sec.items if isinstance(f, report_html.Figure)] == ["smoothness_zoom"]
    md = report_html.render_markdown(secs, "t")
    assert md.index("Bottom line") < md.index("## Table 2") and "**Q x10** (d = 0.90" in md
    assert "## Assumptions" in md and "zigzag" in md      # the reference trajectories as assumptions


def test_links_render_as_anchors_to_the_repository_files(tmp_path):
    """[text](address) marks become <a href> links in the HTML (relative, no resource is loaded) and stay
    Markdown links; the links name the notebooks, the CSV tables and paperkit/claims.py."""
    from paperkit.presentation import summary
    links = summary.links_text(["05_simulation_study"], ["claims", "table2"])
    secs, _ = _summary_pages(tmp_path, links)
    page = report_html.render_html(secs, "t")
    assert '<a href="notebooks/05_simulation_study.ipynb">05_simulation_study</a>' in page
    assert '<a href="tables/claims.csv">claims</a>' in page and '<a href="../paperkit/claims.py">' in page
    assert "[claims](tables/claims.csv)" in report_html.render_markdown(secs, "t")
    assert (ROOT / "paperkit" / "claims.py").exists() and (ROOT / "notebooks" / "05_simulation_study.ipynb").exists()


def test_readme_durations_block_is_the_provenance_s():
    """The README's durations sentence (between its markers) is the one the committed provenance gives:
    no typed duration. (After a code change the lead's `make report` rewrites both together.)"""
    from paperkit.presentation import summary
    text = (ROOT / "README.md").read_text()
    assert summary.DURATIONS_START in text and summary.DURATIONS_END in text
    block = text.split(summary.DURATIONS_START, 1)[1].split(summary.DURATIONS_END, 1)[0].strip()
    prov = json.loads((ROOT / "report" / "provenance.json").read_text())
    assert block == summary.durations_markdown(prov)
    outside = text.replace(block, "")
    assert not re.search(r"about \d+(?:½)? minutes", outside), "a typed duration outside the marked block"


def test_no_output_cites_a_file_missing_from_the_repository():
    """Assumption rationales and claims' texts name no file that is not in the repository (e.g. design notes
    a reader does not have)."""
    from paperkit.presentation import tables
    from paperkit import paper
    texts = [r["rationale"] for r in tables.assumptions_table()] + list(paper.TEXT_CLAIMS.values())
    for t in texts:
        for name in re.findall(r"\b[\w/.-]+\.(?:md|py|ipynb|tex)\b", t):
            assert list(ROOT.rglob(Path(name).name)), (name, t[:80])


def test_readme_headline_starts_with_the_bottom_line(tmp_path):
    """The README's headline block is the bottom line, then table 2 in brief; update_readme rewrites only the
    text between the given markers."""
    from paperkit import claims
    from paperkit.presentation import summary
    from test_tables_claims import fake_results, good_head, good_pos, good_tc
    res = fake_results(good_pos, good_head, good_tc)
    rows = claims.evaluate(res)
    bottom = summary.bottom_line(res, rows)
    head = report_html.headline_markdown(res, rows, summary=bottom)
    assert head.startswith("**Bottom line.**") and head.index("**4-frame prediction**") > len(bottom)
    readme = tmp_path / "README.md"
    readme.write_text(f"a\n{summary.DURATIONS_START}\nold\n{summary.DURATIONS_END}\nb\n")
    assert report_html.update_readme(readme, "new", summary.DURATIONS_START, summary.DURATIONS_END)
    assert readme.read_text() == f"a\n{summary.DURATIONS_START}\nnew\n{summary.DURATIONS_END}\nb\n"
    assert not report_html.update_readme(readme, "x")          # no headline markers: untouched
