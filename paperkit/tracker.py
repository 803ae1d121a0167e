r"""Frame-by-frame tracking: the filters as a robot team's planner uses them.

:meth:`Filter.run` filters a recorded sequence. A planner instead receives, every 33 ms frame, one
measurement per robot and wants the estimates and the h-frame predictions *now*. A
:class:`Tracker` holds R independent tracks (one per robot) of any registered filter and advances
them one frame per :meth:`Tracker.update`::

    trk = pk.Tracker("ekf", model, robots=5, gate=True, horizons=(4,))
    out = trk.update(y_k, u_k)          # y_k (5, 3), NaN rows for robots not seen; u_k (5, 3)
    out.x, out.pred[4], out.accepted, out.nis

Each update is exactly one iteration of the loop of :meth:`Filter.run` (:meth:`Filter.advance`),
so a recorded sequence fed frame by frame gives the numbers of ``run()`` (a test checks it for every
filter). The predictions use the inputs the caller expects to apply (``u_future``); by default the
last input is held. :meth:`Tracker.replay` feeds a recorded sequence frame by frame and times each
update (notebook 02 compares it with ``run()`` and the 33 ms frame budget).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, is_dataclass

import numpy as np

from .filters import filter_class
from .model import StateSpaceModel
from .rng import BatchRNG, spawn_streams
from .validation import array_shape, check_horizons, check_int, check_seed, finite, real_array

__all__ = ["Tracker", "TrackerOutput", "Replay"]


@dataclass
class TrackerOutput:
    """What :meth:`Tracker.update` returns for one frame (R robots, n states)."""

    x: np.ndarray            # (R, n) filtered estimates x_k|k (NaN for tracks not started)
    pred: dict               # h -> (R, n) predictions x_(k+h)|k
    accepted: np.ndarray     # (R,) bool: the measurement was used (False: none, or gated out)
    nis: np.ndarray          # (R,) νᵀS⁻¹ν of this frame's measurement (NaN without one)
    frame: int               # frames since the tracker started (0 for the first update)


@dataclass
class Replay:
    """A recorded sequence fed to a :class:`Tracker` frame by frame (:meth:`Tracker.replay`): the
    outputs of every update stacked over the K frames, and the time each update took."""

    x: np.ndarray            # (R, K, n) filtered estimates
    pred: dict               # h -> (R, K, n) predictions x_(k+h)|k (NaN past the end of the record)
    accepted: np.ndarray     # (R, K) bool
    nis: np.ndarray          # (R, K)
    seconds: np.ndarray      # (K,) wall time of each update (the first one initializes)


class Tracker:
    """R independent tracks of the filter ``name`` (a registry name or a Filter subclass).

    Parameters
    ----------
    name : str or Filter subclass
    model : StateSpaceModel
    robots : int
        Number of tracks R.
    gate : bool
        The Improbability Filter (default True, as a tracker of outlier-prone vision data wants).
    horizons : int or tuple of int
        The predictions x̂_(k+h)|k returned by every update (default (4,)).
    x0 : array (R, n), optional
        Initial estimates; by default the model's x0 from the first measurement of each track.
    seed : int or BatchRNG
        The filters that sample draw from one stream per track (``spawn_streams(seed, i)``).
    **options
        The filter's options (``pk.describe(name)``). With ``backend='auto'`` (the default) the frames
        and predictions of the EKF, the UKF and the PF, and DD1's predictions, run compiled where a
        kernel exists for the model, the same numbers to rounding: for the EKF and the UKF about a
        microsecond per track instead of the NumPy step's interpreter overhead (a UKF + IF frame of one
        robot measured 0.06 ms against NumPy's 0.26), for the PF a third of the NumPy frame's time for
        one robot and half for ten; ``backend='numpy'`` keeps them on NumPy.
    """

    def __init__(self, name, model: StateSpaceModel, robots: int = 1, gate: bool = True, horizons=(4,),
                 x0=None, seed=0, **options):
        self.robots = check_int("robots", robots)
        cls = filter_class(name)
        n = options.pop("reacquire_after", None)
        # the restarts are the tracker's loop (as run()'s): its filter is built without them, so that
        # reacquire_after, which run()'s kernels lack, does not keep the frames on NumPy
        self.filter = cls(model, gate=gate, **options)
        self.reacquire_after = cls.check_reacquire(n, gate)
        self.model = model
        self.horizons = check_horizons(horizons)
        if x0 is not None:
            x0 = finite("x0", array_shape("x0", real_array("x0", x0), (self.robots, model.n)))
        self._x0 = x0
        if isinstance(seed, BatchRNG):
            if seed.runs != self.robots:
                raise ValueError(f"seed: a BatchRNG with {seed.runs} streams for {self.robots} robots")
            self._rng, self._seed = seed, 0
        else:
            self._seed = check_seed("seed", seed)
            self._rng = BatchRNG([spawn_streams(self._seed, i) for i in range(self.robots)])
        self._restarts = 0
        self._streak = np.zeros(self.robots, int)       # consecutive rejections (reacquire_after)
        #: (R,) restarts of each track after ``reacquire_after`` consecutive rejections
        self.reacquired = np.zeros(self.robots, int)
        self._state = None
        self._gate_state = None
        self._started = np.zeros(self.robots, bool)
        if model.m is None:
            raise ValueError(f"model: {model.name!r} does not declare its input dimension (StateSpaceModel.input_dim)")
        self._u = np.zeros((self.robots, model.m))
        self.frame = -1

    # ---- inputs ---------------------------------------------------------------------------------
    def _rows(self, name, a, width):
        a = real_array(name, a)
        if a.ndim == 1 and self.robots == 1:
            a = a[None]
        return array_shape(name, a, (self.robots, width))

    def _future(self, u_future, u, H):
        """The inputs u_k, u_(k+1), … of the predictions: u_future (≤ H, R, m), or u held H times.
        With fewer than H given, only the horizons they cover are predicted."""
        if u_future is None:
            return [u] * H
        uf = real_array("u_future", u_future)
        if uf.ndim == 2 and self.robots == 1:
            uf = uf[:, None, :]
        finite("u_future", array_shape("u_future", uf, ("frames",) + u.shape)[:H])
        return [uf[j] for j in range(min(H, uf.shape[0]))]

    # ---- tracking -------------------------------------------------------------------------------
    def update(self, y, u=None, u_future=None) -> TrackerOutput:
        """Advance every track by one frame with this frame's measurements y (R, p) (NaN rows: not
        seen) and the inputs u (R, m) applied since the last frame (ignored on the first call, which
        initializes as ``run`` does). ``u_future`` (H, R, m): the inputs of the predictions."""
        m = self.model
        y = finite("y", self._rows("y", y, m.p), allow_nan=True, what="NaN rows: not seen")
        have = np.isfinite(y).all(axis=1)
        flt = self.filter
        if self._state is None:
            x0 = self._x0 if self._x0 is not None else np.where(have[:, None], m.x0(np.nan_to_num(y)), np.nan)
            self._started = have.copy() if self._x0 is None else np.ones(self.robots, bool)
            self._state = flt.initialize(np.nan_to_num(x0), self._rng if flt.uses_rng else None)
            self._gate_state = flt.new_gate_state(self.robots)     # gate_threshold='auto': τ learned per track
            accepted, nis = self._started & have, np.full(self.robots, np.nan)
            u = self._inputs(np.zeros((self.robots, m.m)) if u is None else u)
        else:
            if u is None:
                raise ValueError("u: the inputs applied since the last frame are required after the first frame")
            u = self._inputs(u)
            seen = None if have.all() else have
            self._state, accepted, d2 = flt.advance(self._state, y, u, seen, self._gate_state)
            if self.reacquire_after is not None:        # as run(): restart a track its gate locked out
                self._state = flt._reacquire(self._state, y, have & self._started, accepted, self._streak,
                                             self.reacquired, self._rng if flt.uses_rng else None,
                                             self.reacquire_after)   # a track not started yet has no streak
            nis = np.full(self.robots, np.nan) if d2 is None else np.where(have, d2, np.nan)
            accepted = accepted & self._started
        self.frame += 1
        self._u = u
        new = have & ~self._started                 # first sight of a track: start it there
        for i in np.flatnonzero(new):
            self.reset(i, y[i])
            accepted[i] = True
        return self._output(accepted, nis, u, u_future)

    def _inputs(self, u):
        return finite("u", self._rows("u", u, self.model.m))

    def _output(self, accepted, nis, u, u_future) -> TrackerOutput:
        flt, H = self.filter, (max(self.horizons) if self.horizons else 0)
        x = flt.mean(self._state).copy()
        pred = {}
        if H:
            ahead = flt.predict_mean_ahead(self._state, self._future(u_future, u, H))
            nan = np.full((self.robots, self.model.n), np.nan)
            pred = {h: ahead[h - 1].copy() if h <= len(ahead) else nan.copy() for h in self.horizons}
        off = ~self._started
        if off.any():
            x[off] = np.nan
            for p in pred.values():
                p[off] = np.nan
        return TrackerOutput(x=x, pred=pred, accepted=np.asarray(accepted, bool).copy(), nis=nis, frame=self.frame)

    def replay(self, y, u) -> Replay:
        """Feed the recorded measurements y (R, K, p) with the inputs u (K, m) or (R, K, m) frame by
        frame, as a live planner would receive them; the predictions of frame k use the recorded
        inputs u_k … u_(k+h−1) (as ``Filter.run``'s ``ahead_inputs="known"``), so a fresh tracker gives
        ``run()``'s numbers. Each update is timed (``time.perf_counter``)."""
        import time
        m = self.model
        y = array_shape("y", real_array("y", y), (self.robots, "steps", m.p))
        K = y.shape[1]
        u = finite("u", array_shape("u", real_array("u", u), (K, m.m), (self.robots, K, m.m)))
        U = np.broadcast_to(u, (self.robots, K, m.m)).transpose(1, 0, 2)          # (K, R, m)
        H = max(self.horizons) if self.horizons else 0
        outs, seconds = [], np.empty(K)
        for k in range(K):
            fut = U[k:min(k + H, K - 1)]
            t0 = time.perf_counter()
            outs.append(self.update(y[:, k], None if k == 0 else U[k - 1], u_future=fut))
            seconds[k] = time.perf_counter() - t0
        return Replay(x=np.stack([o.x for o in outs], 1), pred={h: np.stack([o.pred[h] for o in outs], 1)
                                                                for h in self.horizons},
                      accepted=np.stack([o.accepted for o in outs], 1), nis=np.stack([o.nis for o in outs], 1),
                      seconds=seconds)

    def predict(self, h: int, u_future=None) -> np.ndarray:
        """The h-frame prediction (R, n) from the current estimates, with the inputs u_future (h, R, m)
        (default: the last input held). Does not change the tracks (a particle filter's draws do
        advance its stream)."""
        h = check_int("h", h)
        if self._state is None:
            raise RuntimeError("predict: no frame yet; call update() first")
        ahead = self.filter.predict_mean_ahead(self._state, self._future(u_future, self._u, h))
        if len(ahead) < h:
            raise ValueError(f"u_future: has inputs for {len(ahead)} frames, the prediction needs h={h}")
        out = ahead[h - 1].copy()
        out[~self._started] = np.nan
        return out

    def reset(self, i: int, y) -> None:
        """(Re)start track i from the measurement y (p,) with the model's P0 (a new robot in slot i, or
        one that was lost)."""
        i = check_int("i", i, 0)
        if i >= self.robots:
            raise ValueError(f"i={i} is not allowed: expected a track index in [0, {self.robots})")
        y = finite("y", array_shape("y", real_array("y", y).reshape(-1), (self.model.p,)))
        if self._state is None:
            raise RuntimeError("reset: no frame yet; call update() first")
        self._restarts += 1          # a (re)started track samples its first cloud from a stream of its own
        rng = BatchRNG([spawn_streams(self._seed, i, self._restarts)]) if self.filter.uses_rng else None
        one = self.filter.initialize(self.model.x0(y[None]), rng)
        _splice(self._state, one, i, self.robots)
        self._started[i] = True
        self._streak[i] = 0

    def drop(self, i: int) -> None:
        """Stop track i: its outputs are NaN until :meth:`reset` or a new sighting starts it again."""
        i = check_int("i", i, 0)
        if i >= self.robots:
            raise ValueError(f"i={i} is not allowed: expected a track index in [0, {self.robots})")
        self._started[i] = False
        self._streak[i] = 0


def _splice(state, one, i, R):
    """Write the single-run state ``one`` into row i of the batched ``state`` (in place): every array
    field whose leading axis is the runs axis."""
    if not is_dataclass(state):
        raise TypeError(f"tracker: the filter's state {type(state).__name__} is not a dataclass")
    for f in fields(state):
        a, b = getattr(state, f.name), getattr(one, f.name)
        if isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.ndim and a.shape[0] == R:
            if not a.flags.writeable:
                a = a.copy()
                setattr(state, f.name, a)
            a[i] = b[0]
