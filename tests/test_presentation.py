"""paperkit.presentation: the one Markdown renderer and the tables and figures moved out of the notebooks."""

from paperkit.presentation import report, report_html


# ---- the one Markdown renderer -----------------------------------------------------------------
def test_markdown_table_cells():
    """Floats to 4 significant digits, containers as JSON, None empty; '|' and newlines cannot break a row."""
    rows = [{"a": 0.123456, "b": None, "c": "x|y", "d": [1, 2], "e": "two\nlines"}]
    md = report.markdown_table(rows)
    assert md.splitlines() == ["| a | b | c | d | e |", "|---|---|---|---|---|",
                               "| 0.1235 |  | x\\|y | [1, 2] | two lines |"]
    assert report.markdown_table(rows, ["c", "a"]).splitlines()[0] == "| c | a |"


def test_report_pages_use_the_same_renderer():
    """A table in the Markdown report page is exactly markdown_table's output, under its caption."""
    rows = [{"k": 1.0 / 3.0, "v": (1, "a")}, {"k": None, "v": "p|q"}]
    page = report_html.render_markdown([report_html.Section("S", [report_html.Table(rows, caption="Cap")])])
    assert "*Cap*\n\n" + report.markdown_table(rows) in page
    html = report_html.render_html([report_html.Section("S", [report_html.Table(rows)])])
    assert "<td>0.3333</td>" in html and "<td>[1, &quot;a&quot;]</td>" in html
