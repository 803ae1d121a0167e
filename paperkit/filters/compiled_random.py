r"""The random streams of :class:`paperkit.rng.BatchRNG`, drawn inside compiled kernels (numba).

A kernel that samples (the particle filters) must consume exactly the numbers the NumPy filter
gets from its BatchRNG: per run, a ``numpy.random.Generator`` on PCG64 whose normals and uniforms
are pre-drawn into two buffers, refilled (``max(chunk, count)`` numbers at a time) at the call that
exhausts them. Serving those numbers from Python costs more than the filter's own arithmetic (a
normal from NumPy's ``standard_normal`` costs about as much as propagating a particle), so the
kernels draw them themselves:

* :func:`next_uint64` is PCG64 (XSL-RR, 128-bit LCG: NumPy's default bit generator), on the state
  ``(state_hi, state_lo, inc_hi, inc_lo)`` as four uint64;
* :func:`standard_normal` is NumPy's ziggurat (``random_standard_normal``) with its tables, and
  :func:`next_double` NumPy's ``next_double`` (53 random bits), so the numbers are NumPy's, bit for bit;
* :func:`take` replays a BatchRNG buffer: serve ``count`` numbers from the buffer, refilling it from
  the run's generator when it runs out, as ``rng._Buffer.take`` does.

:meth:`paperkit.rng.BatchRNG.export_pcg64` hands a kernel the generators' states and the buffers'
unserved numbers, :meth:`~paperkit.rng.BatchRNG.import_pcg64` takes them back, so the BatchRNG
continues as if the NumPy filter had drawn (``tests/test_compiled.py`` checks all of it).
"""

from __future__ import annotations

import numpy as np

from .compiled import AVAILABLE, _jit

try:                                   # NumPy's ziggurat tables, as numba ships them for its Generator
    from numba.np.random._constants import fi_double, ki_double, wi_double, ziggurat_nor_inv_r, ziggurat_nor_r
    TABLES = AVAILABLE
except ImportError:                    # pragma: no cover - part of numba >= 0.56
    TABLES = False

__all__ = ["TABLES", "jit_inline", "next_uint64", "next_double", "standard_normal", "take", "take_or_serve", "streams",
           "unserved"]


#: :func:`~.compiled._jit` inlined into its callers
jit_inline = _jit(inline=True)

_M_HI = np.uint64(2549297995355413924)         # PCG64's multiplier, 0x2360ED051FC65DA4_4385DF649FCCF645
_M_LO = np.uint64(4865540595714422341)


if AVAILABLE:
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def _mulhi(typingctx, a, b):
        """The high 64 bits of the 128-bit product a·b (one multiply instruction)."""
        def codegen(context, builder, signature, args):
            i128 = ir.IntType(128)
            prod = builder.mul(builder.zext(args[0], i128), builder.zext(args[1], i128))
            return builder.trunc(builder.lshr(prod, ir.Constant(i128, 64)), ir.IntType(64))
        return types.uint64(types.uint64, types.uint64), codegen
else:                                  # pragma: no cover - the kernels need numba
    def _mulhi(a, b):
        return np.uint64((int(a) * int(b)) >> 64)


@jit_inline
def next_uint64(st):
    """PCG64 (XSL-RR): advance st = (state_hi, state_lo, inc_hi, inc_lo) and return 64 random bits."""
    sh, sl = st[0], st[1]
    lo = sl * _M_LO
    hi = _mulhi(sl, _M_LO) + sh * _M_LO + sl * _M_HI
    nlo = lo + st[3]
    nhi = hi + st[2] + (np.uint64(1) if nlo < lo else np.uint64(0))
    st[0] = nhi
    st[1] = nlo
    x = nhi ^ nlo
    rot = nhi >> np.uint64(58)
    return (x >> rot) | (x << ((np.uint64(64) - rot) & np.uint64(63)))


@jit_inline
def next_double(st):
    """A uniform on [0, 1) from 53 bits (NumPy's next_double)."""
    return (next_uint64(st) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@jit_inline
def standard_normal(st):
    """One standard normal by NumPy's ziggurat (random_standard_normal)."""
    while True:
        r = next_uint64(st)
        idx = r & np.uint64(0xFF)
        r >>= np.uint64(8)
        rabs = (r >> np.uint64(1)) & np.uint64(0x000FFFFFFFFFFFFF)
        x = rabs * wi_double[idx]
        if r & np.uint64(1):
            x = -x
        if rabs < ki_double[idx]:
            return x
        if idx == 0:
            while True:
                xx = -ziggurat_nor_inv_r * np.log1p(-next_double(st))
                yy = -np.log1p(-next_double(st))
                if yy + yy > xx * xx:
                    if (rabs >> np.uint64(8)) & np.uint64(1):
                        return -(ziggurat_nor_r + xx)
                    return ziggurat_nor_r + xx
        elif (fi_double[idx - 1] - fi_double[idx]) * next_double(st) + fi_double[idx] < np.exp(-0.5 * x * x):
            return x


@_jit
def take(buf, pos, end, count, chunk, st, normal):
    """Serve ``count`` numbers from a run's buffer ``buf[pos:end]`` (rng._Buffer.take): when too few
    are left, move them to the front and draw ``max(chunk, count)`` more from the generator ``st``
    (normals if ``normal``, else uniforms). Returns ``(offset, pos, end)``: the numbers are
    ``buf[offset:offset + count]``. ``buf`` needs room for ``count − 1 + max(chunk, count)``."""
    if pos + count > end:
        left = end - pos
        for i in range(left):
            buf[i] = buf[pos + i]
        need = max(chunk, count)
        if normal:
            for i in range(left, left + need):
                buf[i] = standard_normal(st)
        else:
            for i in range(left, left + need):
                buf[i] = next_double(st)
        pos, end = 0, left + need
    return pos, pos + count, end


# ---- a kernel's draws, per run: generated here or served from Python ------------------------------
# A sampling kernel takes ``gen, st, nleft, uleft, chunk, nb, noff, ub, uoff``: with ``gen`` it draws the
# BatchRNG's numbers itself from the PCG64 states st (R, 4), continuing the buffers' unserved numbers
# nleft, uleft (R, ·) (BatchRNG.export_pcg64) and returning the unserved ones at the end; else the
# numbers of its steps are served from Python, nb[:, noff:] and ub[:, uoff:] in the order of its
# calls (BatchRNG.draws), and it returns empty arrays.

@_jit
def streams(gen, r, st, nleft, uleft, nbuf, ubuf, nb, noff, ub, uoff):
    """Run r's normals and uniforms with their positions: ``(ns, us, state, npos, nend, upos, uend)``;
    with ``gen`` the buffers nbuf, ubuf (room for a refill, see :func:`take`) start with its unserved
    numbers, else they are the served nb[r, noff:] and ub[r, uoff:]."""
    if gen:
        nend, uend = nleft.shape[1], uleft.shape[1]
        nbuf[:nend] = nleft[r]
        ubuf[:uend] = uleft[r]
        return nbuf, ubuf, st[r], 0, nend, 0, uend
    return nb[r], ub[r], st[0], noff, nb.shape[1], uoff, ub.shape[1]


@_jit
def take_or_serve(gen, buf, pos, end, count, chunk, st, normal):
    """(offset, pos, end) of the next ``count`` numbers: drawn into the run's buffer when ``gen``
    (:func:`take`), else the next ones of the numbers served from Python."""
    if gen:
        return take(buf, pos, end, count, chunk, st, normal)
    return pos, pos + count, end


@_jit
def unserved(r, R, ns, npos, nend, us, upos, uend, nout, uout):
    """Store run r's unserved numbers in (nout, uout) (R, ·), allocated at r = 0: every run has
    drawn the same counts from buffers that started alike, so every run leaves as many."""
    if r == 0:
        nout = np.empty((R, nend - npos))
        uout = np.empty((R, uend - upos))
    nout[r] = ns[npos:nend]
    uout[r] = us[upos:uend]
    return nout, uout
