"""pk.Tracker: filtering frame by frame gives the numbers of run(), for every registered filter."""

from __future__ import annotations

import numpy as np
import pytest

import paperkit as pk
from paperkit import filters, study
from paperkit.filters import compiled
from paperkit.params import NoiseParams
from paperkit.rng import BatchRNG, spawn_streams

MODEL = pk.omni_robot()
SMOKE = study.settings_for("smoke")
CONFIGS = [(n, g) for n in filters.registered() for g in (False, True)]


def _counted(monkeypatch, module, names) -> list:
    """The names of ``module``'s functions ``names`` in the order they are called (each still runs)."""
    calls = []
    for name in names:
        real = getattr(module, name)
        monkeypatch.setattr(module, name, lambda *a, _real=real, _name=name: calls.append(_name) or _real(*a))
    return calls


def _same_frames(ref, got, horizons=(1, 3)):
    """Frame after frame, the tracker outputs ``got`` equal ``ref``: x and the predictions to 1e-12 m,
    the gate's decisions exactly, the NIS to 1e-12 relative (NaN where ``ref`` has NaN)."""
    assert len(got) == len(ref)
    for a, b in zip(ref, got):
        np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-12, equal_nan=True)
        for h in horizons:
            np.testing.assert_allclose(b.pred[h], a.pred[h], rtol=0, atol=1e-12, equal_nan=True)
        np.testing.assert_array_equal(b.accepted, a.accepted)
        np.testing.assert_allclose(b.nis, a.nis, rtol=1e-12, equal_nan=True)


def _replay(trk, s, y):
    """The tracker's outputs frame by frame over y (R, K, 3) with the inputs of s: robot 2 first seen at
    frame 6, robot 1 dropped at frame 30."""
    R = y.shape[0]
    yy = y.copy()
    yy[2, :6] = np.nan
    outs = []
    for k in range(y.shape[1]):
        if k == 30:
            trk.drop(1)
        outs.append(trk.update(yy[:, k], None if k == 0 else np.broadcast_to(s.u[k - 1], (R, 3))))
    return outs


def _same_run(ref, got, horizons=(1, 3)):
    """run() results ``got`` equal ``ref``: x, P and the predictions to 1e-12, the rejections and the
    resets exactly, the NIS to 1e-12 relative."""
    np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.P, ref.P, rtol=0, atol=1e-12)
    for h in horizons:
        np.testing.assert_allclose(got.pred[h], ref.pred[h], rtol=0, atol=1e-12, equal_nan=True)
    np.testing.assert_array_equal(got.rejected, ref.rejected)
    np.testing.assert_allclose(got.nis, ref.nis, rtol=1e-12, equal_nan=True)
    np.testing.assert_array_equal(got.resets, ref.resets)


@pytest.fixture(scope="module")
def sim():
    s = pk.simulate(MODEL, 4, runs=3, seed=5, steps=50, noise=NoiseParams(outlier_prob=0.05))
    y = s.y.copy()
    y[:, 20:22] = np.nan
    y[1, 30] = np.nan
    return s, y


@pytest.mark.parametrize("name, gate", CONFIGS, ids=[f"{n}{'+IF' if g else ''}" for n, g in CONFIGS])
def test_frame_by_frame_equals_run(sim, name, gate, extra=None):
    """A recorded sequence fed frame by frame (with the recorded future inputs for the predictions)
    gives run()'s estimates, predictions, gate decisions and NIS (same streams for the filters that sample)."""
    s, y = sim
    cls = filters.filter_class(name)
    opts = {**study.filter_options(name, SMOKE), **(extra or {})}
    R, K = s.runs, y.shape[1]
    hs = (1, 4)
    ref = pk.make_filter(name, MODEL, gate=gate, backend="numpy", **opts).run(
        y, s.u, horizons=hs, rng=BatchRNG([spawn_streams(2, r) for r in range(R)]))
    trk = pk.Tracker(name, MODEL, robots=R, gate=gate, horizons=hs, seed=BatchRNG([spawn_streams(2, r) for r in range(R)]),
                     **opts)
    U = np.broadcast_to(s.u, (R,) + s.u.shape)
    for k in range(K):
        fut = U[:, k:min(k + max(hs), K - 1)].transpose(1, 0, 2)         # the inputs run() uses
        out = trk.update(y[:, k], None if k == 0 else U[:, k - 1], u_future=fut)
        np.testing.assert_allclose(out.x, ref.x[:, k], rtol=0, atol=1e-12, err_msg=f"x at {k}")
        for h in hs:
            np.testing.assert_allclose(out.pred[h], ref.pred[h][:, k], rtol=0, atol=1e-12, equal_nan=True)
        if k:
            np.testing.assert_array_equal(out.accepted, np.isfinite(y[:, k]).all(-1) & ~ref.rejected[:, k])
            np.testing.assert_allclose(out.nis, ref.nis[:, k], rtol=1e-12, equal_nan=True)
    assert out.frame == K - 1 and cls.name == name
    if name in ("ekf", "dd1", "ukf", "pf") and compiled.AVAILABLE and not extra:
        assert trk.filter.backend == "numba", "the tracker's EKF, DD1, UKF and PF no longer run their frames compiled"


@pytest.mark.parametrize("name", ["ekf", "srukf"])
def test_frame_by_frame_equals_run_with_the_automatic_gate(sim, name):
    """With gate_threshold='auto' each track keeps its own learned τ from frame to frame, so the tracker
    still gives run()'s numbers and gate decisions (would catch a tracker that drops or shares the
    per-run gate state)."""
    test_frame_by_frame_equals_run(sim, name, True, extra={"gate_threshold": "auto"})


PF_FRAME_OPTIONS = [{}, {"resample_threshold": 0.5}, {"resampling": "systematic"},
                    {"predict_noise": False, "floor": False}]


@pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("gate", [False, True])
@pytest.mark.parametrize("opts", PF_FRAME_OPTIONS, ids=["default", "weights-kept", "systematic", "no-noise-no-floor"])
def test_pf_frames_run_in_the_kernel_with_numpys_numbers(sim, gate, opts, monkeypatch):
    """The PF tracker's frames and predictions run in the kernel (compiled_particle.advance and ahead,
    every frame) and give the NumPy frames' numbers on the same streams, a new track and a drop
    included: resampling every frame (the default) or only below N_eff = N/2 (the weights carried from
    frame to frame), systematic resampling (one uniform a frame), noise-free predictions without the
    floor. With GENERATE off (the branch generators other than PCG64 take: export_pcg64 gives None)
    the NumPy frames run, with the same numbers."""
    from paperkit.filters import compiled_particle as cp
    s, y = sim
    R, K = s.runs, y.shape[1]
    calls = _counted(monkeypatch, cp, ("advance", "ahead"))

    def replay(backend, generate=True):
        monkeypatch.setattr(cp, "GENERATE", generate)
        return _replay(pk.Tracker("pf", MODEL, robots=R, gate=gate, horizons=(1, 3), backend=backend, particles=60,
                                  seed=BatchRNG([spawn_streams(4, r) for r in range(R)]), **opts), s, y)

    ref = replay("numpy")
    assert not calls
    got = replay("auto")
    assert calls.count("advance") == K - 1 and calls.count("ahead") == K, calls[:6]
    fallback = replay("auto", generate=False)
    assert calls.count("advance") == 2 * (K - 1)          # called, and gave None: NumPy's frames ran
    _same_frames(ref, got)
    _same_frames(ref, fallback)


@pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("ahead_inputs", ["hold", "zero"])
def test_pf_run_with_held_or_zero_inputs_equals_numpy(sim, ahead_inputs, monkeypatch):
    """run() with held or zero future inputs steps the loop frame by frame (the kernel's frames on the
    compiled backend, every frame): the NumPy filter's x, P, predictions, rejections and NIS."""
    from paperkit.filters import compiled_particle as cp
    s, y = sim
    calls = []
    real = cp.advance
    monkeypatch.setattr(cp, "advance", lambda *a: calls.append(1) or real(*a))
    res = {b: pk.make_filter("pf", MODEL, gate=True, backend=b, particles=60).run(
        y, s.u, horizons=(1, 3), rng=BatchRNG([spawn_streams(6, r) for r in range(s.runs)]), ahead_inputs=ahead_inputs)
        for b in ("numpy", "numba")}
    assert len(calls) == y.shape[1] - 1
    _same_run(res["numpy"], res["numba"])


@pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("gate", [False, True])
@pytest.mark.parametrize("augmented", [True, False])
def test_ukf_frames_run_in_the_kernel_with_numpys_numbers(sim, gate, augmented, monkeypatch):
    """The UKF tracker's frames and predictions run in the kernel (compiled_unscented.advance_ukf and
    ahead_ukf, every frame), either form, and give the NumPy frames' numbers, a new track and a drop
    included."""
    from paperkit.filters import compiled_unscented as cu
    s, y = sim
    R, K = s.runs, y.shape[1]
    calls = _counted(monkeypatch, cu, ("advance_ukf", "ahead_ukf"))

    def replay(backend):
        trk = pk.Tracker("ukf", MODEL, robots=R, gate=gate, horizons=(1, 3), backend=backend, augmented=augmented)
        return _replay(trk, s, y), trk

    ref, _ = replay("numpy")
    assert not calls
    got, trk = replay("auto")
    assert trk.filter.backend == "numba"
    assert calls.count("advance_ukf") == K - 1 and calls.count("ahead_ukf") == K, calls[:6]
    _same_frames(ref, got)


@pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")
def test_ukf_frame_resets_a_covariance_cholesky_cannot_factor():
    """A compiled UKF frame from a P that is not positive definite (or not finite) uses chol(P0) and
    counts the reset, as the NumPy frame does; its x, P, NIS and decision equal the NumPy frame's, a
    track without a measurement (NaN NIS, NumPy's 0) and one the gate refuses included."""
    from paperkit.filters.ukf import UKFState
    n = MODEL.n
    x = np.tile([0.1, -0.3, 0.4, 0.2, 0.1, -0.5], (4, 1))
    P = np.stack([-np.eye(n), np.full((n, n), np.nan), MODEL.P0 * 3, MODEL.P0])
    y = x[:, :3] + [[0.01, -0.02, 0.03], [0.0, 0.0, 0.0], [0.05, 0.0, -0.1], [5.0, 5.0, 0.0]]
    have = np.array([True, True, False, True])
    u = np.tile([0.5, -1.0, 2.0], (4, 1))
    out = {}
    for backend in ("numpy", "numba"):
        flt = pk.make_filter("ukf", MODEL, gate=True, backend=backend)
        st = UKFState(x=x.copy(), P=P.copy(), resets=np.array([0, 2, 0, 0]))
        out[backend] = flt.advance(st, np.where(have[:, None], y, np.nan), u, have)
    (a, acc_a, d2_a), (b, acc_b, d2_b) = out["numpy"], out["numba"]
    np.testing.assert_array_equal(b.resets, [1, 3, 0, 0])
    np.testing.assert_array_equal(b.resets, a.resets)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.P, a.P, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(acc_b, acc_a)
    np.testing.assert_array_equal(acc_b, [True, True, False, False])      # the last one: refused by the gate
    np.testing.assert_allclose(d2_b[have], d2_a[have], rtol=1e-12)
    assert np.isnan(d2_b[2]) and d2_a[2] == 0.0


@pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("ahead_inputs", ["hold", "zero"])
def test_ukf_run_with_held_or_zero_inputs_equals_numpy(sim, ahead_inputs, monkeypatch):
    """run() with held or zero future inputs steps the loop frame by frame, the UKF's frames and its
    predictions (from the rebuilt states of many steps at once) in the kernel on the compiled backend:
    the NumPy filter's x, P, predictions, rejections, NIS and resets."""
    from paperkit.filters import compiled_unscented as cu
    s, y = sim
    calls = _counted(monkeypatch, cu, ("advance_ukf", "ahead_ukf"))
    res = {b: pk.make_filter("ukf", MODEL, gate=True, backend=b).run(
        y, s.u, horizons=(1, 3), store_covariance=True, ahead_inputs=ahead_inputs) for b in ("numpy", "numba")}
    assert calls.count("advance_ukf") == y.shape[1] - 1 and calls.count("ahead_ukf") >= 1
    _same_run(res["numpy"], res["numba"])


def test_unseen_robot_starts_when_first_seen_and_reset_drop():
    """A robot not seen in the first frame has NaN outputs until its first measurement, which starts its
    track there; drop() stops a track and reset() restarts it from a measurement."""
    s = pk.simulate(MODEL, 2, runs=2, seed=1, steps=12)
    y = s.y.copy()
    y[1, :5] = np.nan
    trk = pk.Tracker("ekf", MODEL, robots=2, horizons=4)
    outs = [trk.update(y[:, 0])] + [trk.update(y[:, k], np.broadcast_to(s.u[k - 1], (2, 3))) for k in range(1, 12)]
    assert np.isnan(outs[4].x[1]).all() and np.isnan(outs[4].pred[4][1]).all() and not outs[4].accepted[1]
    np.testing.assert_allclose(outs[5].x[1], MODEL.x0(y[1, 5][None])[0])
    assert np.isfinite(outs[-1].x).all()
    trk.drop(0)
    unseen = y[:, -1].copy()
    unseen[0] = np.nan
    assert np.isnan(trk.update(unseen, np.broadcast_to(s.u[-1], (2, 3))).x[0]).all()
    again = trk.update(y[:, -1], np.broadcast_to(s.u[-1], (2, 3)))          # seen again: restarted there
    np.testing.assert_allclose(again.x[0], MODEL.x0(y[0, -1][None])[0])
    trk.reset(0, y[0, -1])
    np.testing.assert_allclose(trk.predict(1)[0], MODEL.f(MODEL.x0(y[0, -1][None]), s.u[-1])[0])


@pytest.mark.parametrize("kwargs, match", [
    (dict(robots=0), "robots=0"), (dict(robots=2.5), "robots=2.5"), (dict(horizons=(0,)), r"horizons=\(0,\)"),
    (dict(horizons="4"), "horizons="), (dict(x0=np.zeros((2, 6))), "x0"), (dict(seed=-1), "seed=-1"),
    (dict(reacquire_after=0), "reacquire_after=0"), (dict(reacquire_after=3, gate=False), "reacquire_after=3")])
def test_bad_arguments(kwargs, match):
    """Bad tracker arguments raise ValueError naming them."""
    with pytest.raises(ValueError, match=match):
        pk.Tracker("ekf", MODEL, **{"robots": 3, **kwargs})


def test_bad_frames():
    """Bad frames name the argument and the expected shape, before anything changes."""
    trk = pk.Tracker("ekf", MODEL, robots=2)
    with pytest.raises(ValueError, match=r"y: expected shape \(2, 3\)"):
        trk.update(np.zeros((3, 3)))
    trk.update(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="u: the inputs applied since the last frame are required"):
        trk.update(np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"u: expected shape \(2, 3\)"):
        trk.update(np.zeros((2, 3)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"u: expected finite values, got nan at index \(0, 0\)"):
        trk.update(np.zeros((2, 3)), np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match=r"y: expected finite values or NaN \(NaN rows: not seen\), got inf"):
        trk.update(np.full((2, 3), np.inf), np.zeros((2, 3)))


@pytest.mark.parametrize("name", ["ekf", "pf"])
def test_replay_equals_run_and_times_every_frame(sim, name):
    """Tracker.replay feeds a recorded sequence (with missing frames) frame by frame with the recorded
    future inputs: its stacked estimates, predictions, acceptances and NIS are run()'s, and it times
    each of the K updates. Fails if replay skips a frame, shifts the inputs or the predictions."""
    s, y = sim
    R = s.runs
    opts = study.filter_options(name, SMOKE)
    ref = pk.make_filter(name, MODEL, gate=True, backend="numpy", **opts).run(
        y, s.u, horizons=(4,), rng=BatchRNG([spawn_streams(2, r) for r in range(R)]))
    rep = pk.Tracker(name, MODEL, robots=R, horizons=4, seed=BatchRNG([spawn_streams(2, r) for r in range(R)]),
                     **opts).replay(y, s.u)
    np.testing.assert_allclose(rep.x, ref.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep.pred[4], ref.pred[4], rtol=0, atol=1e-12, equal_nan=True)
    np.testing.assert_allclose(rep.nis[:, 1:], ref.nis[:, 1:], rtol=1e-12, equal_nan=True)
    np.testing.assert_array_equal(rep.accepted[:, 1:], ~ref.missing[:, 1:] & ~ref.rejected[:, 1:])
    assert rep.seconds.shape == (y.shape[1],) and (rep.seconds > 0).all()


def test_tracker_figure_draws_each_prediction_from_its_estimate(sim):
    """plots_filters.tracker_figure: one arrow per drawn frame and robot, from x̂_k|k to x̂_(k+h)|k of the
    replay (fails if an arrow starts or ends elsewhere, e.g. at the frame it predicts), and the frame
    budget line at T in ms."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.quiver import Quiver
    from paperkit.presentation import plots_filters
    s, y = sim
    rep = pk.Tracker("ekf", MODEL, robots=s.runs, horizons=4).replay(y, s.u)
    fig = plots_filters.tracker_figure(rep, s.x_true, y, 4, every=10, budget=MODEL.T)
    arrows = [c for c in fig.axes[0].get_children() if isinstance(c, Quiver)]
    ks = np.arange(0, y.shape[1] - 4, 10)
    assert len(arrows) == s.runs
    for i, q in enumerate(arrows):
        np.testing.assert_allclose(q.get_offsets(), rep.x[i, ks, :2])
        np.testing.assert_allclose(np.column_stack([q.U, q.V]), rep.pred[4][i, ks, :2] - rep.x[i, ks, :2])
    assert [ln.get_ydata()[0] for ln in fig.axes[1].get_lines() if ln.get_label().startswith("frame budget")] == \
        [pytest.approx(1e3 * MODEL.T)]


@pytest.mark.parametrize("name", ["ekf", "ukf", "pf"])
def test_tracker_reacquires_a_locked_out_track_as_run_does(name):
    """reacquire_after=n restarts a track after n consecutive rejections, frame by frame as in run():
    with frame 0 at 1e6 m every gated track is locked out, and is restarted at frame 3; the estimates,
    the gate's decisions and the restart counts equal run()'s (same streams for the PF). Would catch a
    tracker that ignores the option (it then rejects every later frame)."""
    model = pk.omni_robot(noise=NoiseParams(outlier_prob=0.0))
    s = pk.simulate(model, 2, runs=3, seed=2, steps=60)
    y = s.y.copy()
    y[:, 0, :2] = 1e6
    opts = study.filter_options(name, SMOKE)
    streams = lambda: BatchRNG([spawn_streams(2, r) for r in range(3)])     # noqa: E731
    ref = pk.make_filter(name, model, gate=True, reacquire_after=3, **opts).run(y, s.u, horizons=(), rng=streams())
    trk = pk.Tracker(name, model, robots=3, gate=True, horizons=(), reacquire_after=3, seed=streams(), **opts)
    rep = trk.replay(y, s.u)
    assert np.all(ref.reacquired == 1)
    if name == "ekf" and compiled.AVAILABLE:
        assert trk.filter.backend == "numba", "reacquire_after keeps the tracker's EKF frames on NumPy"
    np.testing.assert_array_equal(trk.reacquired, ref.reacquired)
    np.testing.assert_array_equal(rep.accepted[:, 1:], ~ref.rejected[:, 1:])
    # to rounding: the tracks sit at 1e6 m until their restart, where an ulp is 1e-10 m (the UKF's
    # compiled frames round differently from run()'s NumPy loop there)
    np.testing.assert_allclose(rep.x, ref.x, rtol=1e-13, atol=1e-10)


def test_tracker_restart_count_leaves_out_tracks_not_started():
    """A robot first seen at frame 5 is started there, not 'reacquired': with reacquire_after=1 and no
    lock-out, no track counts a restart (would catch the gate's refusal of a track's placeholder
    state, before its first sighting starts it, counted as one); backend='numba' with
    reacquire_after is allowed (the tracker's restarts need no kernel)."""
    model = pk.omni_robot(noise=NoiseParams(outlier_prob=0.0))
    s = pk.simulate(model, 2, runs=2, seed=3, steps=30)
    y = s.y.copy()
    y[1, :5] = np.nan
    backend = "numba" if compiled.AVAILABLE else "numpy"
    trk = pk.Tracker("ekf", model, robots=2, gate=True, horizons=(), reacquire_after=1, backend=backend)
    rep = trk.replay(y, s.u)
    assert np.array_equal(trk.reacquired, [0, 0]) and rep.accepted[1, 5:].all()
