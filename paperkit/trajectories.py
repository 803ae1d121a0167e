r"""The six reference trajectories (paper §4.3, figure diff_traj) and the noise-free simulator.

The paper shows its six references only as plots; it says they cover rectilinear and circular
paths, constant acceleration, constant velocity, constant rate of turning and their combinations,
and sudden changes of direction. Each one here is a *voltage program*: we design a court-frame
velocity :math:`\mathbf v^w(t)` and a heading rate :math:`\dot\theta(t)`, limit their rates of change
(linear acceleration ≤ 1.0 m/s², angular ≤ 1.0 rad/s², below the paper's 1.5 m/s² and 2 rad/s²),
rotate the velocity into the body frame, :math:`\mathbf v^r_k = P_0(\theta_k)^T\mathbf v^w_k`, and
invert the discrete model exactly,

.. math:: u_k = B_2^{-1}\Big(\frac{\mathbf v^r_{k+1} - (\mathbb I + TA_{22})\mathbf v^r_k}{T}\Big),

clipped to :math:`|u_i| \le u_{max}`. The reference is then the noise-free generated model driven by
these voltages (:func:`reference`), so it is exactly a trajectory of the model the filters use.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass

import numpy as np

from .params import PAPER, RobotParams

__all__ = ["TRAJECTORIES", "Trajectory", "design", "track", "voltage_program", "reference", "simulate_noise_free",
           "rate_limit"]

A_LIN = 1.0     # m/s², linear-acceleration limit used when designing the programs
A_ANG = 1.0     # rad/s², angular-acceleration limit


@dataclass(frozen=True)
class Trajectory:
    number: int
    name: str
    description: str
    start: tuple          # (x^w, y^w, θ) at t = 0


TRAJECTORIES = {
    1: Trajectory(1, "rectilinear", "Back and forth along x^w: constant acceleration, constant velocity "
                  "(0.9 m/s), constant deceleration and reversal; fixed heading.", (-1.5, -0.3, 0.0)),
    2: Trajectory(2, "circle", "Circle of radius 1 m: speed ramped at constant acceleration to 0.8 m/s, "
                  "then constant; the heading turns with the path at a constant rate.", (0.0, -1.0, 0.0)),
    3: Trajectory(3, "figure-eight", "Figure eight at up to 0.9 m/s while the robot spins at a constant "
                  "0.3 rad/s: translation and rotation combined.", (0.0, 0.0, 0.5)),
    4: Trajectory(4, "square", "Square of side 1.8 m at 0.9 m/s with sharp 90° corners (direction changes "
                  "at the acceleration limit); fixed heading.", (-1.0, -1.0, np.pi / 2)),
    5: Trajectory(5, "accelerating-circle", "Circle of radius 0.9 m at constant tangential acceleration "
                  "(0.2 → 0.85 m/s) while the robot turns at a constant 0.4 rad/s.", (0.9, 0.0, 0.0)),
    6: Trajectory(6, "zigzag", "Straight legs in changing directions with sudden reversals, stops and "
                  "heading turns of ±0.5 rad/s: the hardest to track.", (-1.8, 0.8, -np.pi / 4)),
}


def _targets(number: int, t: np.ndarray):
    """Court-frame velocity targets (K, 2) and heading-rate targets (K,) for trajectory ``number``."""
    K = t.size
    v = np.zeros((K, 2))
    w = np.zeros(K)
    if number == 1:
        leg = 4.0                                   # s per leg, alternating direction
        direction = np.where((t // leg) % 2 == 0, 1.0, -1.0)
        phase = t % leg
        v[:, 0] = np.where(phase < 3.0, direction * 0.9, 0.0)
    elif number == 2:
        R, vmax = 1.0, 0.8
        speed = np.minimum(vmax, 0.4 * t)           # constant acceleration 0.4 m/s², then constant
        phi = np.cumsum(speed) * (t[1] - t[0]) / R
        v[:, 0], v[:, 1] = speed * np.cos(phi), speed * np.sin(phi)
        w[:] = speed / R                            # heading follows the path
    elif number == 3:
        om = 2 * np.pi / 10.0
        v[:, 0] = 1.1 * om * np.cos(om * t)
        v[:, 1] = 0.5 * 2 * om * np.cos(2 * om * t)
        w[:] = 0.3
    elif number == 4:
        side_time = 2.0                             # 2 m at 1 m/s
        leg = (t // side_time).astype(int) % 4
        dirs = np.array([[0, 1], [1, 0], [0, -1], [-1, 0]], dtype=float)
        v[:] = dirs[leg] * 0.9
    elif number == 5:
        R = 0.9
        speed = np.minimum(0.2 + 0.035 * t, 0.85)
        phi = np.cumsum(speed) * (t[1] - t[0]) / R
        v[:, 0], v[:, 1] = -speed * np.sin(phi), speed * np.cos(phi)
        w[:] = 0.4
    elif number == 6:
        legs = [  # (duration s, vx, vy, heading rate)
            (1.5, 1.0, 0.0, 0.0), (1.2, 0.3, -0.9, 0.6), (1.5, 1.0, 0.3, 0.0), (1.0, 0.0, 0.0, -0.6),
            (1.3, -0.2, 1.0, 0.0), (1.5, 0.9, -0.4, 0.6), (1.2, -0.9, -0.5, 0.0), (0.8, 0.0, 0.0, 0.0),
            (1.4, -1.0, 0.2, -0.6), (1.2, 0.2, -0.9, 0.0), (1.5, -0.9, 0.5, 0.6), (1.3, 0.6, 0.8, -0.6),
            (1.5, -0.3, -0.9, 0.0), (1.0, 1.0, 0.0, 0.6), (1.6, -0.6, 0.6, 0.0),
        ]
        edges = np.cumsum([0.0] + [d for d, *_ in legs])
        idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(legs) - 1)
        table = np.array([leg[1:] for leg in legs]) * np.array([0.75, 0.75, 0.8])
        v[:] = table[idx, :2]
        w[:] = table[idx, 2]
    else:
        raise ValueError(f"trajectory={number!r} is not allowed: expected an integer in 1..6")
    return v, w


def rate_limit(target: np.ndarray, limit: float, T: float) -> np.ndarray:
    """Follow ``target`` (K, d) with |Δ| ≤ limit·T per step (constant-acceleration ramps)."""
    out = np.zeros_like(target)
    for k in range(1, target.shape[0]):
        step = target[k - 1] - out[k - 1]
        norm = np.linalg.norm(step)
        out[k] = out[k - 1] + (step if norm <= limit * T else step * (limit * T / norm))
    return out


def design(number: int, T: float = PAPER["T"], steps: int = PAPER["steps"]):
    """The designed path: court-frame position p_d (K, 2), velocity v_d (K, 2), heading θ_d (K,)
    and heading rate w_d (K,), rate-limited and centred on the court."""
    if number not in TRAJECTORIES:
        raise ValueError(f"trajectory={number!r} is not allowed: expected an integer in 1..6")
    t = np.arange(steps) * T
    v_target, w_target = _targets(number, t)
    v_d = rate_limit(v_target, A_LIN, T)
    w_d = rate_limit(w_target[:, None], A_ANG, T)[:, 0]
    p_d = np.vstack([np.zeros((1, 2)), np.cumsum(v_d[:-1], axis=0) * T])
    p_d -= (p_d.min(axis=0) + p_d.max(axis=0)) / 2           # centre the path on the court
    th_d = TRAJECTORIES[number].start[2] + np.concatenate([[0.0], np.cumsum(w_d[:-1]) * T])
    return p_d, v_d, th_d, w_d


K_POS = 2.0     # 1/s, position feedback of the tracking controller that makes the voltage program
K_HEAD = 2.0    # 1/s, heading feedback


def track(p_d, v_d, th_d, w_d, robot: RobotParams | None = None):
    """Motor voltages u (K, 3) and the model's response x (K, 6) along a designed path.

    A tracking controller follows the designed path (p_d (K, 2), v_d (K, 2), θ_d (K,), w_d (K,)):
    it asks for the body velocity v^r = P_0(θ)^T (v_d + K_pos (p_d − p)) and heading rate
    w_d + K_head (θ_d − θ), inverts the discrete model for the voltages, and scales them into
    |u_i| ≤ u_max when they saturate. The voltages are then a feasible program for the model, and x
    its exact response.
    """
    from .generated import omni_robot as gen
    robot = robot or RobotParams()
    kw = robot.codegen_args()
    steps = p_d.shape[0]
    Ad = gen.A(np.zeros(6), **kw)[3:, 3:]
    Bd_inv = np.linalg.inv(gen.B(**kw)[3:])
    x = np.zeros((steps, 6))
    u = np.zeros((steps, 3))
    x[0, :2], x[0, 2] = p_d[0], th_d[0]
    for k in range(steps - 1):
        x[k + 1] = gen.f(x[k], u[k], **kw)                 # position and heading at k+1 are now fixed
        j = min(k + 2, steps - 1)
        vw = v_d[k + 1] + K_POS * (p_d[j] - x[k + 1, :2])
        th = x[k + 1, 2]
        s, c = np.sin(th), np.cos(th)
        want = np.array([s * vw[0] - c * vw[1], c * vw[0] + s * vw[1],
                         w_d[k + 1] + K_HEAD * (th_d[j] - th)])
        uk = Bd_inv @ (want - Ad @ x[k + 1, 3:])
        peak = np.abs(uk).max()
        u[k + 1] = uk if peak <= robot.u_max else uk * (robot.u_max / peak)
    return u, x


def voltage_program(number: int, robot: RobotParams | None = None, steps: int = PAPER["steps"]):
    """Motor voltages u (K, 3) and the model's response x (K, 6) along trajectory ``number``
    (the designed path of :func:`design` followed by :func:`track`)."""
    robot = robot or RobotParams()
    return track(*design(number, robot.T, steps), robot)


def simulate_noise_free(f, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Iterate x_k = f(x_{k-1}, u_{k-1}) from x0; returns (K, n) with x[0] = x0."""
    K = u.shape[0]
    x = np.empty((K, x0.shape[-1]))
    x[0] = x0
    for k in range(1, K):
        x[k] = f(x[k - 1], u[k - 1])
    return x


def reference(number: int, robot: RobotParams | None = None, steps: int = PAPER["steps"]):
    """(u (K, 3), x_ref (K, 6)): the voltage program and the noise-free generated-model response,
    x_ref[k] = f(x_ref[k-1], u[k-1]). Computed once per (trajectory, robot, steps) and copied out to
    every later call (a study asks for them once per cell)."""
    u, x_ref = _reference(number, robot or RobotParams(), steps)
    return u.copy(), x_ref.copy()


@functools.lru_cache(maxsize=64)
def _reference(number: int, robot: RobotParams, steps: int):
    from .generated import omni_robot as gen
    u, x = voltage_program(number, robot, steps)
    kw = robot.codegen_args()
    return u, simulate_noise_free(lambda xx, uu: gen.f(xx, uu, **kw), x[0], u)
