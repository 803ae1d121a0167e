"""Bad input to every public entry point raises a clear error before any computation.

One table: each row is (what is wrong, the call, the exception type, a regex of its message). The
message must name the argument, the value (or the first bad entry and its index) and what is
allowed. To cover a new case, add a row. Each row was a silent wrong answer or an unrelated error
deep in NumPy, the generated code or the RNG before the checks in ``paperkit.validation``.
"""

import numpy as np
import pytest

import paperkit as pk
from paperkit.rng import BatchRNG, spawn_streams

M = pk.omni_robot()
LG = pk.linear_gaussian_model()
SIM = pk.simulate(M, 2, runs=2, seed=1, steps=12)
Y, U = SIM.y, SIM.u                                      # (2, 12, 3), (12, 3)
SMALL = {"pf": dict(particles=20), "sppf": dict(particles=4), "gmsppf": dict(particles=20, components=2)}


def _set(a, idx, value):
    """A copy of a with a[idx] = value."""
    a = np.array(a, dtype=complex if isinstance(value, complex) else float)
    a[idx] = value
    return a


def run(name="ekf", y=Y, u=U, gate=False, **kw):
    """Filter ``name`` (small options) run on y, u with the run() keywords kw."""
    return pk.make_filter(name, M, gate=gate, **SMALL.get(name, {})).run(y, u, **{"horizons": (1,), **kw})


def tracker(**kw):
    return pk.Tracker("ekf", M, **{"robots": 2, **kw})


def started():
    """A two-robot tracker after its first frame."""
    t = tracker()
    t.update(Y[:, 0])
    return t


def advance(name="ekf", backend="auto", have=None, row=None, gate=False, y=None, u=np.zeros((2, 3))):
    """One Filter.advance frame of two runs after initialization with y (default: frame 1), y's
    ``row`` made NaN, and u."""
    flt = pk.make_filter(name, M, gate=gate, backend=backend, **SMALL.get(name, {}))
    st = flt.initialize(np.tile(M.x0(Y[0, 0]), (2, 1)), BatchRNG([spawn_streams(3, r) for r in range(2)]))
    y = Y[:, 1].copy() if y is None else y
    if row is not None:
        y[row] = np.nan
    return flt.advance(st, y, u, have)


X0 = np.zeros(6)
CASES = [
    # ---- Filter.advance: have=None promises a measurement for every run ------------------------------------
    *[(f"advance {f} ({b}): NaN row with have=None", lambda f=f, b=b, g=g: advance(f, b, row=1, gate=g), ValueError,
       r"y: 1 row\(s\) not finite \(\[1\]\), but have=None says every run has a measurement")
      for f, b, g in (("ekf", "numba", False), ("ekf", "numpy", False), ("ekf", "numpy", True), ("ukf", "auto", True),
                      ("pf", "auto", False))],
    *[(f"advance ekf ({b}): have marks a NaN row", lambda b=b: advance(backend=b, have=np.array([True, True]), row=0),
       ValueError, r"y: 1 row\(s\) not finite \(\[0\]\), but have marks them as having a measurement")
      for b in ("numba", "numpy")],
    # ---- Filter.advance: y and u have one row per run of the state (the compiled frames index them per run)
    *[(f"advance {f} ({b}): u of one row for two runs", lambda f=f, b=b: advance(f, b, u=np.zeros((1, 3))), ValueError,
       r"u: expected shape \(3,\) or \(2, 3\), got \(1, 3\)")
      for f, b in (("ekf", "numba"), ("ekf", "numpy"), ("ukf", "numba"), ("pf", "auto"))],
    *[(f"advance {f} ({b}): y of three runs for two", lambda f=f, b=b: advance(f, b, y=np.zeros((3, 3))), ValueError,
       r"y: expected shape \(2, 3\), got \(3, 3\)") for f, b in (("ekf", "numba"), ("ukf", "numba"))],
    ("advance: y of one run, 1-D", lambda: advance(y=np.zeros(3)), ValueError, r"y: expected shape \(2, 3\), got \(3,\)"),
    ("advance: NaN in u", lambda: advance(u=_set(np.zeros((2, 3)), (1, 2), np.nan)), ValueError,
     r"u: expected finite values, got nan at index \(1, 2\)"),
    ("advance: have of 3 runs", lambda: advance(have=np.ones(3, bool)), ValueError,
     r"have=array\(\[ True,  True,  True\]\) is not allowed: expected None or a boolean array of shape \(2,\)"),
    ("advance (numba): have as 0/1", lambda: advance(backend="numba", have=np.array([1, 0])), ValueError,
     r"have=.* is not allowed: expected None or a boolean array of shape \(2,\)"),
    # ---- Filter.run: the inputs u and x0 ----------------------------------------------------------------
    *[(f"{f}: NaN in u", lambda f=f: run(f, u=_set(U, (3, 1), np.nan)), ValueError,
       r"u: expected finite values, got nan at index \(3, 1\)") for f in ("ekf", "ukf", "pf", "sppf", "gmsppf")],
    ("inf in u (R, K, m)", lambda: run(u=_set(np.broadcast_to(U, (2, 12, 3)), (1, 4, 0), np.inf)), ValueError,
     r"u: expected finite values, got inf at index \(1, 4, 0\)"),
    ("NaN in x0", lambda: run(x0=_set(X0, 2, np.nan)), ValueError, r"x0: expected finite values, got nan at index \(2,\)"),
    ("gmsppf: NaN in x0", lambda: run("gmsppf", x0=_set(X0, 4, np.nan)), ValueError, r"x0: .* nan at index \(4,\)"),
    ("u with 4 inputs", lambda: run(u=np.zeros((12, 4))), ValueError,
     r"u: expected shape \(12, 3\) or \(2, 12, 3\), got \(12, 4\)"),
    ("u with 2 inputs", lambda: run(u=np.zeros((12, 2))), ValueError, r"u: expected shape \(12, 3\) .*got \(12, 2\)"),
    ("u one step short", lambda: run(u=U[:11]), ValueError, r"u: expected shape \(12, 3\) .*got \(11, 3\)"),
    ("x0 of 2 states", lambda: run(x0=np.zeros(2)), ValueError, r"x0: expected shape \(6,\) or \(2, 6\), got \(2,\)"),
    ("u as strings", lambda: run(u=np.full((12, 3), "a")), TypeError, r"u: expected real numbers, got strings"),
    # ---- Filter.run: the measurements y -----------------------------------------------------------------
    ("no runs", lambda: run(y=Y[:0]), ValueError, r"y: expected at least one run, got shape \(0, 12, 3\)"),
    ("complex y", lambda: run(y=_set(Y, (0, 3, 0), 1 + 1j)), TypeError, r"y: expected real numbers, got complex"),
    ("+inf in y", lambda: run(y=_set(Y, (1, 5, 1), np.inf)), ValueError,
     r"y: expected finite values or NaN \(NaN marks a missing measurement\), got inf at index \(1, 5, 1\)"),
    ("+inf in frame 0", lambda: run(y=_set(Y, (0, 0, 2), np.inf)), ValueError, r"y: .*got inf at index \(0, 0, 2\)"),
    ("NaN in frame 0", lambda: run(y=_set(Y, (1, 0, 2), np.nan)), ValueError,
     r"y: the first measurement initializes the filter and must not be NaN \(missing\), got nan at index \(1, 0, 2\)"),
    ("y with 2 components", lambda: run(y=Y[..., :2]), ValueError, r"y: expected shape \(steps, 3\) or"),
    # ---- Filter.run: horizons and the other keywords ----------------------------------------------------
    *[(f"horizons={h!r}", lambda h=h: run(horizons=h), ValueError,
       r"horizons=.* is not allowed: expected an integer in \[1, 11\] or a tuple of them")
      for h in ((1.5,), ("4",), (True,), None, (1, np.nan), (0,), (12,), "4", 1.5, True)],
    ("store_covariance='yes'", lambda: run(store_covariance="yes"), ValueError, r"store_covariance='yes' is not allowed"),
    ("ahead_inputs=['known']", lambda: run(ahead_inputs=["known"]), ValueError, r"ahead_inputs=\['known'\] is not allowed"),
    ("pf: rng=-1", lambda: run("pf", rng=-1), ValueError, r"rng=-1 is not allowed: expected an integer >= 0"),
    ("pf: rng=1.5", lambda: run("pf", rng=1.5), ValueError, r"rng=1.5 is not allowed"),
    # ---- make_filter: the gate and the options ----------------------------------------------------------
    ("gate_threshold='5'", lambda: pk.make_filter("ekf", M, gate=True, gate_threshold="5"), ValueError,
     r"gate_threshold='5' is not allowed: expected a number > 0"),
    ("gate_probability='0.9'", lambda: pk.make_filter("ekf", M, gate=True, gate_probability="0.9"), ValueError,
     r"gate_probability='0.9' is not allowed: expected a probability in \(0, 1\)"),
    ("gate_threshold=True", lambda: pk.make_filter("ekf", M, gate=True, gate_threshold=True), ValueError,
     r"gate_threshold=True is not allowed"),
    ("gate_threshold without the gate", lambda: pk.make_filter("ekf", M, gate_threshold=5.0), ValueError,
     r"gate_threshold=5.0 is not allowed: expected None when gate=False"),
    ("gate_probability without the gate", lambda: pk.make_filter("pf", M, gate_probability=0.9), ValueError,
     r"gate_probability=0.9 is not allowed: expected None when gate=False"),
    ("gate='yes'", lambda: pk.make_filter("ekf", M, gate="yes"), ValueError, r"gate='yes' is not allowed: expected True or False"),
    ("particles=True", lambda: pk.make_filter("pf", M, particles=True), ValueError, r"option particles=True is not allowed"),
    ("reacquire_after without the gate", lambda: pk.make_filter("ekf", M, reacquire_after=3), ValueError,
     r"reacquire_after=3 is not allowed"),
    ("model={}", lambda: pk.make_filter("ekf", {}), TypeError, r"model: expected a paperkit StateSpaceModel, got dict"),
    ("unknown filter", lambda: pk.make_filter("kf2", M), ValueError, r"filter name 'kf2' is unknown"),
    # ---- Tracker ---------------------------------------------------------------------------------------
    ("Tracker robots=0", lambda: tracker(robots=0), ValueError, r"robots=0 is not allowed: expected an integer >= 1"),
    *[(f"Tracker horizons={h!r}", lambda h=h: tracker(horizons=h), ValueError, r"horizons=.* is not allowed")
      for h in ((0,), None, 1.5, (True,), ("4",))],
    ("Tracker seed=-1", lambda: tracker(seed=-1), ValueError, r"seed=-1 is not allowed: expected an integer >= 0"),
    ("Tracker seed=1.5", lambda: tracker(seed=1.5), ValueError, r"seed=1.5 is not allowed"),
    ("Tracker x0 of one robot", lambda: tracker(x0=np.zeros(6)), ValueError, r"x0: expected shape \(2, 6\), got \(6,\)"),
    ("Tracker NaN x0", lambda: tracker(x0=_set(np.zeros((2, 6)), (1, 3), np.nan)), ValueError,
     r"x0: expected finite values, got nan at index \(1, 3\)"),
    ("Tracker gate_threshold='5'", lambda: tracker(gate_threshold="5"), ValueError, r"gate_threshold='5' is not allowed"),
    ("Tracker gate=False with a threshold", lambda: tracker(gate=False, gate_threshold=9.0), ValueError,
     r"gate_threshold=9.0 is not allowed: expected None when gate=False"),
    ("update: y of 3 robots", lambda: tracker().update(np.zeros((3, 3))), ValueError, r"y: expected shape \(2, 3\), got \(3, 3\)"),
    ("update: complex y", lambda: tracker().update(np.zeros((2, 3), complex)), TypeError, r"y: expected real numbers, got complex"),
    ("update: +inf in y", lambda: tracker().update(_set(np.zeros((2, 3)), (1, 0), np.inf)), ValueError,
     r"y: expected finite values or NaN \(NaN rows: not seen\), got inf at index \(1, 0\)"),
    ("update: NaN in u", lambda: started().update(Y[:, 1], _set(np.zeros((2, 3)), (0, 2), np.nan)), ValueError,
     r"u: expected finite values, got nan at index \(0, 2\)"),
    ("update: u with 4 inputs", lambda: started().update(Y[:, 1], np.zeros((2, 4))), ValueError,
     r"u: expected shape \(2, 3\), got \(2, 4\)"),
    ("update: u_future of other robots", lambda: started().update(Y[:, 1], np.zeros((2, 3)), np.zeros((4, 3, 3))),
     ValueError, r"u_future: expected shape \(frames, 2, 3\), got \(4, 3, 3\)"),
    ("predict: h=0", lambda: started().predict(0), ValueError, r"h=0 is not allowed: expected an integer >= 1"),
    ("predict: h=True", lambda: started().predict(True), ValueError, r"h=True is not allowed"),
    ("reset: i=2", lambda: started().reset(2, Y[0, 0]), ValueError, r"i=2 is not allowed: expected a track index in \[0, 2\)"),
    ("reset: NaN y", lambda: started().reset(0, _set(Y[0, 0], 1, np.nan)), ValueError,
     r"y: expected finite values, got nan at index \(1,\)"),
    ("replay: y of 3 robots", lambda: tracker().replay(np.zeros((3, 12, 3)), U), ValueError,
     r"y: expected shape \(2, steps, 3\), got \(3, 12, 3\)"),
    ("replay: NaN in u", lambda: tracker().replay(Y, _set(U, (6, 2), np.nan)), ValueError,
     r"u: expected finite values, got nan at index \(6, 2\)"),
    # ---- simulate and StateSpaceModel.simulate ---------------------------------------------------------
    ("simulate seed=-1", lambda: pk.simulate(M, 2, runs=1, seed=-1, steps=5), ValueError,
     r"seed=-1 is not allowed: expected an integer >= 0"),
    ("simulate seed=1.5", lambda: pk.simulate(M, 2, runs=1, seed=1.5, steps=5), ValueError, r"seed=1.5 is not allowed"),
    ("simulate run_offset=-1", lambda: pk.simulate(M, 2, runs=1, run_offset=-1, steps=5), ValueError,
     r"run_offset=-1 is not allowed: expected an integer >= 0"),
    ("simulate noise='x'", lambda: pk.simulate(M, 2, runs=1, noise="x", steps=5), TypeError,
     r"noise='x' is not allowed: expected None .* or a paperkit NoiseParams"),
    ("simulate trajectory=True", lambda: pk.simulate(M, True, runs=1, steps=5), ValueError,
     r"trajectory=True is not allowed: expected an integer in 1..6"),
    ("simulate trajectory=7", lambda: pk.simulate(M, 7, runs=1, steps=5), ValueError, r"trajectory=7 is not allowed"),
    ("simulate runs=0", lambda: pk.simulate(M, 2, runs=0, steps=5), ValueError, r"runs=0 is not allowed"),
    ("simulate steps=1", lambda: pk.simulate(M, 2, runs=1, steps=1), ValueError, r"steps=1 is not allowed: expected an integer >= 2"),
    ("simulate model='x'", lambda: pk.simulate("x", 2), TypeError, r"model: expected a paperkit StateSpaceModel, got str"),
    ("model.simulate: NaN in u", lambda: LG.simulate(_set(np.zeros((5, 2)), (2, 0), np.nan)), ValueError,
     r"u: expected finite values, got nan at index \(2, 0\)"),
    ("model.simulate: u with 3 inputs", lambda: LG.simulate(np.zeros((5, 3))), ValueError,
     r"u: expected shape \(steps, 2\), got \(5, 3\)"),
    ("model.simulate: runs=0", lambda: LG.simulate(np.zeros((5, 2)), runs=0), ValueError, r"runs=0 is not allowed"),
    ("model.simulate: x0 of 2 states", lambda: LG.simulate(np.zeros((5, 2)), x0=np.zeros(2)), ValueError,
     r"x0: expected shape \(4,\) or \(1, 4\), got \(2,\)"),
    ("model.simulate: rng=-1", lambda: LG.simulate(np.zeros((5, 2)), rng=-1), ValueError, r"rng=-1 is not allowed"),
    # ---- the parameter dataclasses and the models ------------------------------------------------------
    ("first_frame_clean='no'", lambda: pk.NoiseParams(first_frame_clean="no"), ValueError,
     r"NoiseParams.first_frame_clean='no' is not allowed: expected True or False"),
    ("outlier_prob=True", lambda: pk.NoiseParams(outlier_prob=True), ValueError,
     r"NoiseParams.outlier_prob=True is not allowed: expected a probability in \[0, 1\]"),
    ("sigma_w='abc'", lambda: pk.NoiseParams(sigma_w="abc"), ValueError,
     r"NoiseParams.sigma_w='abc' is not allowed: expected 3 standard deviations"),
    ("sigma_w with a zero", lambda: pk.NoiseParams(sigma_w=(0.005, 0.0, 0.02)), ValueError, r"NoiseParams.sigma_w=.*> 0"),
    ("court='x'", lambda: pk.NoiseParams(court="x"), ValueError, r"NoiseParams.court='x' is not allowed"),
    ("q_scale=True", lambda: pk.NoiseParams(q_scale=True), ValueError, r"NoiseParams.q_scale=True is not allowed"),
    ("RobotParams m=True", lambda: pk.RobotParams(m=True), ValueError, r"RobotParams.m=True is not allowed"),
    ("RobotParams T=0", lambda: pk.RobotParams(T=0.0), ValueError, r"RobotParams.T=0.0 is not allowed: expected a finite number > 0"),
    ("StudyParams seed=-1", lambda: pk.StudyParams(seed=-1), ValueError, r"StudyParams.seed=-1 is not allowed"),
    ("StudyParams seed=1.5", lambda: pk.StudyParams(seed=1.5), ValueError, r"StudyParams.seed=1.5 is not allowed"),
    ("StudyParams horizons=(1.5,)", lambda: pk.StudyParams(horizons=(1.5,)), ValueError, r"StudyParams.horizons=\(1.5,\)"),
    ("StudyParams horizons=None", lambda: pk.StudyParams(horizons=None), ValueError, r"StudyParams.horizons=None"),
    ("StudyParams trajectories=(True,)", lambda: pk.StudyParams(trajectories=(True,)), ValueError,
     r"StudyParams.trajectories=\(True,\)"),
    ("linear_gaussian_model T=-1", lambda: pk.linear_gaussian_model(T=-1), ValueError,
     r"T=-1 is not allowed: expected a finite number > 0"),
    ("linear_gaussian_model r=0", lambda: pk.linear_gaussian_model(r=0), ValueError, r"r=0 is not allowed"),
    ("linear_gaussian_model q='a'", lambda: pk.linear_gaussian_model(q="a"), ValueError, r"q='a' is not allowed"),
    ("non-positive-definite R", lambda: pk.StateSpaceModel("m", LG.f, LG.F, LG.H, LG.Q, -LG.R, LG.P0, 0.1), ValueError,
     r"StateSpaceModel.R: must be symmetric positive definite, got smallest eigenvalue -0.04"),
    ("non-symmetric Q", lambda: pk.StateSpaceModel("m", LG.f, LG.F, LG.H, LG.Q + np.triu(np.ones((4, 4)), 1), LG.R,
                                                   LG.P0, 0.1), ValueError, r"StateSpaceModel.Q: .*non-symmetric"),
    ("model T=0", lambda: pk.StateSpaceModel("m", LG.f, LG.F, LG.H, LG.Q, LG.R, LG.P0, 0.0), ValueError,
     r"StateSpaceModel.T=0.0 is not allowed"),
    ("omni_robot robot='x'", lambda: pk.omni_robot(robot="x"), TypeError, r"robot='x' is not allowed"),
    ("omni_robot noise=1", lambda: pk.omni_robot(noise=1), TypeError, r"noise=1 is not allowed"),
]


@pytest.mark.parametrize("call, error, message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_named(call, error, message):
    """Each bad input raises the given error whose message names the argument and the value (or the
    first bad entry and its index) and what is allowed; fails if it passes silently, raises another
    type, or raises from deep inside with another message."""
    with pytest.raises(error, match=message):
        call()


def test_bad_input_fails_before_any_computation():
    """A NaN input raises before a sampling filter draws anything: the BatchRNG handed to run() is
    where it was (fails if the check came after the loop had started)."""
    rng = BatchRNG([spawn_streams(3, r) for r in range(2)])
    with pytest.raises(ValueError, match="u: expected finite values"):
        run("pf", u=_set(U, (5, 0), np.nan), rng=rng)
    fresh = BatchRNG([spawn_streams(3, r) for r in range(2)])
    np.testing.assert_array_equal(rng.standard_normal(4), fresh.standard_normal(4))


def test_valid_forms_are_still_accepted():
    """What the checks allow keeps working as before: one horizon as an int (the same as a 1-tuple),
    one run as (K, p), x0 as (n,), inputs (R, K, m), integer arrays and NumPy integers."""
    a = run(horizons=4)
    b = run(horizons=(4,))
    assert tuple(a.pred) == (4,)
    np.testing.assert_array_equal(a.pred[4], b.pred[4])
    np.testing.assert_array_equal(run(y=Y[0]).x[0], run().x[0])
    np.testing.assert_array_equal(run(x0=X0).x, run(x0=np.zeros((2, 6))).x)
    np.testing.assert_array_equal(run(u=np.broadcast_to(U, (2, 12, 3))).x, run().x)
    np.testing.assert_array_equal(run(horizons=(np.int64(2), 1)).pred[2], run(horizons=(2,)).pred[2])
    assert pk.Tracker("ekf", M, robots=2, horizons=4).horizons == (4,)


@pytest.mark.parametrize("name, backend", [("ekf", "numba"), ("ekf", "numpy"), ("ukf", "numba"), ("pf", "auto")])
def test_advance_takes_one_input_for_every_run(name, backend):
    """Filter.advance with u (m,) is the frame with that input on every run ((R, m), broadcast before
    the compiled frames read it per run): the same x (or particles), decisions and NIS."""
    u = np.array([0.5, -1.0, 2.0])
    one = advance(name, backend, gate=True, u=u)
    every = advance(name, backend, gate=True, u=np.tile(u, (2, 1)))
    for a, b in zip(vars(one[0]).values(), vars(every[0]).values()):
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(one[1], every[1])
    np.testing.assert_array_equal(one[2], every[2])
