"""Generate ``paperkit/generated/omni_robot.py`` from the symbolic derivation.

The generated functions take NumPy arrays with leading batch dimensions (``x`` (..., 6),
``u`` (..., 3), broadcast against each other) and the robot parameters as keyword scalars.
``out=`` (optional; a tuple of arrays for the functions returning several) is an array of the
result's shape to write into, possibly a strided view: a particle filter that stores its cloud
component-major passes the transposed view and gets contiguous per-component writes. ``out`` must
not overlap ``x`` (the inputs are read after the first output component is written).
Common subexpressions are eliminated by ``sympy.cse``. The file's header names the sympy version
and a hash of the derivation source, so a stale file is detected by ``make check-generated`` and
by the test suite, which regenerate it in memory and compare.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import sympy as sp
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.pycode import PythonCodePrinter

from . import derivation
from .derivation import PARAMETER_SYMBOLS, STATE, INPUT, derive

__all__ = ["generate_source", "generate_scalar_source", "write", "check", "TARGET", "TARGET_SCALAR",
           "source_hash"]

TARGET = Path(__file__).resolve().parents[1] / "generated" / "omni_robot.py"
TARGET_SCALAR = Path(__file__).resolve().parents[1] / "generated" / "omni_robot_scalar.py"

_PARAM_NAMES = {"m": "m", "I_0": "I0", "L": "L", "r": "r", "N": "N", "J_0": "J0", "K_T": "K_T",
                "K_G": "K_G", "R_a": "R_a", "b_0": "b0", "T": "T"}
_STATE_NAMES = ["x_w", "y_w", "theta", "xd_r", "yd_r", "thetad"]
_INPUT_NAMES = ["u1", "u2", "u3"]


def source_hash() -> str:
    """sha256 of the derivation and generator sources (what determines the generated file)."""
    h = hashlib.sha256()
    for mod_file in (derivation.__file__, __file__):
        h.update(Path(mod_file).read_bytes())
    return h.hexdigest()[:16]


class _Printer(NumPyPrinter):
    def _print_Symbol(self, expr):
        return _RENAME.get(expr, super()._print_Symbol(expr))


_RENAME = {}
for _s in PARAMETER_SYMBOLS:
    _RENAME[_s] = _PARAM_NAMES[_s.name]
for _s, _n in zip(STATE, _STATE_NAMES):
    _RENAME[_s] = _n
for _s, _n in zip(INPUT, _INPUT_NAMES):
    _RENAME[_s] = _n


def _function(name: str, doc: str, matrix, uses_x: bool, uses_u: bool, vector) -> str:
    """Source of one generated function; ``matrix`` may be a list of matrices (returned as a tuple),
    with ``vector`` a matching list of flags (True: a (..., rows) vector)."""
    printer = _Printer({"fully_qualified_modules": False, "inline": True})
    mats = matrix if isinstance(matrix, (list, tuple)) else [matrix]
    vecs = vector if isinstance(vector, (list, tuple)) else [vector]
    flat = [e for M in mats for e in M]
    syms = iter(sp.numbered_symbols("c"))
    repl, reduced = sp.cse(flat, symbols=syms, optimizations="basic")
    args = []
    if uses_x:
        args.append("x")
    if uses_u:
        args.append("u")
    params = ", ".join(_PARAM_NAMES[s.name] for s in PARAMETER_SYMBOLS)
    out_arg = "out=None" if len(mats) == 1 else "out=(None,) * %d" % len(mats)
    lines = [f"def {name}({', '.join(args + ['*', params, out_arg])}):", f'    """{doc}"""']
    if uses_x:
        lines.append("    x = np.asarray(x, dtype=float)")
    if uses_u:
        lines.append("    u = np.asarray(u, dtype=float)")
    batch = []
    if uses_x:
        batch.append("x.shape[:-1]")
    if uses_u:
        batch.append("u.shape[:-1]")
    lines.append(f"    batch = np.broadcast_shapes({', '.join(batch)})" if batch else "    batch = ()")
    free = set().union(*[e.free_symbols for e in reduced]) | set().union(
        *[e.free_symbols for _, e in repl]) if (reduced or repl) else set()
    if uses_x:
        for i, s in enumerate(STATE):
            if s in free:
                lines.append(f"    {_STATE_NAMES[i]} = x[..., {i}]")
    if uses_u:
        for i, s in enumerate(INPUT):
            if s in free:
                lines.append(f"    {_INPUT_NAMES[i]} = u[..., {i}]")
    for sym, expr in repl:
        lines.append(f"    {sym} = {printer.doprint(expr)}")
    start = 0
    names = []
    for j, (M, vec) in enumerate(zip(mats, vecs)):
        out = "out" if len(mats) == 1 else f"out{j}"
        given = "out" if len(mats) == 1 else f"out[{j}]"
        names.append(out)
        shape = f"({M.rows},)" if vec else f"({M.rows}, {M.cols})"
        zeros = any(e == 0 for e in reduced[start:start + len(M)])
        if len(mats) > 1:
            lines.append(f"    {out} = {given}")
        lines.append(f"    if {out} is None:")
        lines.append(f"        {out} = np.zeros(batch + {shape})")
        if zeros:
            lines.append("    else:")
            lines.append(f"        {out}[...] = 0")
        for idx, expr in enumerate(reduced[start:start + len(M)]):
            if expr == 0:
                continue
            pos = f"{idx}" if vec else f"{idx // M.cols}, {idx % M.cols}"
            lines.append(f"    {out}[..., {pos}] = {printer.doprint(expr)}")
        start += len(M)
    lines.append(f"    return {', '.join(names)}")
    return "\n".join(lines)


class _ScalarPrinter(PythonCodePrinter):
    def _print_Symbol(self, expr):
        return _RENAME.get(expr, super()._print_Symbol(expr))


def _scalar_function(name: str, doc: str, matrix, uses_x: bool, uses_u: bool, vector) -> str:
    """Source of one scalar function for compiled kernels: one state ``x`` (n,), one input ``u`` (m,),
    the parameter vector ``p`` (in :data:`PARAMS` order), and output arrays written in place (every
    entry, zeros included)."""
    printer = _ScalarPrinter({"fully_qualified_modules": False, "inline": True})
    mats = matrix if isinstance(matrix, (list, tuple)) else [matrix]
    vecs = vector if isinstance(vector, (list, tuple)) else [vector]
    flat = [e for M in mats for e in M]
    repl, reduced = sp.cse(flat, symbols=iter(sp.numbered_symbols("c")), optimizations="basic")
    outs = ["out"] if len(mats) == 1 else [f"out{j}" for j in range(len(mats))]
    args = (["x"] if uses_x else []) + (["u"] if uses_u else []) + ["p"] + outs
    lines = [f"def {name}({', '.join(args)}):", f'    """{doc}"""']
    free = set().union(*[e.free_symbols for e in reduced], *[e.free_symbols for _, e in repl])
    for i, s in enumerate(PARAMETER_SYMBOLS):
        if s in free:
            lines.append(f"    {_PARAM_NAMES[s.name]} = p[{i}]")
    for names, syms in ((_STATE_NAMES, STATE if uses_x else ()), (_INPUT_NAMES, INPUT if uses_u else ())):
        for i, s in enumerate(syms):
            if s in free:
                lines.append(f"    {names[i]} = {'x' if names is _STATE_NAMES else 'u'}[{i}]")
    for sym, expr in repl:
        lines.append(f"    {sym} = {printer.doprint(expr)}")
    start = 0
    for out, M, vec in zip(outs, mats, vecs):
        for idx, expr in enumerate(reduced[start:start + len(M)]):
            pos = f"{idx}" if vec else f"{idx // M.cols}, {idx % M.cols}"
            lines.append(f"    {out}[{pos}] = {printer.doprint(expr) if expr != 0 else '0.0'}")
        start += len(M)
    return "\n".join(lines)


def _scalar_cols_function(name: str, doc: str, matrix, rows: bool = False) -> str:
    """Source of a scalar function over many points with one input: ``X`` (n, M) holds a point per
    column, ``out`` (rows, M) gets the (vector) result per column; with ``rows``, ``X`` (M, n) holds
    a point per row and gets its result in place (the sigma-point kernels' layout: a point's entries
    are all read before its row is written). The subexpressions of the parameters and of ``u`` are
    computed once, before the loop over the points, which holds only what depends on the point (in
    the column layout a loop compilers vectorize, given vectorizable sin and cos; in the row layout
    what depends on one state alone is recomputed only when that state differs from the previous
    point's and the first point's)."""
    def at(arr, k):
        return f"X[i, {k}]" if rows else f"{arr}[{k}, i]"
    printer = _ScalarPrinter({"fully_qualified_modules": False, "inline": True})
    repl, reduced = sp.cse(list(matrix), symbols=iter(sp.numbered_symbols("c")), optimizations="basic")
    lines = [f"def {name}(X, u, p{'' if rows else ', out'}):", f'    """{doc}"""']
    free = set().union(*[e.free_symbols for e in reduced], *[e.free_symbols for _, e in repl])
    for i, s in enumerate(PARAMETER_SYMBOLS):
        if s in free:
            lines.append(f"    {_PARAM_NAMES[s.name]} = p[{i}]")
    for i, s in enumerate(INPUT):
        if s in free:
            lines.append(f"    {_INPUT_NAMES[i]} = u[{i}]")
    states = list(STATE)
    deps = {x: {x} for x in states}   # per-point symbol → the states it depends on
    inner = []
    keyed = {}                        # rows: state → the subexpressions that depend on that state alone
    for sym, expr in repl:
        on = set().union(*(deps[x] for x in expr.free_symbols if x in deps))
        if not on:
            lines.append(f"    {sym} = {printer.doprint(expr)}")
            continue
        deps[sym] = on
        if rows and len(on) == 1:
            keyed.setdefault(next(iter(on)), []).append((sym, expr))
        else:
            inner.append(f"        {sym} = {printer.doprint(expr)}")
    # the sigma-point sets repeat a state's value from point to point (a lower factor's later columns
    # leave the first states unchanged, so x ± γ S[:, l] keeps the centre's θ): what depends on that
    # state alone (sin θ, cos θ) is recomputed only when it differs from the previous point's and from
    # the first point's (the centre's); the same numbers, since the functions are deterministic (a zero
    # is always recomputed: 0.0 == -0.0, and sin keeps the sign of a zero)
    for state, subs in keyed.items():
        name_ = _STATE_NAMES[states.index(state)]
        lines.append(f"    {name_}_last = math.nan")
        lines.append(f"    {name_}_first = math.nan")
        lines.extend(f"    {sym} = 0.0" for sym, _ in subs)
        lines.extend(f"    {sym}_first = 0.0" for sym, _ in subs)
    lines.append(f"    for i in range(X.shape[{0 if rows else 1}]):")
    for i, s in enumerate(STATE):
        if s in free:
            lines.append(f"        {_STATE_NAMES[i]} = {at('X', i)}")
    for state, subs in keyed.items():
        name_ = _STATE_NAMES[states.index(state)]
        lines.append(f"        if {name_} != {name_}_last or {name_} == 0.0:")
        lines.append(f"            if {name_} == {name_}_first and {name_} != 0.0:")
        lines.extend(f"                {sym} = {sym}_first" for sym, _ in subs)
        lines.append("            else:")
        lines.extend(f"                {sym} = {printer.doprint(expr)}" for sym, expr in subs)
        lines.append(f"            {name_}_last = {name_}")
        lines.append("            if i == 0:")
        lines.append(f"                {name_}_first = {name_}")
        lines.extend(f"                {sym}_first = {sym}" for sym, _ in subs)
    lines.extend(inner)
    for idx, expr in enumerate(reduced):
        lines.append(f"        {at('out', idx)} = {printer.doprint(expr) if expr != 0 else '0.0'}")
    return "\n".join(lines)


def generate_scalar_source() -> str:
    """The scalar twin of :func:`generate_source`: plain Python on one state, for compiled kernels."""
    d = derive()
    params = ", ".join(repr(_PARAM_NAMES[s.name]) for s in PARAMETER_SYMBOLS)
    header = f'''"""GENERATED by `make generate` (paperkit.symbolic.codegen) -- do not edit by hand.

sympy {sp.__version__}; derivation source hash {source_hash()}.

The model of :mod:`paperkit.generated.omni_robot` as scalar code on ONE state, for compiled kernels
(numba compiles these functions; they also run as plain Python). ``x`` (6,), ``u`` (3,), ``p`` the
robot parameters in :data:`PARAMS` order; results are written into the ``out`` arrays, every entry.
``f_cols_into`` takes many points as the columns of ``X`` (6, M), for one input; ``f_rows_inplace``
as the rows of ``X`` (M, 6), which it overwrites with their images.
"""

import math
from math import sin, cos, sqrt  # noqa: F401

SOURCE_HASH = "{source_hash()}"
SYMPY_VERSION = "{sp.__version__}"
PARAMS = ({params})
'''
    funcs = [
        _scalar_function("f_into", "out (6,) = f(x, u) (DE1).", d.f, True, True, True),
        _scalar_function("F_into", "out (6, 6) = df/dx at x.", d.F, True, False, False),
        _scalar_function("f_and_F_into", "out0 (6,) = f(x, u), out1 (6, 6) = df/dx, sharing subexpressions.",
                         [d.f, d.F], True, True, [True, False]),
        _scalar_cols_function("f_cols_into", "out[:, i] = f(X[:, i], u) for the points X (6, M) stored as columns, "
                              "one input u (3,).", d.f),
        _scalar_cols_function("f_rows_inplace", "X[i] = f(X[i], u) in place for the points X (M, 6) stored "
                              "as rows, one input u (3,).", d.f, rows=True),
    ]
    return header + "\n\n" + "\n\n\n".join(funcs) + "\n"


def generate_source() -> str:
    d = derive()
    header = f'''"""GENERATED by `make generate` (paperkit.symbolic.codegen) -- do not edit by hand.

sympy {sp.__version__}; derivation source hash {source_hash()}.

Forward-Euler discrete model of the three-wheel omni robot (paper DE1/DEM1, with the B2 errata
corrected): x_k = A(theta_{{k-1}}) x_{{k-1}} + B u_{{k-1}}. State x = [x^w, y^w, theta, xdot^r,
ydot^r, thetadot], input u = motor voltages. All functions accept leading batch dimensions.
"""

import numpy as np
from numpy import sin, cos, sqrt  # noqa: F401

SOURCE_HASH = "{source_hash()}"
SYMPY_VERSION = "{sp.__version__}"
'''
    funcs = [
        _function("f", "Noise-free transition f(x, u) = A(theta) x + B u (DE1), shape (..., 6).",
                  d.f, True, True, True),
        _function("F", "Jacobian df/dx (..., 6, 6), including the theta column that A(theta) omits.",
                  d.F, True, False, False),
        _function("A", "Discrete A(theta) (DEM1), shape (..., 6, 6); depends on x only through theta.",
                  d.A, True, False, False),
        _function("B", "Discrete input matrix B (DEM1) with the corrected B2, shape (6, 3).",
                  d.B, False, False, False),
        _function("f_and_F", "(f(x, u), df/dx) together, sharing their subexpressions (the EKF's time update).",
                  [d.f, d.F], True, True, [True, False]),
    ]
    return header + "\n\n" + "\n\n\n".join(funcs) + "\n"


def write(path: Path = TARGET) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(generate_source())
    (path.parent / TARGET_SCALAR.name).write_text(generate_scalar_source())
    init = path.parent / "__init__.py"
    if not init.exists():
        init.write_text('"""Code generated from paperkit.symbolic; see `make generate`."""\n')
    return path


def check(path: Path = TARGET) -> bool:
    """True when the committed files (the NumPy and the scalar code) equal what the derivation
    generates now."""
    scalar = path.parent / TARGET_SCALAR.name
    return (path.exists() and path.read_text() == generate_source()
            and scalar.exists() and scalar.read_text() == generate_scalar_source())
