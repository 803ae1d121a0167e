"""The accuracy–cost front (paperkit.beyond_front): the Pareto helper, the "matches" rule, the
smallest matching N, the points' validation, and a tiny front run on the smoke profile's data."""

import dataclasses

import numpy as np
import pytest

from paperkit import beyond_front as bf
from paperkit import study
from paperkit.presentation import tables_front


# ---- the Pareto front ------------------------------------------------------------------------
def test_pareto_front_hand_case():
    """On a hand-made set the non-dominated points are exactly the ones expected: a point with both
    coordinates no better than another's (one strictly worse) is off; ties stay; NaN is off and
    dominates nothing. Catches a reversed comparison or a front that drops ties."""
    costs = [1.0, 2.0, 3.0, 4.0, 4.0, 2.0, np.nan, 0.5]
    errs = [5.0, 3.0, 4.0, 1.0, 2.0, 3.0, 0.1, np.nan]
    mask = bf.pareto_front(costs, errs)
    assert mask.tolist() == [True, True, False, True, False, True, False, False]


def test_pareto_front_rejects_mismatched_shapes():
    """Costs and errors of different lengths raise a ValueError naming both (no silent broadcast)."""
    with pytest.raises(ValueError, match="costs and errors"):
        bf.pareto_front([1.0, 2.0], [1.0])


# ---- the "matches" rule -------------------------------------------------------------------------
def test_matches_paired_on_constructed_differences():
    """Paired rule: a constant offset far above the noise is 'worse' (no match), one far below is
    'better' (a match), a zero-mean difference is a 'tie' (a match); the interval is the t-interval
    of the per-run differences. Catches a swapped sign or an unpaired interval where paired is asked."""
    rng = np.random.default_rng(1)
    b = rng.uniform(0.01, 0.03, 40)                          # per-run RMSE of the reference
    jitter = rng.normal(0, 1e-4, 40)
    worse = bf.matches(b + 0.002 + jitter, b)
    better = bf.matches(b - 0.002 + jitter, b)
    tie = bf.matches(b + jitter - jitter.mean(), b)
    assert (worse["verdict"], worse["matches"]) == ("worse", False)
    assert (better["verdict"], better["matches"]) == ("better", True)
    assert (tie["verdict"], tie["matches"]) == ("tie", True)
    assert worse["lo"] < 0.002 < worse["hi"] and worse["rule"] == "paired"
    # the runs' spread (0.01-0.03) cancels in the pairs: unpaired, the same offset is a tie
    assert bf.matches(b + 0.002 + jitter, b, paired=False)["verdict"] == "tie"


def test_matches_welch_and_bad_input():
    """Welch's rule separates two independent samples whose means differ by many standard errors;
    paired samples of different lengths and single runs raise ValueError."""
    rng = np.random.default_rng(2)
    a, b = rng.normal(1.0, 0.1, 30), rng.normal(0.5, 0.1, 50)
    r = bf.matches(a, b, paired=False)
    assert r["verdict"] == "worse" and r["rule"] == "Welch" and r["lo"] < 0.5 < r["hi"]
    with pytest.raises(ValueError, match="paired"):
        bf.matches(a, b)
    with pytest.raises(ValueError, match="at least 2 runs"):
        bf.matches([1.0], [1.0], paired=False)


def test_smallest_match_needs_every_larger_n():
    """The smallest N from which every larger N matches: one matching small N followed by a failure
    does not count; nothing matching gives None; the order of the input does not matter."""
    assert bf.smallest_match([25, 50, 100, 200, 400], [False, True, False, True, True]) == 200
    assert bf.smallest_match([400, 25, 200, 100, 50], [True, False, True, False, True]) == 200
    assert bf.smallest_match([25, 50], [False, False]) is None
    assert bf.smallest_match([25, 50], [True, True]) == 25


# ---- points ------------------------------------------------------------------------------------
def test_point_validation():
    """A point with an unknown option, a value its filter does not allow, or bad runs raises a
    ValueError naming it before anything runs; an unknown reading or group is refused by run_front."""
    with pytest.raises(ValueError, match="'nparticles' is not an option of 'pf'"):
        bf.Point("pf", options=(("nparticles", 10),))
    with pytest.raises(ValueError, match="particles=0"):
        bf.Point("pf", options=(("particles", 0),))
    with pytest.raises(ValueError, match="runs=0"):
        bf.Point("pf", runs=0)
    with pytest.raises(ValueError, match="reading='nope'"):
        bf.run_front("smoke", reading="nope")
    with pytest.raises(ValueError, match="groups"):
        bf.run_front("smoke", groups=("ekf",))


def test_point_labels_are_unique_on_each_profile():
    """Every point of a profile has its own label (the tables and the figure key on them): the
    variants name their scheme and floor, so the default variant differs from the grid's PF."""
    for profile in study.PROFILES:
        labels = [p.label for p in bf.front_points(profile) + bf.gaussian_points()]
        assert len(labels) == len(set(labels)), profile


def _tiny():
    s = study.settings_for("smoke", filters=("ekf", "pf"))
    return dataclasses.replace(s, runs=2, trajectories=(2, 5), steps=61)


def test_run_point_is_the_study_cell():
    """A point without options beyond the study's is the study's cell bit for bit (same data, same
    streams): the front's PF at the study's N and its EKF + IF are the study's numbers."""
    s = _tiny()
    for name, gate in (("pf", False), ("ekf", True)):
        cell = study.run_cell(s, name, gate)
        pt = bf.run_point(s, bf.Point(name, gate=gate))
        for h in s.horizons:
            np.testing.assert_array_equal(pt[f"pos_{h}"], cell[f"pos_{h}"])


def test_run_points_takes_the_study_cells_for_the_points_that_are_cells(tmp_path, monkeypatch):
    """run_points loads a point with the study's runs and options (a Gaussian point, the PF at the
    study's N) from the study's cells and runs only the others through run_point."""
    s = _tiny()
    n = study.filter_options("pf", s)["particles"]
    cellish = [bf.Point("ekf", gate=True, group="gaussian"), bf.Point("pf", options=(("particles", n),))]
    others = [bf.Point("pf", options=(("particles", n + 1),)), bf.Point("pf", options=(("particles", n),), runs=1),
              bf.Point("pf", gate=True, options=(("particles", n),))]     # the study runs no PF + IF
    ran = []
    real = bf.run_point
    monkeypatch.setattr(bf, "run_point", lambda s_, p: ran.append(p) or real(s_, p))
    got = bf.run_points(s, cellish + others, cache=tmp_path, jobs=1)
    assert sorted(map(repr, ran)) == sorted(map(repr, others))
    res = study.run_study(dataclasses.replace(s, filters=("ekf", "pf")), cache=tmp_path, jobs=1, timing=False,
                          progress=False)
    assert res.counts["computed"] == 0 and res.counts["loaded"] == len(res.settings.configs())
    for p in cellish:
        np.testing.assert_array_equal(got[p]["pos_4"], res.cells[(p.name, p.gate)]["pos_4"])
        assert str(got[p]["backend"]) == str(res.cells[(p.name, p.gate)]["backend"])


def test_fewer_runs_are_the_first_runs():
    """A point on fewer runs per trajectory runs the first runs of each trajectory, so the reference's
    per-run RMSE on those runs (Front.on_runs_of) is the reference run on them; Front.common puts it
    on the all-runs scale as the reference's mean plus the paired difference (a full-run point keeps
    its own mean)."""
    s = _tiny()
    ref, p = bf.Point("ekf", gate=True), bf.Point("pf", options=(("particles", 30),), runs=1)
    front = bf.Front(reading="default", settings=s, points=[ref, p], cells={ref: bf.run_point(s, ref), p: bf.run_point(s, p)},
                     reference=ref)
    np.testing.assert_array_equal(front.on_runs_of(ref, p), bf.run_point(s, bf.Point("ekf", gate=True, runs=1))["pos_4"])
    assert front.rmse(p).shape == (2,)
    # on the all-runs scale: the reference's own mean, and for p the reference's mean plus p's paired difference
    assert front.common(ref) == front.summary(ref)
    d = front.rmse(p) - front.on_runs_of(ref, p)
    assert front.common(p)[0] == pytest.approx(front.rmse(ref).mean() + d.mean(), rel=1e-12)


def test_pf_accuracy_improves_with_particles():
    """On the same data the PF with 25 particles is significantly less accurate 4 frames ahead than
    with 600 (paired rule): the one trend of the front robust enough to test."""
    s = _tiny()
    few = bf.run_point(s, bf.Point("pf", options=(("particles", 25),)))["pos_4"]
    many = bf.run_point(s, bf.Point("pf", options=(("particles", 600),)))["pos_4"]
    assert few.mean() > many.mean()
    assert bf.matches(few, many)["verdict"] == "worse"


def test_tiny_front_structure(tmp_path):
    """A tiny front (the smoke PF grid and the Gaussian filters, a short timing): every drawn point
    has a row with its costs, the Pareto front is a non-empty subset of the drawn points, the match
    table has one row per N of the grid, and the smallest matching N (if any) is one whose row
    matches, as do all larger N."""
    front = bf.run_front("smoke", groups=("pf",), cache=tmp_path, jobs=1, timing={})
    shown = front.shown()
    front.timing = bf.shared_timing(front.settings, [shown], repeats=2, steps=20, cache=tmp_path)
    rows = tables_front.front_table(front)
    assert [r["point"] for r in rows] == [p.label for p in shown]
    assert all(np.isfinite(front.single_us(p)) and front.batched_us(p) > 0 for p in shown)
    on = front.on_front("single")
    assert on and set(on) <= set(shown)
    m = front.pf_match()
    grid = study.PROFILES["smoke"]["front_pf_particles"]
    assert [r["N"] for r in m["rows"]] == sorted(grid)
    assert len(tables_front.match_table(front)) == len(grid)
    if m["N"] is not None:
        assert all(r["matches"] for r in m["rows"] if r["N"] >= m["N"])
        assert m["tc_lo"] <= m["tc_ratio"] <= m["tc_hi"]
    # the practical reading: within the margin means the interval's upper end is below margin x the reference
    for r in m["rows"]:
        assert r["within"] == (r["hi"] <= 0.01 * r["ref_mean"])
    wide = front.pf_match(margin=0.99)
    assert wide["within_N"] == min(grid)          # every N is within 99% of the EKF + IF here
    with pytest.raises(ValueError, match="margin=0"):
        front.pf_match(margin=0)
    # a second call loads every point from the cache: the same numbers
    again = bf.run_front("smoke", groups=("pf",), cache=tmp_path, jobs=1, timing={})
    for p in front.points:
        np.testing.assert_array_equal(again.rmse(p), front.rmse(p))


def test_ratio_text_says_not_testable_when_the_interval_holds_one():
    """A cost ratio whose interval holds 1 is printed 'not testable'; a resolved one, and the
    reference against itself (exactly 1), are not; a missing ratio is a dash."""
    assert tables_front.ratio_text((1.2, 0.9, 1.5)).endswith("(not testable)")
    assert "not testable" not in tables_front.ratio_text((2.0, 1.5, 3.0))
    assert "not testable" not in tables_front.ratio_text((1.0, 1.0, 1.0))
    assert tables_front.ratio_text((float("nan"),) * 3) == "—"
