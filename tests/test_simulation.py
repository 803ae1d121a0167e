"""Reference trajectories, measurement noise and pk.simulate."""

import numpy as np
import pytest
from scipy.stats import binom

import paperkit as pk
from paperkit.params import NoiseParams
from paperkit.trajectories import TRAJECTORIES, reference

MODEL = pk.omni_robot()


@pytest.mark.parametrize("number", sorted(TRAJECTORIES))
def test_reference_inside_court_and_limits(number):
    """601 samples, inside the court, |u| ≤ u_max, speed ≤ 1.25 m/s, accelerations within the paper's limits."""
    robot = MODEL.robot
    u, x = reference(number)
    assert x.shape == (601, 6) and u.shape == (601, 3)
    half = np.array(MODEL.noise.court) / 2 - pk.PAPER["robot_diameter"] / 2
    assert np.all(np.abs(x[:, :2]) <= half)
    assert np.abs(u).max() <= robot.u_max + 1e-12
    v_w = np.diff(x[:, :2], axis=0) / robot.T
    assert np.linalg.norm(v_w, axis=1).max() <= pk.PAPER["top_speed"]
    acc = np.linalg.norm(np.diff(v_w, axis=0), axis=1) / robot.T
    assert acc.max() <= pk.PAPER["peak_acceleration"]
    assert (np.abs(np.diff(x[:, 5])) / robot.T).max() <= 2.0          # σ_θ̈ = 2 rad/s² (§4.2)
    assert np.linalg.norm(v_w, axis=1).max() > 0.5                     # it does move


def test_reference_is_the_generated_model():
    """x_ref[k] = f(x_ref[k-1], u[k-1]) exactly: the reference is noise-free model output."""
    u, x = reference(3)
    np.testing.assert_array_equal(MODEL.f(x[:-1], u[:-1]), x[1:])


def test_trajectories_differ():
    """The six references are six different paths."""
    paths = [reference(n)[1][:, :2] for n in TRAJECTORIES]
    for i in range(6):
        for j in range(i + 1, 6):
            assert np.abs(paths[i] - paths[j]).max() > 0.3


def test_outlier_fraction_binomial():
    """The outlier fraction lies in the binomial 99.9% interval for p = outlier_prob."""
    sim = pk.simulate(MODEL, 1, runs=40, seed=3)
    n = sim.outlier[:, 1:].size
    lo, hi = binom.interval(0.999, n, MODEL.noise.outlier_prob)
    assert lo <= sim.outlier[:, 1:].sum() <= hi
    assert not sim.outlier[:, 0].any()                                 # the initializing frame is clean


def test_outliers_relocate_uniformly_over_court():
    """Outlier measurements cover the court and the full heading range; inliers stay within ~5σ."""
    noise = NoiseParams(outlier_prob=0.5)
    sim = pk.simulate(MODEL, 2, runs=10, seed=4, noise=noise)
    y = sim.y[sim.outlier]
    half = np.array(noise.court) / 2
    assert np.all(np.abs(y[:, :2]) <= half) and np.all(np.abs(y[:, :2]).max(axis=0) > 0.9 * half)
    assert y[:, 2].min() < -3.0 and y[:, 2].max() > 3.0
    inl = ~sim.outlier
    err = sim.y[inl][:, :2] - sim.x_true[inl][:, :2]
    assert np.abs(err).max() < 6 * 0.005


def test_same_seed_same_numbers_other_seed_differs():
    """Same seed: identical arrays; another seed: different; a run is the same in any batch."""
    a = pk.simulate(MODEL, 2, runs=5, seed=7)
    b = pk.simulate(MODEL, 2, runs=5, seed=7)
    c = pk.simulate(MODEL, 2, runs=5, seed=8)
    np.testing.assert_array_equal(a.y, b.y)
    assert not np.allclose(a.y, c.y)
    single = pk.simulate(MODEL, 2, runs=1, seed=7, run_offset=3)
    np.testing.assert_array_equal(single.y[0], a.y[3])
    other_traj = pk.simulate(MODEL, 3, runs=5, seed=7)
    assert not np.allclose(a.y - a.x_true[..., :3], other_traj.y - other_traj.x_true[..., :3])


def test_heading_measurement_wrapped():
    """Measured headings lie in (−π, π] even where the reference heading winds past ±π."""
    sim = pk.simulate(MODEL, 2, runs=3, seed=1)
    assert sim.x_true[0, :, 2].max() > np.pi                          # the circle turns more than half a turn
    assert np.all(sim.y[..., 2] <= np.pi) and np.all(sim.y[..., 2] > -np.pi)
    inl = ~sim.outlier
    d = np.angle(np.exp(1j * (sim.y[..., 2] - sim.x_true[..., 2])))
    assert np.abs(d[inl]).max() < 6 * 0.02


@pytest.mark.parametrize("kwargs, name", [({"trajectory": 0}, "trajectory"), ({"runs": 0}, "runs"),
                                          ({"steps": 1}, "steps")])
def test_simulate_bad_input(kwargs, name):
    """Bad simulate arguments raise ValueError naming them."""
    with pytest.raises(ValueError, match=name):
        pk.simulate(MODEL, **kwargs)


# ---- StateSpaceModel.simulate: data from a model's own equations -----------------------------------
def test_model_simulate_has_the_model_noise():
    """Process residuals have covariance Q, measurement residuals R, and x_0 ~ N(x0, P0)."""
    m = pk.linear_gaussian_model()
    u = np.random.default_rng(0).standard_normal((50, 2))
    x0 = np.array([1.0, -2.0, 0.5, 0.0])
    x, y = m.simulate(u, runs=4000, rng=1, x0=x0)
    A, B = m.info["A"], m.info["B"]
    v = (x[:, 1:] - x[:, :-1] @ A.T - u[:-1] @ B.T).reshape(-1, 4)
    w = (y - x @ m.H.T).reshape(-1, 2)
    assert np.linalg.norm(np.cov(v.T) - m.Q) / np.linalg.norm(m.Q) < 0.02
    assert np.linalg.norm(np.cov(w.T) - m.R) / np.linalg.norm(m.R) < 0.02
    np.testing.assert_allclose(x[:, 0].mean(0), x0, atol=5 * np.sqrt(np.diag(m.P0).max() / 4000))


def test_model_simulate_draw_order():
    """The documented draws, in order (x_0 deviations, each step's process noise, all measurement
    noise): the tests' linear data depend on it; a seed or a Generator gives the same numbers."""
    m = pk.linear_gaussian_model()
    g = np.random.default_rng(3)
    u = g.standard_normal((20, 2))
    x, y = m.simulate(u, runs=3, rng=g)
    g = np.random.default_rng(3)
    g.standard_normal((20, 2))
    A, B = m.info["A"], m.info["B"]
    L0, Lq, Lr = (np.linalg.cholesky(M) for M in (m.P0, m.Q, m.R))
    ref = [g.standard_normal((3, 4)) @ L0.T]
    for k in range(1, 20):
        ref.append(ref[-1] @ A.T + u[k - 1] @ B.T + g.standard_normal((3, 4)) @ Lq.T)
    ref = np.stack(ref, 1)
    np.testing.assert_array_equal(x, ref)
    np.testing.assert_array_equal(y, ref @ m.H.T + g.standard_normal((3, 20, 2)) @ Lr.T)
    np.testing.assert_array_equal(m.simulate(u, runs=3, rng=7)[1], m.simulate(u, runs=3, rng=np.random.default_rng(7))[1])


def test_model_simulate_wraps_measured_angles():
    """On the robot the measured heading is wrapped to (−π, π]; the state's heading is not."""
    m = pk.omni_robot()
    u, xr = pk.trajectories.reference(2, m.robot)
    x, y = m.simulate(u, runs=2, rng=0, x0=xr[0])
    assert np.abs(y[..., 2]).max() <= np.pi and np.abs(x[..., 2]).max() > np.pi
    d = np.angle(np.exp(1j * (y[..., 2] - x[..., 2])))
    assert np.abs(d).max() < 6 * np.sqrt(m.R[2, 2])
