r"""Symbolic derivation of the three-wheel omni-directional robot model (paper §3).

Everything is built from the paper's own equations, in its notation, and nothing is copied from
its printed matrices (DEM1): those are rebuilt separately in :mod:`paperkit.symbolic.errata` and
compared with what is derived here.

The chain of equations (labels as in the paper's LaTeX source):

* ``kin_lcs``  :math:`P_1 \mathbf{v^r} = \frac{r}{N}\dot{\boldsymbol\phi}` (wheel kinematics),
* ``kin_gcs``  :math:`\mathbf{v^w} = P_0 \mathbf{v^r}` (rotation to the court frame),
* ``dyn_lcs``  :math:`I\dot{\mathbf v}^r = \pm I\dot\theta\,\mathbf{z^r}\times\mathbf{v^r_p} + P_1^T\mathbf f`,
* ``mot_dyn``, ``mot_elec``: DC motors; with :math:`d\mathbf i_a/dt = 0` this gives ``mot_dyn1``,
* ``mot_dyn2`` :math:`\mathbf f = -a_1 P_1\dot{\mathbf v}^r + a_2 P_1 \mathbf v^r + a_3\mathbf u`,
* ``dyn_lcs2`` :math:`H\dot{\mathbf v}^r = [\dot\theta\dot y^r, -\dot\theta\dot x^r, 0]^T + a_2 I^{-1}P_1^TP_1\mathbf v^r + a_3 I^{-1}P_1^T\mathbf u`,
* ``DE1``/``DEM1``: linearization about :math:`\mathbf v^r = 0` and forward-Euler discretization,
  :math:`x_k = A(\theta_{k-1})x_{k-1} + B u_{k-1}`.

The EKF needs the Jacobian :math:`\partial f/\partial x` of that discrete map, which is *not*
:math:`A(\theta)`: the rotation block depends on :math:`\theta`, so the θ column gains
:math:`T\,\partial(P_0(\theta)\mathbf v^r)/\partial\theta`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import sympy as sp

__all__ = ["Derivation", "derive", "PARAMETER_SYMBOLS"]

# Robot parameters (paper, table tab:symbol) and the sampling period.
m, I0, L, r, N, J0 = sp.symbols("m I_0 L r N J_0", positive=True)
K_T, K_G, R_a, b0 = sp.symbols("K_T K_G R_a b_0", positive=True)
T = sp.symbols("T", positive=True)
PARAMETER_SYMBOLS = (m, I0, L, r, N, J0, K_T, K_G, R_a, b0, T)

# State x = [x^w, y^w, θ, ẋ^r, ẏ^r, θ̇] and input u = [u1, u2, u3] (motor voltages).
xw, yw, theta, xr_d, yr_d, theta_d = sp.symbols("x^w y^w theta xdot^r ydot^r thetadot", real=True)
u1, u2, u3 = sp.symbols("u_1 u_2 u_3", real=True)
STATE = sp.Matrix([xw, yw, theta, xr_d, yr_d, theta_d])
INPUT = sp.Matrix([u1, u2, u3])


@dataclass(frozen=True)
class Derivation:
    """The derived model: every intermediate quantity, as sympy matrices."""

    P0: sp.Matrix          # rotation, body -> court (kin_gcs)
    P1: sp.Matrix          # wheel geometry (kin_lcs)
    I: sp.Matrix           # generalized inertia
    a1: sp.Expr
    a2: sp.Expr
    a3: sp.Expr
    f_wheels: sp.Matrix    # traction forces from mot_dyn1 solved for f (mot_dyn2)
    H: sp.Matrix           # I + a1 I^-1 P1^T P1
    coriolis_dyn_lcs: sp.Matrix   # the velocity-product term as written in dyn_lcs
    coriolis_dyn_lcs2: sp.Matrix  # ... and as written in dyn_lcs2
    vdot: sp.Matrix        # body-frame accelerations (dyn_lcs2 solved for v̇)
    A22: sp.Matrix         # ∂v̇/∂v at v = 0 (continuous)
    B2: sp.Matrix          # ∂v̇/∂u (continuous)
    A: sp.Matrix           # discrete A(θ) (DEM1)
    B: sp.Matrix           # discrete B (DEM1)
    f: sp.Matrix           # x_k = A(θ_{k-1}) x_{k-1} + B u_{k-1}  (DE1, noise-free)
    F: sp.Matrix           # full Jacobian ∂f/∂x (EKF)
    state: sp.Matrix = field(default_factory=lambda: STATE)
    input: sp.Matrix = field(default_factory=lambda: INPUT)


@lru_cache(maxsize=1)
def derive() -> Derivation:
    """Derive the model from the paper's equations (cached: it takes a few hundred ms)."""
    psi = sp.pi / 6
    P0 = sp.Matrix([[sp.sin(theta), sp.cos(theta), 0],
                    [-sp.cos(theta), sp.sin(theta), 0],
                    [0, 0, 1]])
    P1 = sp.Matrix([[1, 0, L],
                    [-sp.sin(psi), sp.cos(psi), L],
                    [-sp.sin(psi), -sp.cos(psi), L]])
    Imat = sp.diag(m, m, I0)
    v = sp.Matrix([xr_d, yr_d, theta_d])
    vdot_s = sp.Matrix(sp.symbols("xddot^r yddot^r thetaddot", real=True))
    fvec = sp.Matrix(sp.symbols("f_1 f_2 f_3", real=True))

    # kin_lcs: P1 v = (r/N) φ̇  ⇒  φ̇ = (N/r) P1 v,  φ̈ = (N/r) P1 v̇
    phi_d = (N / r) * P1 * v
    phi_dd = (N / r) * P1 * vdot_s
    # mot_dyn1: J0 φ̈ = K_T (u − K_G φ̇)/R_a − b0 φ̇ − (r/N) f, solved for f (mot_dyn2)
    mot_dyn1 = J0 * phi_dd - (K_T * (INPUT - K_G * phi_d) / R_a - b0 * phi_d - (r / N) * fvec)
    sol = sp.solve(list(mot_dyn1), list(fvec), dict=True)[0]
    f_wheels = sp.Matrix([sp.expand(sol[fi]) for fi in fvec])
    a1 = J0 * N**2 / r**2
    a2 = -(N**2 / r**2) * (K_T * K_G / R_a + b0)
    a3 = K_T * N / (R_a * r)

    # Velocity-product terms: dyn_lcs writes +I θ̇ z^r × v_p, dyn_lcs2 writes [θ̇ẏ, −θ̇ẋ, 0].
    z_cross_v = sp.Matrix([0, 0, 1]).cross(sp.Matrix([xr_d, yr_d, 0]))
    coriolis_dyn_lcs = theta_d * z_cross_v                 # after multiplying dyn_lcs by I^-1
    coriolis_dyn_lcs2 = sp.Matrix([theta_d * yr_d, -theta_d * xr_d, 0])

    # dyn_lcs with mot_dyn2 substituted, written with the dyn_lcs2 velocity-product term:
    # I v̇ = I·cor + P1^T(−a1 P1 v̇ + a2 P1 v + a3 u)  ⇒  H v̇ = cor + I^-1 P1^T(a2 P1 v + a3 u)
    H = sp.eye(3) + a1 * Imat.inv() * P1.T * P1
    H = H.applyfunc(sp.simplify)
    rhs = coriolis_dyn_lcs2 + a2 * Imat.inv() * P1.T * P1 * v + a3 * Imat.inv() * P1.T * INPUT
    vdot = (H.inv() * rhs).applyfunc(sp.simplify)

    # Linearize about the nominal state v = 0 (DE1): the Coriolis term drops out.
    at_rest = {xr_d: 0, yr_d: 0, theta_d: 0, u1: 0, u2: 0, u3: 0}
    A22 = vdot.jacobian(v).subs(at_rest).applyfunc(sp.simplify)
    B2 = vdot.jacobian(INPUT).subs(at_rest).applyfunc(sp.simplify)

    # Forward-Euler discretization (DEM1).
    A = sp.BlockMatrix([[sp.eye(3), P0 * T], [sp.zeros(3, 3), sp.eye(3) + A22 * T]]).as_explicit()
    B = sp.BlockMatrix([[sp.zeros(3, 3)], [B2 * T]]).as_explicit()
    f = A * STATE + B * INPUT
    F = f.jacobian(STATE).applyfunc(sp.simplify)
    return Derivation(P0=P0, P1=P1, I=Imat, a1=a1, a2=a2, a3=a3, f_wheels=f_wheels, H=H,
                      coriolis_dyn_lcs=coriolis_dyn_lcs, coriolis_dyn_lcs2=coriolis_dyn_lcs2,
                      vdot=vdot, A22=A22, B2=B2, A=A, B=B, f=f, F=F)
