"""The decoy scenario (paperkit.decoy): the line, the decoy, the measurement model, figure Cpp1."""

import warnings

import numpy as np
import pytest

import paperkit as pk
from paperkit import decoy
from paperkit.presentation import plots
from paperkit.params import PAPER


@pytest.fixture(scope="module")
def model():
    return pk.omni_robot()


@pytest.fixture(scope="module")
def sim(model):
    return decoy.simulate_decoy(model, runs=60, seed=3)


def test_line_inside_court_and_limits(model):
    """The reference is a line parallel to y^w, 4 back-and-forth cycles in ≈11 s, inside the court, within u_max and top speed."""
    p = decoy.DecoyParams()
    u, x = decoy.line_reference(p, model.robot)
    assert x.shape == (p.steps, 6) and u.shape == (p.steps, 3)
    assert abs(p.steps * model.T - 11.0) < 0.1
    assert np.ptp(x[:, 0]) < 1e-3 and np.ptp(x[:, 2]) < 1e-3          # parallel to y^w, fixed heading
    assert np.ptp(x[:, 1]) > 0.3
    L, W = model.noise.court
    r = PAPER["robot_diameter"] / 2
    assert np.all(np.abs(x[:, 0]) <= L / 2 - r) and np.all(np.abs(x[:, 1]) <= W / 2 - r)
    assert np.abs(u).max() <= model.robot.u_max + 1e-12
    assert np.linalg.norm(x[:, 3:5], axis=-1).max() <= PAPER["top_speed"]
    vy = np.gradient(x[:, 1])
    moving = np.abs(vy) > 1e-4
    reversals = np.count_nonzero(np.diff(np.sign(vy[moving])) != 0)
    assert reversals == 2 * p.round_trips - 1                          # 8 legs
    # the reference is the model's own noise-free response to the voltages
    assert np.allclose(x[1:], model.f(x[:-1], u[:-1]), atol=1e-12)


def test_decoy_crosses_the_line():
    """The decoy moves along x^w between its turning points and crosses the robot's line."""
    p = decoy.DecoyParams()
    d = decoy.decoy_path(p)
    assert np.allclose(d[:, 1], p.decoy_y) and d[:, 0].min() >= p.decoy_x[0] - 1e-12
    assert d[:, 0].max() <= p.decoy_x[1] + 1e-12
    side = np.sign(d[:, 0] - p.line_x)
    assert np.count_nonzero(np.diff(side) != 0) >= 3


def test_decoy_frames_mostly_near(sim):
    """Decoy frames occur at the modelled rate (binomial bound) and mostly when the decoy is near."""
    p = sim.params
    expected = sim.probability[1:].sum() * sim.runs                    # frame 0 is clean
    var = (sim.probability[1:] * (1 - sim.probability[1:])).sum() * sim.runs
    assert abs(sim.outlier.sum() - expected) < 4 * np.sqrt(var)
    assert not sim.outlier[:, 0].any()
    near = sim.distance < 2 * p.s
    frac_near = sim.outlier[:, near].sum() / sim.outlier.sum()
    assert frac_near > 0.8
    assert sim.outlier[:, near].mean() > 10 * sim.outlier[:, ~near].mean()
    # a decoy frame reports the decoy's pose plus the Gaussian noise R
    sig = np.asarray(sim.noise.sigma_w)
    rr, kk = np.nonzero(sim.outlier)
    res = sim.y[rr, kk] - sim.decoy[kk]
    res[:, 2] = pk.filters.linalg.wrap_angle(res[:, 2])
    assert np.all(np.abs(res) < 6 * sig)
    ok = ~sim.outlier
    res = (sim.y - sim.x_true[..., :3])[ok]
    res[:, 2] = pk.filters.linalg.wrap_angle(res[:, 2])
    assert np.allclose(res.std(axis=0), sig, rtol=0.05)


def test_probability_function():
    """decoy_probability is p_near·exp(−d²/(2s²)) + p_far."""
    p = decoy.DecoyParams(p_near=0.3, s=0.1, p_far=0.02)
    d = np.array([0.0, 0.1, 0.2, 5.0])
    assert np.allclose(decoy.decoy_probability(d, p), 0.3 * np.exp(-0.5 * (d / 0.1) ** 2) + 0.02)


def test_same_seed_same_numbers(model):
    """Same seed, same numbers bit for bit; another seed, other numbers."""
    a = decoy.simulate_decoy(model, runs=3, seed=11)
    b = decoy.simulate_decoy(model, runs=3, seed=11)
    c = decoy.simulate_decoy(model, runs=3, seed=12)
    assert np.array_equal(a.y, b.y) and np.array_equal(a.outlier, b.outlier)
    assert not np.array_equal(a.y, c.y)


def test_batch_equals_single(model):
    """Run r of a batch equals the single run with run_offset=r."""
    batch = decoy.simulate_decoy(model, runs=4, seed=5)
    for r in range(4):
        one = decoy.simulate_decoy(model, runs=1, seed=5, run_offset=r)
        assert np.array_equal(one.y[0], batch.y[r]) and np.array_equal(one.outlier[0], batch.outlier[r])


@pytest.mark.parametrize("field,value", [
    ("steps", 1), ("steps", 3.5), ("round_trips", 0), ("speed", 0.0), ("accel", -1.0), ("s", 0.0),
    ("decoy_speed", float("nan")), ("p_near", 1.5), ("p_far", -0.1), ("decoy_start", 1.0),
    ("decoy_x", (1.0, -1.0)), ("decoy_x", (0.0,)), ("line_x", float("inf")), ("heading", "north"),
])
def test_bad_params_raise(field, value):
    """A bad DecoyParams value raises ValueError naming the field."""
    with pytest.raises(ValueError, match=f"DecoyParams.{field}"):
        decoy.DecoyParams(**{field: value})


def test_probabilities_must_sum_to_at_most_one():
    """p_near + p_far > 1 is rejected."""
    with pytest.raises(ValueError, match="p_far"):
        decoy.DecoyParams(p_near=0.8, p_far=0.3)


def test_bad_runs_raise(model):
    """runs must be a positive integer; the model must be the robot's."""
    with pytest.raises(ValueError, match="runs"):
        decoy.simulate_decoy(model, runs=0)
    with pytest.raises(ValueError, match="model"):
        decoy.simulate_decoy(pk.linear_gaussian_model(), runs=1)


def test_ekf_if_rejects_decoy_frames(sim, model):
    """EKF+IF rejects most decoy frames (all large jumps; all with Q·T²) and beats the EKF without the IF."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        gated = pk.make_filter("ekf", model, gate=True).run(sim.y, sim.u, horizons=(4,))
        plain = pk.make_filter("ekf", model).run(sim.y, sim.u, horizons=(4,))
        tight = pk.omni_robot(noise=pk.NoiseParams(q_mode="rate_T2"))
        gated_t = pk.make_filter("ekf", tight, gate=True).run(sim.y, sim.u, horizons=(4,))
    assert gated.rejected[sim.outlier].mean() > 0.6
    far = sim.outlier & (sim.distance > 0.4)[None]
    assert gated.rejected[far].mean() > 0.9
    assert gated_t.rejected[sim.outlier].mean() > 0.98
    assert gated_t.rejected[~sim.outlier].mean() < 0.01
    e_g = pk.metrics.rmse(gated.pred[4], sim.x_true, 4)[0].mean()
    e_p = pk.metrics.rmse(plain.pred[4], sim.x_true, 4)[0].mean()
    e_t = pk.metrics.rmse(gated_t.pred[4], sim.x_true, 4)[0].mean()
    assert e_g < e_p and e_t < 0.03


def test_figure(sim, model):
    """decoy_figure draws the two panels x^w(t), y^w(t)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    res = pk.make_filter("ekf", model, gate=True).run(sim.y[:1], sim.u, horizons=(4,))
    fig = plots.decoy_figure(sim, res, 4)
    assert len(fig.axes) == 2 and fig.axes[1].get_ylabel().startswith("$y^w$")
    plt.close(fig)
