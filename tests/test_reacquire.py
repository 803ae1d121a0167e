"""Recovery from a gate lock-out (reacquire_after) and the lock-out count."""

from __future__ import annotations

import numpy as np
import pytest

import paperkit as pk
from paperkit import filters, study
from paperkit.params import NoiseParams
from paperkit.rng import BatchRNG, spawn_streams

MODEL = pk.omni_robot(noise=NoiseParams(outlier_prob=0.0))
K0, JUMP = 200, 2.0


@pytest.fixture(scope="module")
def kidnapped():
    """Trajectory 3, outlier-free, the robot moved 2 m along x at frame 200 (truth and measurements)."""
    sim = pk.simulate(MODEL, 3, runs=4, seed=3, steps=400)
    y, x = sim.y.copy(), sim.x_true.copy()
    y[:, K0:, 0] += JUMP
    x[:, K0:, 0] += JUMP
    return sim, y, x


def _err(res, x):
    return np.linalg.norm(res.x[..., :2] - x[..., :2], axis=-1)           # (R, K)


@pytest.mark.parametrize("name", ["ekf", "ukf", "pf"])
def test_kidnapped_robot_is_reacquired(kidnapped, name):
    """Moved 2 m mid-run: with reacquire_after=n the error is back at its outlier-free level within
    n + 5 frames; without it, the gated filter is still lost 20 frames later (it waits for its
    covariance to grow)."""
    sim, y, x = kidnapped
    n = 5
    opts = study.filter_options(name, study.settings_for("smoke"))
    rng = lambda: BatchRNG([spawn_streams(1, r) for r in range(sim.runs)])   # noqa: E731
    base = _err(pk.make_filter(name, MODEL, gate=True, **opts).run(sim.y, sim.u, horizons=(), rng=rng()), sim.x_true)
    level = np.max(base[:, 50:])                                            # the outlier-free error
    plain = pk.make_filter(name, MODEL, gate=True, **opts).run(y, sim.u, horizons=(), rng=rng())
    fixed = pk.make_filter(name, MODEL, gate=True, reacquire_after=n, **opts).run(y, sim.u, horizons=(), rng=rng())
    assert np.all(fixed.reacquired >= 1) and np.all(plain.reacquired == 0)
    assert np.max(_err(fixed, x)[:, K0 + n + 5:]) <= max(2 * level, 0.05)
    assert np.min(_err(plain, x)[:, K0 + 20]) > 0.5


def test_outlier_in_frame_zero_locks_out_without_the_option():
    """Frame 0 at 1e6 m: the gated EKF rejects every later frame (a lock-out, counted); with
    reacquire_after=3 it restarts at frame 3 and then tracks as if frame 0 had been clean."""
    sim = pk.simulate(MODEL, 2, runs=3, seed=2, steps=120)
    y = sim.y.copy()
    y[:, 0, :2] = 1e6
    lost = pk.make_filter("ekf", MODEL, gate=True).run(y, sim.u, horizons=())
    assert lost.rejected[:, 1:].all() and lost.lockouts.all()
    ok = pk.make_filter("ekf", MODEL, gate=True, reacquire_after=3).run(y, sim.u, horizons=())
    assert np.all(ok.reacquired == 1) and not ok.lockouts.any()
    assert np.max(_err(ok, sim.x_true)[:, 10:]) < 0.05


@pytest.mark.parametrize("name", filters.registered())
def test_reacquire_batch_equals_single_runs(name):
    """With restarts in some runs only, a batch still equals its single runs (every filter)."""
    sim = pk.simulate(MODEL, 2, runs=3, seed=4, steps=60)
    y = sim.y.copy()
    y[1, 0, :2] += 3.0                                      # run 1 starts 3 m off: it is reacquired
    cls = filters.filter_class(name)
    flt = cls(MODEL, gate=True, reacquire_after=2, **study.filter_options(name, study.settings_for("smoke")))
    streams = [spawn_streams(7, r) for r in range(3)]
    batch = flt.run(y, sim.u, horizons=(1,), rng=BatchRNG(streams))
    assert batch.reacquired[1] >= 1
    for r in range(3):
        one = flt.run(y[r:r + 1], sim.u, horizons=(1,), rng=BatchRNG([streams[r]]))
        np.testing.assert_allclose(one.x[0], batch.x[r], rtol=0, atol=1e-10)
        assert one.reacquired[0] == batch.reacquired[r]


@pytest.mark.parametrize("value", [0, -1, 2.5, True, "3"])
def test_bad_reacquire_after(value):
    """reacquire_after must be an integer >= 1 and needs the gate."""
    with pytest.raises(ValueError, match=f"reacquire_after={value!r} is not allowed"):
        pk.make_filter("ekf", MODEL, gate=True, reacquire_after=value)
    with pytest.raises(ValueError, match="reacquire_after=3 is not allowed"):
        pk.make_filter("ekf", MODEL, reacquire_after=3)


def test_nees_works_on_every_filter():
    """metrics.nees returns a finite NEES for every filter's result, with the SPPF's singular sample
    covariances (weight collapsed on fewer particles than states) flagged and handled by the
    pseudo-inverse; on a regular covariance it equals eᵀP⁻¹e."""
    from paperkit import metrics
    sim = pk.simulate(pk.omni_robot(), 2, runs=4, seed=1, steps=60)
    for name in filters.registered():
        res = pk.make_filter(name, pk.omni_robot(), **study.filter_options(name, study.settings_for("smoke"))).run(
            sim.y, sim.u, horizons=(), rng=3)
        v, singular = metrics.nees(res.x, res.P, sim.x_true, return_singular=True)
        assert v.shape == (4, 60) and np.isfinite(v).all() and np.all(v >= -1e-9), name
        if name == "ekf":
            assert not singular.any()
            e = res.x[0, 5] - sim.x_true[0, 5]
            assert v[0, 5] == pytest.approx(e @ np.linalg.solve(res.P[0, 5], e))
    P = np.diag([1.0, 4.0, 0.0])[None, None]
    v, s = metrics.nees(np.array([[[1.0, 2.0, 5.0]]]), P, np.zeros((1, 1, 3)), angles=(), return_singular=True)
    assert s.all() and v[0, 0] == pytest.approx(1.0 + 1.0)          # the null direction is ignored
