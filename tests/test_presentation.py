"""paperkit.presentation: the one Markdown renderer, and the tables and figures moved out of the notebooks
(each test checks numbers it can know)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from paperkit import decoy, metrics, paper
from paperkit import study as st
from paperkit.presentation import plots, report, report_html, tables
from test_tables_claims import fake_results, good_head, good_pos, good_tc


# ---- the one Markdown renderer -----------------------------------------------------------------
def test_markdown_table_cells():
    """Floats to 4 significant digits, lists and dicts as JSON, None empty; '|' and newlines cannot break a row."""
    rows = [{"a": 0.123456, "b": None, "c": "x|y", "d": [1, 2], "e": "two\nlines", "f": (0.5, 1)}]
    md = report.markdown_table(rows)
    assert md.splitlines() == ["| a | b | c | d | e | f |", "|---|---|---|---|---|---|",
                               "| 0.1235 |  | x\\|y | [1, 2] | two lines | (0.5, 1) |"]
    assert report.markdown_table(rows, ["c", "a"]).splitlines()[0] == "| c | a |"


def test_report_pages_use_the_same_renderer():
    """A table in the Markdown report page is exactly markdown_table's output, under its caption."""
    rows = [{"k": 1.0 / 3.0, "v": [1, "a"]}, {"k": None, "v": "p|q"}]
    page = report_html.render_markdown([report_html.Section("S", [report_html.Table(rows, caption="Cap")])])
    assert "*Cap*\n\n" + report.markdown_table(rows) in page
    html = report_html.render_html([report_html.Section("S", [report_html.Table(rows)])])
    assert "<td>0.3333</td>" in html and "<td>[1, &quot;a&quot;]</td>" in html


# ---- the study's tables and figures (notebook 05) ---------------------------------------------


def study_results(pos=good_pos, **kw):
    """fake_results with the per-cell gate statistics and timing arrays the study records."""
    res = fake_results(pos, good_head, good_tc, **kw)
    n = len(res.settings.trajectories) * res.settings.runs
    for i, c in enumerate(res.cells.values()):
        c.update(outliers_rejected=np.array(0.9 + 0.001 * i), inliers_rejected=np.array(0.00123), nis_mean=np.array(2.5),
                 resets=np.arange(n) % 2, finite=np.array(True), elapsed=np.array(0.5), runs_total=np.array(n))
    return res


def test_study_table_prints_tiny_cis_with_two_digits():
    """A CI of ~1e-6 prints as '9.9e-07', never '± 0.0000'; PF w/IF (not run) is '—'; paper order."""
    rows = tables.study_table(study_results(), 4)
    assert [r["filter"] for r in rows] == [paper.LABELS[n] for n in paper.FILTER_ORDER]
    ekf = rows[0]
    assert ekf["pos w/IF [m]"].startswith("0.0250 ± ") and "e-0" in ekf["pos w/IF [m]"]
    assert not any("0.0000" in str(v) for r in rows for v in r.values())
    pf = rows[paper.FILTER_ORDER.index("pf")]
    assert pf["pos w/IF [m]"] == pf["Tc/Tcmin w/IF"] == "—" and pf["pos wo/IF [m]"].startswith("0.0100 ± ")
    assert ekf["Tc/Tcmin wo/IF"] == 1.0


def test_fmt_mean_ci():
    """4 decimals, the half-width by fmt_ci (two significant digits below 1e-3), the mean alone without a CI."""
    assert tables.fmt_mean_ci(0.01234, 0.0456) == "0.0123 ± 0.0456"
    assert tables.fmt_mean_ci(0.01234, 3.3e-5) == "0.0123 ± 3.3e-05"
    assert tables.fmt_mean_ci(0.01234, math.nan) == "0.0123" and tables.fmt_mean_ci(0.5, 0.0) == "0.5000 ± 0"
    assert tables.fmt_mean_ci(0.0123456, 0.0001, scale=1e3) == "12.3456 ± 0.1000"


def test_gate_and_timing_tables():
    """One row per configuration; the cells' arrays become percentages, counts and ratios."""
    res = study_results()
    gate = tables.gate_table(res)
    assert [r["configuration"] for r in gate] == [tables.config_label(*c) for c in st.CONFIGS]
    assert gate[0]["configuration"] == "EKF +IF" and gate[0]["outliers rejected %"] == 90.0
    assert gate[0]["inliers rejected %"] == 0.123 and gate[0]["runs with resets"] == gate[0]["resets (all runs)"]
    timing = tables.timing_table(res)
    assert timing[0]["Tc/Tcmin h=4"] == 1.0 and timing[0]["Tc h=4 [ms]"] == pytest.approx(1070.0)
    s = res.settings
    assert timing[0]["batched µs/run-step"] == round(1e6 * 0.5 / (len(s.trajectories) * s.runs * (s.steps - 1)), 2)


def test_sensitivity_sweep_and_table(monkeypatch):
    """study.sensitivity runs every variant with its noise and gate, the PF only at the study's gate;
    the table ranks each variant's configurations and leaves the PF's cell empty where it was not run."""
    seen = []

    def fake_run_study(s, **kw):
        seen.append(s)
        scale = 2.0 if s.noise.q_mode == "literal" else 1.0
        return study_results(lambda n, g, h: scale * good_pos(n, g, h), filters=s.filters)
    monkeypatch.setattr(st, "run_study", fake_run_study)
    sweep = st.sensitivity("smoke", filters=("ekf", "pf"))
    variants = st.sensitivity_variants()
    assert list(sweep) == [v[0] for v in variants] and len(seen) == len(variants) == 8
    for s, (_, q_mode, p_out, q) in zip(seen, variants):
        assert (s.noise.q_mode, s.noise.outlier_prob, s.gate_probability) == (q_mode, p_out, q)
        assert ("pf" in s.filters) == (q == 0.999)
    rows = tables.sensitivity_table(sweep, 4)
    assert list(rows[0])[:4] == ["variant", "EKF +IF", "EKF", "PF"]
    assert rows[0]["PF"] is None and rows[1]["PF"] == 0.01
    assert rows[1]["ranking"] == "PF < EKF+IF < EKF" and rows[1]["EKF+IF rank"] == 2
    assert rows[1]["IF gain EKF (wo/w)"] == 4.0 and rows[4]["EKF +IF"] == 0.05


def test_study_figures():
    """The horizon figure has both panels (the PF in the w/IF one as '(no IF)'); the heat map one cell a value."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    res = study_results()
    fig = plots.rmse_horizon_figure(res)
    labels = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert len(labels) == len(paper.FILTER_ORDER) and "PF" in labels
    assert "PF (no IF)" in fig.axes[0].get_legend_handles_labels()[1]
    plt.close(fig)
    fig = plots.trajectory_heatmap(res, 4)
    assert len(fig.axes[0].texts) == len(st.CONFIGS) * len(res.settings.trajectories)
    assert fig.axes[0].texts[0].get_text() == "0.025"
    plt.close(fig)


def test_decoy_tables():
    """run_ekf gives the EKF with and without the IF per reading of Q; the tables count and bin the decoy frames."""
    runs = decoy.run_ekf(("rate_T2",), runs=2, seed=0, horizon=4)
    sim, by_gate = runs["rate_T2"]
    assert set(by_gate) == {True, False} and not by_gate[False].rejected.any()
    rows = tables.decoy_table(runs, 4)
    assert [r["filter"] for r in rows] == ["EKF +IF", "EKF"] and rows[1]["decoy frames rejected %"] == 0.0
    assert rows[0]["decoy frames / run"] == round(float(sim.outlier.sum(axis=1).mean()), 1)
    binned = tables.decoy_distance_table(runs)[0]
    counts = [int(v.split(" of ")[1]) for k, v in binned.items() if k != "Q" and v != "—"]
    assert sum(counts) == sim.outlier.sum()


def test_accepted_nis():
    """The mean NIS over the accepted frames only; NaN when no frame has a NIS."""
    res = SimpleNamespace(nis=np.array([[np.nan, 2.0, 4.0, 100.0]]), rejected=np.array([[False, False, False, True]]))
    assert metrics.accepted_nis(res) == 3.0
    none = SimpleNamespace(nis=np.full((1, 3), np.nan), rejected=np.zeros((1, 3), bool))
    assert math.isnan(metrics.accepted_nis(none))


def test_notebook_durations(tmp_path):
    """papermill's duration of each executed notebook; a notebook without one, or unreadable, is left out."""
    (tmp_path / "01_a.ipynb").write_text('{"metadata": {"papermill": {"duration": 12.5}}}')
    (tmp_path / "02_b.ipynb").write_text('{"metadata": {}}')
    (tmp_path / "03_c.ipynb").write_text("not json")
    assert report.notebook_durations(tmp_path) == {"01_a": 12.5}
