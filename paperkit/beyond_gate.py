r"""Beyond the paper (§6): an automatic gate and a robust update, evaluated against the fixed gates.

The paper leaves open "automatically adjusting the IF parameters so as to maximize the rejection of
false positives". :func:`run_gate_study` runs one filter (the EKF by default; every Gaussian filter
takes the same options) on the study's trajectories under each outlier model of the atlas
(``'uniform'`` court-wide relocations, ``'local'`` jumps of 0.3 m, ``'decoy'`` a team-mate's pose, and
local jumps of only 0.03 m = 6 σ_w, which the gates can confuse with inliers) and each outlier rate, with

* the Improbability Filter at fixed χ²₃ quantiles (the study's is 0.999, τ = 16.27),
* ``gate_threshold="auto"`` (:class:`paperkit.filters.gating.AutoGate`: a per-run online mixture,
  told neither the rate nor the truth),
* the robust updates without any gate (``robust_update="huber"`` and ``"student-t"``),
* no gate at all,

all on the same measurements (common random numbers), and records per configuration the gate's
operating point (outliers rejected, inliers rejected: one point of its ROC), the position RMSE of
the 1-, 4- and 8-frame predictions, and the lock-outs. :meth:`GateStudy.verdicts` compares the
automatic gate with the best fixed quantile at each (model, rate): paired over runs, the automatic
gate *matches* when the 95% interval of its RMSE difference to the best quantile contains zero or
lies below it.

Sizes come from ``study.PROFILES`` (``gate_*`` keys). The fixed gates run compiled where a kernel
exists; the automatic gate and the robust updates run on NumPy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from . import metrics, study
from .filters import make_filter
from .params import NoiseParams, chi2_quantile

__all__ = ["OUTLIER_MODELS", "ROBUST", "Cell", "GateStudy", "fixed_tau", "gate_labels", "gate_settings",
           "paired_ci", "run_cell", "run_gate_study", "run_filters_check", "wilson"]

#: the outlier models of the study: name -> NoiseParams fields. The atlas's three, and local jumps of
#: 0.03 m (6 σ_w): near enough to the truth for the gates to disagree
OUTLIER_MODELS = {
    "uniform": dict(outlier_model="uniform"),
    "local": dict(outlier_model="local"),
    "local 0.03 m": dict(outlier_model="local", outlier_jump=0.03),
    "decoy": dict(outlier_model="decoy"),
}
ROBUST = ("huber", "student-t")
HORIZONS = (1, 4, 8)


def gate_labels(quantiles) -> tuple:
    """The configurations of the study, in order: 'none', each fixed quantile, 'auto', the robust updates."""
    return ("none",) + tuple(float(q) for q in quantiles) + ("auto",) + ROBUST


def _filter_kw(gate) -> dict:
    if gate == "none":
        return {}
    if gate == "auto":
        return dict(gate=True, gate_threshold="auto")
    if gate in ROBUST:
        return dict(robust_update=gate)
    return dict(gate=True, gate_probability=float(gate))


def gate_settings(profile: str, outlier_model: str, rate: float) -> study.Settings:
    """The study's settings of ``profile`` with the gate study's sizes and this outlier model and rate."""
    p = study.PROFILES[profile]
    noise = NoiseParams(**OUTLIER_MODELS[outlier_model], outlier_prob=float(rate))
    return study.settings_for(profile, noise=noise, runs=p["gate_runs"], trajectories=tuple(p["gate_trajectories"]),
                              steps=p["gate_steps"])


def wilson(k, n, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (NaN, NaN when n = 0)."""
    if n == 0:
        return float("nan"), float("nan")
    z = stats.norm.ppf(0.5 + confidence / 2)
    ph = k / n
    centre = (ph + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(ph * (1 - ph) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def paired_ci(a, b, confidence: float = 0.95) -> tuple[float, float]:
    """(mean, half-width) of the Student-t interval of the paired difference a − b over runs."""
    m, h = metrics.mean_ci(np.asarray(a, float) - np.asarray(b, float), confidence)
    return float(m), float(h)


@dataclass
class Cell:
    """One configuration on one (outlier model, rate): counts and per-run errors."""

    model: str
    rate: float
    gate: object                       # 'none', a quantile, 'auto', 'huber' or 'student-t'
    out_rejected: float                # outlier frames the gate rejected (NaN: no gate)
    outliers: int                      # outlier frames (frame 0 excluded)
    in_rejected: float                 # inlier frames the gate rejected (NaN: no gate)
    inliers: int
    pos: dict                          # h -> (runs,) position RMSE of the h-frame predictions
    lockouts: np.ndarray               # (runs,) bool
    tau: np.ndarray | None             # (runs,) final τ of the automatic gate; None otherwise
    backend: str

    @property
    def outliers_rejected(self) -> float:
        return self.out_rejected / self.outliers if self.outliers else float("nan")

    @property
    def inliers_rejected(self) -> float:
        return self.in_rejected / self.inliers if self.inliers else float("nan")

    @property
    def gated(self) -> bool:
        return self.gate != "none" and self.gate not in ROBUST


def run_cell(s: study.Settings, gate, name: str = "ekf", data=None, model_name: str = "") -> Cell:
    """One configuration of filter ``name`` on the data of settings ``s`` (or ``data`` from
    :func:`paperkit.study.stacked_data`)."""
    model, y, u, x_true, outlier = study.stacked_data(s) if data is None else data
    flt = make_filter(name, model, **_filter_kw(gate), **study.filter_options(name, s))
    res = flt.run(y, u, horizons=s.horizons, store_covariance=False)
    out, inl = outlier[:, 1:], ~outlier[:, 1:]
    rej = res.rejected[:, 1:] if flt.gate else np.full(out.shape, np.nan)
    pos = {h: metrics.rmse(res.pred[h], x_true, h)[0] for h in s.horizons}
    return Cell(model=model_name, rate=s.noise.outlier_prob, gate=gate,
                out_rejected=rej[out].sum(), outliers=int(out.sum()),
                in_rejected=rej[inl].sum(), inliers=int(inl.sum()), pos=pos,
                lockouts=np.asarray(res.lockouts if flt.gate else np.zeros(y.shape[0], bool)),
                tau=None if res.thresholds is None else res.thresholds[:, -1].copy(), backend=flt.backend)


@dataclass
class GateStudy:
    """Every cell of the gate study: ``cells[(model, rate, gate)]``."""

    profile: str
    filter: str
    models: tuple
    rates: tuple
    gates: tuple
    cells: dict = field(default_factory=dict)

    @property
    def quantiles(self) -> tuple:
        return tuple(g for g in self.gates if isinstance(g, float))

    def best_fixed(self, model: str, rate: float, h: int = 1):
        """The fixed quantile with the smallest mean position RMSE at horizon h."""
        return min(self.quantiles, key=lambda q: float(np.mean(self.cells[(model, rate, q)].pos[h])))

    def verdict(self, model: str, rate: float, h: int = 1) -> dict:
        """The automatic gate against the best fixed quantile (chosen knowing the results) at (model, rate)."""
        q = self.best_fixed(model, rate, h)
        a, b = self.cells[(model, rate, "auto")], self.cells[(model, rate, q)]
        d, half = paired_ci(a.pos[h], b.pos[h])
        if d - half > 0:
            word = "worse"
        elif d + half < 0:
            word = "better"
        else:
            word = "tie"
        return dict(model=model, rate=rate, h=h, best=q, auto=a, fixed=b, diff=d, half=half, verdict=word,
                    matches=word != "worse")

    def verdicts(self, h: int = 1) -> list[dict]:
        return [self.verdict(m, r, h) for m in self.models for r in self.rates]


def run_gate_study(profile: str = "smoke", name: str = "ekf", models=tuple(OUTLIER_MODELS), rates=None,
                   quantiles=None, progress: bool = False, cache=None, jobs: int | None = None) -> GateStudy:
    """The gate study of ``profile``: every configuration of :func:`gate_labels` on every outlier model
    and rate (sizes from ``study.PROFILES[profile]``, keys ``gate_*``), each (model, rate) a task of the
    study's engine (``jobs`` processes, default one per core), kept in the study's ``cache`` (default
    :func:`paperkit.study.default_cache`); ``progress`` shows the engine's status line."""
    if profile not in study.PROFILES:
        raise ValueError(f"profile={profile!r} is not allowed: expected one of {', '.join(study.PROFILES)}")
    p = study.PROFILES[profile]
    models = tuple(models)
    for m in models:
        if m not in OUTLIER_MODELS:
            raise ValueError(f"models: {m!r} is not allowed: expected outlier models from {tuple(OUTLIER_MODELS)}")
    rates = tuple(float(r) for r in (p["gate_rates"] if rates is None else rates))
    quantiles = tuple(p["gate_fixed_quantiles"] if quantiles is None else quantiles)
    gates = gate_labels(quantiles)
    gs = GateStudy(profile=profile, filter=name, models=models, rates=rates, gates=gates)
    groups = [((m, r), gate_settings(profile, m, r), tuple((name, g) for g in gates), m) for m in models for r in rates]
    for (m, r), cells in _run_groups(groups, f"gate study[{profile}]", progress, cache, jobs).items():
        gs.cells.update({(m, r, g): c for (_, g), c in cells.items()})
    return gs


# ---- the cells on the study's engine and cache ----------------------------------------------------
_SCALARS = ("out_rejected", "outliers", "in_rejected", "inliers", "backend")


def _cells_task(s: study.Settings, configs, model_name: str) -> dict:
    """The cells of ``configs`` ((filter, gate), ...) on the data of ``s``, as arrays (an engine task)."""
    data = study.stacked_data(s)
    out = {}
    for i, (name, gate) in enumerate(configs):
        c = run_cell(s, gate, name, data, model_name)
        out.update({f"{i}|{f}": np.array(getattr(c, f)) for f in _SCALARS})
        out.update({f"{i}|pos_{h}": v for h, v in c.pos.items()})
        out[f"{i}|lockouts"] = c.lockouts
        if c.tau is not None:
            out[f"{i}|tau"] = c.tau
    return out


def _cells_of(data: dict, s: study.Settings, configs, model_name: str) -> dict:
    out = {}
    for i, (name, gate) in enumerate(configs):
        v = lambda f: data[f"{i}|{f}"]      # noqa: E731
        out[(name, gate)] = Cell(model=model_name, rate=s.noise.outlier_prob, gate=gate,
                                 out_rejected=float(v("out_rejected")), outliers=int(v("outliers")),
                                 in_rejected=float(v("in_rejected")), inliers=int(v("inliers")),
                                 pos={h: v(f"pos_{h}") for h in s.horizons}, lockouts=v("lockouts"),
                                 tau=data.get(f"{i}|tau"), backend=str(v("backend")))
    return out


def _run_groups(groups, label: str, progress: bool = False, cache=None, jobs: int | None = None) -> dict:
    """``{tag: {(filter, gate): Cell}}`` for ``groups`` = [(tag, settings, configs, model name)]: each
    group (the configurations sharing one data set) one task of the study's engine, one process per
    core, loaded from the study's cache when it holds it (``progress``: the engine's status line)."""
    cache = study.check_cache(cache)
    items = []
    for i, (tag, s, configs, model_name) in enumerate(groups):
        key = study.work_key(s, {"configs": repr(configs), "model": model_name}, "gate", __file__)
        items.append((tag, f"gate-{i}", (s, configs, model_name), cache / s.profile / f"gate-{key[:20]}.npz", key))
    data = study.run_cached(items, _cells_task, cache, label, jobs=jobs, progress=progress)
    return {tag: _cells_of(data[tag], s, configs, model_name) for tag, s, configs, model_name in groups}


def fixed_tau(q: float, p: int = 3) -> float:
    """τ of a fixed quantile (for the tables)."""
    return chi2_quantile(q, p)



#: the configurations of the every-filter check: the study's gate, the automatic gate, the Student-t update
CHECK_GATES = (0.999, "auto", "student-t")


def run_filters_check(profile: str = "smoke", model: str = "local 0.03 m", rate: float = 0.1,
                      names=None, cache=None, jobs: int | None = None) -> dict:
    """Every Gaussian filter (``names``; default the registry's) with :data:`CHECK_GATES` on one outlier model
    and rate, where the configurations differ (sizes: ``gate_check_runs`` runs of the profile's first gate
    trajectory): ``{(name, gate): Cell}``. Shows whether the EKF's verdicts carry over to the other filters."""
    from .filters import registered
    p = study.PROFILES[profile]
    names = registered("gaussian") if names is None else tuple(names)
    s = gate_settings(profile, model, rate)
    s = study.settings_for(profile, noise=s.noise, runs=p["gate_check_runs"], trajectories=(p["gate_trajectories"][0],),
                           steps=p["gate_steps"])
    groups = [("check", s, tuple((n, g) for n in names for g in CHECK_GATES), model)]
    return _run_groups(groups, f"gate check[{profile}]", cache=cache, jobs=jobs)["check"]
