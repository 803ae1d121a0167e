"""The sympy derivation, its errata and the generated code."""

import difflib

import numpy as np
import pytest
import sympy as sp

from paperkit.generated import omni_robot as gen
from paperkit.params import RobotParams
from paperkit.symbolic import codegen
from paperkit.symbolic.derivation import PARAMETER_SYMBOLS, STATE, INPUT, derive
from paperkit.symbolic.errata import errata, printed


DIFF_LINES = 40          # how much of a stale file's diff the failure shows


def test_generated_file_is_fresh():
    """The committed generated module equals what the derivation generates now (as SymForce's
    ``compare_or_update``: a stale file fails with what to run and the start of the diff)."""
    committed, fresh = codegen.TARGET.read_text(), codegen.generate_source()
    if committed != fresh:
        name = f"paperkit/generated/{codegen.TARGET.name}"
        diff = list(difflib.unified_diff(committed.splitlines(keepends=True), fresh.splitlines(keepends=True),
                                         fromfile=f"{name} (committed)", tofile=f"{name} (generated now)"))
        more = f"... {len(diff) - DIFF_LINES} more diff lines\n" if len(diff) > DIFF_LINES else ""
        pytest.fail(f"{name} is stale: run `make generate` and commit the result.\n"
                    + "".join(diff[:DIFF_LINES]) + more, pytrace=False)
    assert gen.SOURCE_HASH == codegen.source_hash(), "run `make generate` (the imported module is stale)"
    assert gen.SYMPY_VERSION == sp.__version__, "run `make generate` (generated with another sympy)"


def _values(rng):
    """Random positive parameter values (not the defaults, so no coincidence can hide an error)."""
    return {s: float(v) for s, v in zip(PARAMETER_SYMBOLS, rng.uniform(0.2, 3.0, len(PARAMETER_SYMBOLS)))}


@pytest.mark.parametrize("name", ["f", "F", "A", "B", "f_and_F"])
def test_generated_matches_lambdify(name):
    """Every generated function equals a fresh sympy.lambdify of the derivation on batched inputs
    (f_and_F, which the EKF calls, returns f and F in one call: both are compared)."""
    d = derive()
    rng = np.random.default_rng(1)
    vals = _values(rng)
    exprs = {"f": [d.f], "F": [d.F], "A": [d.A], "B": [d.B], "f_and_F": [d.f, d.F]}[name]
    refs = [sp.lambdify((list(STATE), list(INPUT)), e.subs(vals), "numpy") for e in exprs]
    x = rng.normal(size=(4, 5, 6))
    u = rng.normal(size=(4, 5, 3))
    kw = dict(zip(["m", "I0", "L", "r", "N", "J0", "K_T", "K_G", "R_a", "b0", "T"],
                  [vals[s] for s in PARAMETER_SYMBOLS]))
    fn = getattr(gen, name)
    args = {"f": (x, u), "F": (x,), "A": (x,), "B": (), "f_and_F": (x, u)}[name]
    out = fn(*args, **kw)
    outs = list(out) if name == "f_and_F" else [out]
    assert len(outs) == len(refs)
    for got, ref, expr in zip(outs, refs, exprs):
        for idx in np.ndindex(4, 5):
            want = np.array(ref(x[idx], u[idx]), dtype=float)
            want = want.reshape(-1) if expr.shape[1] == 1 else want
            g = got if name == "B" else got[idx]
            np.testing.assert_allclose(g, want, rtol=1e-12, atol=1e-12)


def test_jacobian_is_derivative_of_f():
    """F equals a central finite difference of the generated f (so the θ column is right)."""
    kw = RobotParams().codegen_args()
    rng = np.random.default_rng(2)
    x = rng.normal(size=6)
    u = rng.normal(size=3)
    eps = 1e-6
    num = np.stack([(gen.f(x + eps * e, u, **kw) - gen.f(x - eps * e, u, **kw)) / (2 * eps)
                    for e in np.eye(6)], axis=1)
    np.testing.assert_allclose(gen.F(x, **kw), num, atol=1e-8)
    assert not np.allclose(gen.F(x, **kw), gen.A(x, **kw))


def test_derived_matrices_structure():
    """P1ᵀP1 is diag(3/2, 3/2, 3L²) and the derived B2 has full rank."""
    d = derive()
    L = [s for s in PARAMETER_SYMBOLS if s.name == "L"][0]
    assert sp.simplify(d.P1.T * d.P1 - sp.diag(sp.Rational(3, 2), sp.Rational(3, 2), 3 * L**2)) == sp.zeros(3)
    assert d.B2.rank(simplify=True) == 3


def test_errata_find_the_B2_errors():
    """The errata show B2's rank-2 second row and its missing H⁻¹, and agree on A22 and P1."""
    found = {(e.label, e.quantity): e for e in errata()}
    assert found[("DEM1", "A_{22}")].verdict == "agrees"
    assert found[("kin_lcs", "P_1")].verdict == "agrees"
    assert found[("kin_gcs", "P_0")].verdict == "agrees"
    row2 = found[("DEM1", "B_2, row 2")]
    assert row2.verdict == "error" and "rank(B_2) = 2" in row2.consequence
    assert found[("DEM1", r"B_2\ \text{prefactor}")].verdict == "error"
    assert found[("dyn_lcs", r"\dot\theta\,\mathbf z^r\times\mathbf v^r_p")].verdict == "typo"
    assert printed()["B2"].rank(simplify=True) == 2


def test_printed_B2_differs_by_H_inverse():
    """Derived B2 = H⁻¹ × (printed B2 with the row-2 sign fixed), symbolically."""
    d = derive()
    fixed = printed()["B2"].copy()
    fixed[1, 1] = -fixed[1, 1]
    assert sp.simplify(d.B2 - d.H.inv() * fixed) == sp.zeros(3)
