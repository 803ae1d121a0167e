r"""Errata: the paper's printed matrices against the ones derived from its own equations.

Each :class:`Erratum` is data — equation label, quantity, what is printed, what the derivation
gives, a verdict, and the consequence — so that the derivation notebook renders it and the report
reuses it. The symbolic comparisons are done here, not asserted by hand: change the derivation and
the verdicts change with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .derivation import (I0, L, N, J0, K_G, K_T, R_a, b0, derive, m, r, theta, xr_d, yr_d,
                         theta_d)

__all__ = ["Erratum", "printed", "errata", "errata_table"]


@dataclass(frozen=True)
class Erratum:
    label: str          # equation label in the paper's LaTeX source
    quantity: str
    printed: str        # LaTeX
    derived: str        # LaTeX
    verdict: str        # "agrees", "error", "typo", "approximation"
    consequence: str

    def as_dict(self) -> dict:
        return dict(label=self.label, quantity=self.quantity, printed=self.printed,
                    derived=self.derived, verdict=self.verdict, consequence=self.consequence)


def printed() -> dict[str, sp.Matrix]:
    """The matrices exactly as printed in the paper (§3.1 and DEM1), in terms of a1, a2, a3."""
    d = derive()
    a1, a2, a3 = d.a1, d.a2, d.a3
    P0 = sp.Matrix([[sp.sin(theta), sp.cos(theta), 0], [-sp.cos(theta), sp.sin(theta), 0], [0, 0, 1]])
    psi = sp.pi / 6
    P1 = sp.Matrix([[1, 0, L], [-sp.sin(psi), sp.cos(psi), L], [-sp.sin(psi), -sp.cos(psi), L]])
    A22 = sp.diag(3 * a2 / (2 * m + 3 * a1), 3 * a2 / (2 * m + 3 * a1), 3 * a2 / (I0 / L**2 + 3 * a1))
    B2 = a3 / (2 * m) * sp.Matrix([[2, -1, -1],
                                   [0, -sp.sqrt(3), -sp.sqrt(3)],
                                   [2 * m * L / I0] * 3])
    return dict(P0=P0, P1=P1, A22=A22, B2=B2)


def _is_zero(expr_matrix) -> bool:
    return all(sp.simplify(e) == 0 for e in expr_matrix)


def _wheel_geometry_P1() -> sp.Matrix:
    """P1 rebuilt from wheel positions: contact points at angles β = −90°, 30°, 150° (rear,
    front-right, front-left) on a circle of radius L, each wheel driving along z × p_i / L."""
    rows = []
    for beta in (-sp.pi / 2, sp.pi / 6, 5 * sp.pi / 6):
        p = sp.Matrix([L * sp.cos(beta), L * sp.sin(beta), 0])
        dvec = sp.Matrix([0, 0, 1]).cross(p) / L
        # rolling speed of wheel i: d_i · (v_p + θ̇ z × p_i) = d_i · v_p + L θ̇
        rows.append([dvec[0], dvec[1], sp.simplify(dvec.dot(sp.Matrix([0, 0, 1]).cross(p)) / 1)])
    return sp.Matrix(rows)


def errata(values: dict | None = None) -> list[Erratum]:
    """Compare printed and derived quantities; ``values`` (symbol name -> number) gives the
    numeric consequences, by default the robot parameters of :mod:`paperkit.params`."""
    d = derive()
    pr = printed()
    if values is None:
        from ..params import RobotParams
        values = RobotParams().symbol_values()
    subs = {s: values[s.name] for s in (m, I0, L, r, N, J0, K_T, K_G, R_a, b0)}
    lx = sp.latex
    out: list[Erratum] = []

    # P0: a proper rotation consistent with "θ = angle between y^r and x^w".
    P0 = pr["P0"]
    orthonormal = _is_zero(P0 * P0.T - sp.eye(3)) and sp.simplify(P0.det()) == 1
    yr_axis = P0 * sp.Matrix([0, 1, 0])
    heading_ok = _is_zero(yr_axis - sp.Matrix([sp.cos(theta), sp.sin(theta), 0]))
    out.append(Erratum("kin_gcs", "P_0", lx(P0), lx(d.P0),
                       "agrees" if (orthonormal and heading_ok and _is_zero(P0 - d.P0)) else "error",
                       "Proper rotation (det = 1); its second column is (cos θ, sin θ), so θ is the "
                       "angle of y^r from x^w, as the notation table says."))

    # P1: from the wheel geometry.
    P1g = _wheel_geometry_P1()
    out.append(Erratum("kin_lcs", "P_1", lx(pr["P1"]), lx(P1g),
                       "agrees" if _is_zero(pr["P1"] - P1g) else "error",
                       "Rows match wheels at −90°, 30°, 150° on radius L driving along z×p_i: "
                       "P_1^T P_1 = " + lx(sp.simplify(P1g.T * P1g)) + ", so the dynamics decouple."))

    # mot_dyn2 coefficients.
    vdot_s = sp.Matrix(sp.symbols("xddot^r yddot^r thetaddot", real=True))
    v = sp.Matrix([xr_d, yr_d, theta_d])
    f_printed = -d.a1 * d.P1 * vdot_s + d.a2 * d.P1 * v + d.a3 * d.input
    out.append(Erratum("mot_dyn2", "a_1, a_2, a_3", r"a_1=J_0N^2/r^2,\ a_2=-\tfrac{N^2}{r^2}(K_TK_G/R_a+b_0),\ a_3=K_TN/(R_ar)",
                       lx(sp.simplify(d.f_wheels.T)), "agrees" if _is_zero(d.f_wheels - f_printed) else "error",
                       "Solving mot_dyn1 for f gives exactly the printed a_1, a_2, a_3."))

    # Coriolis sign.
    same = _is_zero(d.coriolis_dyn_lcs - d.coriolis_dyn_lcs2)
    out.append(Erratum("dyn_lcs", r"\dot\theta\,\mathbf z^r\times\mathbf v^r_p",
                       lx(d.coriolis_dyn_lcs.T) + r"\ \text{(dyn\_lcs)}",
                       lx(d.coriolis_dyn_lcs2.T) + r"\ \text{(dyn\_lcs2)}",
                       "agrees" if same else "typo",
                       "dyn_lcs and dyn_lcs2 carry the velocity-product term with opposite signs; the "
                       "body-frame Newton law m(v̇ + ω×v) = F gives dyn_lcs2's sign. It vanishes in "
                       "the linearization about v = 0, so A_22 and B_2 are unaffected."))

    # A22.
    A22_ok = _is_zero(pr["A22"] - d.A22)
    out.append(Erratum("DEM1", "A_{22}", lx(pr["A22"]), lx(d.A22), "agrees" if A22_ok else "error",
                       "The printed A_22 equals H^{-1} a_2 I^{-1} P_1^T P_1: it includes H^{-1}. "
                       "Numerically diag(" + ", ".join(f"{float(x.subs(subs)):.4f}" for x in d.A22.diagonal()) + ") 1/s."))

    # B2: rank and the missing H^-1.
    B2p, B2d = pr["B2"], d.B2
    rank_p, rank_d = B2p.rank(simplify=True), B2d.rank(simplify=True)
    row2_p, row2_d = B2p[1, :], B2d[1, :]
    no_H = (d.a3 * d.I.inv() * d.P1.T).applyfunc(sp.simplify)         # a3 I^-1 P1^T, without H^-1
    missing_H = _is_zero(B2d - d.H.inv() * no_H) and _is_zero(B2p[[0, 2], :] - no_H[[0, 2], :])
    sign_only = _is_zero(B2p[1, :] - sp.Matrix([[1, -1, 1]]).multiply_elementwise(no_H[1, :]))
    Hinv = [float(h.subs(subs)) for h in d.H.inv().diagonal()]
    out.append(Erratum("DEM1", "B_2, row 2", lx(row2_p), lx(row2_d), "error",
                       f"Printed columns 2 and 3 are equal, so rank(B_2) = {rank_p} (derived: {rank_d}): "
                       "wheels 2 and 3 would push the robot the same way sideways and no voltage could "
                       "move it along y^r alone. From P_1 the second entry is +√3, not −√3."
                       + (" It is a sign slip only." if sign_only else "")))
    out.append(Erratum("DEM1", r"B_2\ \text{prefactor}", lx(B2p), lx(B2d),
                       "error" if missing_H else "agrees",
                       "The printed a_3/(2m) prefactor is a_3 I^{-1} P_1^T without the H^{-1} that A_22 "
                       f"carries: at the default parameters the derived rows are scaled by "
                       f"{Hinv[0]:.3f}, {Hinv[1]:.3f}, {Hinv[2]:.3f} (translation, translation, rotation), "
                       "so the printed B_2 overstates the input gain by "
                       f"{100 * (1 / Hinv[0] - 1):.0f}% and {100 * (1 / Hinv[2] - 1):.0f}%."))

    # EKF Jacobian versus A(θ).
    extra = (d.F - d.A).applyfunc(sp.simplify)
    out.append(Erratum("DE1", r"\partial f/\partial x", lx(d.A), lx(d.F), "approximation",
                       "A(θ_{k−1}) depends on θ, so DE1 is not linear: the EKF Jacobian has the extra "
                       "θ column " + lx(extra[:2, 2].T) + ", which A(θ) alone omits."))

    # Text errata in the IF section and units.
    out.append(Erratum("IF", r"P(y_k|\hat y_k,S_k)\ \text{normalization}",
                       r"\left(2\pi\left|S_k\right|\right)^{n/2}", r"(2\pi)^{p/2}\left|S_k\right|^{1/2}",
                       "typo", "Only the constant changes; the Mahalanobis form MD used for gating is unaffected."))
    out.append(Erratum("IF", r"\hat y_k,\ S_k", r"h(\hat x_k),\ H P_k H^T + R",
                       r"h(\hat x_k^-),\ H P_k^- H^T + R", "typo",
                       "The gate must use the predicted state and covariance (before the update it decides on)."))
    out.append(Erratum("sec:methodology", r"\sigma_{\ddot\theta}", r"2\ \mathrm{rad/s}", r"2\ \mathrm{rad/s^2}",
                       "typo", "Unit only."))
    out.append(Erratum("measurement_model", r"w_{k-l}", r"\in\mathbb R^n", r"\in\mathbb R^p", "typo",
                       "The measurement noise has the dimension p of y."))
    out.append(Erratum("DEM1", "discretization", r"\mathbb I + A_{22}T,\ B_2T",
                       r"e^{A_{22}T},\ A_{22}^{-1}(e^{A_{22}T}-\mathbb I)B_2", "approximation",
                       "Forward Euler, not the exact zero-order hold; at T = 1/30 s the difference is "
                       + f"{100 * abs(1 - (1 + float(d.A22[2, 2].subs(subs)) / 30) / float(sp.exp(d.A22[2, 2].subs(subs) / 30))):.2f}% "
                       "on the rotational pole. paperkit keeps Euler, as the paper."))
    return out


def errata_table(values: dict | None = None) -> list[dict]:
    return [e.as_dict() for e in errata(values)]
