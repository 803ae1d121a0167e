"""Checks of scalar arguments, shared by the filters' options, the parameter dataclasses and
:func:`paperkit.simulate`.

Each predicate returns True or False; the caller raises the ``ValueError`` that names the argument,
the value and what is allowed (:func:`fail` words it the same way everywhere). A bool is never a
number here: ``particles=True`` is a mistake, not one particle.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["is_bool", "is_real", "is_int", "is_ratio", "is_probability", "fail"]

_REAL = (int, float, np.integer, np.floating)
_BOOL = (bool, np.bool_)


def is_bool(v) -> bool:
    """True or False (Python's or NumPy's)."""
    return isinstance(v, _BOOL)


def is_real(v) -> bool:
    """A finite real number (Python or NumPy), not a bool."""
    return isinstance(v, _REAL) and not isinstance(v, _BOOL) and math.isfinite(v)


def is_int(v, lo: int = 1) -> bool:
    """An integer (Python or NumPy), not a bool, at least ``lo``."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, _BOOL) and v >= lo


def is_ratio(v) -> bool:
    """A finite real number in (0, 1] (e.g. the resampling threshold N_eff/N)."""
    return is_real(v) and 0.0 < v <= 1.0


def is_probability(v) -> bool:
    """A finite real number in [0, 1]."""
    return is_real(v) and 0.0 <= v <= 1.0


def fail(name: str, value, allowed: str):
    """Raise the ValueError ``name=value is not allowed: expected allowed``."""
    raise ValueError(f"{name}={value!r} is not allowed: expected {allowed}")
