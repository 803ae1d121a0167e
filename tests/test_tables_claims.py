"""Tables 1–3, the claims and the report pages, on synthetic Results with known numbers."""

import re

import numpy as np
import pytest

from paperkit import claims, paper
from paperkit.presentation import report_html, tables
from paperkit import study as st

CONFIGS = st.CONFIGS
GAUSS = claims.GAUSSIAN_FILTERS


def fake_results(pos, head, tc, filters=None, runs=5, jitter=1e-6):
    """A Results whose per-run RMSE is pos(name, gate, h) (+ tiny jitter) and Tc seconds tc(name, gate, h)."""
    s = st.settings_for("smoke", runs=runs, filters=filters)
    n = len(s.trajectories) * s.runs
    rng = np.random.default_rng(0)
    cells, timings = {}, {}
    for name, gate in s.configs():
        c = {}
        for h in s.horizons:
            c[f"pos_{h}"] = pos(name, gate, h) + jitter * rng.standard_normal(n)
            c[f"head_{h}"] = head(name, gate, h) + jitter * rng.standard_normal(n)
        cells[(name, gate)] = c
        timings[(name, gate)] = {f"tc_{h}": np.array(tc(name, gate, h)) for h in s.horizons}
    return st.Results(settings=s, cells=cells, timings=timings, wall=1.0)


def paper_results():
    """Our values equal the paper's (Tc seconds = the paper's ratios; absent PF w/IF cells left out)."""
    def val(col):
        return lambda n, g, h: paper.value(h, n, col + ("_if" if g else ""))
    return fake_results(val("pos"), val("head"), val("tc"), jitter=0.0)


# ---- a study built to satisfy every claim, and one built to violate every claim -------------
def good_pos(n, g, h):
    if n == "pf":
        return 0.01 if h < 8 else 0.05
    if n == "sppf":
        return (0.02 if h < 8 else 0.03) if g else 0.2
    if n == "ekf":
        return (0.025 if h < 8 else 0.035) if g else 0.1
    if n == "gmsppf":
        return 0.033 if g else 0.2          # apart from SPPF + IF's 0.03 at 8 frames: no tie for best
    return (0.04 + 0.001 * GAUSS.index(n)) if g else 0.1 + 0.001 * GAUSS.index(n)


def good_head(n, g, h):
    return {"gmsppf": 0.3, "sppf": 0.3, "cdkf": 0.05, "srukf": 0.05, "srcdkf": 0.05}.get(n, 0.1)


def good_tc(n, g, h):
    base = {"ekf": 1.0, "pf": 5.0, "gmsppf": 30.0, "sppf": 40.0}.get(n, 3.0)
    over = {"ekf": 0.07, "sppf": 0.025}.get(n, 0.03)
    return base * (1 + over) if g else base


def bad_pos(n, g, h):
    if n == "pf":
        return 1.0
    if n == "sppf" and g:
        return 2.0
    if n == "ekf" and g:
        return 0.9
    return 0.2 if g else 0.1            # the IF makes every Gaussian filter worse


def bad_head(n, g, h):
    return 0.01 if n in ("gmsppf", "sppf") else 0.5


def bad_tc(n, g, h):
    base = {"ekf": 3.0, "pf": 600.0, "gmsppf": 0.1, "sppf": 0.1}.get(n, 1.0)
    return base * 2 if g else base      # the IF doubles the cost


def smooth_and_rough(pf_rough: bool):
    """4-frame 'predictions': a straight line and the same line with frame-to-frame jitter."""
    k = np.arange(121.0)
    line = np.zeros((2, 121, 6))
    line[..., 0] = 0.01 * k
    rough = line.copy()
    rough[..., :2] += 0.05 * np.random.default_rng(1).standard_normal((2, 121, 2))
    return {("pf", False): rough if pf_rough else line, ("ekf", True): line if pf_rough else rough}


# ---- tables --------------------------------------------------------------------------------
def test_ranks_function():
    """'a', 'b', 'c' go to the three smallest finite values; ties share a rank; NaN and None get none."""
    r = tables.ranks({"p": 0.3, "q": 0.1, "r": 0.2, "s": 0.4, "t": float("nan"), "u": None})
    assert r == {"p": "c", "q": "a", "r": "b", "s": "", "t": "", "u": ""}
    r = tables.ranks({"p": 0.10001, "q": 0.1, "r": 0.2}, decimals=4)
    assert r == {"p": "a", "q": "a", "r": "c"}


def test_table_ranks_and_layout():
    """On known numbers the table marks the right cells ᵃ/ᵇ/ᶜ, prints '---' for the PF w/IF and the paper beside."""
    res = fake_results(good_pos, good_head, good_tc)
    rows = {r["Filter"]: r for r in tables.results_table(res, 4)}
    assert list(rows) == [paper.LABELS[n] for n in paper.FILTER_ORDER]
    col = "pos w/IF [m]"
    assert rows["SPPF"][col].endswith("ᵃ") and rows["SPPF"][col].startswith("0.0200 ± ")
    assert rows["EKF"][col].endswith("ᵇ")
    assert rows["GMSPPF"][col].endswith("ᶜ")
    assert not rows["DD1"][col][-1] in "ᵃᵇᶜ"
    assert rows["PF"][col] == "---" and rows["PF"]["paper pos w/IF"] == "---"
    assert rows["PF"]["pos wo/IF [m]"].endswith("ᵃ")
    assert rows["EKF"]["paper pos w/IF"] == "0.0234ᵇ"
    assert rows["EKF"]["Tc/Tcmin w/IF"] == "1.000ᵃ"
    # three Gaussian filters tie in heading wo/IF at 0.05 → all 'a', and the next value is 'd' (no mark)
    head = [r["head wo/IF [rad]"][-1] for r in rows.values()]
    assert head.count("ᵃ") == 3 and "ᵇ" not in head and "ᶜ" not in head


def test_absent_filter_is_na():
    """A filter outside Settings.filters shows 'n/a' in our cells and still shows the paper's value."""
    res = fake_results(good_pos, good_head, good_tc, filters=("ekf", "cdkf"))
    rows = {r["Filter"]: r for r in tables.results_table(res, 1)}
    assert rows["UKF"]["pos w/IF [m]"] == "n/a" and rows["UKF"]["paper pos w/IF"] == "0.0379"


def test_kendall_tau_is_one_on_the_papers_values():
    """With our values equal to the paper's, Kendall τ is 1 in every column and horizon."""
    agree = tables.rank_agreement(paper_results())
    assert len(agree) == 18
    for row in agree:
        assert row["tau"] == pytest.approx(1.0), row
        assert row["filters"] == (9 if row["key"].endswith("if") else 10)


def test_kendall_tau_detects_reversal():
    """Reversing the order of one column gives τ = −1 there."""
    res = fake_results(lambda n, g, h: 1.0 - paper.value(h, n, "pos_if") if g else good_pos(n, g, h),
                       good_head, good_tc, jitter=0.0)
    row = [r for r in tables.rank_agreement(res) if r["horizon"] == 4 and r["key"] == "pos_if"][0]
    assert row["tau"] == pytest.approx(-1.0) and row["filters"] == 9


def test_trajectory_assumption_errata_tables():
    """Per-trajectory rows per configuration; every assumption listed; errata carry verdicts."""
    res = fake_results(good_pos, good_head, good_tc)
    rows = tables.trajectory_table(res, 4)
    assert len(rows) == 19 and set(rows[0]) == {"configuration", "trajectory 2", "trajectory 5"}
    assert rows[0]["configuration"] == "EKF + IF" and rows[0]["trajectory 2"].startswith("0.0250 ± ")
    from paperkit.params import assumptions
    a = tables.assumptions_table()
    assert [r["name"] for r in a] == [x.name for x in assumptions()]
    assert all(set(r) == {"name", "value", "unit", "rationale"} for r in a)


def test_paper_rank_check_finds_the_papers_own_inconsistency():
    """Table 2, heading wo/IF: the paper marks DD2 (0.1360) second although DD1 (0.1351) is lower."""
    rows = tables.paper_rank_check()
    assert any(r["horizon"] == 4 and r["filter"] == "DD2" and r["printed rank"] == "b" for r in rows)
    assert not any(r["horizon"] == 8 and r["column"].startswith("pos w/IF") for r in rows)


# ---- claims --------------------------------------------------------------------------------
def test_claims_reproduced_when_satisfied():
    """Every claim is 'reproduced' on a study built to satisfy it."""
    out = claims.evaluate(fake_results(good_pos, good_head, good_tc), smooth_and_rough(pf_rough=True))
    assert [r["id"] for r in out] == list(paper.TEXT_CLAIMS)
    bad = {r["id"]: (r["verdict"], r["reason"]) for r in out if r["verdict"] != "reproduced"}
    assert not bad


def test_claims_not_reproduced_when_violated():
    """Every claim is 'not reproduced' on a study built to violate it."""
    out = claims.evaluate(fake_results(bad_pos, bad_head, bad_tc), smooth_and_rough(pf_rough=False))
    bad = {r["id"]: (r["verdict"], r["reason"]) for r in out if r["verdict"] != "not reproduced"}
    assert not bad


def test_claims_not_testable_without_filters_or_predictions():
    """Claims about absent filters, or needing predictions not given, are 'not testable' with a reason."""
    out = {r["id"]: r for r in claims.evaluate(fake_results(good_pos, good_head, good_tc, filters=("ekf", "dd1")))}
    for cid in ("pf_best_1_4", "sppf_if_best_8", "pf_5x_ekf_if", "sppf_gmsppf_costliest", "if_overhead_sppf",
                "sppf_gmsppf_heading", "pf_not_smooth"):
        assert out[cid]["verdict"] == "not testable" and out[cid]["reason"], cid
    assert "PF" in out["pf_best_1_4"]["reason"]
    assert out["ekf_realtime"]["verdict"] == "reproduced"
    assert out["if_improves_gaussian"]["verdict"] == "reproduced"


def test_claims_partly():
    """PF lowest at one horizon only, and an IF overhead of 25–∞% at none → 'partly' / 'not reproduced'."""
    res = fake_results(lambda n, g, h: (0.5 if h == 4 else good_pos(n, g, h)) if n == "pf" else good_pos(n, g, h),
                       good_head, good_tc)
    out = {r["id"]: r for r in claims.evaluate(res)}
    assert out["pf_best_1_4"]["verdict"] == "partly"
    assert out["pf_best_1_4"]["numbers"]["pf_4"] == pytest.approx(0.5, abs=1e-4)


def test_roughness():
    """Second differences vanish on a straight line and equal 6σ² per axis pair for white jitter."""
    k = np.arange(2000.0)
    line = np.stack([0.01 * k, -0.02 * k, 0 * k], -1)[None]
    assert claims.roughness(line) == pytest.approx(0.0, abs=1e-20)
    jit = line + 0.1 * np.random.default_rng(0).standard_normal(line.shape)
    assert claims.roughness(jit) == pytest.approx(2 * 6 * 0.01, rel=0.1)


# ---- the pages -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    d = tmp_path_factory.mktemp("figs")
    fig, ax = plt.subplots(figsize=(1, 1))
    ax.plot([0, 1])
    fig.savefig(d / "demo.png")
    plt.close(fig)
    (d / "demo.json").write_text('{"caption": "A demo figure."}')
    res = fake_results(good_pos, good_head, good_tc)
    rows = claims.evaluate(res)
    prov = {"commit": "abc", "dirty": False, "params_hash": "h", "date": "today", "machine": {"cpus": 1},
            "versions": {"numpy": "x"}, "study_wall_s": 1.0}
    secs = report_html.report_sections(res, rows, report_html.figures_from(d), prov)
    return res, report_html.render_html(secs, "t"), report_html.render_markdown(secs, "t")


def test_html_is_self_contained(pages):
    """No external src/href (http, //, or a file path): the figure is a base64 data URI; CSS is inline."""
    _, page, _ = pages
    refs = re.findall(r'(?:src|href)\s*=\s*"([^"]*)"', page)
    assert refs and all(r.startswith(("data:", "#")) for r in refs), [r for r in refs if not r.startswith(("data:", "#"))]
    assert "data:image/png;base64," in page and "A demo figure." in page
    assert "<link" not in page and "<script" not in page and "@import" not in page and "url(" not in page
    assert '<td class="ok">reproduced</td>' in page


def test_markdown_has_headline_table_and_links(pages):
    """README: table 2 (4 frames) with our cells beside the paper's, figures linked from ../figures/."""
    res, _, md = pages
    assert "## Table 2 (4 frames) beside the paper" in md
    head = md.split("## Table 2 (4 frames) beside the paper", 1)[1].split("\n## ", 1)[0]
    assert "| " + " | ".join(tables.display_columns()) + " |" in head
    for row in tables.results_table(res, 4):
        assert "| " + " | ".join(row[c] for c in tables.display_columns()) + " |" in head
    ekf = next(r for r in tables.results_table(res, 4) if r[tables.display_columns()[0]] == "EKF")
    ours = ekf[tables.display_columns()[1]]
    assert ours.startswith("0.0250 ± ") and ours.endswith("ᵇ") and float(ours[9:-1]) > 0   # the CI never prints as 0
    assert "| EKF | " + ours + " | 0.0234ᵇ |" in head
    assert "](../figures/demo.png)" in md
    assert "## Claims of §5 and §6" in md and "reproduced" in md
    assert "## Assumptions" in md and "## Errata" in md and "## Provenance" in md


def test_if_overhead_inside_the_timing_noise_is_not_testable():
    """With repeated Tc whose noise (±20%) swamps the paper's 5–9% IF overhead, the EKF overhead claim is
    'not testable' at this resolution; with tight repeats (±0.1%) and an overhead of +6% it is reproduced,
    and with +1% (resolved, but a ninth of the paper's 8.9%) only partly: the effect must be of the size
    claimed. Would catch any positive overhead counted as the paper's."""
    rng = np.random.default_rng(1)

    def results(noise, extra):
        def tc(n, g, h):
            base = 1.0 + (extra if g else 0.0)
            return base * (1 + noise * rng.standard_normal(10))
        return fake_results(lambda n, g, h: 0.01, lambda n, g, h: 0.1, tc, filters=("ekf",))
    noisy = claims.if_overhead_ekf(results(0.2, 0.06))
    assert noisy["verdict"] == "not testable" and "resolution" in noisy["reason"]
    tight = claims.if_overhead_ekf(results(0.001, 0.06))
    assert tight["verdict"] == "reproduced", tight
    cheap = claims.if_overhead_ekf(results(0.001, 0.01))
    assert cheap["verdict"] == "partly" and "0 within a factor 2" in cheap["reason"], cheap


def test_if_overhead_reason_says_why_the_gate_is_cheap_here():
    """The overhead claims explain a near-zero (or negative) overhead: the distance the IF tests is computed
    with or without it, so it adds a comparison and skips the update on the frames it rejects, whose share
    comes from the gated cell (2.5% here; the ungated cell's 0% beside it), in both verdict branches, and
    not beside a resolved large overhead, which it would contradict. Would catch the share read from the
    ungated cell, a fraction printed as a percentage, the explanation missing from the 'not testable'
    branch, or attached to a 'not reproduced' 60% overhead."""
    rng = np.random.default_rng(2)

    def results(noise):
        res = fake_results(lambda n, g, h: 0.01, lambda n, g, h: 0.1,
                           lambda n, g, h: 1.0 + noise * rng.standard_normal(10), filters=("ekf",))
        for gate, share in ((True, 0.025), (False, 0.0)):
            c = res.cells[("ekf", gate)]
            c["rejected"] = np.full(len(c["pos_1"]), share)
            res.timings[("ekf", gate)]["backend"] = np.array("numba")
        return res
    for noise, verdict in ((0.001, "partly"), (0.3, "not testable")):
        out = claims.if_overhead_ekf(results(noise))
        assert out["verdict"] == verdict, out
        assert "comparison with the threshold" in out["reason"] and "(2.5% of the study's frames)" in out["reason"], out
    bare = fake_results(lambda n, g, h: 0.01, lambda n, g, h: 0.1, lambda n, g, h: np.full(10, 1.0), filters=("ekf",))
    for gate in (True, False):
        bare.timings[("ekf", gate)]["backend"] = np.array("numba")
    out = claims.if_overhead_ekf(bare)
    assert "comparison with the threshold" in out["reason"] and "of the study's frames" not in out["reason"]
    numpy_timed = results(0.001)
    numpy_timed.timings[("ekf", False)]["backend"] = np.array("numpy")
    assert "comparison with the threshold" not in claims.if_overhead_ekf(numpy_timed)["reason"]
    costly = results(0.001)                         # a resolved overhead of 60%: the text would contradict it
    for k in ("tc_1", "tc_4", "tc_8"):
        costly.timings[("ekf", True)][k] = costly.timings[("ekf", True)][k] * 1.6
    out = claims.if_overhead_ekf(costly)
    assert out["verdict"] == "not reproduced" and "comparison with the threshold" not in out["reason"], out


def test_pf_cost_ratio_far_from_the_papers_is_explained_per_particle():
    """A PF/EKF + IF ratio far above the text's 5 (beyond its 'partly' band), timed on the kernels, is
    explained by the PF's work per particle (its N from the settings) and, when the ratio rises from each
    horizon to the next beyond the noise, says so with both ends;
    a ratio within the verdict's band, or timings from NumPy (per-call overhead), get no such text.
    Would catch the explanation attached to a ratio near or below the text's (5x reproduced, 12x partly, 1x), a
    'grows' for a falling or non-monotone ratio, or the particle count not taken from the settings."""
    def results(ratio_at, backend="numba"):
        res = fake_results(lambda n, g, h: 0.01, lambda n, g, h: 0.1,
                           lambda n, g, h: np.full(10, ratio_at(h) if n == "pf" else 1.0) * (1 + 1e-4 * np.arange(10)),
                           filters=("ekf", "pf"))
        for k in res.timings:
            res.timings[k]["backend"] = np.array(backend)
        return res
    far = claims.pf_5x_ekf_if(results(lambda h: 100.0 * h))
    n = st.settings_for("smoke").particles
    assert far["verdict"] == "not reproduced", far
    assert f"moves its {n} particles" in far["reason"] and "grows with the horizon (100× at 1 frame(s), 800× at 8)" \
        in far["reason"], far["reason"]
    falling = claims.pf_5x_ekf_if(results(lambda h: 100.0 / h))
    assert "of the order of the number of particles" in falling["reason"] and "grows" not in falling["reason"]
    bumpy = claims.pf_5x_ekf_if(results(lambda h: {1: 100.0, 4: 300.0, 8: 200.0}[h]))     # up, then down
    assert "of the order of the number of particles" in bumpy["reason"] and "grows" not in bumpy["reason"]
    for ratio, verdict in ((5.0, "reproduced"), (12.0, "partly"), (1.0, "not reproduced")):
        out = claims.pf_5x_ekf_if(results(lambda h: ratio))     # near, in the 'partly' band, below: no such text
        assert out["verdict"] == verdict and "particles" not in out["reason"], out
    assert "particles" not in claims.pf_5x_ekf_if(results(lambda h: 100.0, backend="numpy"))["reason"]


# ---- the statistical rules: ties, effect sizes, timings, smoothness ------------------------------
def tied_results(pf_gap=0.0):
    """Every Gaussian filter + IF at 0.44 m with run-to-run noise of 0.025 m (intervals overlap by far),
    the PF ``pf_gap`` above them; everything else as in good_pos."""
    def pos(n, g, h):
        if n == "pf":
            return 0.44 + pf_gap
        if g and n in GAUSS:
            return 0.44 + 1e-4 * GAUSS.index(n)      # 0.4400–0.4406: far inside the ±0.02 intervals
        return good_pos(n, g, h) + 1.0
    return fake_results(pos, good_head, good_tc, jitter=0.025, runs=10)


def test_ties_share_a_rank_and_no_filter_is_named_best():
    """Filters that agree within their 95% intervals share rank a (no letter separates them), and the claims
    say 'tied' instead of naming one best; the PF inside the tie is 'partly', far above it 'not reproduced'."""
    res = tied_results()
    rows = {r["name"]: r for r in tables.results_values(res, 4)}
    assert all(rows[n]["pos_if_rank"] == "a" for n in GAUSS), {n: rows[n]["pos_if_rank"] for n in GAUSS}
    assert tables.ranks({"x": 1.0, "y": 1.1}, cis={"x": 0.2, "y": 0.2}) == {"x": "a", "y": "a"}
    assert tables.ranks({"x": 1.0, "y": 1.5}, cis={"x": 0.2, "y": 0.2}) == {"x": "a", "y": "b"}
    agree = next(r for r in tables.rank_agreement(res) if r["horizon"] == 4 and r["key"] == "pos_if")
    assert agree["our best"].startswith(f"{len(GAUSS)} tied: ")     # every Gaussian filter, none named best
    out = {r["id"]: r for r in claims.evaluate(res)}
    pf = out["pf_best_1_4"]
    assert "tied for best" in pf["we find"] and pf["verdict"] == "partly", pf
    assert "best EKF" not in pf["we find"] and "best UKF" not in pf["we find"]
    far = {r["id"]: r for r in claims.evaluate(tied_results(pf_gap=0.2))}["pf_best_1_4"]
    assert far["verdict"] == "not reproduced" and "not lowest" in far["we find"]


def test_best_group_and_differs():
    """differs: intervals apart; best_group: the lowest first, then every key overlapping it."""
    assert claims.differs((1.0, 0.1), (1.3, 0.1)) and not claims.differs((1.0, 0.2), (1.3, 0.2))
    assert claims.differs((1.0, float("nan")), (1.1, 0.0))
    k0, tied = claims.best_group({"a": (1.0, 0.1), "b": (1.15, 0.1), "c": (2.0, 0.1)})
    assert k0 == "a" and tied == ["a", "b"]


def test_small_heading_gap_is_not_reproduced():
    """A significant 0.6% heading gap (0.01488 against 0.01479 rad, tiny noise) is far below the paper's
    ~4× and so not reproduced; the effect rule's constants are in the reason; a 6× gap is reproduced."""
    def head(gap):
        return lambda n, g, h: 0.01479 * (gap if n in ("gmsppf", "sppf") else 1.0)
    small = {r["id"]: r for r in claims.evaluate(fake_results(good_pos, head(1.006), good_tc, jitter=1e-7))}
    c = small["sppf_gmsppf_heading"]
    assert c["verdict"] == "not reproduced", c
    assert c["numbers"]["significant_small_if"] == c["numbers"]["pairs_if"] == 12
    assert f"paper's ratio to the power {claims.EFFECT_SHARE:g}" in c["reason"]
    big = {r["id"]: r for r in claims.evaluate(fake_results(good_pos, head(6.0), good_tc, jitter=1e-7))}
    assert big["sppf_gmsppf_heading"]["verdict"] == "reproduced"
    sig, large, r = claims.effect_holds((0.01488, 1e-6), (0.01479, 1e-6), 4.0)
    assert sig and not large and r == pytest.approx(1.006, abs=1e-3)


def test_pf_5x_names_its_columns_and_shows_the_batched_ratio():
    """The PF-cost check says that table 1's 4.901 is against the EKF without the IF, compares the single-run
    ratio with the text's 5, and shows the batched ratio of the study's cells beside it."""
    res = fake_results(good_pos, good_head, good_tc)
    for (n, g), c in res.cells.items():
        c["elapsed"], c["runs_total"] = np.array({"pf": 9.0, "ekf": 1.0}.get(n, 2.0)), np.array(10)
    c = {r["id"]: r for r in claims.evaluate(res)}["pf_5x_ekf_if"]
    assert "without the IF" in c["paper says"] and "4.901" in c["paper says"]
    assert c["numbers"]["batched_ratio"] == pytest.approx(9.0 / 1.0)
    assert "batched" in c["we find"] and "single run" in c["we find"]
    assert c["numbers"]["ratio_1"] == pytest.approx(5.0 / 1.07)
    assert c["verdict"] == "reproduced"


def test_smoothness_reports_the_truth_and_the_ekf_without_the_if():
    """The truth's roughness (stored as roughness_truth) reaches the text, and the PF is compared with the EKF
    without the IF (the paper's text) as well as with the EKF + IF; rough against only one is 'partly'."""
    pred = smooth_and_rough(pf_rough=True)
    k = np.arange(121.0)
    truth = np.zeros((2, 121, 3))
    truth[..., 0] = 0.01 * k + 1e-4 * np.sin(k)
    pred["truth"] = truth
    pred[("ekf", False)] = pred[("pf", False)] * 1.0        # as rough as the PF
    c = {r["id"]: r for r in claims.evaluate(fake_results(good_pos, good_head, good_tc), pred)}["pf_not_smooth"]
    assert "the true trajectory" in c["we find"] and f"{c['numbers']['roughness_truth']:.3g}" in c["we find"]
    assert "EKF " in c["we find"] and c["numbers"]["ratio_noif"] == pytest.approx(1.0)
    assert c["verdict"] == "partly"


def test_cost_ordering_inside_the_timing_noise_is_not_testable():
    """GMSPPF and SPPF on top of every Tc column but with repeats so noisy that their intervals overlap the
    third's: the cost-ordering claim is not testable at this resolution; with tight repeats reproduced."""
    rng = np.random.default_rng(2)

    def res(noise):
        r = fake_results(good_pos, good_head, good_tc)
        for k, t in r.timings.items():
            for key in t:
                t[key] = float(t[key]) * (1 + noise * rng.standard_normal(5))
        return r
    tight = {c["id"]: c for c in claims.evaluate(res(1e-4))}["sppf_gmsppf_costliest"]
    assert tight["verdict"] == "reproduced" and "in 6 of 6 resolved columns" in tight["we find"]
    samples = {"gmsppf": [28.0, 30.0, 32.0], "sppf": [40.0, 40.0, 40.0], "cdkf": [10.0, 20.0, 30.0]}

    def tc(n, g, h):      # CDKF third at 20 ± 25 (3 repeats): its interval reaches GMSPPF's 30 ± 5
        return samples.get(n, [1.0, 1.0, 1.0] if n == "ekf" else [3.0, 3.0, 3.0])
    out = {c["id"]: c for c in claims.evaluate(fake_results(good_pos, good_head, tc))}["sppf_gmsppf_costliest"]
    assert out["verdict"] == "not testable" and "at this resolution" in out["reason"], out
