r"""Compiled kernels: whole runs of a filter in one call, the time loop and the loop over runs inside
compiled code (numba).

Each kernel is the filter's step written once, for ONE run, as textbook code on small arrays
(``x = f(x, u)``, ``P = F P Fᵀ + Q``), inside the loop over time and runs. The model enters
through its scalar generated code (:mod:`paperkit.generated.omni_robot_scalar`, printed by sympy
from the same derivation as the NumPy functions), so a kernel exists for the omni robot model; any
other model runs on the NumPy implementation, which stays the tested reference: a compiled run
equals it to rounding (``tests/test_compiled.py``, ≤ 1e-10 relative), except the GMSPPF's where the
algorithm amplifies rounding, as NumPy's runs do from themselves
(:data:`~paperkit.filters.compiled_unscented.GMSPPF_ROUNDING`).

Filters choose with ``backend=``: ``"auto"`` (default: compiled where a kernel exists for the
model and options, else NumPy), ``"numba"`` (compiled, or a ValueError saying why not) or
``"numpy"``. The environment variable ``PAPERKIT_BACKEND=numpy`` makes ``"auto"`` mean NumPy.

Compilation happens once per machine: numba's on-disk cache (``cache=True``) keeps the machine
code beside this module's bytecode, so only the first process after an install pays it
(``make env`` warms it).
"""

from __future__ import annotations

import math
import os
import weakref

import numpy as np

from ..generated import omni_robot_scalar as gen

try:
    import numba
    AVAILABLE = True
except ImportError:                       # pragma: no cover - numba is in the lock
    numba = None
    AVAILABLE = False

__all__ = ["AVAILABLE", "BACKENDS", "resolve_backend", "model_params", "warm", "ekf_run", "ekf_advance", "f_iterated",
           "kernel_outputs", "kernel_result", "logaddexp", "inv3", "quad3"]

BACKENDS = ("auto", "numba", "numpy")


def _drop_stale_caches(here=None, gen_file=None) -> None:
    """Delete numba's cached machine code of the kernels when any of their sources changed.

    numba validates a cached function against its own source file only, while a kernel's machine
    code includes the helpers it calls from the other compiled modules and the generated model: after
    an edit (or a checkout) of a helper alone, its callers would load stale code from the cache,
    silently (or crash, had the helper's signature changed). So the caches of every ``compiled*.py``
    here and of the generated scalar code are kept only while a hash of all those sources is the
    one they were built from. (With NUMBA_CACHE_DIR set, numba keeps them elsewhere: not checked.)"""
    import hashlib
    from pathlib import Path
    here = Path(here or Path(__file__).resolve().parent)
    gen_file = Path(gen_file or Path(gen.__file__).resolve())
    sources = sorted(here.glob("compiled*.py")) + [gen_file]
    digest = hashlib.sha256(b"".join(f.read_bytes() for f in sources)).hexdigest()
    stamp = here / "__pycache__" / "compiled-sources.sha256"
    try:
        if stamp.exists() and stamp.read_text() == digest:
            return
        for cache in (here / "__pycache__", gen_file.parent / "__pycache__"):
            for f in list(cache.glob("compiled*.nb[ic]")) + list(cache.glob(gen_file.stem + ".*.nb[ic]")):
                f.unlink(missing_ok=True)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:                         # a read-only install: nothing to clean, nothing to stamp
        pass


if AVAILABLE and not os.environ.get("NUMBA_CACHE_DIR"):
    _drop_stale_caches()


def _jit(fn=None, *, inline: bool = False, reassoc: bool = False, refcount: bool = True):
    """The kernels' ``numba.njit``: cached on disk, without the GIL, NumPy's error model (a division by
    zero gives inf or NaN, as in the NumPy filters). ``inline``: inlined into its callers by numba, for
    small functions called per number or per point, where a call would pass its arrays with two atomic
    reference-count updates each. ``reassoc``: fastmath 'reassoc', so that LLVM may sum in vector
    lanes, a different rounding order from a serial loop's, as NumPy's own (pairwise, BLAS) sums are.
    ``refcount=False``: compiled without numba's reference counting (its ``_nrt`` option), for the
    kernels' loops and per-step helpers, which allocate nothing (numba refuses to compile an allocation
    there): in a refcounted function every array argument, and every variable an inlined helper binds
    to one, costs two atomic updates: without them the sigma-point kernels run 5–17% faster, and the
    EKF's 30%.
    What such a function calls is compiled with its own choice (a rare path may allocate in a
    refcounted helper); it must not return an array.
    ``_jit(inline=True)`` returns the decorator. Without numba: ``fn`` itself."""
    if fn is None:
        return lambda f: _jit(f, inline=inline, reassoc=reassoc, refcount=refcount)
    if not AVAILABLE:
        return fn
    flags = dict(cache=True, nogil=True, error_model="numpy")
    if inline:
        flags["inline"] = "always"
    if reassoc:
        flags["fastmath"] = {"reassoc"}
    flags["_nrt"] = refcount        # explicit: a callee otherwise inherits its first caller's choice
    return numba.njit(**flags)(fn)


def supports_model(model) -> str | None:
    """None when the kernels can run ``model``; else the reason they cannot."""
    if not AVAILABLE:
        return "numba is not installed"
    if getattr(model, "robot", None) is None or model.name != "omni_robot":
        return f"no compiled kernel for the model {model.name!r} (only the omni robot ships scalar code)"
    if model.measured_states != (0, 1, 2) or tuple(model.obs_angles) != (2,):
        return "the kernels measure (x, y, θ) directly, with a wrapped heading"
    if not _same_f_and_F(model):
        return "the model's f or F is not the generated robot code (replaced?): the kernels would ignore it"
    return None


_PROBE_X = np.array([0.3, -0.2, 0.7, 0.4, -0.1, 0.25])
_PROBE_U = np.array([1.0, -2.0, 0.5])


def _same_f_and_F(model) -> bool:
    """Whether model.f and model.F equal the scalar code at a probe point (a model made with
    dataclasses.replace(robot, f=...) keeps its name and robot, but not its f); cached per model."""
    ok = _PROBED.get(model)
    if ok is None:
        ok = _PROBED[model] = _probe(model)
    return ok


_PROBED: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _probe(model) -> bool:
    p = model_params(model)
    f_ref, F_ref = np.empty(6), np.empty((6, 6))
    gen.f_into(_PROBE_X, _PROBE_U, p, f_ref)
    gen.F_into(_PROBE_X, p, F_ref)
    try:
        fx = np.asarray(model.f(_PROBE_X, _PROBE_U), dtype=float)
        Fx = np.asarray(model.F(_PROBE_X, _PROBE_U), dtype=float)
    except Exception:
        return False
    return (fx.shape == (6,) and Fx.shape == (6, 6) and np.allclose(fx, f_ref, rtol=1e-12, atol=1e-14)
            and np.allclose(Fx, F_ref, rtol=1e-12, atol=1e-14))


def default_backend() -> str:
    """What ``backend="auto"`` means in this process for a filter whose kernel can run: 'numba', or
    'numpy' without numba or under ``PAPERKIT_BACKEND=numpy``. The study's cache keys record it, since
    the GMSPPF's runs on the two backends part where the algorithm amplifies rounding."""
    return "numpy" if not AVAILABLE or os.environ.get("PAPERKIT_BACKEND", "auto") == "numpy" else "numba"


def resolve_backend(flt, backend: str, reason: str | None) -> str:
    """The backend a filter runs on: ``reason`` is why its kernel cannot run (None: it can)."""
    if backend not in BACKENDS:
        raise ValueError(f"{flt.name}: backend={backend!r} is not allowed: expected one of {BACKENDS}")
    if backend == "numpy":
        return "numpy"
    if backend == "numba":
        if reason:
            raise ValueError(f"{flt.name}: backend='numba' is not available: {reason}")
        return "numba"
    return "numpy" if reason else default_backend()


def model_params(model) -> np.ndarray:
    """The robot parameters as the vector the scalar code reads (``gen.PARAMS`` order)."""
    kw = model.robot.codegen_args()
    return np.array([kw[k] for k in gen.PARAMS], dtype=float)


def frame_y(y, have):
    """A frame's measurements (R, p) as the kernels read them: a float copy, NaN in the rows ``have``
    marks False (not seen; None: every row seen)."""
    return np.array(y, dtype=float) if have is None else np.where(have[:, None], y, np.nan)


def stack_inputs(inputs, batch: tuple, m: int) -> np.ndarray:
    """The inputs of h-frame predictions, each (m,) or batch + (m,), as one array (H,) + batch + (m,)
    (each broadcast over the batch)."""
    U = np.empty((len(inputs),) + tuple(batch) + (m,))
    for j, u in enumerate(inputs):
        U[j] = u
    return U


def kernel_outputs(flt, y, horizons, store_covariance):
    """The arrays every kernel fills for ``y`` (R, K, p): ``(hs, xs, Ps, pred, rejected, nis, resets,
    tau)`` — the horizons as int64, x (R, K, n), P (or an empty stand-in), pred (H, R, K, n) NaN where
    k + h ≥ K, rejections, NIS (NaN until set), resets per run and the gate's τ (inf without it)."""
    R, K, _ = y.shape
    n = flt.model.n
    return (np.array(horizons, dtype=np.int64), np.empty((R, K, n)),
            np.empty((R, K, n, n)) if store_covariance else np.empty((0, 0, 0, 0)),
            np.full((len(horizons), R, K, n), np.nan), np.zeros((R, K), bool), np.full((R, K), np.nan),
            np.zeros(R, np.int64), np.inf if flt.threshold is None else float(flt.threshold))


def kernel_result(horizons, xs, Ps, pred, rejected, nis, resets, store_covariance):
    """``Filter._run_compiled``'s return value from the arrays of :func:`kernel_outputs`."""
    return (xs, Ps if store_covariance else None, {h: pred[i] for i, h in enumerate(horizons)},
            rejected, nis, resets.astype(int))


f_into = _jit(gen.f_into)
f_and_F_into = _jit(gen.f_and_F_into)
f_rows_inplace = _jit(gen.f_rows_inplace, inline=True)


_LOG2 = math.log(2.0)


@_jit(refcount=False)
def cp1(src, dst):
    """dst = src for vectors, element by element: a slice copy needs numba's reference counting,
    which the refcount-free loops (``_jit(refcount=False)``) do without. (Not inlined by numba, whose
    inlining of its many call sites added seconds of compilation; LLVM inlines it.)"""
    for a in range(dst.shape[0]):
        dst[a] = src[a]


@_jit(refcount=False)
def cp2(src, dst):
    """dst = src for matrices, element by element (see cp1)."""
    for a in range(dst.shape[0]):
        for b in range(dst.shape[1]):
            dst[a, b] = src[a, b]


@_jit
def logaddexp(x, y):
    """np.logaddexp for two floats (NumPy's branches)."""
    if x == y:
        return x + _LOG2
    t = x - y
    if t > 0.0:
        return x + math.log1p(math.exp(-t))
    if t <= 0.0:
        return y + math.log1p(math.exp(t))
    return t


@_jit
def wrap(a):
    """wrap_angle for one float: (−π, π], values inside returned unchanged, −π ↦ π."""
    if -math.pi < a <= math.pi:
        return a
    r = (a + math.pi) % (2.0 * math.pi) - math.pi
    return math.pi if r <= -math.pi else r


@_jit(refcount=False)
def inv3(S, out):
    """out = S⁻¹ for a 3×3 S by its adjugate; returns det(S). ``out`` may be ``S``: every entry is read first."""
    a00, a01, a02 = S[0, 0], S[0, 1], S[0, 2]
    a10, a11, a12 = S[1, 0], S[1, 1], S[1, 2]
    a20, a21, a22 = S[2, 0], S[2, 1], S[2, 2]
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (a02 * a21 - a01 * a22) / det
    out[1, 1] = (a00 * a22 - a02 * a20) / det
    out[2, 1] = (a01 * a20 - a00 * a21) / det
    out[0, 2] = (a01 * a12 - a02 * a11) / det
    out[1, 2] = (a02 * a10 - a00 * a12) / det
    out[2, 2] = (a00 * a11 - a01 * a10) / det
    return det


@_jit(refcount=False)
def quad3(Si, nu):
    """νᵀ S⁻¹ ν for a 3-vector ν and the inverse Si = S⁻¹ of :func:`inv3` (the gate's d²)."""
    d2 = 0.0
    for a in range(3):
        for b in range(3):
            d2 += nu[a] * Si[a, b] * nu[b]
    return d2


@_jit(refcount=False)
def mm(A, B, out):
    """out = A B for small matrices (loops: no BLAS call overhead at 6×6)."""
    n, m = A.shape
    q = B.shape[1]
    for i in range(n):
        for j in range(q):
            s = 0.0
            for k in range(m):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@_jit(refcount=False)
def mmT(A, B, out):
    """out = A Bᵀ for small matrices."""
    n, m = A.shape
    q = B.shape[0]
    for i in range(n):
        for j in range(q):
            s = 0.0
            for k in range(m):
                s += A[i, k] * B[j, k]
            out[i, j] = s


@_jit(refcount=False)
def _ahead_f(x, u, k, H, hs, pred, r, p, xa, tmp):
    """pred[i, r, k] = f iterated hs[i] times from x with u[k], u[k+1], … (only where k + h < K)."""
    K = u.shape[0]
    cp1(x, xa)
    for j in range(1, H + 1):
        if k + j > K - 1:
            break
        f_into(xa, u[k + j - 1], p, tmp)
        cp1(tmp, xa)
        for i in range(hs.shape[0]):
            if hs[i] == j:
                cp1(xa, pred[i, r, k])


@_jit(inline=True)
def correct_direct(x, P, yk, Rm, gate, tau, S, Si, G, nu, W):
    """The measurement update with the IF of a measurement of x[:3] itself (H = [I 0], the heading
    wrapped), in place on the prior x, P: the EKF's, and the UKF's (for this h the unscented transform
    is exact: ŷ = x[:3], P_yy = P[:3, :3] + R, P_xy = P[:, :3]). Skipped when yk has a NaN. Returns
    (νᵀS⁻¹ν, refused): NaN without a measurement; refused when the gate rejects it. S, Si (3, 3),
    G (n, 3), nu (3,), W (n, n) are scratch."""
    n = x.shape[0]
    if not (math.isfinite(yk[0]) and math.isfinite(yk[1]) and math.isfinite(yk[2])):
        return math.nan, False
    for i in range(3):
        nu[i] = yk[i] - x[i]
        for j in range(3):
            S[i, j] = P[i, j] + Rm[i, j]
    nu[2] = wrap(nu[2])
    inv3(S, Si)
    d2 = quad3(Si, nu)
    if gate and not d2 <= tau:
        return d2, True
    # K = P Hᵀ S⁻¹, x += K ν, P −= K H P, symmetrized
    for i in range(n):
        for j in range(3):
            G[i, j] = P[i, 0] * Si[0, j] + P[i, 1] * Si[1, j] + P[i, 2] * Si[2, j]
        x[i] += G[i, 0] * nu[0] + G[i, 1] * nu[1] + G[i, 2] * nu[2]
    for i in range(n):
        for j in range(n):
            W[i, j] = G[i, 0] * P[0, j] + G[i, 1] * P[1, j] + G[i, 2] * P[2, j]
    P -= W
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v
    return d2, False


@_jit(inline=True)
def _ekf_step(x, P, uk, yk, Q, Rm, p, gate, tau, xp, F, FP, S, Si, G, nu):
    """One frame of the EKF with the IF, in place on x (6,) and P (6, 6): the time update with uk, then
    the gate and the measurement update with yk (:func:`correct_direct`), skipped when yk has a NaN.
    Returns (νᵀS⁻¹ν, refused): NaN without a measurement; refused when the gate rejects it."""
    # time update: x⁻ = f(x, u), P⁻ = F P Fᵀ + Q
    f_and_F_into(x, uk, p, xp, F)
    cp1(xp, x)
    mm(F, P, FP)
    mmT(FP, F, P)
    for a in range(x.shape[0]):
        for b in range(x.shape[0]):
            P[a, b] += Q[a, b]
    return correct_direct(x, P, yk, Rm, gate, tau, S, Si, G, nu, FP)


@_jit(inline=True)
def correct_scratch(n):
    """The scratch arrays of :func:`correct_direct`: S, Si, G, nu."""
    return np.empty((3, 3)), np.empty((3, 3)), np.empty((n, 3)), np.empty(3)


@_jit(inline=True)
def _ekf_scratch(n):
    """The scratch arrays of _ekf_step: xp, F, FP, S, Si, G, nu."""
    S, Si, G, nu = correct_scratch(n)
    return np.empty(n), np.empty((n, n)), np.empty((n, n)), S, Si, G, nu


@_jit
def ekf_run(y, u, x0, P0, Q, Rm, p, gate, tau, hs, xs, Ps, pred, rejected, nis, store_P):
    """The EKF (paper Algorithm 1, eq. MESE) with the IF on every run: y (R, K, 3), u (R, K, 3),
    x0 (R, 6); writes xs (R, K, 6), Ps (R, K, 6, 6) if store_P, pred (len(hs), R, K, 6),
    rejected (R, K), nis (R, K)."""
    n = x0.shape[1]
    xp, F, FP, S, Si, G, nu = _ekf_scratch(n)
    _ekf_loops(y, u, x0, P0, Q, Rm, p, gate, tau, hs, xs, Ps, pred, rejected, nis, store_P, np.empty(n),
               np.empty((n, n)), xp, F, FP, S, Si, G, nu, np.empty(n), np.empty(n))


@_jit(refcount=False)
def _ekf_loops(y, u, x0, P0, Q, Rm, p, gate, tau, hs, xs, Ps, pred, rejected, nis, store_P, x, P, xp, F, FP, S,
               Si, G, nu, xa, tmp):
    """ekf_run's loops over runs and time, on the scratch arrays it allocates (the frames' y and u are
    read through views, which cost nothing without reference counting)."""
    R, K, _ = y.shape
    H = 0
    for i in range(hs.shape[0]):
        H = max(H, hs[i])
    for r in range(R):
        for k in range(K):
            if k == 0:
                cp1(x0[r], x)
                cp2(P0, P)
            else:
                d2, refused = _ekf_step(x, P, u[r, k - 1], y[r, k], Q, Rm, p, gate, tau, xp, F, FP, S, Si, G, nu)
                if not math.isnan(d2):
                    nis[r, k] = d2
                rejected[r, k] = refused
            cp1(x, xs[r, k])
            if store_P:
                cp2(P, Ps[r, k])
            if H:
                _ahead_f(x, u[r], k, H, hs, pred, r, p, xa, tmp)


@_jit
def ekf_advance(x, P, y, u, Q, Rm, p, gate, tau, d2):
    """One frame of every track, in place on x (R, 6) and P (R, 6, 6) (:meth:`Filter.advance`, for a
    tracker): the time update with u (R, 3), the IF and the measurement update with y (R, 3), NaN rows
    not seen. Writes d2 (R,) (NaN without a measurement); returns the refused (R,) bool."""
    R, n = x.shape
    xr = np.empty(n)
    Pr = np.empty((n, n))
    xp, F, FP, S, Si, G, nu = _ekf_scratch(n)
    refused = np.zeros(R, np.bool_)
    for r in range(R):
        xr[:] = x[r]
        Pr[:, :] = P[r]
        d2[r], refused[r] = _ekf_step(xr, Pr, u[r], y[r], Q, Rm, p, gate, tau, xp, F, FP, S, Si, G, nu)
        x[r] = xr
        P[r] = Pr
    return refused


@_jit
def f_iterated(x, inputs, p, out):
    """out[j] = f applied j + 1 times from x (R, 6) with inputs[0], …, inputs[j] (H, R, 3): the
    noise-free h-step means (:meth:`Filter._f_iterated`)."""
    H, R, _ = inputs.shape
    n = x.shape[1]
    xa = np.empty(n)
    tmp = np.empty(n)
    for r in range(R):
        xa[:] = x[r]
        for j in range(H):
            f_into(xa, inputs[j, r], p, tmp)
            xa[:] = tmp
            out[j, r] = xa


def _warm_filter(name: str) -> None:
    """Compile (or load) the kernels of filter ``name``, with and without the IF, on a tiny problem:
    its run and, through a tracker's frames, its per-frame kernels (the EKF's advance, f iterated)."""
    import paperkit as pk
    from . import filter_class
    from ..rng import BatchRNG, spawn_streams
    model = pk.omni_robot()
    sim = pk.simulate(model, 2, runs=1, seed=0, steps=12)
    cls = filter_class(name)
    for gate in (False, True):
        opts = {"particles": 4} if "particles" in cls.OPTIONS else {}
        flt = cls(model, gate=gate, **opts)
        if flt.backend == "numba":
            flt.run(sim.y, sim.u, horizons=(1, 2), rng=BatchRNG([spawn_streams(0, 0)]) if cls.uses_rng else None)
            pk.Tracker(name, model, robots=1, gate=gate, horizons=(2,), **opts).replay(sim.y[:, :3], sim.u[:3])


def warm(jobs: int | None = None) -> float:
    """Compile (or load from numba's cache) every kernel by running each filter that has one on a
    tiny problem; returns the seconds it took. ``jobs`` processes compile side by side (default: one
    per core; numba writes each cache file atomically). ``make env`` calls it, so a user's first run is
    not the one that compiles."""
    import concurrent.futures as cf
    import multiprocessing as mp
    import time
    from . import registered, threads
    t0 = time.perf_counter()
    names = list(registered())
    jobs = min(len(names), threads.cores()) if jobs is None else int(jobs)
    if jobs <= 1:
        for name in names:
            _warm_filter(name)
    else:
        with cf.ProcessPoolExecutor(jobs, mp_context=mp.get_context("fork")) as pool:
            for f in [pool.submit(_warm_filter, n) for n in reversed(names)]:    # the costliest first
                f.result()
    return time.perf_counter() - t0
