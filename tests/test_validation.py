"""paperkit.validation: the scalar checks shared by the filters' options, the parameters and simulate."""

import math

import numpy as np
import pytest

import paperkit as pk
from paperkit.validation import is_bool, is_int, is_probability, is_ratio, is_real


def test_predicates():
    """Numbers of either library pass, bools and non-finite values never count as numbers."""
    for v in (0, 1.5, -2, np.float64(3.0), np.int32(4)):
        assert is_real(v)
    for v in (True, np.bool_(False), math.nan, math.inf, "1", None):
        assert not is_real(v)
    assert is_int(1) and is_int(np.int64(7)) and is_int(0, lo=0)
    assert not (is_int(0) or is_int(2.0) or is_int(True))
    assert is_ratio(1.0) and is_ratio(0.5) and not (is_ratio(0.0) or is_ratio(1.5))
    assert is_probability(0.0) and is_probability(1) and not is_probability(-0.1)
    assert is_bool(True) and is_bool(np.bool_(True)) and not is_bool(1)


def test_bools_are_not_counts_or_sizes():
    """A bool where a count or a physical value belongs raises ValueError naming it, everywhere."""
    model = pk.omni_robot()
    with pytest.raises(ValueError, match="runs"):
        pk.simulate(model, 2, runs=True)
    with pytest.raises(ValueError, match="RobotParams.m"):
        pk.RobotParams(m=True)
    with pytest.raises(ValueError, match="StudyParams.runs"):
        pk.StudyParams(runs=True)
    with pytest.raises(ValueError, match="particles"):
        pk.make_filter("pf", model, particles=True)
    with pytest.raises(ValueError, match="gate_threshold"):
        pk.make_filter("ekf", model, gate=True, gate_threshold=True)
