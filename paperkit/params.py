"""Parameters of the study: what the paper gives, and what it leaves unstated.

Every value the paper states is a plain constant with the section it comes from. Every value it
does *not* state is an :class:`Assumption` (value, unit, rationale): the dataclasses below take
their defaults from those, and :func:`assumptions` lists them for the report. All dataclasses are
frozen and validated on construction: a bad value raises ``ValueError`` naming the field, the value
and what is allowed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from .validation import check_bool, check_real, check_seed, fail, is_int, is_probability, is_real, real_array

__all__ = ["Assumption", "PAPER", "ASSUMPTIONS", "RobotParams", "NoiseParams", "StudyParams",
           "assumptions", "chi2_quantile"]


@dataclass(frozen=True)
class Assumption:
    """A value the paper does not give: what we use, in what unit, and why."""

    name: str
    value: Any
    unit: str
    rationale: str


def chi2_quantile(prob: float, dof: int) -> float:
    from scipy.stats import chi2
    return float(chi2.ppf(prob, dof))


# ---- values the paper states ---------------------------------------------------------------
PAPER = dict(
    T=1.0 / 30.0,                 # §5: T = 1/30 s, the 30 fps camera
    steps=601,                    # §4.3: 20 s at 30 Hz → 601 points
    horizons=(1, 4, 8),           # §5, tables 1–3
    runs=20,                      # §4.3: twenty runs per trajectory
    trajectories=6,               # §4.3, figure diff_traj
    particles=600,                # §5: the PF used 600 particles
    sigma_v=(0.067, 0.067, 0.2, 2.0, 2.0, 2.0),   # §4.2: Q = diag(σ²) (m/s, m/s, rad/s, m/s², m/s², rad/s²)
    sigma_w=(0.005, 0.005, 0.020),                # §4.2: R = diag(σ²) (m, m, rad)
    top_speed=1.25,               # §4.1: maximum velocity 1.25 m/s
    peak_acceleration=1.5,        # §4.2: maximum linear acceleration 1.5 m/s²
    robot_diameter=0.18,          # §4.1: robot maximum diameter 18 cm
)

# ---- values the paper leaves unstated -------------------------------------------------------
_A = Assumption
ASSUMPTIONS: dict[str, Assumption] = {a.name: a for a in [
    _A("m", 2.0, "kg", "Lumped mass of robot and wheels; 2006-era F-180 robots weighed 1.5–3 kg."),
    _A("I0", 0.008, "kg m²", "≈ ½ m R² for an 18 cm diameter body (R = 0.09 m)."),
    _A("L", 0.075, "m", "Wheel-contact radius inside the 18 cm footprint."),
    _A("r", 0.025, "m", "50 mm omni wheel."),
    _A("N", 20.0, "–", "Cheap spur gearbox (the paper: 'low cost gearboxes')."),
    _A("J0", 5e-7, "kg m²", "Rotor, gears and wheel reflected to the motor shaft."),
    _A("K_T", 0.005, "N m/A", "Small 6 V brushed motor; K_T = K_G in SI units."),
    _A("K_G", 0.005, "V s/rad", "Back-EMF constant equal to K_T (SI)."),
    _A("R_a", 9.7, "Ω", "Armature resistance of an N20-class low-cost gear motor."),
    _A("b0", 5e-7, "N m s/rad", "Viscous friction at the motor shaft."),
    _A("u_max", 6.0, "V", "Voltage limit. With the values above the model's worst-direction top speed "
       "is 1.25 m/s and its peak acceleration from rest 1.5 m/s², the limits the paper states (§4)."),
    _A("court", (4.9, 3.4), "m", "2006-era RoboCup SSL field; outliers relocate the robot uniformly on it."),
    _A("outlier_prob", 0.01, "–", "Bernoulli probability of an 'instantaneous relocation' per frame; "
       "the paper gives none. 0.01 × 601 frames gives about six jumps per 20 s run, as many as its figure Ntrj "
       "shows. Measured: with it the Gaussian filters without the IF err several times more than the paper "
       "reports (tables 1–3 give the ratio); 0.05 makes them worse still. Notebook 05 sweeps 0.002 and 0.05, the "
       "atlas runs both as readings."),
    _A("first_frame_clean", True, "–", "The first frame initializes every filter (x0 = measured pose, §4.2), "
       "so it is taken free of outliers: a tracker starts on a confirmed detection."),
    _A("q_mode", "rate_T2", "–", "§4.2 gives Q's entries as rates (m/s, m/s²): 0.067 m/s is 'the largest "
       "change in velocity over T'. 'rate_T2' uses Q·T² as the per-step covariance: unit-consistent, the same "
       "scaling as the paper's P0 = Q·T², and the only reading under which the 600-particle PF tracks the robot at "
       "all (with Q taken literally, 2 m/s of velocity noise per frame leaves the PF 1–3 effective particles and it "
       "loses the robot, RMSE ≈ 3 m), whereas the paper's PF is its most accurate filter. 'literal' is offered "
       "and compared in notebook 05."),
    _A("if_threshold", "chi2(0.999, 3)", "–", "IF gate on the squared Mahalanobis distance: the 99.9% "
       "quantile of χ²₃ (16.27). The paper found its threshold 'empirically' and does not give it."),
    _A("sppf_particles", 20, "–", "SPPF particle count: the paper's Tc ratio SPPF/SR-UKF ≈ 11 suggests "
       "10–20 SR-UKF steps per frame."),
    _A("gmsppf_components", 3, "–", "GMSPPF mixture components G, as in ReBEL's demos."),
    _A("gmsppf_particles", 600, "–", "GMSPPF particles, as many as the PF."),
    _A("reset_covariance", "P0", "–", "A non-positive-definite covariance is reset to P0 = Q·T² (the "
       "paper says it reset, not to what)."),
]}


def assumptions() -> list[Assumption]:
    """Every value the paper does not give, as used by default."""
    return list(ASSUMPTIONS.values())


def _a(name):
    return ASSUMPTIONS[name].value


def _positive(obj, names):
    for n in names:
        v = getattr(obj, n)
        if not (is_real(v) and v > 0):
            fail(f"{type(obj).__name__}.{n}", v, "a finite number > 0")


def _as_sigma(obj, name, length):
    try:
        v = real_array(name, getattr(obj, name))
    except TypeError:
        fail(f"{type(obj).__name__}.{name}", getattr(obj, name), f"{length} standard deviations (finite numbers > 0)")
    if v.shape != (length,):
        fail(f"{type(obj).__name__}.{name}", getattr(obj, name), f"{length} standard deviations")
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        fail(f"{type(obj).__name__}.{name}", getattr(obj, name),
             "standard deviations that are finite and > 0 (a positive-definite diagonal covariance)")
    object.__setattr__(obj, name, tuple(float(x) for x in v))


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the three-wheel robot (paper table tab:symbol); all assumed."""

    m: float = _a("m")
    I0: float = _a("I0")
    L: float = _a("L")
    r: float = _a("r")
    N: float = _a("N")
    J0: float = _a("J0")
    K_T: float = _a("K_T")
    K_G: float = _a("K_G")
    R_a: float = _a("R_a")
    b0: float = _a("b0")
    u_max: float = _a("u_max")
    T: float = PAPER["T"]

    def __post_init__(self):
        _positive(self, [f.name for f in dataclasses.fields(self)])

    def symbol_values(self) -> dict[str, float]:
        """Values keyed by the sympy symbol names of :mod:`paperkit.symbolic.derivation`."""
        return {"m": self.m, "I_0": self.I0, "L": self.L, "r": self.r, "N": self.N, "J_0": self.J0,
                "K_T": self.K_T, "K_G": self.K_G, "R_a": self.R_a, "b_0": self.b0, "T": self.T}

    def codegen_args(self) -> dict[str, float]:
        """Keyword arguments of the generated functions in :mod:`paperkit.generated.omni_robot`."""
        return {"m": self.m, "I0": self.I0, "L": self.L, "r": self.r, "N": self.N, "J0": self.J0,
                "K_T": self.K_T, "K_G": self.K_G, "R_a": self.R_a, "b0": self.b0, "T": self.T}


@dataclass(frozen=True)
class NoiseParams:
    """Process and measurement noise (§4.2) and the outlier model (§3.3, §4.2)."""

    sigma_v: tuple = PAPER["sigma_v"]
    sigma_w: tuple = PAPER["sigma_w"]
    q_mode: str = _a("q_mode")
    outlier_prob: float = _a("outlier_prob")
    court: tuple = _a("court")
    first_frame_clean: bool = _a("first_frame_clean")
    outlier_model: str = "uniform"     # 'uniform' (relocation over the court), 'local' or 'decoy'
    outlier_jump: float = 0.3          # m: the size of a 'local' outlier's jump
    q_scale: float = 1.0               # factor on the filters' Q (the truth is noise-free: a tuning choice)

    OUTLIER_MODELS = ("uniform", "local", "decoy")

    def __post_init__(self):
        _as_sigma(self, "sigma_v", 6)
        _as_sigma(self, "sigma_w", 3)
        if self.outlier_model not in self.OUTLIER_MODELS:
            fail("NoiseParams.outlier_model", self.outlier_model, "'uniform', 'local' or 'decoy'")
        for name in ("outlier_jump", "q_scale"):
            check_real(f"NoiseParams.{name}", getattr(self, name), 0.0)
        check_bool("NoiseParams.first_frame_clean", self.first_frame_clean)
        if self.q_mode not in ("literal", "rate_T2"):
            fail("NoiseParams.q_mode", self.q_mode, "'literal' or 'rate_T2'")
        p = self.outlier_prob
        if not is_probability(p):
            fail("NoiseParams.outlier_prob", p, "a probability in [0, 1]")
        try:
            c = real_array("court", self.court)
        except TypeError:
            c = np.empty(0)
        if c.shape != (2,) or not np.all(np.isfinite(c)) or np.any(c <= 0):
            fail("NoiseParams.court", self.court, "(length, width) in metres, both > 0")
        object.__setattr__(self, "court", (float(c[0]), float(c[1])))

    def Q(self, T: float) -> np.ndarray:
        """The filters' process-noise covariance per step: diag(σ_v²)·q_scale, times T² in 'rate_T2'
        mode (P0 does not scale with q_scale)."""
        q = np.diag(np.square(self.sigma_v)) * self.q_scale
        return q * T**2 if self.q_mode == "rate_T2" else q

    def R(self) -> np.ndarray:
        return np.diag(np.square(self.sigma_w))

    def P0(self, T: float) -> np.ndarray:
        """Initial covariance P0 = Q·T² (§4.2), with Q as the paper prints it."""
        return np.diag(np.square(self.sigma_v)) * T**2


@dataclass(frozen=True)
class StudyParams:
    """The design of the simulation study (§4.3, §5)."""

    steps: int = PAPER["steps"]
    horizons: tuple = PAPER["horizons"]
    runs: int = PAPER["runs"]
    trajectories: tuple = tuple(range(1, PAPER["trajectories"] + 1))
    particles: int = PAPER["particles"]
    sppf_particles: int = _a("sppf_particles")
    gmsppf_components: int = _a("gmsppf_components")
    gmsppf_particles: int = _a("gmsppf_particles")
    if_probability: float = 0.999
    seed: int = 20080501

    def __post_init__(self):
        for n in ("steps", "runs", "particles", "sppf_particles", "gmsppf_components", "gmsppf_particles"):
            v = getattr(self, n)
            if not is_int(v):
                fail(f"StudyParams.{n}", v, "an integer ≥ 1")
        h = tuple(self.horizons) if np.iterable(self.horizons) and not isinstance(self.horizons, str) else ()
        if not h or any(not is_int(x) or x >= self.steps for x in h):
            fail("StudyParams.horizons", self.horizons, f"a non-empty tuple of integers in [1, {self.steps - 1}]")
        object.__setattr__(self, "horizons", h)
        t = tuple(self.trajectories) if np.iterable(self.trajectories) and not isinstance(self.trajectories, str) else ()
        if not t or any(not is_int(x) or x > 6 for x in t):
            fail("StudyParams.trajectories", self.trajectories, "trajectory numbers in 1..6")
        object.__setattr__(self, "trajectories", t)
        if not (is_real(self.if_probability) and 0.0 < self.if_probability < 1.0):
            fail("StudyParams.if_probability", self.if_probability, "a probability in (0, 1)")
        check_seed("StudyParams.seed", self.seed)

    @property
    def if_threshold(self) -> float:
        return chi2_quantile(self.if_probability, 3)
