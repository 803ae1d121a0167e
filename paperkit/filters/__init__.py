"""The ten filters of the paper behind one interface, and the registry that knows them.

:data:`REGISTRY` maps each name to its class, in the paper's table order (as scipy's ``solve_ivp``
maps method names to solver classes); :func:`make_filter` builds one from a name or a class::

    flt = make_filter("ukf", model, gate=True, alpha=1.0)
    res = flt.run(sim.y, sim.u, horizons=(1, 4, 8))

``gate=True`` adds Browning's Improbability Filter (:mod:`paperkit.filters.gating`). Every fact about
a filter (its label, family, random stream, whether the paper gated it, its study options, its cost)
is a class attribute (see :class:`Filter`); :func:`describe` prints them with the options. A filter
of your own is a :class:`Filter` subclass; :func:`register` adds it to the registry, after which the
study, the tables and the tests treat it as one of the ten.
"""

from __future__ import annotations

from .base import Filter, FilterResult, Option
from .cdkf import CDKF, SRCDKF
from .divided_difference import DD1, DD2
from .ekf import EKF
from .gmsppf import GMSPPF
from .particle import PF
from .sppf import SPPF
from .ukf import SRUKF, UKF

__all__ = ["FILTERS", "REGISTRY", "make_filter", "filter_class", "register", "unregister", "describe",
           "registered", "Filter", "FilterResult", "Option", "EKF", "DD1", "DD2", "UKF", "CDKF", "SRUKF",
           "SRCDKF", "PF", "GMSPPF", "SPPF"]

# The one list of the paper's filters, in its table order (tables tab:result1-3).
_PAPER = (EKF, DD1, DD2, UKF, CDKF, SRUKF, SRCDKF, PF, GMSPPF, SPPF)

REGISTRY: dict[str, type[Filter]] = {}


def _check_class(cls) -> None:
    if not (isinstance(cls, type) and issubclass(cls, Filter)) or cls is Filter:
        raise TypeError(f"filter: expected a subclass of paperkit.filters.Filter, got {cls!r}")
    if not isinstance(cls.name, str) or not cls.name.isidentifier() or cls.name == Filter.name:
        raise ValueError(f"{cls.__name__}.name={cls.name!r} is not allowed: expected a lower-case identifier "
                         "of its own (the registry key)")
    if cls.family not in Filter.FAMILIES:
        raise ValueError(f"{cls.__name__}.family={cls.family!r} is not allowed: expected one of {Filter.FAMILIES}")
    if isinstance(cls.stream, bool) or not isinstance(cls.stream, int) or cls.stream < 0:
        raise ValueError(f"{cls.__name__}.stream={cls.stream!r} is not allowed: expected an integer >= 0, "
                         "fixed for the class (its random-stream id)")
    unknown = sorted(set(cls.study_options) - set(cls.OPTIONS))
    if unknown:
        raise ValueError(f"{cls.__name__}.study_options names {unknown[0]!r}, which is not one of its OPTIONS")


def register(cls: type[Filter], *, first: bool = False) -> type[Filter]:
    """Add a :class:`Filter` subclass to the registry (at the end, or ``first``); returns the class.

    Its ``name`` and ``stream`` must be unused: the stream id keys its random numbers, so two filters
    sharing one would draw the same samples. Usable as a class decorator.
    """
    _check_class(cls)
    if cls.name in REGISTRY:
        raise ValueError(f"filter name {cls.name!r} is already registered (by {REGISTRY[cls.name].__name__})")
    taken = {c.stream: c for c in REGISTRY.values()}
    if cls.stream in taken:
        raise ValueError(f"{cls.__name__}.stream={cls.stream} is already the stream of {taken[cls.stream].name!r}: "
                         f"expected an unused id (taken: {sorted(taken)})")
    items = list(REGISTRY.items())
    REGISTRY.clear()
    REGISTRY.update(([(cls.name, cls)] + items) if first else (items + [(cls.name, cls)]))
    return cls


def unregister(name: str) -> type[Filter]:
    """Remove a filter from the registry; returns its class."""
    filter_class(name)
    return REGISTRY.pop(name)


for _cls in _PAPER:
    register(_cls)

#: The paper's ten filter names in its table order (the registry at import; :func:`registered`
#: reflects later :func:`register` calls).
FILTERS: tuple[str, ...] = tuple(REGISTRY)


def registered(family: str | None = None) -> tuple[str, ...]:
    """The names in the registry now, in order; only those of ``family`` if given."""
    if family is not None and family not in Filter.FAMILIES:
        raise ValueError(f"family={family!r} is not allowed: expected one of {Filter.FAMILIES}")
    return tuple(n for n, c in REGISTRY.items() if family is None or c.family == family)


def filter_class(name) -> type[Filter]:
    """The class registered under ``name``, or ``name`` itself if it is a Filter subclass."""
    if isinstance(name, type):
        _check_class(name)
        return name
    if not isinstance(name, str) or name not in REGISTRY:
        raise ValueError(f"filter name {name!r} is unknown: expected one of {', '.join(REGISTRY)} "
                         "or a Filter subclass")
    return REGISTRY[name]


def make_filter(name, model, gate: bool = False, **options) -> Filter:
    """Build a filter for ``model`` from its registry name or its class; ``options`` are its keywords.

    ``gate=True`` adds the Improbability Filter; ``gate_threshold`` or ``gate_probability`` set its τ.
    An unknown option, or a value outside what is allowed, raises ``ValueError`` naming it.
    The filters and their options are tabulated below (``pk.describe(name)`` prints one).
    """
    return filter_class(name)(model, gate=gate, **options)


def _options_table() -> str:
    rows = ["    ========  ========  ==================================================================",
            "    name      family    options (default)",
            "    ========  ========  =================================================================="]
    for n, c in REGISTRY.items():
        opts = ", ".join(f"{k}={o.default!r}" for k, o in c.OPTIONS.items()) or "—"
        rows.append(f"    {n:<8s}  {c.family:<8s}  {opts}")
    rows.append(rows[0])
    return "\n".join(rows)


make_filter.__doc__ += "\n" + _options_table() + "\n"


def describe(name, file=None) -> None:
    """Print (to ``file``, default stdout) what a filter is: its label, family, random
    stream, whether the paper gated it, the study's options, and every option with its default,
    what is allowed and its doc."""
    import sys
    cls = filter_class(name)
    head = (cls.__doc__ or "").strip().splitlines()
    lines = [f"{cls.name}: {cls.label} ({cls.family} filter, class {cls.__module__}.{cls.__qualname__})"]
    if head:
        lines.append("  " + head[0])
    lines.append(f"  random stream id {cls.stream}; the paper ran it {'with and without' if cls.paper_gate else 'without'}"
                 " the Improbability Filter; relative cost hint " + f"{cls.cost:g}")
    if cls.study_options:
        lines.append("  study sets: " + ", ".join(f"{k} <- Settings.{v}" for k, v in cls.study_options.items()))
    lines.append("  options:")
    for k, o in cls.OPTIONS.items():
        lines.append(f"    {k} = {o.default!r}  ({o.allowed})" + (f"\n        {o.doc}" if o.doc else ""))
    for k, doc in Filter.GATE_OPTIONS.items():
        lines.append(f"    {k}\n        {doc}")
    print("\n".join(lines), file=file or sys.stdout)
