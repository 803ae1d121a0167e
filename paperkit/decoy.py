r"""The decoy scenario: a simulated counterpart of the paper's real-robot test (§4.3, §5, figure Cpp1).

The paper validated the EKF with the IF on a real F-180 robot "programmed to follow a simple
straight line parallel to the :math:`y^w` axis back and forth. The motion was repeated four times
and lasted approximately 11 seconds", while "a decoy robot with similar color patches moving along
a trajectory that intersects the path of the robot being tracked" made the vision system report
the decoy instead of the robot now and then. Nothing else is given; everything below is an explicit
assumption (:class:`DecoyParams`, each field documented).

**The tracked robot.** Its court-frame velocity target is a square wave along :math:`y^w`,
:math:`\pm v_c` with ``round_trips`` periods in ``duration`` seconds (the heading fixed), limited to
the acceleration ``accel`` per axis (:func:`paperkit.trajectories.rate_limit`), integrated to the
designed path and turned into a motor-voltage program by the same tracking controller as the six
study trajectories (:func:`paperkit.trajectories.track`, gains :data:`paperkit.trajectories.K_POS`, ``K_HEAD``). The
reference is the noise-free generated model driven by those voltages, so it is exactly a
trajectory of the model the filter uses.

**The decoy.** A second robot moving back and forth along :math:`x^w` on the line
:math:`y^w = y_c` (``decoy_y``) with a triangular position profile (constant speed, instant
reversals) between ``decoy_x`` limits, so its path crosses the tracked robot's line. It is seen by
the vision only; collisions are not modelled.

**The measurement.** With :math:`d_k` the distance between the two robots' centres, frame k is a
*decoy frame* with probability

.. math:: p_k = p_{near}\,\exp\!\big(-d_k^2/(2 s^2)\big) + p_{far},

and then the vision reports the decoy's pose instead of the robot's; either way the Gaussian noise
:math:`N(0, R)` of the model is added and the heading is wrapped to (−π, π]. The first frame is kept
clean when ``NoiseParams.first_frame_clean`` (the filter initializes from it).

Each run r draws from the measurement stream (seed, 0, :data:`DECOY_TRAJECTORY`, r)
(:func:`paperkit.noise.measurement_seeds` with trajectory key 7, disjoint from the study's 1–6), in
this order, K×3 normals and K uniforms: the same seed gives the same numbers, and a batch gives the
numbers of its single runs.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .filters import make_filter
from .filters.linalg import wrap_angle
from .model import StateSpaceModel, omni_robot
from .noise import measurement_seeds
from .params import NoiseParams, RobotParams
from .rng import BatchRNG
from .simulation import Simulation
from .trajectories import rate_limit, simulate_noise_free, track
from .validation import is_int, is_real

__all__ = ["DECOY_TRAJECTORY", "DecoyParams", "DecoySimulation", "line_design", "track", "line_reference",
           "decoy_path", "decoy_probability", "simulate_decoy", "run_ekf"]

DECOY_TRAJECTORY = 7      # the trajectory key of the decoy scenario's measurement streams


@dataclass(frozen=True)
class DecoyParams:
    """The decoy scenario. The paper gives only "a straight line parallel to y^w, back and forth,
    four times, about 11 s" and "a decoy with similar colour patches crossing the path"; every value
    below is an assumption.

    steps        330 frames: 11 s at 30 Hz (the paper: "approximately 11 seconds").
    round_trips  4: "the motion was repeated four times" read as four back-and-forth cycles.
    speed        0.5 m/s cruise speed v_c along y^w; with ``accel`` a leg of 1.375 s is ≈ 0.44 m
                 long (the model's response, after the controller, spans ≈ 0.49 m).
    accel        1.0 m/s²: the design acceleration limit of the six study trajectories.
    line_x       0.0 m: the x^w of the line (centre of the court).
    line_y       0.0 m: the y^w of the line's midpoint.
    heading      0.0 rad: the robot's fixed heading.
    decoy_y      0.0 m: the decoy moves along x^w on y^w = decoy_y, across the midpoint of the line.
    decoy_x      (-0.9, 0.9) m: the decoy's turning points.
    decoy_speed  0.65 m/s: the decoy's constant speed; it crosses the line every 2.77 s, about once
                 per cycle of the robot, so it meets the robot at a similar phase each time.
    decoy_start  0.0: where in its cycle the decoy starts (fraction of its period, from decoy_x[0]).
                 With these values the centres never come closer than 0.23 m (the robots are
                 0.18 m across), so every decoy frame is a jump of at least 0.23 m.
    decoy_heading 1.2 rad: the decoy's fixed heading (its patches point elsewhere than the robot's).
    p_near       0.5: probability of a decoy frame when the two centres coincide (an "extreme
                 situation", as the paper wanted: about 30 decoy frames, 9%, per 11 s run).
    s            0.2 m: distance scale of the confusion (about one robot diameter).
    p_far        0.005: probability of a decoy frame at any distance (a distant confusion).
    """

    steps: int = 330
    round_trips: int = 4
    speed: float = 0.5
    accel: float = 1.0
    line_x: float = 0.0
    line_y: float = 0.0
    heading: float = 0.0
    decoy_y: float = 0.0
    decoy_x: tuple = (-0.9, 0.9)
    decoy_speed: float = 0.65
    decoy_start: float = 0.0
    decoy_heading: float = 1.2
    p_near: float = 0.5
    s: float = 0.2
    p_far: float = 0.005

    def __post_init__(self):
        def fail(name, allowed):
            raise ValueError(f"DecoyParams.{name}={getattr(self, name)!r} is not allowed: expected {allowed}")

        def number(name):
            v = getattr(self, name)
            if not is_real(v):
                fail(name, "a finite number")
            return float(v)

        for name in ("steps", "round_trips"):
            if not is_int(getattr(self, name), 2 if name == "steps" else 1):
                fail(name, "an integer ≥ 2" if name == "steps" else "an integer ≥ 1")
        for name in ("speed", "accel", "decoy_speed", "s"):
            if number(name) <= 0:
                fail(name, "a finite number > 0")
        for name in ("line_x", "line_y", "heading", "decoy_y", "decoy_heading"):
            number(name)
        if not 0.0 <= number("decoy_start") < 1.0:
            fail("decoy_start", "a fraction of the period in [0, 1)")
        for name in ("p_near", "p_far"):
            if not 0.0 <= number(name) <= 1.0:
                fail(name, "a probability in [0, 1]")
        if self.p_near + self.p_far > 1.0:
            fail("p_far", f"p_near + p_far ≤ 1 (p_near = {self.p_near})")
        try:
            dx = np.asarray(self.decoy_x, dtype=float)
        except (TypeError, ValueError):
            dx = np.zeros(0)
        if dx.shape != (2,) or not np.all(np.isfinite(dx)) or not dx[0] < dx[1]:
            fail("decoy_x", "two finite turning points (x_min, x_max) with x_min < x_max")
        object.__setattr__(self, "decoy_x", (float(dx[0]), float(dx[1])))

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True, eq=False)
class DecoySimulation(Simulation):
    """A :class:`paperkit.simulation.Simulation` of the decoy scenario: ``outlier`` marks the decoy
    frames, ``decoy`` (K, 3) is the decoy's pose, ``distance`` (K,) the distance between the robots,
    ``probability`` (K,) the decoy-frame probability of each frame."""

    decoy: np.ndarray = None
    distance: np.ndarray = None
    probability: np.ndarray = None
    params: DecoyParams = None


# ---- the tracked robot ------------------------------------------------------------------------
def line_design(params: DecoyParams | None = None, T: float = 1.0 / 30.0):
    """The designed line: position p_d (K, 2), velocity v_d (K, 2), heading θ_d (K,), rate w_d (K,)."""
    p = params or DecoyParams()
    K = p.steps
    t = np.arange(K) * T
    period = K * T / p.round_trips
    v_target = np.zeros((K, 2))
    lead = p.speed / p.accel            # start at rest at one end: the first switch comes `lead` early
    v_target[:, 1] = np.where(((t + lead) % period) < period / 2, p.speed, -p.speed)
    v_d = rate_limit(v_target, p.accel, T)
    pos = np.concatenate([[0.0], np.cumsum(v_d[:-1, 1]) * T])
    pos -= (pos.min() + pos.max()) / 2
    p_d = np.column_stack([np.full(K, p.line_x), p.line_y + pos])
    return p_d, v_d, np.full(K, p.heading), np.zeros(K)


def line_reference(params: DecoyParams | None = None, robot: RobotParams | None = None):
    """(u (K, 3), x_ref (K, 6)): the line's voltage program and the noise-free model response."""
    from .generated import omni_robot as gen
    robot = robot or RobotParams()
    u, x = track(*line_design(params, robot.T), robot)
    kw = robot.codegen_args()
    return u, simulate_noise_free(lambda xx, uu: gen.f(xx, uu, **kw), x[0], u)


# ---- the decoy and the measurements -------------------------------------------------------------
def decoy_path(params: DecoyParams | None = None, T: float = 1.0 / 30.0) -> np.ndarray:
    """The decoy's pose (K, 3): a triangle wave along x^w between the turning points, on y^w = decoy_y."""
    p = params or DecoyParams()
    t = np.arange(p.steps) * T
    lo, hi = p.decoy_x
    span = hi - lo
    period = 2 * span / p.decoy_speed
    phase = ((t / period) + p.decoy_start) % 1.0
    x = lo + span * (1 - np.abs(1 - 2 * phase))
    return np.column_stack([x, np.full(p.steps, p.decoy_y), np.full(p.steps, p.decoy_heading)])


def decoy_probability(distance, params: DecoyParams | None = None) -> np.ndarray:
    """p = p_near · exp(−d²/(2 s²)) + p_far: the probability that a frame reports the decoy."""
    p = params or DecoyParams()
    d = np.asarray(distance, dtype=float)
    return p.p_near * np.exp(-0.5 * (d / p.s) ** 2) + p.p_far


def simulate_decoy(model: StateSpaceModel, runs: int = 20, seed: int = 0,
                   params: DecoyParams | None = None, run_offset: int = 0) -> DecoySimulation:
    """The line with the decoy for ``runs`` Monte Carlo runs (run r uses stream (seed, 0, 7, run_offset + r))."""
    if not isinstance(model, StateSpaceModel) or model.robot is None:
        raise ValueError("model: simulate_decoy needs the omni robot model (pk.omni_robot())")
    if not is_int(runs):
        raise ValueError(f"runs={runs!r} is not allowed: expected an integer >= 1")
    p = params or DecoyParams()
    if not isinstance(p, DecoyParams):
        raise TypeError(f"params: expected DecoyParams, got {type(p).__name__}")
    noise = model.noise
    u, x_ref = line_reference(p, model.robot)
    K = p.steps
    decoy = decoy_path(p, model.T)
    dist = np.linalg.norm(x_ref[:, :2] - decoy[:, :2], axis=-1)
    prob = decoy_probability(dist, p)
    x_true = np.broadcast_to(x_ref, (runs,) + x_ref.shape)
    rng = BatchRNG(measurement_seeds(seed, DECOY_TRAJECTORY, range(run_offset, run_offset + runs)), chunk=4 * K)
    gauss = rng.standard_normal((K, 3)) * np.asarray(noise.sigma_w)
    hit = rng.random(K) < prob
    if noise.first_frame_clean:
        hit[:, 0] = False
    y = np.where(hit[..., None], decoy, x_ref[:, :3]) + gauss
    y[..., 2] = wrap_angle(y[..., 2])
    return DecoySimulation(trajectory=DECOY_TRAJECTORY, seed=seed, x_true=x_true, u=u, y=y, outlier=hit,
                           t=np.arange(K) * model.T, noise=noise, decoy=decoy, distance=dist, probability=prob,
                           params=p)


def run_ekf(q_modes=("literal", "rate_T2"), runs: int = 20, seed: int = 0, params: DecoyParams | None = None,
            horizon: int = 4) -> dict:
    """The EKF with and without the IF on the decoy scenario under each reading of Q:
    {q_mode: (DecoySimulation, {gate: FilterResult})}, predictions 1 and ``horizon`` frames ahead."""
    out = {}
    for q_mode in q_modes:
        m = omni_robot(noise=NoiseParams(q_mode=q_mode))
        sim = simulate_decoy(m, runs=runs, seed=seed, params=params)
        out[q_mode] = (sim, {gate: make_filter("ekf", m, gate=gate).run(sim.y, sim.u, horizons=(1, horizon))
                             for gate in (True, False)})
    return out
