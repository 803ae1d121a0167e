"""The committed outputs of `make report` are what the code computes now.

A cheap slice of the study — the EKF with and without the IF on every run of every trajectory —
is recomputed and compared with the committed tables; a stale report (code changed, `make report`
not rerun and committed) fails here.
"""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from paperkit import study

ROOT = Path(__file__).resolve().parents[1]
TABLES = ROOT / "report" / "tables"


def _committed(horizon):
    with open(TABLES / f"table{ {1: 1, 4: 2, 8: 3}[horizon] }_values.csv".replace(" ", "")) as fh:
        return {row["name"]: row for row in csv.DictReader(fh)}


def test_report_is_the_paper_profile():
    """The committed report comes from the paper profile (not a smoke run)."""
    prov = json.loads((ROOT / "report" / "provenance.json").read_text())
    assert prov["profile"] == "paper"
    assert prov["configurations"] == 19


@pytest.mark.parametrize("gate", [True, False])
def test_ekf_slice_equals_committed_tables(gate):
    """EKF (±IF) position and heading RMSE over 6 trajectories × 20 runs equal the committed table values."""
    s = study.settings_for("paper", filters=("ekf",))
    cell = study.run_cell(s, "ekf", gate)
    tag = "_if" if gate else ""
    for h in s.horizons:
        row = _committed(h)["ekf"]
        assert float(row[f"pos{tag}_mean"]) == pytest.approx(np.mean(cell[f"pos_{h}"]), rel=1e-9)
        assert float(row[f"head{tag}_mean"]) == pytest.approx(np.mean(cell[f"head_{h}"]), rel=1e-9)


def test_report_was_made_by_this_code():
    """The committed report's provenance names the code hash of the modules that compute the study's numbers;
    any change to them since (a filter, the model, the study) makes every committed number suspect."""
    prov = json.loads((ROOT / "report" / "provenance.json").read_text())
    assert prov.get("study_code_hash") == study.code_hash(), (
        f"the committed report was computed by paperkit code {prov.get('study_code_hash')}, this checkout is "
        f"{study.code_hash()}: run make report and commit its outputs")
