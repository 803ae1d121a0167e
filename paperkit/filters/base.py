r"""The filter contract and the shared run loop.

Every filter, Gaussian or particle, is a subclass of :class:`Filter` that implements four steps on
a *state* object holding a batch of R runs (DESIGN.md: batch axes lead):

``initialize(x0, rng)``
    the state at k = 0 from the initial estimate x0 (R, n) and P0.
``predict(state, u)``
    the time update with the known input u (R, m): returns the new state (never mutates the old
    one, so a state can be forked for horizon predictions).
``moments(state)``
    the predictive measurement distribution: ``(y_hat (R, p), S (R, p, p), aux)`` with S the
    innovation covariance *including R*. The Improbability Filter and the NIS use it; ``aux`` is
    whatever the correction needs again (gains, cross-covariances).
``correct(state, y, nu, aux, accept)``
    the measurement update with the measurement y (R, p) and its wrapped innovation ν (R, p)
    (``None`` when moments were not needed) for the runs where ``accept`` (R,) is True; the other
    runs keep the predicted state. Where there is no measurement, y holds a finite placeholder.

and ``mean(state)`` / ``covariance(state)``. :meth:`Filter.run` then does, for k = 1 … K−1, the
time update, the gate, the measurement update, and the h-frame predictions
:math:`\hat x_{k+h|k}` by iterating the filter's own time update with the known inputs (§5,
ALGORITHMS.md §11). A NaN measurement means "no measurement": the filter only predicts.

A filter that resets a non-positive-definite covariance counts it in ``state.resets``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..model import StateSpaceModel
from . import gating

__all__ = ["Filter", "FilterResult", "Option"]


@dataclass(frozen=True)
class Option:
    """A keyword option of a filter: default, a check, what is allowed (for the error), source."""

    default: Any
    check: Any            # callable value -> bool
    allowed: str
    doc: str = ""


@dataclass
class FilterResult:
    """What :meth:`Filter.run` returns (shapes with R runs, K steps, n states, p measurements)."""

    name: str
    gate: bool
    threshold: float | None
    x: np.ndarray                 # (R, K, n) filtered estimates x_k|k
    P: np.ndarray | None          # (R, K, n, n) their covariances; None if run(store_covariance=False)
    pred: dict                    # h -> (R, K, n) predictions x_(k+h)|k, NaN past the end
    rejected: np.ndarray          # (R, K) bool: measurements the gate discarded
    missing: np.ndarray           # (R, K) bool: NaN measurements (predict only)
    nis: np.ndarray               # (R, K) normalized innovation squared (NaN where no measurement)
    resets: np.ndarray            # (R,) covariance resets
    elapsed: float                # seconds for the whole run (all R runs)
    options: dict = field(default_factory=dict)

    @property
    def runs(self) -> int:
        return self.x.shape[0]


def _finite(value) -> bool:
    return np.isfinite(value)


class Filter:
    """Base class: subclasses implement initialize, predict, moments, correct, mean, covariance."""

    name: ClassVar[str] = "filter"
    OPTIONS: ClassVar[dict[str, Option]] = {}
    uses_rng: ClassVar[bool] = False

    def __init__(self, model: StateSpaceModel, gate: bool = False, gate_threshold: float | None = None,
                 gate_probability: float | None = None, **options):
        if not isinstance(model, StateSpaceModel):
            raise TypeError(f"model: expected a paperkit StateSpaceModel, got {type(model).__name__}")
        if not isinstance(gate, (bool, np.bool_)):
            raise ValueError(f"gate={gate!r} is not allowed: expected True or False")
        unknown = sorted(set(options) - set(self.OPTIONS))
        if unknown:
            allowed = ", ".join(sorted(self.OPTIONS)) or "none"
            raise ValueError(f"{self.name}: unknown option {unknown[0]!r}; allowed options: {allowed}, "
                             "gate, gate_threshold, gate_probability")
        self.options = {}
        for key, opt in self.OPTIONS.items():
            value = options.get(key, opt.default)
            try:
                ok = bool(opt.check(value))
            except Exception:
                ok = False
            if not ok:
                raise ValueError(f"{self.name}: option {key}={value!r} is not allowed: expected {opt.allowed}")
            self.options[key] = value
        self.model = model
        self.gate = bool(gate)
        self.threshold = gating.gate_threshold(model.p, gate_probability, gate_threshold) if (
            gate or gate_threshold is not None or gate_probability is not None) else None
        self._configure()

    # ---- to implement ------------------------------------------------------------------------
    def _configure(self) -> None:
        """Precompute what the options determine (weights, factors)."""

    def initialize(self, x0: np.ndarray, rng=None):
        raise NotImplementedError

    def predict(self, state, u: np.ndarray):
        raise NotImplementedError

    def moments(self, state):
        raise NotImplementedError

    def correct(self, state, y: np.ndarray, nu, aux, accept: np.ndarray):
        raise NotImplementedError

    def mean(self, state) -> np.ndarray:
        raise NotImplementedError

    def covariance(self, state) -> np.ndarray:
        raise NotImplementedError

    def predict_mean_ahead(self, state, inputs: list[np.ndarray]):
        """Means after iterating the time update with each input in turn (the h-step predictor).

        The default iterates the full time update; a filter whose mean prediction does not depend
        on its covariance may override this with a cheaper, equal computation.
        """
        out = []
        for u in inputs:
            state = self.predict(state, u)
            out.append(self.mean(state))
        return out

    def innovation_distance(self, nu: np.ndarray, S: np.ndarray, aux) -> np.ndarray:
        """νᵀ S⁻¹ ν (the NIS and the IF's d_M); a filter that already holds S⁻¹ may override this."""
        return gating.mahalanobis_sq(nu, S)

    def wants_moments(self) -> bool:
        """Whether moments() is needed when there is no gate (Gaussian filters: always)."""
        return True

    #: How run() may compute the h-step predictions after the loop, vectorized over time: None
    #: (per step, the default), "mean" (the predicted mean depends on the filtered mean alone) or
    #: "moments" (on the filtered mean and covariance). Then :meth:`ahead_state` must be given.
    ahead_from: ClassVar[str | None] = None

    def ahead_state(self, x: np.ndarray, P: np.ndarray | None):
        """A state with batch (R, k) equal, for predict_mean_ahead, to the filtered states with means
        x (R, k, n) and covariances P (R, k, n, n) (None when ``ahead_from == "mean"``)."""
        raise NotImplementedError

    # ---- the shared loop ------------------------------------------------------------------------
    def _check_inputs(self, y, u, horizons):
        y = np.asarray(y, dtype=float)
        if y.ndim == 2:
            y = y[None]
        if y.ndim != 3 or y.shape[-1] != self.model.p:
            raise ValueError(f"y: expected shape (runs, steps, {self.model.p}), got {np.shape(y)}")
        R, K = y.shape[:2]
        if K < 2:
            raise ValueError(f"y: need at least 2 steps, got {K}")
        u = np.asarray(u, dtype=float)
        if u.ndim == 2:
            u = np.broadcast_to(u, (R,) + u.shape)
        if u.ndim != 3 or u.shape[:2] != (R, K):
            raise ValueError(f"u: expected shape ({K}, m) or ({R}, {K}, m), got {np.shape(u)}")
        horizons = tuple(sorted({int(h) for h in horizons}))
        if any(h < 1 or h >= K for h in horizons):
            raise ValueError(f"horizons={horizons}: each must be an integer in [1, {K - 1}]")
        if not np.all(np.isfinite(y[:, 0])):
            raise ValueError("y: the first measurement initializes the filter and must not be NaN")
        return y, u, horizons

    def run(self, y, u, horizons=(1, 4, 8), rng=None, x0=None, store_covariance=True) -> FilterResult:
        """Filter the measurements y (R, K, p) with inputs u (K, m) or (R, K, m).

        ``rng``: a :class:`paperkit.rng.BatchRNG` (or a seed) for filters that sample.
        ``x0``: initial estimates (R, n); by default the model's x0 from the first measurement.
        ``store_covariance``: record P (R, K, n, n) at every step (default); ``False`` skips it for
        callers that only need the estimates and predictions, and then ``FilterResult.P`` is None.
        """
        y, u, horizons = self._check_inputs(y, u, horizons)
        R, K, p = y.shape
        n = self.model.n
        if self.uses_rng:
            rng = _as_batch_rng(rng, R)
        t0 = time.perf_counter()
        x0 = self.model.x0(y[:, 0]) if x0 is None else np.broadcast_to(np.asarray(x0, float), (R, n))
        state = self.initialize(np.array(x0, dtype=float), rng)
        H = max(horizons) if horizons else 0
        # predictions after the loop, vectorized over time, when the filtered state can be rebuilt
        later = bool(H) and self.ahead_from is not None
        keep_P = store_covariance or (later and self.ahead_from == "moments")
        xs = np.empty((R, K, n))          # every step is written below
        Ps = np.empty((R, K, n, n)) if keep_P else None
        pred = {h: np.empty((R, K, n)) for h in horizons}
        for h in horizons:
            pred[h][:, K - h:] = np.nan      # x_(k+h)|k past the end of the data
        have_all = np.isfinite(y).all(axis=-1)             # (R, K): the measurement exists
        complete = have_all.all(axis=0).tolist()           # step k: every run has its measurement
        missing = ~have_all
        rejected = np.zeros((R, K), bool)
        nis = np.full((R, K), np.nan)
        gate_on = self.gate
        tau = self.threshold
        angles = tuple(self.model.obs_angles)
        need_moments = gate_on or self.wants_moments()
        every = np.ones(R, bool)
        every.flags.writeable = False

        def record(k, st):
            xs[:, k] = self.mean(st)
            if keep_P:
                Ps[:, k] = self.covariance(st)
            if H and not later:
                ahead = self.predict_mean_ahead(st, [u[:, j] for j in range(k, min(k + H, K - 1))])
                for h in horizons:
                    if h <= len(ahead):
                        pred[h][:, k] = ahead[h - 1]

        record(0, state)
        for k in range(1, K):
            state = self.predict(state, u[:, k - 1])
            yk = y[:, k]
            have = None if complete[k] else have_all[:, k]      # None: all runs measured
            if need_moments:
                y_hat, S, aux = self.moments(state)
                if have is not None:
                    yk = np.where(have[:, None], yk, y_hat)
                nu = yk - y_hat
                for i in angles:
                    c = nu[:, i]
                    if not (-np.pi < c.min() and c.max() <= np.pi):    # False with NaN too
                        nu[:, i] = _wrap(c)
                d2 = self.innovation_distance(nu, S, aux)
                if have is None:
                    nis[:, k] = d2
                    accept = d2 <= tau if gate_on else every
                else:
                    nis[:, k] = np.where(have, d2, np.nan)
                    accept = have & (d2 <= tau) if gate_on else have
            else:
                aux = nu = None
                if have is None:
                    accept = every
                else:
                    yk = np.where(have[:, None], yk, 0.0)
                    accept = have
            if gate_on:
                rejected[:, k] = ~accept if have is None else have & ~accept
            state = self.correct(state, yk, nu, aux, accept)
            record(k, state)
        if later:
            self._predict_all_ahead(xs, Ps, u, horizons, pred)
        elapsed = time.perf_counter() - t0
        return FilterResult(name=self.name, gate=gate_on, threshold=tau, x=xs,
                            P=Ps if store_covariance else None, pred=pred,
                            rejected=rejected, missing=missing, nis=nis,
                            resets=np.asarray(getattr(state, "resets", np.zeros(R, int))).copy(),
                            elapsed=elapsed, options=dict(self.options))

    def _predict_all_ahead(self, xs, Ps, u, horizons, pred):
        """x̂_(k+h)|k for every k at once: predict_mean_ahead on the rebuilt states of a block of steps.

        Step k uses the inputs u_k … u_(k+h−1); past the data (k + j > K − 2) the last input is
        repeated, and those predictions, which lie past the end, are not kept.
        """
        R, K, _ = xs.shape
        H = max(horizons)
        block = max(1, _AHEAD_BLOCK // R)            # bounds the memory of the batched states
        for k0 in range(0, K - 1, block):
            k1 = min(k0 + block, K - 1)
            steps = np.arange(k0, k1)
            st = self.ahead_state(xs[:, k0:k1], None if Ps is None else Ps[:, k0:k1])
            ahead = self.predict_mean_ahead(st, [u[:, np.minimum(steps + j, K - 2)] for j in range(H)])
            for h in horizons:
                m = min(k1, K - h) - k0
                if m > 0:
                    pred[h][:, k0:k0 + m] = ahead[h - 1][:, :m]


_AHEAD_BLOCK = 1024     # runs × steps per block of the vectorized predictions (cache-sized)


def _wrap(a):
    """linalg.wrap_angle for a float array (the same values) with fewer calls, for the hot loop."""
    r = np.remainder(a + np.pi, _TWO_PI) - np.pi             # in [−π, π)
    if not r.min() > -np.pi:                                 # (True with NaN too)
        r = np.where(r <= -np.pi, r + _TWO_PI, r)             # −π ↦ π
    return np.where(np.abs(a) < np.pi, a, r)                   # |a| = π gives ±π ↦ π, as wrap_angle


_TWO_PI = 2.0 * np.pi


def _as_batch_rng(rng, R):
    from ..rng import BatchRNG, spawn_streams
    if isinstance(rng, BatchRNG):
        if rng.runs != R:
            raise ValueError(f"rng: has {rng.runs} streams for {R} runs")
        return rng
    seed = 0 if rng is None else rng
    return BatchRNG([spawn_streams(seed, 1, r) for r in range(R)])
