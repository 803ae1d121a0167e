"""Readings of what the paper leaves unstated, as options: each changes what it says and nothing else."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import paperkit as pk
from paperkit import study
from paperkit.params import NoiseParams
from paperkit.simulation import decoy_trajectory

MODEL = pk.omni_robot()


def _sim(**noise):
    return pk.simulate(MODEL, 2, runs=3, seed=4, steps=200, noise=NoiseParams(outlier_prob=0.05, **noise))


def test_outlier_models_differ_only_on_outlier_frames():
    """'uniform', 'local' and 'decoy' flag the same frames and leave every inlier measurement as it is;
    a local outlier lies outlier_jump from the noisy true pose, a decoy one at the other robot's."""
    u, loc, dec = _sim(), _sim(outlier_model="local", outlier_jump=0.4), _sim(outlier_model="decoy")
    np.testing.assert_array_equal(u.outlier, loc.outlier)
    np.testing.assert_array_equal(u.outlier, dec.outlier)
    inl = ~u.outlier
    np.testing.assert_array_equal(u.y[inl], loc.y[inl])
    np.testing.assert_array_equal(u.y[inl], dec.y[inl])
    o = u.outlier
    assert np.all(np.abs(u.y[o][:, :2]) <= np.array(NoiseParams().court) / 2)
    clean = pk.simulate(MODEL, 2, runs=3, seed=4, steps=200, noise=NoiseParams(outlier_prob=0.0))
    np.testing.assert_allclose(np.linalg.norm(loc.y[o][:, :2] - clean.y[o][:, :2], axis=-1), 0.4, rtol=1e-12)
    np.testing.assert_allclose(loc.y[o][:, 2], clean.y[o][:, 2])
    other = pk.simulate(MODEL, decoy_trajectory(2), runs=3, seed=4, steps=200).x_true
    np.testing.assert_allclose(dec.y[o][:, :2] - clean.y[o][:, :2], (other - u.x_true)[o][:, :2], atol=1e-12)


def test_first_frame_clean_only_concerns_frame_zero():
    """first_frame_clean=False lets frame 0 be an outlier; every later frame is as before."""
    a = pk.simulate(MODEL, 2, runs=50, seed=1, steps=20, noise=NoiseParams(outlier_prob=0.3))
    b = pk.simulate(MODEL, 2, runs=50, seed=1, steps=20, noise=NoiseParams(outlier_prob=0.3, first_frame_clean=False))
    assert not a.outlier[:, 0].any() and b.outlier[:, 0].any()
    np.testing.assert_array_equal(a.y[:, 1:], b.y[:, 1:])
    with pytest.raises(ValueError, match="first_frame_clean"):
        NoiseParams(first_frame_clean="no")


def test_q_scale_scales_the_filters_Q_only():
    """q_scale multiplies the filters' Q; R, P0 and the simulated data do not change."""
    m2 = pk.omni_robot(noise=NoiseParams(q_scale=0.01))
    np.testing.assert_allclose(m2.Q, 0.01 * MODEL.Q, rtol=1e-15)
    np.testing.assert_array_equal(m2.R, MODEL.R)
    np.testing.assert_array_equal(m2.P0, MODEL.P0)
    np.testing.assert_array_equal(pk.simulate(m2, 3, runs=2, seed=0).y, pk.simulate(MODEL, 3, runs=2, seed=0).y)
    for bad in (0, -1.0, np.inf, True):
        with pytest.raises(ValueError, match="q_scale"):
            NoiseParams(q_scale=bad)


def test_ahead_inputs_change_the_predictions_only():
    """ahead_inputs='zero'/'hold' leave the filtered estimates as they are and give the predictions of
    f iterated with zero / the last applied input (EKF: the predicted mean is f of the mean)."""
    s = _sim()
    flt = pk.make_filter("ekf", MODEL, gate=True, backend="numpy")      # the other modes run on NumPy
    known = flt.run(s.y, s.u, horizons=(1, 2))
    for mode, ufun in (("zero", lambda k: np.zeros(3)), ("hold", lambda k: s.u[k - 1] if k else np.zeros(3))):
        r = flt.run(s.y, s.u, horizons=(1, 2), ahead_inputs=mode)
        np.testing.assert_array_equal(r.x, known.x)
        assert not np.allclose(r.pred[2][:, :-2], known.pred[2][:, :-2])
        for k in (0, 7, 100):
            x1 = MODEL.f(known.x[:, k], ufun(k))
            np.testing.assert_allclose(r.pred[1][:, k], x1, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(r.pred[2][:, k], MODEL.f(x1, ufun(k)), rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="ahead_inputs='later'"):
        flt.run(s.y, s.u, ahead_inputs="later")


@pytest.fixture(scope="module")
def smoke():
    return study.settings_for("smoke", steps=60, runs=2, trajectories=(2,))


def test_filter_inputs_none_runs_the_filter_without_inputs(smoke):
    """filter_inputs='none': the cell is the filter run with u = 0 on the same data."""
    s = dataclasses.replace(smoke, filter_inputs="none")
    cell = study.run_cell(s, "ekf", True)
    model, y, u, x_true, _ = study.stacked_data(smoke)
    res = pk.make_filter("ekf", model, gate=True, gate_probability=s.gate_probability).run(y, 0 * u, horizons=s.horizons)
    np.testing.assert_allclose(cell["pos_4"], pk.metrics.rmse(res.pred[4], x_true, 4)[0], rtol=1e-12)
    assert not np.allclose(cell["pos_4"], study.run_cell(smoke, "ekf", True)["pos_4"])


def test_crn_off_gives_each_filter_its_own_data(smoke):
    """crn=False: two filters see different measurements, one filter the same every time; with common
    random numbers (the default) all see the study's data. Keys of the cache differ by reading."""
    s = dataclasses.replace(smoke, crn=False)
    y_ekf, y_ukf = study.stacked_data(s, "ekf")[1], study.stacked_data(s, "ukf")[1]
    assert not np.allclose(y_ekf, y_ukf)
    np.testing.assert_array_equal(y_ekf, study.stacked_data(s, "ekf")[1])
    np.testing.assert_array_equal(study.stacked_data(smoke, "ekf")[1], study.stacked_data(smoke, "ukf")[1])
    keys = {study.cell_key(dataclasses.replace(smoke, **kw), "ekf", True) for kw in (
        {}, {"crn": False}, {"filter_inputs": "none"}, {"ahead_inputs": "hold"},
        {"noise": NoiseParams(outlier_model="local")}, {"noise": NoiseParams(q_scale=0.1)})}
    assert len(keys) == 6


@pytest.mark.parametrize("kw, match", [(dict(filter_inputs="some"), "filter_inputs='some'"),
                                       (dict(ahead_inputs="future"), "ahead_inputs='future'"),
                                       (dict(crn="yes"), "crn='yes'")])
def test_bad_readings(kw, match):
    with pytest.raises(ValueError, match=match):
        study.settings_for("smoke", **kw)
    with pytest.raises(ValueError, match="outlier_model"):
        NoiseParams(outlier_model="gaussian")
