"""The committed outputs of `make report` are what the code computes now, and agree with each other.

Three kinds of check, each failing with what differs and "run make report":

* recomputed slices: the EKF with and without the IF on every run of every trajectory, against the
  committed table values; and every configuration on one run of the first trajectory, against the study's
  own per-run RMSEs that notebook 05 commits in ``report/tables/study_fingerprint.csv``;
* the committed numbers rebuild the committed text: tables 1–3 (means ± CI and the ᵃ/ᵇ/ᶜ ranks), the study
  tables of notebook 05, the rank agreement, the README headline and ``report/README.md``'s tables, and the
  verdicts of the claims that need only the tables' means and Tc ratios, recomputed from the committed
  ``table*_values.csv`` by the library functions that wrote them;
* provenance: the committed report is the paper profile, made by this code (its code hash).
"""

import csv
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from paperkit import claims, paper, study
from paperkit.presentation import report, report_html, tables

ROOT = Path(__file__).resolve().parents[1]
TABLES = ROOT / "report" / "tables"
NUM = {1: 1, 4: 2, 8: 3}
RERUN = "run make report and commit its outputs"


def _rows(name):
    with open(TABLES / f"{name}.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _committed(horizon):
    return {row["name"]: row for row in _rows(f"table{NUM[horizon]}_values")}


def _needs(path: Path):
    """Skip when a file that only the newer pipeline writes is absent (fail under CI, where the
    committed report must be complete)."""
    if not path.exists():
        msg = f"{path.relative_to(ROOT)} is not committed yet: {RERUN}"
        if os.environ.get("CI"):
            pytest.fail(msg + " (CI is set: the committed report must include it)")
        pytest.skip(msg)


def _float(text):
    return math.nan if text in ("", "nan", "None") else float(text)


class CommittedResults:
    """The part of :class:`paperkit.study.Results` that tables 1–3, the headline and the table-only
    claims read (means, CI half-widths, Tc ratios), served from the committed ``table*_values.csv``."""

    def __init__(self):
        self.settings = study.settings_for("paper")
        self.values = {h: _committed(h) for h in self.settings.horizons}
        first = self.values[self.settings.horizons[0]]
        self.cells = {(n, g): True for n, g in self.settings.configs()
                      if math.isfinite(_float(first[n][f"pos{'_if' if g else ''}_mean"]))}
        self.timings = {(n, g): True for n, g in self.cells
                        if math.isfinite(_float(first[n][f"tc{'_if' if g else ''}_mean"]))}

    def _get(self, name, gate, horizon, quantity):
        row = self.values[horizon][name]
        key = f"{quantity}{'_if' if gate else ''}"
        return _float(row[f"{key}_mean"]), _float(row[f"{key}_ci"])

    def summary(self, name, gate, horizon, what="pos", confidence=0.95):
        return self._get(name, gate, horizon, what)

    def tc_ratio_interval(self, name, gate, horizon, confidence=0.95):
        # the interval is r·exp(±w) (study.tc_ratio_ci) and the table stores half its width, r·sinh(w)
        r, half = self._get(name, gate, horizon, "tc")
        w = math.asinh(half / r)
        return r, r * math.exp(-w), r * math.exp(w)

    def tc_ratio(self, name, gate, horizon):
        return self._get(name, gate, horizon, "tc")[0]

    def tc_interval(self, name, gate, horizon, confidence=0.95):
        """(mean, lower, upper) of Tc [ms] from the committed study_timing table ('m ± half')."""
        label = f"{paper.LABELS[name]}{' +IF' if gate else ''}"
        row = next(r for r in _rows("study_timing") if r["configuration"] == label)
        m, half = (float(x) for x in row[f"Tc h={horizon} [ms]"].split("±"))
        return m, m - half, m + half

    def tc_seconds(self, name, gate, horizon):
        # the ratio to the column's fastest orders a column as the seconds do (the claims compare within one)
        return self.tc_ratio(name, gate, horizon)


@pytest.fixture(scope="module")
def committed():
    return CommittedResults()


def _same_rows(ours, path_rows, what):
    cols = list(path_rows[0])
    want = [{c: r[c] for c in cols} for r in path_rows]
    got = [{c: report.cell_text(r.get(c)) if not isinstance(r.get(c), str) else r.get(c) for c in cols} for r in ours]
    for w, g in zip(want, got):
        assert g == w, (f"{what}: the committed row {w} differs from the one its committed values give, {g}: {RERUN}")
    assert len(got) == len(want), f"{what}: {len(want)} committed rows, the committed values give {len(got)}: {RERUN}"


# ---- provenance ---------------------------------------------------------------------------------
def test_report_is_the_paper_profile():
    """The committed report comes from the paper profile (not a smoke run), with all 19 configurations."""
    prov = json.loads((ROOT / "report" / "provenance.json").read_text())
    assert prov["profile"] == "paper", f"report/provenance.json says profile {prov['profile']!r}: {RERUN}"
    assert prov["configurations"] == len(study.CONFIGS), f"{prov['configurations']} configurations: {RERUN}"


def test_report_was_made_by_this_code():
    """The committed report's provenance names the code hash of the modules that compute the study's numbers;
    any change to them since (a filter, the model, the study) makes every committed number suspect."""
    prov = json.loads((ROOT / "report" / "provenance.json").read_text())
    assert prov.get("study_code_hash") == study.code_hash(), (
        f"the committed report was computed by paperkit code {prov.get('study_code_hash')}, this checkout is "
        f"{study.code_hash()}: {RERUN}")


# ---- recomputed slices --------------------------------------------------------------------------
@pytest.mark.parametrize("gate", [True, False])
def test_ekf_slice_equals_committed_tables(gate):
    """EKF (±IF) position and heading RMSE over 6 trajectories × 20 runs equal the committed table values."""
    s = study.settings_for("paper", filters=("ekf",))
    cell = study.run_cell(s, "ekf", gate)
    tag = "_if" if gate else ""
    for h in s.horizons:
        row = _committed(h)["ekf"]
        for what in ("pos", "head"):
            ours, theirs = np.mean(cell[f"{what}_{h}"]), float(row[f"{what}{tag}_mean"])
            assert theirs == pytest.approx(ours, rel=1e-9), (
                f"EKF{' +IF' if gate else ''} {what} RMSE {h} frames: committed {theirs!r}, recomputed {ours!r}: {RERUN}")


def _fingerprint():
    path = TABLES / "study_fingerprint.csv"
    return {(r["filter"], r["gate"] == "True"): r for r in _rows("study_fingerprint")} if path.exists() else {}


def test_fingerprint_covers_every_configuration():
    """The committed fingerprint has one row per configuration of the paper's study (so the slice test
    below guards all 19), all from run 1 of the same trajectory."""
    _needs(TABLES / "study_fingerprint.csv")
    fp = _fingerprint()
    assert sorted(fp) == sorted(study.CONFIGS), (
        f"study_fingerprint.csv has configurations {sorted(fp)}, the study {sorted(study.CONFIGS)}: {RERUN}")
    where = {(r["trajectory"], r["run"]) for r in fp.values()}
    first = str(study.settings_for("paper").trajectories[0])
    assert where == {(first, "0")}, f"study_fingerprint.csv's rows come from (trajectory, run) {where}, not ({first}, 0): {RERUN}"


@pytest.mark.parametrize("name,gate", study.CONFIGS, ids=[f"{n}{'+IF' if g else ''}" for n, g in study.CONFIGS])
def test_every_configuration_slice_equals_committed_fingerprint(name, gate):
    """Each configuration, recomputed on one run of one trajectory (a fraction of a second), gives the
    per-run RMSEs the committed study recorded for that run: position and heading at every horizon.
    A filter, model or seed change that moves any cell of the study fails here."""
    _needs(TABLES / "study_fingerprint.csv")
    row = _fingerprint().get((name, gate))
    assert row is not None, f"study_fingerprint.csv has no row for {name}{' +IF' if gate else ''}: {RERUN}"
    s = study.settings_for("paper")
    got = report.fingerprint_slice(s, name, gate, int(row["trajectory"]), int(row["run"]))
    for key, value in got.items():
        assert float(row[key]) == pytest.approx(value, rel=1e-9), (
            f"{row['configuration']} {key} (trajectory {row['trajectory']}, run {row['run']}): committed "
            f"{row[key]}, recomputed {value!r}: {RERUN}")


# ---- the committed numbers rebuild the committed text ---------------------------------------------
@pytest.mark.parametrize("horizon", [1, 4, 8])
def test_tables_text_and_ranks_follow_from_committed_values(committed, horizon):
    """table{1,2,3}.csv (mean ± CI with ᵃ/ᵇ/ᶜ, the paper's value and rank) is what `tables.results_table` makes
    of the committed values, and each committed rank is the one `tables.ranks` gives the committed means."""
    rebuilt = tables.results_values(committed, horizon)
    for row, theirs in zip(rebuilt, _rows(f"table{NUM[horizon]}_values")):
        for key, _, _ in tables.COLUMNS:
            assert row[f"{key}_rank"] == theirs[f"{key}_rank"], (
                f"table {NUM[horizon]}, {row['filter']} {key}: committed rank {theirs[f'{key}_rank']!r}, the "
                f"committed means rank it {row[f'{key}_rank']!r}: {RERUN}")
    _same_rows(tables.results_table(committed, horizon), _rows(f"table{NUM[horizon]}"), f"table{NUM[horizon]}.csv")


@pytest.mark.parametrize("horizon", [1, 4, 8])
def test_study_tables_follow_from_committed_values(committed, horizon):
    """Notebook 05's study_rmse_h{h}.csv shows the same means, intervals and Tc ratios as tables 1–3."""
    _same_rows(tables.study_table(committed, horizon), _rows(f"study_rmse_h{horizon}"), f"study_rmse_h{horizon}.csv")


def test_rank_agreement_follows_from_committed_values(committed):
    """rank_agreement.csv (Kendall τ, p, best filters) is what the committed means give beside the paper's."""
    for ours, theirs in zip(tables.rank_agreement(committed), _rows("rank_agreement"), strict=True):
        assert (ours["filters"], ours["our best"], ours["paper best"]) == (
            int(theirs["filters"]), theirs["our best"], theirs["paper best"]), (
            f"rank agreement {theirs['horizon']} {theirs['column']}: committed {theirs}, the committed means give "
            f"{ours}: {RERUN}")
        for k in ("tau", "p"):
            assert _float(theirs[k]) == pytest.approx(ours[k], rel=1e-9, nan_ok=True), (
                f"rank agreement {theirs['horizon']} {theirs['column']} {k}: committed {theirs[k]}, the committed "
                f"means give {ours[k]!r}: {RERUN}")


def _headline_block(text):
    assert report_html.HEADLINE_START in text and report_html.HEADLINE_END in text, "README.md lost its headline markers"
    return text.split(report_html.HEADLINE_START, 1)[1].split(report_html.HEADLINE_END, 1)[0].strip()


def test_readme_headline_follows_from_committed_tables(committed):
    """The top-level README's headline (table 2 in brief and the verdict counts) is exactly what
    `headline_markdown` writes from the committed table values and claims."""
    block = _headline_block((ROOT / "README.md").read_text())
    want = report_html.headline_markdown(committed, _rows("claims")).strip()
    assert block.endswith(want), f"README.md's headline differs from the committed tables' numbers:\n{block}\n---\n{want}\n{RERUN}"
    # the bottom line above the table is the report's own summary, paragraph for paragraph
    bottom = [p for p in block[:-len(want)].strip().split("\n\n") if p.strip()]
    assert bottom and bottom[0].startswith("**Bottom line.**"), f"README.md's headline lost its bottom line: {RERUN}"
    report_md = (ROOT / "report" / "README.md").read_text()
    missing = [p[:80] for p in bottom if p not in report_md]
    assert not missing, f"README.md's bottom line is not report/README.md's summary: {missing}; {RERUN}"


def test_report_readme_shows_the_committed_tables(committed):
    """report/README.md shows tables 1–3 and the claims as the committed CSVs have them."""
    text = (ROOT / "report" / "README.md").read_text()
    for h in (1, 4, 8):
        md = report.markdown_table(tables.results_table(committed, h), tables.display_columns(), math="github")
        assert md.strip() in text, f"report/README.md does not show table {NUM[h]} as the committed values give it: {RERUN}"
    md = report.markdown_table(_rows("claims"), ["claim", "paper says", "we find", "verdict", "reason"], math="github")
    assert md.strip() in text, f"report/README.md's claims differ from report/tables/claims.csv: {RERUN}"


@pytest.mark.parametrize("check", [claims.pf_best_1_4, claims.sppf_if_best_8, claims.ekf_if_tradeoff],
                         ids=lambda f: f.__name__)
def test_table_claims_follow_from_committed_values(committed, check):
    """The verdict, findings and numbers of each claim that needs only the tables' means (and the order of
    Tc within a column) are what its check gives on the committed table values."""
    theirs = {r["id"]: r for r in _rows("claims")}[check.__name__]
    ours = check(committed)
    for k in ("verdict", "we find", "reason"):
        assert ours[k] == theirs[k], f"claim {check.__name__} {k}: committed {theirs[k]!r}, from the tables {ours[k]!r}: {RERUN}"
    nums = json.loads(theirs["numbers"])
    assert nums.keys() == ours["numbers"].keys(), (
        f"claim {check.__name__}: committed numbers {sorted(nums)}, from the tables {sorted(ours['numbers'])}: {RERUN}")
    for k, v in ours["numbers"].items():
        assert nums[k] == (pytest.approx(v, rel=1e-12) if isinstance(v, float) else v), (
            f"claim {check.__name__} number {k}: committed {nums[k]!r}, from the tables {v!r}: {RERUN}")


def test_claims_cover_the_paper_and_use_known_verdicts():
    """claims.csv has one row per claim of paper.TEXT_CLAIMS, in order, with its text, and each verdict is one
    of `claims.VERDICTS`."""
    rows = _rows("claims")
    assert [(r["id"], r["claim"]) for r in rows] == list(paper.TEXT_CLAIMS.items()), (
        f"claims.csv's claims are not paperkit.paper's: {RERUN}")
    bad = [(r["id"], r["verdict"]) for r in rows if r["verdict"] not in claims.VERDICTS]
    assert not bad, f"claims.csv has verdicts outside {claims.VERDICTS}: {bad}: {RERUN}"


def test_paper_values_in_committed_tables_are_the_papers():
    """The paper's values and printed ranks beside ours in table*_values.csv are paperkit.paper's."""
    for h in (1, 4, 8):
        for n, row in _committed(h).items():
            for key, _, _ in tables.COLUMNS:
                pc = paper.TABLES[h][n][key]
                assert _float(row[f"{key}_paper"]) == pytest.approx(
                    math.nan if pc.value is None else pc.value, nan_ok=True), (
                    f"table {NUM[h]} {n} {key}: committed paper value {row[f'{key}_paper']}, paperkit.paper has "
                    f"{pc.value}: {RERUN}")
                assert row[f"{key}_paper_rank"] == (pc.rank or ""), (
                    f"table {NUM[h]} {n} {key}: committed paper rank {row[f'{key}_paper_rank']!r}, paperkit.paper "
                    f"has {pc.rank!r}: {RERUN}")


def _printed_mean(text):
    """The mean of a committed 'mean ± half-width' cell and half a unit of its last printed decimal."""
    mean = text.split(" ± ")[0].strip()
    return float(mean), 0.5 * 10.0 ** -len(mean.split(".")[1])


@pytest.mark.parametrize("horizon", [1, 4, 8])
def test_trajectory_tables_average_to_the_committed_means(horizon):
    """Every run of every trajectory counts once in a table mean, so the mean of a configuration's six
    per-trajectory means (trajectories_pos_h.csv) is its committed table value, to the printing's rounding."""
    values = _committed(horizon)
    label = {f"{paper.LABELS[n]}{' + IF' if g else ''}": (n, g) for n, g in study.CONFIGS}
    for row in _rows(f"trajectories_pos_{horizon}"):
        name, gate = label[row["configuration"]]
        cells = [_printed_mean(v) for k, v in row.items() if k.startswith("trajectory ")]
        ours = float(np.mean([m for m, _ in cells]))
        theirs = float(values[name][f"pos{'_if' if gate else ''}_mean"])
        assert abs(ours - theirs) <= max(r for _, r in cells) + 1e-12, (
            f"{row['configuration']}, {horizon} frames: the per-trajectory means average to {ours:.5f}, the table "
            f"says {theirs:.5f}: {RERUN}")


def test_timing_table_ratios_are_the_tables():
    """study_timing.csv's Tc/Tcmin (2 decimals) is tables 1–3's Tc/Tcmin (full precision), rounded."""
    label = {f"{paper.LABELS[n]}{' +IF' if g else ''}": (n, g) for n, g in study.CONFIGS}
    for row in _rows("study_timing"):
        name, gate = label[row["configuration"]]
        for h in (1, 4, 8):
            shown = float(row[f"Tc/Tcmin h={h}"].split(" [")[0])
            theirs = float(_committed(h)[name][f"tc{'_if' if gate else ''}_mean"])
            assert abs(shown - theirs) <= 0.005 + 1e-9, (
                f"{row['configuration']} Tc/Tcmin {h} frames: study_timing.csv {shown}, table {theirs:.4f}: {RERUN}")
