"""The unscented kernels (paperkit.filters.compiled_unscented) beyond the study's defaults, which
tests/test_compiled.py covers: what stays on NumPy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import paperkit as pk
from paperkit.filters import compiled

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")

MODEL = pk.omni_robot()


def test_replaced_f_stays_on_numpy():
    """A model whose f was replaced (dataclasses.replace keeps the name and the robot) runs on NumPy;
    backend='numba' says why. Other Q, R, P0 are read by the kernels: those stay compiled."""
    wild = dataclasses.replace(MODEL, f=lambda x, u: MODEL.f(x, u) + 0.05 * np.sin(40 * x))
    assert pk.make_filter("ekf", wild).backend == "numpy"
    with pytest.raises(ValueError, match="not the generated robot code"):
        pk.make_filter("ekf", wild, backend="numba")
    assert pk.make_filter("ekf", dataclasses.replace(MODEL, Q=MODEL.Q * 2)).backend == "numba"
