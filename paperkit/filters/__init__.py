"""The ten filters of the paper behind one interface.

``FILTERS`` lists their names in the paper's table order; :func:`make_filter` builds one::

    flt = make_filter("ukf", model, gate=True, alpha=1.0)
    res = flt.run(sim.y, sim.u, horizons=(1, 4, 8))

``gate=True`` adds Browning's Improbability Filter (:mod:`paperkit.filters.gating`).
"""

from __future__ import annotations

from importlib import import_module

from .base import Filter, FilterResult, Option

__all__ = ["FILTERS", "REGISTRY", "make_filter", "filter_class", "Filter", "FilterResult", "Option"]

FILTERS = ("ekf", "dd1", "dd2", "ukf", "cdkf", "srukf", "srcdkf", "pf", "sppf", "gmsppf")

# name -> "module:Class"; imported on first use
REGISTRY = {
    "ekf": "ekf:EKF",
    "dd1": "divided_difference:DD1",
    "dd2": "divided_difference:DD2",
    "ukf": "ukf:UKF",
    "srukf": "ukf:SRUKF",
    "cdkf": "cdkf:CDKF",
    "srcdkf": "cdkf:SRCDKF",
    "pf": "particle:PF",
    "sppf": "sppf:SPPF",
    "gmsppf": "gmsppf:GMSPPF",
}


def filter_class(name: str) -> type[Filter]:
    """The class registered under ``name`` (one of FILTERS)."""
    if name not in REGISTRY:
        raise ValueError(f"filter name {name!r} is unknown: expected one of {', '.join(FILTERS)}")
    module, cls = REGISTRY[name].split(":")
    return getattr(import_module(f"{__name__}.{module}"), cls)


def make_filter(name: str, model, gate: bool = False, **options) -> Filter:
    """Build filter ``name`` for ``model``; ``options`` are the filter's documented keywords."""
    return filter_class(name)(model, gate=gate, **options)
