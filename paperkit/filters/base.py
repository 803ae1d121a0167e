r"""The filter contract (:class:`Filter`), its options (:class:`Option`), the result
(:class:`FilterResult`) and the shared run loop (:meth:`Filter.run`).

Every filter of the paper, Gaussian or particle, is a subclass of :class:`Filter` that implements four
steps on a batch of R runs; its docstring is the contract a new filter fulfils. :meth:`Filter.run`
does the rest: the time loop, the Improbability Filter, missing measurements, and the h-frame
predictions (§5).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

from ..model import StateSpaceModel
from ..validation import array_shape, check_bool, check_horizons, check_seed, fail, finite, is_int, is_real, real_array
from . import gating, threads
from .linalg import wrap_angle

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
    reacquired: np.ndarray | None = None   # (R,) re-initializations after a lock-out (reacquire_after)
    thresholds: np.ndarray | None = None   # (R, K) the τ of each frame (gate_threshold='auto'; else None)

    @property
    def runs(self) -> int:
        return self.x.shape[0]

    @property
    def lockouts(self) -> np.ndarray:
        """(R,) bool: runs whose gate rejected more than half of their measured frames (a gate
        locked onto a wrong estimate rejects the measurements that would correct it)."""
        measured = (~self.missing[:, 1:]).sum(axis=1)
        return self.rejected[:, 1:].sum(axis=1) > 0.5 * np.maximum(measured, 1)


def options_doc(cls) -> str:
    """The NumPy-style "Options" section of a filter class: each option, its default, what is allowed
    and its doc, then the gate options every filter takes."""
    lines = ["Options", "-------"]
    for key, opt in cls.OPTIONS.items():
        lines.append(f"{key} : {opt.allowed}, default {opt.default!r}")
        if opt.doc:
            lines.append(f"    {opt.doc}")
    for key, doc in Filter.GATE_OPTIONS.items():
        lines.append(f"{key}")
        lines.append(f"    {doc}")
    return "\n".join("    " + ln if ln else ln for ln in lines)


class Filter:
    """Base class of every filter: the contract a subclass fulfils, and the shared run loop.

    A filter works on a *state* object that holds a batch of R independent runs (batch axes lead:
    means (R, n), covariances (R, n, n), particles (R, N, n)). :meth:`run` drives it; a subclass
    implements the steps below and never loops over runs.

    **Facts** (class attributes; the registry :data:`paperkit.filters.REGISTRY` and everything
    derived from it read them, nothing else lists them):

    ``name``
        the registry key ("srukf").
    ``label``
        the paper's label ("SR-UKF").
    ``family``
        ``"gaussian"`` (moments of a Gaussian) or ``"particle"`` (a weighted sample).
    ``stream``
        a fixed id of the filter's own random stream: the study seeds filter ``F`` on run ``r``
        of trajectory ``t`` with ``SeedSequence(seed, spawn_key=(1, F.stream, t, r))``, so adding,
        removing or reordering filters never changes another filter's numbers. Unique in the
        registry.
    ``paper_gate``
        whether the paper also ran the filter with the Improbability Filter (False: the PF).
    ``study_options``
        the options that the study sets from its settings: option name -> field of
        :class:`paperkit.study.Settings` (the PF: ``{"particles": "particles"}``).
    ``cost``
        a relative cost hint (the EKF is 1) that orders the study's work, slowest first.
    ``OPTIONS``
        the keyword options, name -> :class:`Option` (default, check, what is allowed, doc).
    ``uses_rng``
        True if the filter samples: :meth:`run` then hands it a :class:`paperkit.rng.BatchRNG`.

    **The four steps** (each returns a new state and never mutates its argument, so a state can be
    forked for the h-frame predictions):

    1. ``initialize(x0, rng)`` — the state at k = 0 from the initial estimates x0 (R, n) and the
       model's P0; ``rng`` is the BatchRNG (None unless ``uses_rng``).
    2. ``predict(state, u)`` — the time update with the known input u (R, m).
    3. ``moments(state)`` — the predictive measurement distribution ``(y_hat (R, p), S (R, p, p),
       aux)``, S the innovation covariance *including R*; ``aux`` is whatever the correction needs
       again (gains, cross-covariances). The IF and the NIS use ``y_hat`` and ``S``.
    4. ``correct(state, y, nu, aux, accept)`` — the measurement update with y (R, p) and its wrapped
       innovation ν = y − ŷ (R, p), for the runs where ``accept`` (R,) is True; the other runs keep
       the predicted state. Where a run has no measurement, y holds a finite placeholder. ``nu`` and
       ``aux`` are None when :meth:`wants_moments` is False and there is no gate.

    and the read-outs ``mean(state)`` (R, n) and ``covariance(state)`` (R, n, n).

    **Optional hooks** (defaults are correct for any filter; override them to be faster):

    * :meth:`predict_mean_ahead` — the means of iterating ``predict`` with a list of inputs (the
      h-frame predictor, §5).
    * :attr:`ahead_from` and :meth:`ahead_state` — let :meth:`run` compute every h-frame prediction
      after the loop, vectorized over time, from the filtered means (``"mean"``) or means and
      covariances (``"moments"``).
    * :meth:`innovation_distance` — νᵀ S⁻¹ ν, for a filter that already holds S⁻¹.
    * :meth:`wants_moments` — whether ``moments`` is needed when there is no gate.

    A filter that resets a non-positive-definite covariance counts it in ``state.resets`` (R,).

    **The loop** (:meth:`run`), for k = 1 … K−1: ``predict``; ``moments``; the gate
    d² = νᵀS⁻¹ν ≤ τ (eq. IF; a NaN measurement means predict only); ``correct``; the predictions
    x̂_(k+h)|k by iterating the time update with the known inputs.
    """

    name: ClassVar[str] = "filter"
    label: ClassVar[str] = "Filter"
    family: ClassVar[str] = "gaussian"
    stream: ClassVar[int | None] = None
    paper_gate: ClassVar[bool] = True
    study_options: ClassVar[dict[str, str]] = {}
    cost: ClassVar[float] = 1.0
    OPTIONS: ClassVar[dict[str, Option]] = {}
    uses_rng: ClassVar[bool] = False

    FAMILIES: ClassVar[tuple[str, ...]] = ("gaussian", "particle")
    GATE_OPTIONS: ClassVar[dict[str, str]] = {
        "gate": "True: the Improbability Filter (a Mahalanobis gate on the innovation); default False",
        "gate_threshold": "τ on d² = νᵀS⁻¹ν, a number > 0, or 'auto' (with gate=True only; 'auto': each run learns "
                          "its τ online from its own d² by a χ²_p / broad-component mixture, rejecting where the "
                          "outlier posterior exceeds 1/2; runs on NumPy; FilterResult.thresholds holds each frame's "
                          "τ); default: the χ²_p quantile of gate_probability",
        "gate_probability": "the χ²_p probability that sets τ, in (0, 1) (with gate=True only); default 0.999 "
                            "(τ = 16.27 for p = 3)",
        "backend": "'auto' (compiled where a kernel exists for the model and options, else NumPy), "
                   "'numba' or 'numpy'; default 'auto'",
        "reacquire_after": "None (the paper's IF) or n >= 1: after n consecutive rejected measurements, restart "
                           "that run from the current measurement with P0 (counted in FilterResult.reacquired)",
        "robust_update": "None (the Kalman update), 'huber' (R/w with Huber's weight on the Mahalanobis distance) "
                         "or 'student-t' (R/w from the variational Student-t update); Gaussian filters only, runs on "
                         "NumPy; combines with the gate (applied to the measurements it accepts)",
        "robust_dof": "ν > 0, the Student-t degrees of freedom of robust_update='student-t'; default 4",
    }

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.OPTIONS and "__doc__" in cls.__dict__ and cls.__doc__ and "Options\n    -------" not in cls.__doc__:
            cls.__doc__ = cls.__doc__.rstrip() + "\n\n" + options_doc(cls)

    def __init__(self, model: StateSpaceModel, gate: bool = False, gate_threshold: float | None = None,
                 gate_probability: float | None = None, backend: str = "auto", reacquire_after: int | None = None,
                 robust_update: str | None = None, robust_dof: float | None = None, **options):
        if not isinstance(model, StateSpaceModel):
            raise TypeError(f"model: expected a paperkit StateSpaceModel, got {type(model).__name__}")
        check_bool("gate", gate)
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
        if not gate:       # τ belongs to the gate: a τ without it would be reported but never used
            for key, value in (("gate_threshold", gate_threshold), ("gate_probability", gate_probability)):
                if value is not None:
                    fail(key, value, "None when gate=False (τ is the gate's threshold; pass gate=True)")
        # the gate's τ is checked in gating.gate_threshold alone (the one place its allowed values live)
        self.threshold = gating.gate_threshold(model.p, gate_probability, gate_threshold) if gate else None
        self.reacquire_after = self.check_reacquire(reacquire_after, gate)
        self.auto_gate = isinstance(self.threshold, str)     # 'auto' (gate=True was checked above)
        self._check_robust(robust_update, robust_dof)
        self._configure()
        from . import compiled
        reason = (self.compiled_unavailable() if self.reacquire_after is None else "reacquire_after runs on NumPy")
        if reason is None and self.auto_gate:
            reason = "gate_threshold='auto' runs on NumPy"
        if reason is None and self.robust_update is not None:
            reason = "robust_update runs on NumPy"
        self.backend = compiled.resolve_backend(self, backend, reason)

    @classmethod
    def check_reacquire(cls, reacquire_after, gate: bool) -> int | None:
        """``reacquire_after`` checked (None, or an integer >= 1 with the gate) and as an int."""
        if reacquire_after is not None and not (is_int(reacquire_after) and gate):
            raise ValueError(f"{cls.name}: reacquire_after={reacquire_after!r} is not allowed: expected None or an "
                             "integer >= 1, with gate=True (it undoes a lock-out of the gate)")
        return None if reacquire_after is None else int(reacquire_after)

    def _check_robust(self, robust_update, robust_dof):
        if not (robust_update is None or (isinstance(robust_update, str) and robust_update in gating.ROBUST_UPDATES)):
            raise ValueError(f"{self.name}: robust_update={robust_update!r} is not allowed: expected None, 'huber' "
                             "or 'student-t'")
        if robust_update is not None and self.family != "gaussian":
            raise ValueError(f"{self.name}: robust_update={robust_update!r} is not allowed: expected None for a "
                             f"{self.family} filter (the robust update scales R in a Gaussian update)")
        if robust_dof is not None and (robust_update != "student-t" or not (is_real(robust_dof) and robust_dof > 0)):
            raise ValueError(f"{self.name}: robust_dof={robust_dof!r} is not allowed: expected None or a number > 0, "
                             "with robust_update='student-t'")
        self.robust_update = robust_update
        self.robust_dof = float(gating.STUDENT_DOF if robust_dof is None else robust_dof)

    def new_gate_state(self, runs: int):
        """The per-run state of the automatic gate (:class:`~paperkit.filters.gating.AutoGate`) for
        :meth:`advance`; None for a fixed τ."""
        return gating.AutoGate(runs, self.model.p) if self.auto_gate else None

    def compiled_unavailable(self) -> str | None:
        """Why this filter, with its model and options, cannot run compiled (None: it can, through
        :meth:`_run_compiled`). The default: it has no compiled kernel."""
        return f"{self.name} has no compiled kernel"

    def _run_compiled(self, y, u, horizons, x0, rng, store_covariance):
        """The whole run in compiled code: ``(x, P or None, pred {h: array}, rejected, nis, resets)``."""
        raise self._missing("_run_compiled")

    # ---- to implement ------------------------------------------------------------------------
    def _missing(self, what: str):
        return NotImplementedError(f"{type(self).__name__} does not implement {what}(), which the Filter "
                                   "contract requires (see help(paperkit.filters.Filter))")

    def _configure(self) -> None:
        """Precompute what the options determine (weights, factors); called at the end of __init__."""

    def initialize(self, x0: np.ndarray, rng=None):
        """Step 1: the state of R runs at k = 0 from x0 (R, n) and the model's P0."""
        raise self._missing("initialize")

    def predict(self, state, u: np.ndarray):
        """Step 2: the time update with the input u (R, m); returns a new state."""
        raise self._missing("predict")

    def moments(self, state):
        """Step 3: ``(y_hat (R, p), S (R, p, p) including R, aux)`` of the predicted state."""
        raise self._missing("moments")

    def correct(self, state, y: np.ndarray, nu, aux, accept: np.ndarray):
        """Step 4: the measurement update of the runs where ``accept`` (R,) is True; returns a new state."""
        raise self._missing("correct")

    def mean(self, state) -> np.ndarray:
        """The estimate (R, n) of a state."""
        raise self._missing("mean")

    def covariance(self, state) -> np.ndarray:
        """The covariance (R, n, n) of a state."""
        raise self._missing("covariance")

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

    def _f_iterated(self, x: np.ndarray, inputs: list[np.ndarray]):
        """The means x pushed through the noise-free f with each input in turn: predict_mean_ahead
        for a filter whose predicted mean is f of its mean (the EKF, DD1). On the compiled backend
        one call of :func:`.compiled.f_iterated` (a tracker's frame), the same numbers to rounding."""
        if self.backend == "numba" and inputs:
            from . import compiled
            n, m = self.model.n, self.model.m
            X = np.array(x, dtype=float).reshape(-1, n)
            U = compiled.stack_inputs(inputs, x.shape[:-1], m)
            out = np.empty((len(inputs),) + X.shape)
            compiled.f_iterated(X, U.reshape(len(inputs), -1, m), self._params(), out)
            return list(out.reshape((len(inputs),) + x.shape))
        out = []
        for u in inputs:
            x = self.model.f(x, u)
            out.append(x)
        return out

    def _params(self) -> np.ndarray:
        """The model's parameters as the compiled kernels read them (kept from the first call)."""
        if getattr(self, "_kernel_params", None) is None:
            from . import compiled
            self._kernel_params = compiled.model_params(self.model)
        return self._kernel_params

    def innovation_distance(self, nu: np.ndarray, S: np.ndarray, aux) -> np.ndarray:
        """νᵀ S⁻¹ ν (R,) (the NIS and the IF's d_M); a filter that already holds S⁻¹ may override this."""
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
        raise self._missing("ahead_state")

    # ---- the shared loop ------------------------------------------------------------------------
    def _check_inputs(self, y, u, horizons, x0=None):
        """y (R, K, p), u (R, K, m), the horizons and x0 (R, n) or None, checked before any computation:
        a TypeError or ValueError names the argument, the value (or the first bad entry and its index)
        and what is allowed."""
        p, m, n = self.model.p, self.model.m, self.model.n
        y = array_shape("y", real_array("y", y), ("steps", p), ("runs", "steps", p))
        if y.ndim == 2:
            y = y[None]
        R, K = y.shape[:2]
        if R < 1:
            raise ValueError(f"y: expected at least one run, got shape {y.shape}")
        if K < 2:
            raise ValueError(f"y: need at least 2 steps, got {K}")
        finite("y", y, allow_nan=True, what="NaN marks a missing measurement")
        first = np.isfinite(y[:, 0])
        if not first.all():
            r, i = np.argwhere(~first)[0]
            raise ValueError("y: the first measurement initializes the filter and must not be NaN (missing), "
                             f"got {y[r, 0, i]} at index ({r}, 0, {i})")
        u = array_shape("u", real_array("u", u), (K, m), (R, K, m))       # m None: not declared, any
        finite("u", u)
        if u.ndim == 2:
            u = np.broadcast_to(u, (R,) + u.shape)
        horizons = check_horizons(horizons, K)
        if x0 is not None:
            x0 = finite("x0", array_shape("x0", real_array("x0", x0), (n,), (R, n)))
            x0 = np.broadcast_to(x0, (R, n))
        return y, u, horizons, x0

    def advance(self, state, y, u, have=None, gate_state=None):
        """One frame of the loop: the time update with the input u (R, m) (or (m,), the same for every
        run), the gate and the measurement update with y (R, p), R the state's runs (ValueError
        otherwise, before the frame). ``have`` (R,) marks the runs that have a measurement (None: all; the
        others only predict, and their rows of y are ignored); a run it marks must have a finite row of
        y (ValueError otherwise, before the frame). Returns ``(state, accept (R,),
        d2 (R,) or None)``: which measurements were used, and νᵀS⁻¹ν (None when the filter needed no
        moments); d2 of a run without a measurement is meaningless. ``gate_state``: the
        :meth:`new_gate_state` of the runs, required with ``gate_threshold='auto'`` (it decides with the
        current τ, then learns from this frame's d2)."""
        if self.auto_gate and gate_state is None:
            raise ValueError(f"{self.name}: gate_state is required with gate_threshold='auto': expected "
                             "flt.new_gate_state(runs), kept from frame to frame")
        y, u = self._check_frame(state, y, u)
        return self._advance(state, y, u, check_have(y, have), gate_state)

    def _check_frame(self, state, y, u):
        """:meth:`advance`'s y (R, p) and u (R, m) or (m,) (broadcast to (R, m)), R the runs of the state
        (its ``resets`` (R,)); the compiled frames index them per run, unchecked."""
        p, m = self.model.p, self.model.m
        resets = getattr(state, "resets", None)
        R = resets.shape[0] if isinstance(resets, np.ndarray) and resets.ndim == 1 else "runs"
        if (type(y) is np.ndarray and type(u) is np.ndarray and y.dtype == u.dtype == np.float64
                and y.shape == (R, p) and u.shape == (R, m) and np.isfinite(u).all()):
            return y, u                          # a tracker's frame, checked there already: the short way
        y = array_shape("y", real_array("y", y), (R, p))
        u = finite("u", array_shape("u", real_array("u", u), (m,), (y.shape[0], m)))
        if u.ndim == 1:
            u = np.broadcast_to(u, (y.shape[0],) + u.shape)
        return y, u

    def _advance(self, state, y, u, have, gate_state):
        """:meth:`advance` on checked arguments (``run()`` builds ``have`` from y's finite rows itself)."""
        state = self.predict(state, u)
        gate_on, R = self.gate, y.shape[0]
        if gate_on or self.wants_moments():
            y_hat, S, aux = self.moments(state)
            if have is not None:
                y = np.where(have[:, None], y, y_hat)
            nu = y - y_hat
            for i in self.model.obs_angles:
                c = nu[:, i]
                if not (-np.pi < c.min() and c.max() <= np.pi):    # False with NaN too
                    nu[:, i] = wrap_angle(c)
            d2 = self.innovation_distance(nu, S, aux)
            tau = gate_state.threshold() if self.auto_gate else self.threshold
            if have is None:
                accept = d2 <= tau if gate_on else _every(R)
            else:
                accept = have & (d2 <= tau) if gate_on else have
            if self.auto_gate:
                gate_state.observe(d2, have)
            if self.robust_update is not None:
                return self._robust_correct(state, y, nu, aux, d2, accept), accept, d2
        else:
            aux = nu = d2 = None
            if have is None:
                accept = _every(R)
            else:
                y = np.where(have[:, None], y, 0.0)
                accept = have
        return self.correct(state, y, nu, aux, accept), accept, d2

    def _robust_correct(self, state, y, nu, aux, d2, accept):
        """The measurement update with R/w (eqs. HUB, STU of :mod:`~paperkit.filters.gating`); w = 1
        leaves the filter's own update (``aux``) untouched."""
        m = self.model
        if self.robust_update == "huber":
            w = gating.robust_weight(d2, m.p)
            if (w < 1.0).any():
                aux = self.moments(state, r_scale=1.0 / w)[2]
            return self.correct(state, y, nu, aux, accept)
        H, R_inv = m.H, np.linalg.inv(m.R)
        w_aux = aux
        for _ in range(gating.STUDENT_ITERATIONS):
            post = self.correct(state, y, nu, w_aux, accept)
            e = y - self.mean(post) @ H.T
            for i in m.obs_angles:
                e[:, i] = wrap_angle(e[:, i])
            w = gating.student_weight(e, H @ self.covariance(post) @ H.T, R_inv, self.robust_dof)
            w_aux = self.moments(state, r_scale=1.0 / w)[2]
        return self.correct(state, y, nu, w_aux, accept)

    def reinitialize(self, state, runs: np.ndarray, y: np.ndarray, rng=None):
        """The state with the runs ``runs`` (R,) bool restarted from their measurements y (R, p), as
        ``initialize`` starts a run (x0 from y, P0), in place; their reset counts are kept. Works
        for any state that is a dataclass whose per-run arrays lead with the runs axis."""
        idx = np.flatnonzero(runs)
        sub = rng.subset(idx) if (self.uses_rng and rng is not None) else None
        fresh = self.initialize(self.model.x0(y[idx]), sub)
        for f in fields(state):
            a, b = getattr(state, f.name), getattr(fresh, f.name)
            if f.name == "resets" or not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
                continue
            if a.ndim and a.shape[0] == runs.shape[0] and b.shape[0] == idx.size:
                if not a.flags.writeable:
                    a = a.copy()
                    setattr(state, f.name, a)
                a[idx] = b
        return state

    def _reacquire(self, state, y, have, accept, streak, reacquired, rng, n=None):
        """reacquire_after: count consecutive rejections per run (a missing frame neither breaks nor
        extends a streak) and restart the runs that reach n (default ``reacquire_after``) from this
        frame's measurement."""
        measured = np.ones(streak.shape, bool) if have is None else have
        streak[:] = np.where(measured & ~accept, streak + 1, np.where(measured, 0, streak))
        hit = streak >= (self.reacquire_after if n is None else n)
        if hit.any():
            state = self.reinitialize(state, hit, y, rng)
            streak[hit] = 0
            reacquired += hit
        return state

    def run(self, y, u, horizons=(1, 4, 8), rng=None, x0=None, store_covariance=True,
            ahead_inputs: str = "known") -> FilterResult:
        """Filter the measurements y (R, K, p) with inputs u (K, m) or (R, K, m).

        ``rng``: a :class:`paperkit.rng.BatchRNG` (or a seed) for filters that sample.
        ``x0``: initial estimates (R, n); by default the model's x0 from the first measurement.
        ``store_covariance``: record P (R, K, n, n) at every step (default); ``False`` skips it for
        callers that only need the estimates and predictions, and then ``FilterResult.P`` is None.
        ``ahead_inputs``: the inputs of the h-frame predictions from frame k: ``"known"`` (default,
        u_k … u_(k+h−1), as the paper's simulation knows them), ``"hold"`` (the last applied input
        u_(k−1) held; zero at k = 0) or ``"zero"``.

        A compiled run of several runs splits them into blocks, one per thread
        (:func:`paperkit.filters.threads.threads`: every core unless set); the numbers do not depend
        on it.
        """
        if not (isinstance(ahead_inputs, str) and ahead_inputs in ("known", "hold", "zero")):
            fail("ahead_inputs", ahead_inputs, "'known', 'hold' or 'zero'")
        check_bool("store_covariance", store_covariance)
        y, u, horizons, x0 = self._check_inputs(y, u, horizons, x0)
        R, K, p = y.shape
        n = self.model.n
        if self.uses_rng:
            rng = _as_batch_rng(rng, R)
        t0 = time.perf_counter()
        x0 = self.model.x0(y[:, 0]) if x0 is None else x0
        if self.backend == "numba" and ahead_inputs == "known":
            # writeable C arrays: numba types a read-only array (u broadcast for R = 1) or a strided one
            # apart, and compiles (and caches) the kernel once more for each
            y, u = (np.require(a, float, ("C", "W")) for a in (y, u))
            x0 = np.array(x0, dtype=float)
            # the runs in blocks, one per thread (threads.threads(): every core, one in an engine task)
            xs, Ps, pred, rejected, nis, resets = threads.run_in_threads(
                lambda a, b, rng_ab: self._run_compiled(y[a:b], u[a:b], horizons, x0[a:b], rng_ab, store_covariance),
                R, rng if self.uses_rng else None)
            return FilterResult(name=self.name, gate=self.gate, threshold=self.threshold, x=xs, P=Ps, pred=pred,
                                rejected=rejected, missing=~np.isfinite(y).all(axis=-1), nis=nis,
                                resets=resets, elapsed=time.perf_counter() - t0, options=dict(self.options),
                                reacquired=np.zeros(R, int))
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

        def record(k, st):
            xs[:, k] = self.mean(st)
            if keep_P:
                Ps[:, k] = self.covariance(st)
            if H and not later:
                ahead = self.predict_mean_ahead(st, [_ahead_u(u, k, j, ahead_inputs) for j in range(min(H, K - 1 - k))])
                for h in horizons:
                    if h <= len(ahead):
                        pred[h][:, k] = ahead[h - 1]

        streak, reacquired = np.zeros(R, int), np.zeros(R, int)
        gate_state = self.new_gate_state(R)
        thresholds = np.full((R, K), np.nan) if self.auto_gate else None
        record(0, state)
        for k in range(1, K):
            have = None if complete[k] else have_all[:, k]      # None: all runs measured
            if thresholds is not None:
                thresholds[:, k] = gate_state.threshold()
            state, accept, d2 = self._advance(state, y[:, k], u[:, k - 1], have, gate_state)
            if self.reacquire_after is not None:
                state = self._reacquire(state, y[:, k], have, accept, streak, reacquired, rng)
            if d2 is not None:
                nis[:, k] = d2 if have is None else np.where(have, d2, np.nan)
            if gate_on:
                rejected[:, k] = ~accept if have is None else have & ~accept
            record(k, state)
        if later:
            self._predict_all_ahead(xs, Ps, u, horizons, pred, ahead_inputs)
        elapsed = time.perf_counter() - t0
        return FilterResult(name=self.name, gate=gate_on, threshold=None if self.auto_gate else tau, x=xs,
                            P=Ps if store_covariance else None, pred=pred,
                            rejected=rejected, missing=missing, nis=nis,
                            resets=np.asarray(getattr(state, "resets", np.zeros(R, int))).copy(),
                            elapsed=elapsed, options=dict(self.options), reacquired=reacquired,
                            thresholds=thresholds)

    def _predict_all_ahead(self, xs, Ps, u, horizons, pred, ahead_inputs="known"):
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
            ahead = self.predict_mean_ahead(st, [_ahead_u(u, steps, j, ahead_inputs) for j in range(H)])
            for h in horizons:
                m = min(k1, K - h) - k0
                if m > 0:
                    pred[h][:, k0:k0 + m] = ahead[h - 1][:, :m]


def _ahead_u(u, k, j, mode):
    """The input of step j of the predictions from frame(s) k (an int or an array of frames): u_(k+j)
    ('known'; past the data the last input repeats, for predictions that are not kept), u_(k−1)
    ('hold'; zero at k = 0) or zero."""
    K = u.shape[1]
    if mode == "known":
        return u[:, np.minimum(k + j, K - 2)] if isinstance(k, np.ndarray) else u[:, min(k + j, K - 2)]
    if mode == "zero":
        return np.zeros(u.shape[:1] + np.shape(k) + u.shape[2:])
    prev = u[:, np.maximum(k - 1, 0)] if isinstance(k, np.ndarray) else u[:, max(k - 1, 0)]
    return np.where(np.reshape(k, (1,) + np.shape(k) + (1,)) > 0, prev, 0.0)


def check_have(y, have):
    """:meth:`Filter.advance`'s ``have``, checked against the frame's y (R, p): None (every run has a
    measurement) or a boolean array (R,); the rows of y of the runs it marks must be finite. ValueError
    otherwise, before the frame changes anything."""
    h = None
    if have is not None:
        h = np.asarray(have)
        if h.dtype != bool or h.shape != y.shape[:1]:
            fail("have", have, f"None or a boolean array of shape ({y.shape[0]},), one entry per run")
    bad = ~np.isfinite(y).all(axis=-1)
    if h is not None:
        bad &= h
    if bad.any():
        rows = np.flatnonzero(bad)
        said = "have=None says every run has" if h is None else "have marks them as having"
        raise ValueError(f"y: {rows.size} row(s) not finite ({rows[:5].tolist()}{' …' if rows.size > 5 else ''}), "
                         f"but {said} a measurement: pass have, a boolean array (R,) that is False for the "
                         "runs without one")
    return h


def _every(R: int) -> np.ndarray:
    """A read-only all-True mask of R runs (cached: the loop asks for it every step)."""
    m = _EVERY.get(R)
    if m is None:
        m = _EVERY[R] = np.ones(R, bool)
        m.flags.writeable = False
    return m


_EVERY: dict = {}
_AHEAD_BLOCK = 1024     # runs × steps per block of the vectorized predictions (cache-sized)


def _as_batch_rng(rng, R):
    from ..rng import BatchRNG, spawn_streams
    if isinstance(rng, BatchRNG):
        if rng.runs != R:
            raise ValueError(f"rng: has {rng.runs} streams for {R} runs")
        return rng
    seed = 0 if rng is None else check_seed("rng", rng)
    return BatchRNG([spawn_streams(seed, 1, r) for r in range(R)])
