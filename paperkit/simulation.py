"""``pk.simulate``: reference trajectory, voltages and noisy measurements for R Monte Carlo runs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import noise as _noise
from .model import StateSpaceModel
from .params import PAPER, NoiseParams
from .trajectories import TRAJECTORIES, reference
from .validation import check_int, check_seed, fail, is_int

__all__ = ["Simulation", "simulate", "decoy_trajectory"]


def decoy_trajectory(trajectory: int) -> int:
    """The trajectory the other robot of the 'decoy' outlier model drives (the next of the six)."""
    return trajectory % len(TRAJECTORIES) + 1


@dataclass(frozen=True, eq=False)
class Simulation:
    """One reference trajectory and R noisy measurement sequences of it.

    x_true (R, K, 6) noise-free reference (identical over runs), u (K, 3) motor voltages
    (u[k] drives step k → k+1), y (R, K, 3) measurements, outlier (R, K) relocation frames,
    t (K,) times in seconds.
    """

    trajectory: int
    seed: int
    x_true: np.ndarray
    u: np.ndarray
    y: np.ndarray
    outlier: np.ndarray
    t: np.ndarray
    noise: NoiseParams

    @property
    def runs(self) -> int:
        return self.y.shape[0]

    @property
    def steps(self) -> int:
        return self.y.shape[1]


def simulate(model: StateSpaceModel, trajectory: int = 2, runs: int = 20, seed: int = 0,
             noise: NoiseParams | None = None, steps: int = PAPER["steps"], run_offset: int = 0) -> Simulation:
    """Simulate trajectory ``trajectory`` (1–6) and ``runs`` noisy measurement sequences.

    Run r uses the measurement stream (seed, trajectory, run_offset + r), so any subset of runs is
    reproduced exactly by a smaller call. ``noise`` defaults to the model's.
    """
    if not isinstance(model, StateSpaceModel):
        raise TypeError(f"model: expected a paperkit StateSpaceModel, got {type(model).__name__}")
    if not (is_int(trajectory) and trajectory in TRAJECTORIES):
        fail("trajectory", trajectory, f"an integer in 1..{len(TRAJECTORIES)}")
    check_int("runs", runs)
    check_seed("seed", seed)
    if not (noise is None or isinstance(noise, NoiseParams)):
        fail("noise", noise, "None (the model's) or a paperkit NoiseParams", TypeError)
    check_int("steps", steps, 2)
    check_int("run_offset", run_offset, 0)
    if model.robot is None:
        raise ValueError("model: simulate needs the omni robot model (pk.omni_robot())")
    noise = model.noise if noise is None else noise
    u, x_ref = reference(trajectory, model.robot, steps)
    x_true = np.broadcast_to(x_ref, (runs,) + x_ref.shape)
    seeds = _noise.measurement_seeds(seed, trajectory, range(run_offset, run_offset + runs))
    other = None
    if noise.outlier_model == "decoy":            # the team-mate drives the next of the six programs
        other = np.broadcast_to(reference(decoy_trajectory(trajectory), model.robot, steps)[1], x_true.shape)
    y, outlier = _noise.measure(x_true, noise, seeds, other)
    return Simulation(trajectory=trajectory, seed=seed, x_true=x_true, u=u, y=y, outlier=outlier,
                      t=np.arange(steps) * model.T, noise=noise)
