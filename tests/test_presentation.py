"""paperkit.presentation and paperkit.experiments: the one Markdown renderer, and the tables, figures and
experiments moved out of the notebooks (each test checks numbers it can know)."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

import paperkit as pk
from paperkit import decoy, experiments, metrics, paper
from paperkit import study as st
from paperkit.presentation import plots, report, report_html, tables, tables_filters as tf
from paperkit.rng import BatchRNG, spawn_streams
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
    assert '<td class="num">0.3333</td>' in html and "<td>[1, &quot;a&quot;]</td>" in html   # numbers never wrap


# ---- the study's tables and figures (notebook 05) ---------------------------------------------


def study_results(pos=good_pos, **kw):
    """fake_results with the per-cell gate statistics and timing arrays the study records."""
    res = fake_results(pos, good_head, good_tc, **kw)
    n = len(res.settings.trajectories) * res.settings.runs
    for i, c in enumerate(res.cells.values()):
        c.update(outliers_rejected=np.array(0.9 + 0.001 * i), inliers_rejected=np.array(0.00123), nis_mean=np.array(2.5),
                 resets=np.arange(n) % 2, finite=np.array(True), elapsed=np.array(0.5), runs_total=np.array(n))
    return res


def test_study_table_prints_tiny_cis_in_fixed_point():
    """A CI of ~1e-6 prints in fixed point with a non-zero digit, never '± 0.0000' nor '9.9e-07', and every
    cell of a column has the same decimals (one notation per column); PF w/IF (not run) is '—'; paper order."""
    rows = tables.study_table(study_results(), 4)
    assert [r["filter"] for r in rows] == [paper.LABELS[n] for n in paper.FILTER_ORDER]
    ekf = rows[0]
    assert ekf["pos w/IF [m]"].startswith("0.0250 ± ") and "e-" not in ekf["pos w/IF [m]"]
    assert float(ekf["pos w/IF [m]"].split(" ± ")[1]) > 0
    cis = [r["pos w/IF [m]"].split(" ± ")[1] for r in rows if " ± " in r["pos w/IF [m]"]]
    assert len({len(c.split(".")[1]) for c in cis}) == 1
    pf = rows[paper.FILTER_ORDER.index("pf")]
    assert pf["pos w/IF [m]"] == pf["Tc/Tcmin w/IF"] == "—" and pf["pos wo/IF [m]"].startswith("0.0100 ± ")
    assert ekf["Tc/Tcmin wo/IF"] == "1.000"


def test_fmt_mean_ci():
    """The mean to 4 decimals, the half-width in fixed point with one significant digit (two for 10–29),
    at least 4 decimals; the mean alone without a CI; a column shares the half-widths' decimals."""
    assert tables.fmt_mean_ci(0.01234, 0.0456) == "0.0123 ± 0.0456"
    assert tables.fmt_mean_ci(0.01234, 3.3e-5) == "0.0123 ± 0.00003"
    assert tables.fmt_mean_ci(0.01234, 1.4e-5) == "0.0123 ± 0.000014"
    assert tables.fmt_mean_ci(0.01234, math.nan) == "0.0123" and tables.fmt_mean_ci(0.5, 0.0) == "0.5000 ± 0"
    assert tables.fmt_mean_ci(0.0123456, 0.0001, scale=1e3) == "12.3456 ± 0.1000"
    rows = tables.format_ci_columns([{"c": tables.MeanCI(0.0118, 4.9e-5, suffix="ᵃ")}, {"c": tables.MeanCI(0.29, 0.0165)}])
    assert [r["c"] for r in rows] == ["0.0118 ± 0.00005ᵃ", "0.2900 ± 0.01650"]


def test_columns_share_one_notation():
    """markdown_table formats a column's floats together: fixed point with the smallest value's 4 significant
    digits, scientific for all when that needs more than 6 decimals; ints and strings are left alone."""
    md = report.markdown_table([{"tau": -0.1667, "p": 0.6122, "err": 1e-15, "n": 3},
                                {"tau": 0.02273, "p": 0.01591, "err": 2.5e-12, "n": 10}])
    lines = md.splitlines()[2:]
    assert lines[0] == "| -0.16670 | 0.61220 | 1.000e-15 | 3 |"
    assert lines[1] == "| 0.02273 | 0.01591 | 2.500e-12 | 10 |"


def test_paper_values_print_as_the_paper_prints_them():
    """1.000, 3.790, 0.1160 — never 1, 3.79, 0.116 — in the table beside ours, the README headline and the
    paper's own rank check."""
    assert tables.paper_text(1.0, "tc_if") == "1.000" and tables.paper_text(3.79, "tc") == "3.790"
    assert tables.paper_text(0.116, "pos") == "0.1160" and tables.paper_text(None, "pos") == "---"
    head = report_html.headline_markdown(study_results(), [])
    assert "| 3.790 |" in head and "| 0.1160 |" in head and "| 1.000 |" in head
    assert {r["value"] for r in tables.paper_rank_check()} >= {"0.1360"}


def test_gate_and_timing_tables():
    """One row per configuration; the cells' arrays become percentages, counts and ratios."""
    res = study_results()
    gate = tables.gate_table(res)
    assert [r["configuration"] for r in gate] == [tables.config_label(*c) for c in st.CONFIGS]
    assert gate[0]["configuration"] == "EKF +IF" and gate[0]["outliers rejected %"] == 90.0
    assert gate[0]["inliers rejected %"] == 0.123 and gate[0]["runs with resets"] == gate[0]["resets (all runs)"]
    timing = tables.timing_table(res)
    assert timing[0]["Tc/Tcmin h=4"] == "1.00 [1.00, 1.00]"            # the column's fastest: exactly 1
    assert timing[0]["Tc h=4 [ms]"] == "1070.0000"                      # one repeat: no interval
    s = res.settings
    assert timing[0]["batched µs/run-step"] == round(1e6 * 0.5 / (len(s.trajectories) * s.runs * (s.steps - 1)), 2)


def test_sensitivity_sweep_and_table(monkeypatch):
    """study.sensitivity runs every variant with its noise and gate, the PF only at the study's gate;
    the table ranks each variant's configurations and leaves the PF's cell empty where it was not run."""
    seen = []

    def fake_run_studies(studies, **kw):
        seen.extend(studies)
        return [study_results(lambda n, g, h, s=s: (2.0 if s.noise.q_mode == "literal" else 1.0) * good_pos(n, g, h),
                              filters=s.filters) for s in studies]
    monkeypatch.setattr(st, "run_studies", fake_run_studies)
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


# ---- the filter notebooks' tables and experiments (02–04) --------------------------------------
@pytest.fixture(scope="module")
def robot_runs():
    model = pk.omni_robot()
    sim = pk.simulate(model, 2, runs=3, seed=0, steps=121,
                      noise=dataclasses.replace(model.noise, outlier_prob=0.05))
    gated = pk.make_filter("ekf", model, gate=True).run(sim.y, sim.u, horizons=(1, 4, 8))
    plain = pk.make_filter("ekf", model).run(sim.y, sim.u, horizons=(1, 4, 8))
    return model, sim, gated, plain


def test_rmse_tables(robot_runs):
    """RMSE ± CI per horizon beside the paper's EKF values; the score row matches metrics.rmse."""
    model, sim, gated, plain = robot_runs
    rows = tf.rmse_ci_table(sim, {"w/IF": gated, "wo/IF": plain}, "ekf")
    assert [r["horizon"] for r in rows] == [1, 4, 8]
    assert rows[1]["paper pos w/IF, wo/IF"] == "0.0234, 0.0478" and rows[1]["paper head w/IF, wo/IF"] == "0.2078, 0.2510"
    m, ci = metrics.mean_ci(metrics.rmse(gated.pred[4], sim.x_true, 4)[0])
    assert rows[1]["pos w/IF [m]"] == tables.fmt_mean_ci(m, ci)
    row = tf.score_row("EKF + IF", gated, sim, gated.elapsed)
    assert row["pos 4 [m]"] == pytest.approx(m) and row["× EKF+IF"] == 1.0
    assert row["outliers rejected %"] > 90 and row["inliers rejected %"] < 5
    stats = {r["quantity"]: r["value"] for r in tf.gate_statistics(gated, sim)}
    assert stats["threshold τ"] == "16.27" and stats["covariance resets"] == 0
    assert tf.rmse_table(sim, {"a": gated}, key="k")[0]["pos RMSE 4 [m]"] == pytest.approx(m)


def test_gate_sweep(robot_runs):
    """One EKF+IF run per (reading of Q, quantile); a wider gate rejects no more frames."""
    _, sim, gated, _ = robot_runs
    sweep = experiments.gate_sweep(sim, (0.99, 0.9999), q_modes=("rate_T2",))
    rows = tf.gate_sweep_table(sim, sweep)
    assert [(r["Q"], r["quantile"]) for r in rows] == [("rate_T2", 0.99), ("rate_T2", 0.9999)]
    assert rows[0]["τ"] == 11.34 and rows[0]["inliers rejected %"] >= rows[1]["inliers rejected %"]


def test_gaussian_tables_and_pairs(robot_runs):
    """run_configs keys results by (label, gate); the RMSE, cost and pair tables read them."""
    model, sim, _, _ = robot_runs
    configs = [("EKF", "ekf", {}), ("SR-CDKF", "srcdkf", {}), ("DD2 lower", "dd2", {"factor": "lower"})]
    results = experiments.run_configs(model, sim.y, sim.u, configs, gates=(False, True))
    assert set(results) == {(lab, g) for lab, _, _ in configs for g in (False, True)}
    rows = tf.gaussian_rmse_table(sim, results, configs)
    assert len(rows) == 9 and rows[0]["paper pos w/IF, wo/IF"] == "0.0048, 0.0229"
    cost = tf.gaussian_cost_table(sim, results, configs, reference="EKF")
    assert cost[0]["× EKF w/IF"] == 1.0 and cost[0]["max Δ pos RMSE vs EKF (all h, ±IF)"] == 0.0
    pairs = tf.pair_table(results, [("SR-CDKF", "DD2 lower")])
    assert [p["IF"] for p in pairs] == [False, True]
    assert all(p["max Δx̂"] < 1e-9 and p["different gate decisions"] == 0 for p in pairs)
    same = tf.agreement_table(results["EKF", False], {"EKF": results["EKF", False]})[0]
    assert same["max Δx̂ vs KF"] == same["max ΔP vs KF"] == 0.0


@pytest.mark.parametrize("name", ["ekf", "pf"])
def test_warmed_run_times_the_run_alone_with_its_own_numbers(robot_runs, name, monkeypatch):
    """warmed_run (the cost columns of notebooks 03 and 04) runs the filter once, untimed, on the first
    frames of the first run and on a stream of its own, then the full run: the result is a plain run's,
    draws included (the BatchRNG handed in is used by the full run alone: a warm-up on it would shift the
    PF's draws), and it is the second call's result, elapsed included."""
    from paperkit.filters.base import Filter
    model, sim, _, _ = robot_runs
    opts = {"particles": 40} if name == "pf" else {}
    R = sim.y.shape[0]

    def streams():
        return BatchRNG([spawn_streams(3, r) for r in range(R)])

    plain = pk.make_filter(name, model, gate=True, **opts).run(sim.y, sim.u, horizons=(1, 4), rng=streams())
    shapes, results, real = [], [], Filter.run

    def spy(self, y, *a, **k):
        shapes.append(y.shape)
        results.append(real(self, y, *a, **k))
        return results[-1]

    monkeypatch.setattr(Filter, "run", spy)
    warmed = experiments.warmed_run(pk.make_filter(name, model, gate=True, **opts), sim.y, sim.u, (1, 4),
                                    rng=streams())
    assert shapes == [(1, 6, 3), sim.y.shape]          # the warm-up: max(horizons) + 2 frames of one run
    assert warmed is results[1]
    np.testing.assert_array_equal(warmed.x, plain.x)
    np.testing.assert_array_equal(warmed.pred[4], plain.pred[4])
    np.testing.assert_array_equal(warmed.rejected, plain.rejected)


def test_warmed_run_takes_what_run_takes(robot_runs):
    """warmed_run accepts run()'s forms (x0 per run, one run as (K, p), one horizon as an int) with run()'s
    numbers, and rejects bad input with run()'s errors before either run."""
    model, sim, _, _ = robot_runs
    flt = pk.make_filter("ekf", model, gate=True)
    x0 = np.tile(model.x0(sim.y[0, 0]), (sim.y.shape[0], 1)) + 0.01
    np.testing.assert_array_equal(experiments.warmed_run(flt, sim.y, sim.u, (4,), x0=x0).x,
                                  flt.run(sim.y, sim.u, horizons=(4,), x0=x0).x)
    np.testing.assert_array_equal(experiments.warmed_run(flt, sim.y[0], sim.u, 4).pred[4],
                                  flt.run(sim.y[0], sim.u, horizons=4).pred[4])
    with pytest.raises(ValueError, match=r"x0: expected shape \(6,\) or \(\d+, 6\), got \(1, 5\)"):
        experiments.warmed_run(flt, sim.y, sim.u, x0=np.zeros((1, 5)))
    with pytest.raises(ValueError, match=r"horizons=0 is not allowed"):
        experiments.warmed_run(flt, sim.y, sim.u, 0)


def test_point_set_moments():
    """On a linear map every point set and the linearization give the exact moments; on the polar map
    the second-order sets get the mean far closer to Monte Carlo than the linearization does."""
    M = np.array([[1.0, 2.0], [0.5, -1.0]])
    mean, cov = np.array([0.3, -0.2]), np.array([[0.4, 0.1], [0.1, 0.2]])
    lin = experiments.point_set_moments(lambda z: z @ M.T, lambda z: M, mean, cov, samples=1000)
    for m, P in lin.estimates.values():
        np.testing.assert_allclose(m, M @ mean, atol=1e-12)
    for name in ("UT α=1, β=2, κ=0", "CD h=√3 (CDKF, DD2)", "linearization (EKF)"):
        np.testing.assert_allclose(lin.estimates[name][1], M @ cov @ M.T, atol=1e-12)
    polar = experiments.point_set_moments(
        lambda z: np.stack([z[..., 1] * np.cos(z[..., 0]), z[..., 1] * np.sin(z[..., 0])], -1),
        lambda z: np.array([[-z[1] * np.sin(z[0]), np.cos(z[0])], [z[1] * np.cos(z[0]), np.sin(z[0])]]),
        [0.5, 1.0], np.diag([0.36, 0.0225]), samples=100_000)
    err = {r["method"]: r["mean error [mm]"] for r in tf.moment_error_table(polar)}
    assert err["CD h=√3 (CDKF, DD2)"] < 0.2 * err["linearization (EKF)"]
    assert err["DD1 (first order)"] == err["linearization (EKF)"]


def test_weights_tables():
    """The sigma-point weight tables: the UT weights sum to 1 (ReBEL's α = 1: Wm0 = 0, Wc0 = 2), the CD ones too."""
    ut = tf.unscented_weights_table([("robot", 15, (1, 2, 0))])[0]
    assert (ut["points"], ut["Wm0"], ut["Wc0"], ut["Σ Wm"]) == (31, 0.0, 2.0, 1.0)
    cd = tf.central_difference_table([("time update", 12)])[0]
    assert (cd["w0"], cd["Σ w"], cd["h"]) == (-3.0, 1.0, round(math.sqrt(3), 4))


def test_offspring_counts_and_table():
    """Each repetition keeps N particles, the counts are unbiased, and multinomial matches its variance."""
    w = np.array([0.4, 0.3, 0.2, 0.1])
    counts = experiments.offspring_counts(w, reps=4000, seed=1)
    assert all((c.sum(1) == 4).all() for c in counts.values())
    rows = {r["scheme"]: r for r in tf.offspring_table(w, counts)}
    assert all(r["max bias of mean c_i"] < 0.06 for r in rows.values())
    assert rows["multinomial"]["Σ Var c_i"] == pytest.approx(rows["multinomial"]["Σ Var c_i (theory)"], rel=0.05)
    assert rows["systematic"]["Σ Var c_i (theory)"] is None
    assert rows["systematic"]["Σ Var c_i"] < rows["multinomial"]["Σ Var c_i"]


def test_floor_cases(robot_runs):
    """At a far relocation the floor leaves the (uniform) weights unchanged; without it one particle takes them."""
    model, sim, _, _ = robot_runs
    fc = experiments.floor_cases(model, sim, particles=200, seed=0)
    assert sim.outlier[fc.run, fc.frame] and fc.frame >= 2
    rows = tf.floor_table(fc, sim)
    assert rows[1]["N_eff"] == pytest.approx(200) and rows[2]["N_eff"] < 5
    assert rows[1]["max weight"] == pytest.approx(1 / 200) and rows[2]["max weight"] > 0.5


def test_smoothness(robot_runs):
    """The RMS second difference is 0 on a straight line and √12 σ for white jitter of σ per axis;
    the table's ratio column is relative to the reference path."""
    line = np.zeros((2, 500, 3))
    line[..., 0] = 0.01 * np.arange(500)
    assert metrics.second_difference_rms(line) == pytest.approx([0.0, 0.0], abs=1e-15)
    jit = line + 0.1 * np.random.default_rng(0).standard_normal(line.shape)
    assert metrics.second_difference_rms(jit) == pytest.approx(math.sqrt(12) * 0.1, rel=0.1)
    _, sim, gated, _ = robot_runs
    rows = tf.smoothness_table(sim, {"EKF + IF": gated}, 4)
    assert rows[0]["path"] == "reference x(k+4)" and rows[0]["× reference"] == 1.0 and rows[0]["pos RMSE 4 [m]"] is None
    assert rows[1]["× reference"] > 1 and " ± " in rows[1]["RMS 2nd difference [mm/frame²]"]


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


# ---- the bottom line and the report's sections (notebook 09) ------------------------------------
from paperkit import claims  # noqa: E402
from paperkit.presentation import summary  # noqa: E402


def _claim(cid, verdict, numbers=None, we_find="x", reason="r"):
    return {"id": cid, "claim": paper.TEXT_CLAIMS[cid], "paper says": "p", "we find": we_find, "verdict": verdict,
            "reason": reason, "numbers": numbers or {}}


def test_bottom_line_follows_the_verdicts():
    """The bottom line is built from the verdicts: a reproduced claim's phrase sits under 'What reproduces',
    a failed one under 'What does not reproduce'; flipping a verdict moves it; the counts, the closest
    reading with its d and factor, and the replication verdict are in it; nothing is typed."""
    res = study_results()
    rows = [_claim("if_improves_gaussian", "reproduced", {"pairs": 21, "pairs_lower": 21, "pairs_significant": 21}),
            _claim("sppf_if_best_8", "not reproduced", {"sppf_if_8": 0.0452, "pf_8": 0.0185}),
            _claim("if_overhead_ekf", "not testable")]
    atlas_rows = [{"reading": "default", "d": 1.153}, {"reading": "first frame any", "d": 0.589}]
    text = summary.bottom_line(res, rows, atlas_rows, "first frame any", "not consistent: the paper spreads more")
    paras = {p.split(":**")[0].strip("*"): p for p in text.split("\n\n")}
    assert text.startswith("**Bottom line.** Of the 3 statements of §5–§6 checked here, 1 reproduce, 0 partly, "
                           "1 do not and 1 cannot be tested with these data.")
    assert "the IF's effect (21 of 21 (filter, horizon) pairs lower with it, 21 significantly" in paras["What reproduces"]
    ekf = res.summary("ekf", True, 4)[0]
    assert f"{ekf:.4f} m" in paras["What reproduces"]
    assert "SPPF + IF at 8 frames (ours 0.0452 m against the PF's 0.0185 m)" in paras["What does not reproduce"]
    assert "**first frame any** (d = 0.59: a typical cell a factor 1.8" in paras["Why"]
    assert "d = 1.15 (a factor 3.2)" in paras["Why"] and "not consistent" in paras["Why"]
    assert "no reading brings the tables within a factor 1.5" in paras["Why"]
    near = summary.bottom_line(res, rows, [{"reading": "default", "d": 0.2}], "default")
    assert "the default itself" in near and "no reading brings" not in near
    flipped = summary.bottom_line(res, [dict(rows[0], verdict="not reproduced")] + rows[1:])
    assert "What reproduces" not in flipped and "the IF's effect" in flipped.split("What does not reproduce")[1]


def test_bottom_line_calls_a_tie_a_tie():
    """When every Gaussian filter with the IF is inside the others' intervals, the bottom line says the
    differences between filters do not reproduce, with our range and the paper's."""
    from test_tables_claims import tied_results
    res = tied_results()
    text = summary.bottom_line(res, claims.evaluate(res))
    bad = text.split("**What does not reproduce:**")[1]
    assert "the differences between the filters: all 7 Gaussian filters with the IF are tied" in bad
    assert "the paper's 5.1×" in bad      # table 2's max/min over the Gaussian filters + IF, 0.1187/0.0234


def test_optional_sections_render_only_with_their_tables(tmp_path):
    """'The SPPF result' and 'Beyond the paper' appear when their tables exist and are skipped otherwise."""
    assert summary.optional_sections() == [] and summary.optional_sections({}, {}) == []
    assert summary.load_tables(tmp_path, summary.SPPF_PREFIX) == {}
    (tmp_path / "sppf_particles.csv").write_text("particles,rmse\n20,0.03\n")
    (tmp_path / "sppf_particles.md").write_text("SPPF against its particle count\n\n| particles | rmse |\n")
    tabs = summary.load_tables(tmp_path, summary.SPPF_PREFIX)
    assert tabs == {"sppf_particles": ([{"particles": "20", "rmse": "0.03"}], "SPPF against its particle count")}
    secs = summary.optional_sections(tabs, None)
    assert [s.title for s in secs] == ["The SPPF result"] and secs[0].items[1].rows[0]["rmse"] == "0.03"


def test_consistency_table_and_trajectories():
    """NIS against its expected 3, the gate's rejections and lock-outs per configuration; six trajectories."""
    res = study_results()
    for c in res.cells.values():
        c["lockouts"] = np.array([1.0, 0.0, 1.0])
    rows = summary.consistency_table(res)
    assert len(rows) == len(res.cells) and rows[0]["mean NIS (accepted)"] == 2.5 and rows[0]["expected"] == 3
    assert rows[0]["NIS / expected"] == pytest.approx(2.5 / 3, abs=1e-3) and rows[0]["lock-outs (runs)"] == 2
    sec = summary.consistency_section(res)
    gated = sum("+IF" in r["configuration"] for r in rows)
    assert f"With the IF the mean NIS ranges from 2.50 to 2.50 (the gate locked {2 * gated} runs out in all)" in sec.items[0].text
    assert "Without it the mean NIS ranges from 2.50 to 2.50" in sec.items[0].text
    traj = summary.trajectories_table()
    assert [t["trajectory"] for t in traj] == [1, 2, 3, 4, 5, 6] and all(t["description"] for t in traj)


def test_durations_come_from_the_provenance():
    """The README's durations sentence sums the notebooks' recorded durations and names the longest."""
    prov = {"notebook_durations_s": {"04_pf": 224.2, "05_study": 1059.4, "07_report": 3.3}, "machine": {"cpus": 2},
            "date": "2026-12-15T17:08:10+00:00", "profile": "paper"}
    text = summary.durations_markdown(prov)
    assert "21.4 minutes" in text and "05_study (17.7 minutes)" in text and "04_pf (3.7 minutes)" in text
    assert "07_report (3 s)" in text and "2 CPUs" in text
    assert "no notebook durations" in summary.durations_markdown({})


def test_smoothness_figure_zooms_and_checks_its_window():
    """The zoomed x(t) figure draws the truth and each prediction; a window outside the run is a ValueError."""
    k = np.arange(120.0)
    truth = np.zeros((1, 120, 3))
    truth[..., 0] = 0.01 * k
    pred = {"truth": truth, ("pf", False): truth + 0.001, ("ekf", True): truth, ("ekf", False): truth}
    fig = plots.smoothness_figure(pred, start=30, width=20)
    assert len(fig.axes[0].lines) == 4 and "frames 30–49" in fig.axes[0].get_title()
    with pytest.raises(ValueError, match="start=500"):
        plots.smoothness_figure(pred, start=500)


def test_consistency_runs_give_nees_near_its_dof_for_a_gated_ekf():
    """NEES of the pose for the EKF + IF on the smoke profile's data: near 3 with most steps inside the χ²
    bounds, and far above it without the IF (the outliers it accepts); the section says how many are inside."""
    s = st.settings_for("smoke")
    rows = claims.consistency_runs(s, trajectory=s.trajectories[0], runs=2, configs=[("ekf", True), ("ekf", False)])
    gated, plain = rows
    assert gated["configuration"] == "EKF + IF" and 1 < gated["mean NEES (pose)"] < 6 and gated["steps inside %"] > 80
    assert plain["mean NEES (pose)"] > 10 * gated["mean NEES (pose)"]
    sec = summary.consistency_section(study_results(), rows)
    assert "1 of the 2 configurations keep" in sec.items[2].text and sec.items[3].rows == rows


def test_ours_vs_paper_dots_draws_every_configuration_and_horizon():
    """One row per configuration the paper tabulates (19), one panel per horizon, log x; a bad quantity is
    a ValueError naming it."""
    res = study_results()
    fig = plots.ours_vs_paper_dots({"default": res, "closest": res})
    assert len(fig.axes) == 3 and all(ax.get_xscale() == "log" for ax in fig.axes)
    assert len(fig.axes[0].get_yticklabels()) == 19 and fig.axes[0].get_title() == "1 frame"
    with pytest.raises(ValueError, match="what='tc'"):
        plots.ours_vs_paper_dots({"d": res}, what="tc")


def test_findings_reach_their_section_before_figures_and_tables(tmp_path, monkeypatch):
    """A notebook's verdict kept with report.finding is shown, as printed, at the top of its section, then the
    section's figures, then its tables; findings of another prefix stay out (would catch a verdict lost on the
    way to the report or filed under the wrong section)."""
    monkeypatch.setenv("PAPERKIT_OUTPUT", str(tmp_path))
    text = "SPPF + IF / SR-UKF + IF at 8 frames: **not reproduced**."
    assert report.finding("sppf_claim", text, "04_particle_filters") == text
    report.finding("beyond_gate_verdict", "the automatic gate ties", "08")
    found = summary.load_findings(report.findings_dir(), summary.SPPF_PREFIX)
    assert found == {"sppf_claim": text}
    tabs = {"sppf_particles": ([{"particles": "20"}], "cap")}
    fig = report_html.Figure(tmp_path / "sppf_ess.png", "ESS", "sppf_ess", "", "04", None)
    secs = summary.optional_sections(tabs, None, figures={"sppf_ess": fig, "PF_4fr": fig}, findings=found)
    items = secs[0].items
    assert isinstance(items[0], report_html.Text) and items[0].text == text
    assert items[1] is fig and len([i for i in items if isinstance(i, report_html.Figure)]) == 1
    assert isinstance(items[-1], report_html.Table)
    with pytest.raises(ValueError, match="name="):
        report.finding("a/b", text, "04")


def test_durations_say_when_the_study_cells_came_from_an_earlier_run():
    """The README's durations sentence says how many study cells were loaded from an earlier run's cache
    (written before this run began), so a cached rerun's minutes are not read as a full run's; nothing is
    added when every cell was computed in the run."""
    prov = {"date": "2026-12-15T20:00:00+00:00", "profile": "paper", "machine": {"cpus": 2},
            "notebook_durations_s": {"05_study": 100.0, "09_report": 20.0},
            "study_sources": {"cells": [{"written": "2026-12-15T19:40:00+00:00", "commit": "abcdef1234567 x"},
                                        {"written": "2026-12-15T19:59:00+00:00", "commit": "fedcba7654321 y"}]}}
    text = summary.durations_markdown(prov)
    assert "with 1 of the study's 2 cells loaded from an earlier run's cache (commit abcdef1234)" in text
    prov["study_sources"]["cells"].pop(0)
    assert "earlier run" not in summary.durations_markdown(prov)
