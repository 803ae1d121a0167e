"""Checks of arguments, shared by every public entry point: the filters' options and ``run``, the
:class:`paperkit.Tracker`, the parameter dataclasses, the models and :func:`paperkit.simulate`.

Two kinds of helpers. The predicates (``is_*``) return True or False; the caller raises the error
that names the argument, the value and what is allowed (:func:`fail` words it the same way
everywhere). The checkers (``check_*``, ``real_array``, ``array_shape``, ``finite``) raise that error
themselves and return the value in the form the caller uses. A bool is never a number here:
``particles=True`` is a mistake, not one particle. Every check is vectorized (no Python loop over
frames or runs), so ``Filter.run`` and a tracker's per-frame ``update`` can afford them.

The gate's τ (``gate_threshold``, ``gate_probability``) is checked in one place only,
:func:`paperkit.filters.gating.gate_threshold`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["is_bool", "is_real", "is_int", "is_ratio", "is_probability", "fail",
           "check_bool", "check_int", "check_real", "check_seed", "check_horizons",
           "real_array", "array_shape", "finite"]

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


def fail(name: str, value, allowed: str, error=ValueError):
    """Raise ``error`` (ValueError) ``name=value is not allowed: expected allowed``."""
    raise error(f"{name}={value!r} is not allowed: expected {allowed}")


# ---- scalars ----------------------------------------------------------------------------------
def check_bool(name: str, v) -> bool:
    """``v`` if it is True or False, else ValueError."""
    if not is_bool(v):
        fail(name, v, "True or False")
    return bool(v)


def check_int(name: str, v, lo: int = 1, hi: int | None = None) -> int:
    """``v`` as an int if it is an integer (not a bool) in [lo, hi], else ValueError."""
    if not (is_int(v, lo) and (hi is None or v <= hi)):
        fail(name, v, f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]")
    return int(v)


def check_real(name: str, v, lo: float | None = None, *, strict: bool = True) -> float:
    """``v`` as a float if it is a finite number (not a bool) above ``lo`` (at least ``lo`` when
    not ``strict``), else ValueError."""
    ok = is_real(v) and (lo is None or (v > lo if strict else v >= lo))
    if not ok:
        bound = "" if lo is None else f" {'>' if strict else '>='} {lo:g}"
        fail(name, v, f"a finite number{bound}")
    return float(v)


def check_seed(name: str, v):
    """A seed of :func:`paperkit.rng.spawn_streams`: an integer >= 0 (not a bool, not a float, which
    would be truncated) or a ``numpy.random.SeedSequence``, returned unchanged."""
    if not (is_int(v, 0) or isinstance(v, np.random.SeedSequence)):
        fail(name, v, "an integer >= 0 or a numpy SeedSequence")
    return v


def check_horizons(v, steps: int | None = None, name: str = "horizons") -> tuple:
    """The prediction horizons h as a sorted tuple without repeats: one integer or an iterable of
    integers (not bools), each >= 1 and, with ``steps`` K given, below K. ``()`` means none."""
    allowed = "an integer >= 1" if steps is None else f"an integer in [1, {steps - 1}]"
    allowed += " or a tuple of them"
    if is_int(v, lo=-math.inf):
        items = (v,)
    elif isinstance(v, (str, bytes, dict)) or not np.iterable(v):
        fail(name, v, allowed)
    else:
        items = tuple(v)
    for h in items:
        if not (is_int(h) and (steps is None or h < steps)):
            fail(name, v, allowed)
    return tuple(sorted({int(h) for h in items}))


# ---- arrays -----------------------------------------------------------------------------------
def real_array(name: str, value) -> np.ndarray:
    """``value`` as a float array (no copy when it already is one); TypeError for complex values
    (their imaginary part would be dropped), strings, bools or other non-numbers."""
    a = np.asarray(value)
    kind = a.dtype.kind
    if kind == "f":
        return a if a.dtype == np.float64 else a.astype(float)
    if kind in "iu":
        return a.astype(float)
    if kind == "O":
        try:
            return a.astype(float)
        except (TypeError, ValueError):
            pass
    what = {"c": "complex numbers", "b": "bools", "U": "strings", "S": "bytes"}.get(kind, f"dtype {a.dtype}")
    raise TypeError(f"{name}: expected real numbers, got {what} (an array of shape {a.shape})")


def array_shape(name: str, a: np.ndarray, *shapes: tuple) -> np.ndarray:
    """``a`` if its shape matches one of ``shapes``: tuples of lengths, each an int, None (any length,
    not declared) or a string (any length, named in the message: "steps"); else ValueError naming the
    expected shapes."""
    for s in shapes:
        if a.ndim == len(s) and all(d == e or e is None or isinstance(e, str) for d, e in zip(a.shape, s)):
            return a
    words = " or ".join("(" + ", ".join("?" if e is None else str(e) for e in s) + ("," if len(s) == 1 else "") + ")"
                        for s in shapes)
    raise ValueError(f"{name}: expected shape {words}, got {a.shape}")


def finite(name: str, a: np.ndarray, allow_nan: bool = False, what: str = "") -> np.ndarray:
    """``a`` if every entry is finite (NaN allowed with ``allow_nan``), else ValueError naming the
    first bad entry's index and value (``what`` says what the NaN would have meant)."""
    bad = np.isinf(a) if allow_nan else ~np.isfinite(a)
    if bad.any():
        idx = np.unravel_index(int(np.argmax(bad)), a.shape)
        allowed = "finite values or NaN" + (f" ({what})" if what else "") if allow_nan else "finite values"
        raise ValueError(f"{name}: expected {allowed}, got {float(a[idx])} at index {tuple(int(i) for i in idx)}")
    return a
