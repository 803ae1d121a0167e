"""Parameters: validation, and that the assumed robot reproduces the paper's stated limits."""

import numpy as np
import pytest

import paperkit as pk
from paperkit.params import NoiseParams, RobotParams, StudyParams


def test_robot_reproduces_paper_limits():
    """Worst-direction top speed ≈ 1.25 m/s and peak acceleration ≈ 1.5 m/s² within |u| ≤ u_max."""
    lim = pk.robot_limits()
    assert lim["top_speed_worst"] == pytest.approx(pk.PAPER["top_speed"], rel=0.02)
    assert lim["top_acceleration_worst"] == pytest.approx(pk.PAPER["peak_acceleration"], rel=0.02)
    half = pk.robot_limits(RobotParams(u_max=3.0))
    assert half["top_speed_worst"] == pytest.approx(lim["top_speed_worst"] / 2)


def test_every_unstated_value_is_an_assumption():
    """The robot parameters and the unstated study settings are listed with rationales."""
    names = {a.name for a in pk.assumptions()}
    for n in ("m", "I0", "L", "r", "N", "J0", "K_T", "K_G", "R_a", "b0", "u_max", "court", "outlier_prob",
              "q_mode", "if_threshold", "sppf_particles", "gmsppf_components"):
        assert n in names
    assert all(a.rationale for a in pk.assumptions())


@pytest.mark.parametrize("make, field", [
    (lambda: RobotParams(m=-1.0), "RobotParams.m"),
    (lambda: RobotParams(T=0.0), "RobotParams.T"),
    (lambda: NoiseParams(sigma_w=(0.005, -0.005, 0.02)), "NoiseParams.sigma_w"),
    (lambda: NoiseParams(sigma_v=(1.0, 1.0)), "NoiseParams.sigma_v"),
    (lambda: NoiseParams(outlier_prob=1.5), "NoiseParams.outlier_prob"),
    (lambda: NoiseParams(q_mode="bogus"), "NoiseParams.q_mode"),
    (lambda: NoiseParams(court=(4.9,)), "NoiseParams.court"),
    (lambda: StudyParams(horizons=(0, 4)), "StudyParams.horizons"),
    (lambda: StudyParams(runs=0), "StudyParams.runs"),
    (lambda: StudyParams(trajectories=(7,)), "StudyParams.trajectories"),
])
def test_bad_parameters_raise(make, field):
    """A bad value raises ValueError naming the field and what is allowed."""
    with pytest.raises(ValueError, match=field.replace(".", r"\.")) as exc:
        make()
    assert "expected" in str(exc.value)


def test_q_modes():
    """'literal' uses diag(σ²) per step, 'rate_T2' scales it by T²; P0 = diag(σ²)·T² in both."""
    T = 1 / 30
    lit, rate = NoiseParams(q_mode="literal"), NoiseParams(q_mode="rate_T2")
    np.testing.assert_allclose(lit.Q(T)[3, 3], 4.0)
    np.testing.assert_allclose(rate.Q(T), lit.Q(T) * T**2)
    np.testing.assert_allclose(lit.P0(T), rate.P0(T))
    assert pk.omni_robot(noise=rate).Q[0, 0] == pytest.approx(0.067**2 * T**2)


def test_model_rejects_non_pd_covariance():
    """StateSpaceModel refuses a covariance that is not positive definite."""
    import dataclasses
    m = pk.omni_robot()
    with pytest.raises(ValueError, match="Q"):
        dataclasses.replace(m, Q=-np.eye(6))
