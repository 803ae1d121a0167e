"""The numbers behind the notebooks' computed sentences (paperkit.presentation.findings) and the study
fingerprint (paperkit.presentation.report.study_fingerprint / fingerprint_slice)."""

from types import SimpleNamespace

import numpy as np
import pytest

import paperkit as pk
from paperkit import study
from paperkit.presentation import findings, report


@pytest.fixture(scope="module")
def runs():
    model = pk.omni_robot()
    sim = pk.simulate(model, trajectory=2, runs=2, seed=0, steps=61)
    res = {(label, gate): pk.make_filter(name, model, gate=gate).run(sim.y, sim.u, horizons=(1, 4))
           for label, name in (("EKF", "ekf"), ("EKF again", "ekf"), ("UKF", "ukf")) for gate in (True, False)}
    return sim, res


def test_rmse_agreement_of_a_filter_with_itself_is_zero(runs):
    """Two runs of one filter on the same data spread by exactly 0, and the IF's gain is the ratio of the means."""
    sim, res = runs
    a = findings.rmse_agreement(sim, res, ["EKF", "EKF again"], horizons=(1, 4))
    assert a["pos_spread"] == 0 and a["head_spread"] == 0 and a["resets"] == 0
    gains = [pk.metrics.rmse(res["EKF", False].pred[h], sim.x_true, h)[0].mean()
             / pk.metrics.rmse(res["EKF", True].pred[h], sim.x_true, h)[0].mean() for h in (1, 4)]
    assert a["if_gain_min"] == pytest.approx(min(gains))


def test_rmse_agreement_sees_a_different_filter(runs):
    """The EKF against the UKF: a spread above 0 (they are not the same numbers), far below 1e-2 on this model."""
    sim, res = runs
    a = findings.rmse_agreement(sim, res, ["EKF", "UKF"], horizons=(1, 4))
    assert 0 < a["pos_spread"] < 1e-2


def _decoy_run(distance, outlier, rejected):
    sim = SimpleNamespace(distance=np.asarray(distance, float), outlier=np.asarray(outlier, bool),
                          x_true=np.zeros((1, len(distance), 6)))
    res = SimpleNamespace(rejected=np.asarray(rejected, bool), pred={1: np.zeros((1, len(distance), 6))})
    return sim, {True: res}


def test_decoy_distances_and_rejection_count_the_decoy_frames_only():
    """The closest distance and the near share are over the decoy frames (a closer good frame is ignored);
    the rejection share is over the near decoy frames."""
    runs = {"a": _decoy_run([0.1, 0.3, 0.45, 0.9], [[False, True, True, True]], [[False, True, False, True]])}
    d = findings.decoy_distances(runs, near=0.5)
    assert d["closest"] == pytest.approx(0.3) and d["share_near"] == pytest.approx(2 / 3) and d["frames"] == 3
    share, rmse = findings.decoy_rejection(runs, near=0.5, horizon=1)["a"]
    assert share == pytest.approx(0.5) and rmse == 0


def test_fingerprint_rows_are_the_studys_own_run():
    """study_fingerprint reads run ``run`` of the first trajectory from the cells (one row per configuration
    present, every horizon), and rejects a run the study does not have."""
    s = study.settings_for("smoke", filters=("ekf",))
    cells = {(n, g): {f"{w}_{h}": np.arange(s.runs * len(s.trajectories), dtype=float) + (10 if w == "head" else 0)
                      for w in ("pos", "head") for h in s.horizons} for n, g in s.configs()}
    res = study.Results(s, cells, {})
    rows = report.study_fingerprint(res, run=1)
    assert [(r["filter"], r["gate"]) for r in rows] == list(s.configs())
    assert rows[0]["trajectory"] == s.trajectories[0] and rows[0]["pos_1"] == 1.0 and rows[0]["head_8"] == 11.0
    with pytest.raises(ValueError, match="run=5"):
        report.study_fingerprint(res, run=5)


def test_fingerprint_slice_is_the_cell_of_the_full_batch():
    """A configuration on one trajectory with runs 0..r gives run r the numbers the study's full batch gives it
    (every run has its own streams), and a trajectory outside the study is refused."""
    s = study.settings_for("smoke", filters=("ekf",))
    cell = study.run_cell(s, "ekf", True)
    got = report.fingerprint_slice(s, "ekf", True, s.trajectories[0], run=1)
    for key, value in got.items():
        assert value == pytest.approx(cell[key][1], rel=1e-12)
    with pytest.raises(ValueError, match="trajectory=9"):
        report.fingerprint_slice(s, "ekf", True, 9)
