"""The filter contract, checked on every registered filter through one harness.

Each test is parametrized over the registry (``paperkit.filters.REGISTRY``), so a filter added with
``register`` is held to the same contract. Particle counts come from the smoke profile's study
options (``study.filter_options``), so the harness stays fast without a list of names.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import paperkit as pk
from paperkit import filters, study
from paperkit.filters import EKF, Filter, FilterResult
from paperkit.filters.linalg import wrap_angle
from paperkit.params import NoiseParams
from paperkit.rng import BatchRNG, spawn_streams

MODEL = pk.omni_robot()
NAMES = filters.registered()
SMOKE = study.settings_for("smoke")
CONFIGS = [(n, g) for n in NAMES for g in ((False, True) if filters.filter_class(n).paper_gate else (False,))]
ids = [f"{n}{'+IF' if g else ''}" for n, g in CONFIGS]


def _backends(name):
    """The NumPy reference, and the compiled kernel where the filter has one for the robot."""
    return ("numpy", "numba") if pk.make_filter(name, MODEL, **study.filter_options(name, study.settings_for("smoke"))
                                                 ).compiled_unavailable() is None else ("numpy",)


#: (name, gate, backend) for every configuration on every backend it runs on
RUNS = [(n, g, b) for n, g in CONFIGS for b in _backends(n)]
run_ids = [f"{n}{'+IF' if g else ''}-{b}" for n, g, b in RUNS]
BY_NAME = [(n, b) for n in NAMES for b in _backends(n)]
name_ids = [f"{n}-{b}" for n, b in BY_NAME]


def small(name: str) -> dict:
    """The smoke profile's options of a filter (its particle counts)."""
    return study.filter_options(name, SMOKE)


def rng_for(cls, runs: int, seed: int = 3):
    """Per-run streams for a filter that samples (None for the others)."""
    return BatchRNG([spawn_streams(seed, r) for r in range(runs)]) if cls.uses_rng else None


def streams(seed, runs):
    return [spawn_streams(seed, r) for r in range(runs)]


@pytest.fixture(scope="module")
def sim():
    """3 runs, 60 steps, 5% outliers (some gated), on trajectory 2."""
    s = pk.simulate(MODEL, 2, runs=3, seed=11, steps=60, noise=NoiseParams(outlier_prob=0.05))
    assert s.outlier[:, 1:].any()
    return s


# ----------------------------------------------------------------------------------- registry facts
def test_registry_facts_are_complete_and_unique():
    """Every registered class has a label, a valid family, a unique stream id and valid study options;
    the registry is in the paper's table order (tables tab:result1-3)."""
    classes = list(filters.REGISTRY.values())
    assert len({c.stream for c in classes}) == len(classes)
    assert len({c.label for c in classes}) == len(classes)
    for name, c in filters.REGISTRY.items():
        assert c.name == name and issubclass(c, Filter)
        assert c.family in Filter.FAMILIES and c.label and c.cost > 0
        assert set(c.study_options) <= set(c.OPTIONS)
        assert c.uses_rng == (c.family == "particle")
    assert pk.FILTERS == ("ekf", "dd1", "dd2", "ukf", "cdkf", "srukf", "srcdkf", "pf", "gmsppf", "sppf")
    assert [filters.REGISTRY[n].label for n in pk.FILTERS] == [
        "EKF", "DD1", "DD2", "UKF", "CDKF", "SR-UKF", "SR-CDKF", "PF", "GMSPPF", "SPPF"]
    assert len(study.CONFIGS) == 19 and ("pf", True) not in study.CONFIGS


def test_make_filter_takes_a_name_or_a_class():
    """make_filter accepts a registry name or a Filter subclass, and names what it cannot take."""
    assert type(pk.make_filter("ekf", MODEL)) is EKF
    assert type(pk.make_filter(EKF, MODEL, gate=True)) is EKF
    with pytest.raises(ValueError, match="'bogus' is unknown"):
        pk.make_filter("bogus", MODEL)
    with pytest.raises(TypeError, match="subclass of paperkit.filters.Filter"):
        pk.make_filter(dict, MODEL)


class _Dummy(EKF):
    """An EKF under another name, to test the registry."""

    name = "dummy"
    label = "Dummy"
    stream = 99


def test_register_checks_name_and_stream(monkeypatch):
    """register() refuses a taken name or stream id, naming it; unregister() removes the filter."""
    monkeypatch.setattr(filters, "REGISTRY", dict(filters.REGISTRY))
    with pytest.raises(ValueError, match="'ekf' is already registered"):
        filters.register(EKF)
    clash = type("Clash", (EKF,), {"name": "clash", "stream": EKF.stream})
    with pytest.raises(ValueError, match=r"stream=0 is already the stream of 'ekf'"):
        filters.register(clash)
    bad = type("Bad", (EKF,), {"name": "bad", "stream": 50, "family": "kalman"})
    with pytest.raises(ValueError, match="family='kalman'"):
        filters.register(bad)
    filters.register(_Dummy, first=True)
    assert filters.registered()[0] == "dummy" and pk.make_filter("dummy", MODEL).label == "Dummy"
    assert filters.unregister("dummy") is _Dummy and "dummy" not in filters.REGISTRY


def test_inserting_a_filter_first_changes_no_other_cell(monkeypatch):
    """A filter registered at the front of the registry leaves every other filter's study cell bit for
    bit as it was: each filter's random stream is keyed by its class's fixed id, not its position."""
    s = study.settings_for("smoke", steps=40, runs=2, trajectories=(2,))
    before = {c: study.run_cell(s, *c) for c in study.configs()}
    monkeypatch.setattr(filters, "REGISTRY", dict(filters.REGISTRY))
    filters.register(_Dummy, first=True)
    assert study.configs()[:2] == (("dummy", True), ("dummy", False))
    s2 = study.settings_for("smoke", steps=40, runs=2, trajectories=(2,))
    for c, old in before.items():
        new = study.run_cell(s2, *c)
        for key in old:
            if key != "elapsed":
                np.testing.assert_array_equal(new[key], old[key], err_msg=f"{c} {key}")


# ----------------------------------------------------------------------------------- documentation
@pytest.mark.parametrize("name", NAMES)
def test_options_are_documented(name, capsys):
    """Every option has a doc; help() of the class and describe() show each option with its default."""
    cls = filters.filter_class(name)
    pk.describe(name)
    text = capsys.readouterr().out
    assert text.startswith(f"{name}: {cls.label} ({cls.family} filter")
    for key, opt in cls.OPTIONS.items():
        assert opt.doc, f"{name}: option {key} has no doc"
        assert f"{key} = {opt.default!r}" in text
        assert f"{key} : {opt.allowed}, default {opt.default!r}" in cls.__doc__
    assert "gate_threshold" in text and "Options\n    -------" in cls.__doc__
    assert f"    {name:<8s}  {cls.family:<8s}" in pk.make_filter.__doc__


def test_missing_steps_raise_naming_the_class():
    """A subclass that does not implement a step gets NotImplementedError naming its class and the step."""
    Bare = type("Bare", (Filter,), {"name": "bare"})
    flt = Bare(MODEL)
    for step, args in (("initialize", (np.zeros((1, 6)),)), ("predict", (None, None)), ("moments", (None,)),
                       ("correct", (None, None, None, None, None)), ("mean", (None,)), ("covariance", (None,)),
                       ("ahead_state", (None, None))):
        with pytest.raises(NotImplementedError, match=f"Bare does not implement {step}"):
            getattr(flt, step)(*args)


# ----------------------------------------------------------------------------------- the run loop
@pytest.mark.parametrize("name, gate, backend", RUNS, ids=run_ids)
def test_batch_equals_single_runs(sim, name, gate, backend):
    """A batch of R runs gives the numbers of R single runs (each with its own stream)."""
    cls = filters.filter_class(name)
    flt = pk.make_filter(name, MODEL, gate=gate, backend=backend, **small(name))
    R = sim.runs
    batch = flt.run(sim.y, sim.u, horizons=(1, 4), rng=rng_for(cls, R))
    for r in range(R):
        rng = BatchRNG([streams(3, R)[r]]) if cls.uses_rng else None
        one = flt.run(sim.y[r:r + 1], sim.u, horizons=(1, 4), rng=rng)
        np.testing.assert_allclose(one.x[0], batch.x[r], rtol=0, atol=1e-10)
        np.testing.assert_allclose(one.P[0], batch.P[r], rtol=0, atol=1e-10)
        np.testing.assert_allclose(one.pred[4][0], batch.pred[4][r], rtol=0, atol=1e-10, equal_nan=True)
        np.testing.assert_array_equal(one.rejected[0], batch.rejected[r])
        np.testing.assert_array_equal(one.resets[0], batch.resets[r])


@pytest.mark.parametrize("name, gate, backend", RUNS, ids=run_ids)
def test_same_seed_same_numbers(sim, name, gate, backend):
    """The same seed gives the same numbers bit for bit; a filter that samples gives others with another seed."""
    cls = filters.filter_class(name)
    flt = pk.make_filter(name, MODEL, gate=gate, backend=backend, **small(name))
    a = flt.run(sim.y, sim.u, horizons=(4,), rng=rng_for(cls, sim.runs, seed=5))
    b = flt.run(sim.y, sim.u, horizons=(4,), rng=rng_for(cls, sim.runs, seed=5))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.pred[4], b.pred[4])
    if cls.uses_rng:
        c = flt.run(sim.y, sim.u, horizons=(4,), rng=rng_for(cls, sim.runs, seed=6))
        assert not np.allclose(c.x[:, 1:], a.x[:, 1:])


def _by_hand(flt, y, u, rng):
    """The loop of the contract without gate or horizons, stepped by hand: (means after each
    correction, means after each prediction). Runs without a measurement get accept=False."""
    R, K, _ = y.shape
    st = flt.initialize(flt.model.x0(y[:, 0]), rng)
    xs, xp = [flt.mean(st)], [flt.mean(st)]
    for k in range(1, K):
        st = flt.predict(st, u[:, k - 1])
        xp.append(flt.mean(st))
        have = np.isfinite(y[:, k]).all(-1)
        if flt.wants_moments():
            y_hat, _, aux = flt.moments(st)
            yk = np.where(have[:, None], y[:, k], y_hat)
            nu = yk - y_hat
            nu[:, 2] = wrap_angle(nu[:, 2])
        else:
            yk, nu, aux = np.where(have[:, None], y[:, k], 0.0), None, None
        st = flt.correct(st, yk, nu, aux, have)
        xs.append(flt.mean(st))
    return np.stack(xs, 1), np.stack(xp, 1)


@pytest.mark.parametrize("name, backend", BY_NAME, ids=name_ids)
def test_nan_frame_means_predict_only(sim, name, backend):
    """A NaN measurement means predict only: the estimate is the predicted mean, the frame is marked
    missing, not rejected, with NaN NIS there and a NIS on every measured frame; run() equals the contract's steps taken by hand."""
    cls = filters.filter_class(name)
    y = sim.y.copy()
    y[:, 20:23] = np.nan                  # every run misses three frames
    y[1, 40] = np.nan                     # one run misses one frame
    opts = small(name)
    if name == "gmsppf" and backend == "numba":
        # the smoke profile's 100 particles for 3 components meet singular refits, where the kernel's
        # runs part from NumPy's as NumPy's from themselves (compiled_unscented.GMSPPF_ROUNDING); with
        # one component the runs agree to 1e-13 on this data, though without the IF an accepted outlier
        # could still part them (the parting test in tests/test_compiled_unscented.py covers that)
        opts["components"] = 1
    flt = pk.make_filter(name, MODEL, backend=backend, **opts)
    res = flt.run(y, sim.u, horizons=(), rng=rng_for(cls, sim.runs))
    u = np.broadcast_to(sim.u, (sim.runs,) + sim.u.shape)
    ref = pk.make_filter(name, MODEL, backend="numpy", **opts)          # the steps are NumPy's
    xs, xp = _by_hand(ref, y, u, rng_for(cls, sim.runs))
    np.testing.assert_allclose(res.x, xs, rtol=0, atol=1e-10)
    miss = ~np.isfinite(y).all(-1)
    np.testing.assert_array_equal(res.missing, miss)
    np.testing.assert_array_equal(xs[miss], xp[miss])          # no update where there is no measurement
    assert not res.rejected.any() and np.isnan(res.nis[miss]).all()
    measured = ~miss
    measured[:, 0] = False
    assert np.isfinite(res.nis[measured]).all()            # every filter, the PF too


@pytest.mark.parametrize("name, gate, backend", RUNS, ids=run_ids)
def test_result_shapes_dtypes_and_predictions_past_the_end(sim, name, gate, backend):
    """FilterResult has the documented shapes and dtypes; x_(k+h)|k is NaN exactly where k + h ≥ K."""
    cls = filters.filter_class(name)
    flt = pk.make_filter(name, MODEL, gate=gate, backend=backend, **small(name))
    R, K, n = sim.runs, sim.y.shape[1], MODEL.n
    res = flt.run(sim.y, sim.u, horizons=(1, 4), rng=rng_for(cls, R))
    assert isinstance(res, FilterResult) and res.name == name and res.gate == gate and res.runs == R
    assert (res.threshold is None) == (not gate)
    assert res.x.shape == (R, K, n) and res.x.dtype == np.float64
    assert res.P.shape == (R, K, n, n) and res.P.dtype == np.float64
    assert sorted(res.pred) == [1, 4]
    for h, p in res.pred.items():
        assert p.shape == (R, K, n) and p.dtype == np.float64
        assert np.isnan(p[:, K - h:]).all() and np.isfinite(p[:, :K - h]).all()
    for a in (res.rejected, res.missing):
        assert a.shape == (R, K) and a.dtype == bool
    assert res.nis.shape == (R, K) and res.nis.dtype == np.float64
    assert res.resets.shape == (R,) and np.issubdtype(res.resets.dtype, np.integer)
    assert res.options == flt.options and math.isfinite(res.elapsed)
    lean = flt.run(sim.y, sim.u, horizons=(4,), rng=rng_for(cls, R), store_covariance=False)
    assert lean.P is None
    np.testing.assert_array_equal(lean.pred[4], flt.run(sim.y, sim.u, horizons=(4,), rng=rng_for(cls, R)).pred[4])


@pytest.mark.parametrize("name, gate, backend", RUNS, ids=run_ids)
def test_stress_outliers_and_missing_frames(name, gate, backend):
    """30% outliers and NaN frames (a block and 5% at random) on two seeds: no exception, no NaN
    estimate or prediction, missing frames counted exactly and never counted as rejected."""
    cls = filters.filter_class(name)
    flt = pk.make_filter(name, MODEL, gate=gate, backend=backend, **small(name))
    for seed in (6, 7):
        sim = pk.simulate(MODEL, 5, runs=6, seed=seed, steps=100, noise=NoiseParams(outlier_prob=0.3))
        y = sim.y.copy()
        gone = np.random.default_rng(seed).random(y.shape[:2]) < 0.05
        gone[::2, 20:23] = True
        gone[:, 0] = False
        y[gone] = np.nan
        res = flt.run(y, sim.u, horizons=(1, 4), rng=rng_for(cls, sim.runs, seed))
        assert np.isfinite(res.x).all() and np.isfinite(res.P).all()
        assert np.isfinite(res.pred[4][:, :-4]).all()
        assert np.all(res.resets >= 0) and not (res.rejected & res.missing).any()
        np.testing.assert_array_equal(res.missing, gone)
        assert (res.rejected.sum() > 0) == gate


# ----------------------------------------------------------------------------------- options
#: values outside what each option allows (keyed by option name; a new option needs an entry here)
BAD = {
    "jacobian": ["numerical"], "h": [1.0, 0.5, -2.0, float("nan"), "3", True],
    "linear_measurement": ["yes", 1], "factor": ["householder"],
    "alpha": [0, -1.0, float("inf")], "beta": [np.inf, "2"], "kappa": [-15.0, "0"], "augmented": ["yes", 1],
    "literal": ["yes", 0], "particles": [0, 2.5, True, -3], "resampling": ["bogus"],
    "resample_threshold": [0.0, 1.5], "floor": ["yes", 1], "predict_noise": [1, "no"], "carry": ["x"],
    "components": [0, 2.0], "em": ["bogus"], "em_tol": [0.0, -1.0], "em_iterations": [0, 1.5],
}


@pytest.mark.parametrize("name", NAMES)
def test_bad_options_raise_naming_them(name):
    """Every option rejects values outside what it allows, and an arbitrary object, with a ValueError
    naming the filter, the option, the value and what is allowed (the option's own range, or a
    constraint across options such as L + κ > 0); an unknown option is named too."""
    cls = filters.filter_class(name)
    for key, opt in cls.OPTIONS.items():
        assert key in BAD, f"option {key!r} of {name} has no bad values in this test"
        for bad in BAD[key] + [object()]:
            with pytest.raises(ValueError) as info:
                cls(MODEL, **{key: bad})
            msg = str(info.value)
            assert msg.startswith(f"{name}: option {key}={bad!r} is not allowed: expected "), msg
    with pytest.raises(ValueError, match=f"{name}: unknown option 'colour'"):
        cls(MODEL, colour="red")
    with pytest.raises(ValueError, match=f"{name}: backend='fortran' is not allowed"):
        cls(MODEL, backend="fortran", **small(name))
