"""`make bench` runs end to end and writes what its goals rest on (a smoke run: no speed is asserted).

A tiny batch (--quick, 2 runs) of the EKF and the SPPF: the EKF's goals against FilterPy (one run, and
the batch), and the SPPF's compiled-vs-NumPy goal on the first SEGMENT frames, with and without the IF,
every goal timed in interleaved pairs. Checked: the JSON's rows and goals, the paired goals' interval around their ratio, their pair
counts and per-pair times, and that "met" and "met beyond the noise" follow from the ratio and the
interval's lower end.
"""

import importlib.util
import json
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("paperkit_bench", ROOT / "benchmarks" / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def result(bench, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    assert bench.main(["--quick", "--filters", "ekf,sppf", "--batch", "2", "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_rows_cover_both_backends_and_gates(result, bench):
    rows = {(r["filter"], r["gate"], r["backend"]): r for r in result["rows"]}
    assert set(rows) == {(n, g, b) for n in ("ekf", "sppf") for g in (False, True) for b in ("numpy", "numba")}
    for key, r in rows.items():
        assert r["R1_us"] > 0 and r["Rbatch_us"] > 0, key
        paired = key[0] in bench.PAIRED and key[2] == "numpy"
        assert r["Rbatch_steps"] == (bench.SEGMENT - 1 if paired else bench.K - 1), key


def test_paired_goals_carry_their_interval_and_pairs(result, bench):
    goals = {g["what"]: g for g in result["goals"]}
    paired = [g for w, g in goals.items() if w.startswith("SPPF")]
    assert len(paired) == 2 and any("+ IF" in g["what"] for g in paired)
    for g in paired:
        lo, hi = g["ratio_ci"]
        assert lo <= g["ratio"] <= hi and math.isfinite(lo) and math.isfinite(hi), g
        n = max(3, bench.PAIRS - 2)                     # --quick
        assert g["pairs"] == n and len(g["pairs_us"]["baseline"]) == n == len(g["pairs_us"]["ours"])
        # the ratio is the geometric mean of the pairs' ratios
        logs = [math.log(b / o) for b, o in zip(g["pairs_us"]["baseline"], g["pairs_us"]["ours"])]
        assert g["ratio"] == pytest.approx(math.exp(sum(logs) / n), rel=1e-12)
        assert g["met"] == (g["ratio"] >= g["goal"]) and g["met_95"] == (lo >= g["goal"])
    ekf = [g for w, g in goals.items() if w.startswith("EKF")]     # one run, and the batch, against FilterPy
    assert len(ekf) == 2
    for g in ekf:
        lo, hi = g["ratio_ci"]
        n = max(3, bench.PAIRS - 2)
        assert g["pairs"] == n and lo <= g["ratio"] <= hi and g["ratio"] > 0, g
        assert g["ours_us"] == pytest.approx(sorted(g["pairs_us"]["ours"])[n // 2], rel=1e-12), g
    single = next(g for g in ekf if "one run" in g["what"])
    batched = next(g for g in ekf if "batched" in g["what"])
    # both against FilterPy's single run per step (pairs of their own): their baselines agree to the noise
    assert 0.2 < single["baseline_us"] / batched["baseline_us"] < 5


def test_paired_goal_is_met_by_the_ratio_and_beyond_the_noise_by_the_interval(bench):
    """paired_goal on made-up pairs: the geometric mean of the pairs' ratios (not a ratio of means),
    "met" by the ratio, "met_95" only when the interval's lower end reaches the goal."""
    tight = bench.paired_goal({"slow": [60.0, 61.0, 59.0, 60.5], "fast": [10.0, 10.1, 9.9, 10.0]}, 5)
    assert tight["ratio"] == pytest.approx((6.0 * 61 / 10.1 * 59 / 9.9 * 6.05) ** 0.25, rel=1e-12)
    assert tight["met"] and tight["met_95"] and tight["ratio_ci"][0] > 5 and tight["pairs"] == 4
    noisy = bench.paired_goal({"slow": [40.0, 90.0, 60.0], "fast": [10.0, 10.0, 10.0]}, 5)
    lo, hi = noisy["ratio_ci"]
    assert noisy["ratio"] == pytest.approx(6.0, rel=1e-12)       # (4 · 9 · 6)^(1/3); their mean is 6.33
    assert noisy["met"] and not noisy["met_95"] and lo < 5 < noisy["ratio"] < hi
    short = bench.paired_goal({"slow": [40.0, 41.0, 39.0], "fast": [10.0, 10.0, 10.0]}, 5)
    assert not short["met"] and not short["met_95"]
    assert short["pairs_us"] == {"baseline": [40.0, 41.0, 39.0], "ours": [10.0, 10.0, 10.0]}
