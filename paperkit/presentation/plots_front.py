"""The figures of the accuracy–cost front (notebook 08, :mod:`paperkit.beyond_front`).

Each function takes a :class:`paperkit.beyond_front.Front` (or several) and returns a matplotlib
figure; nothing here runs a filter.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GROUP_STYLES", "front_figure", "variant_figure"]

#: marker and colour of each group of points
GROUP_STYLES = {"pf": dict(marker="o", color="C0"), "sppf": dict(marker="s", color="C1"),
                "gmsppf": dict(marker="D", color="C2"), "variant": dict(marker="^", color="C4"),
                "gaussian": dict(marker="*", color="C3", ms=11)}
_GROUP_NAMES = {"pf": "PF (N)", "sppf": "SPPF + IF (N)", "gmsppf": "GMSPPF + IF (N, G)", "variant": "PF variants",
                "gaussian": "Gaussian filters"}


def _cost(front, p, cost):
    return front.single_us(p) if cost == "single" else front.batched_us(p)


def _short(p) -> str:
    """The point's label without the filter name where its group says it (the PF's N, ...)."""
    if p.group in ("pf", "sppf", "gmsppf"):
        return " ".join(w for w in p.label.split(" ")[1:] if w != "+IF")
    return p.label


def _panel(ax, front, cost, groups):
    gaussian = "gaussian" in groups
    particle = tuple(g for g in groups if g != "gaussian")
    pts = front.shown(particle, gaussian)
    for g in groups:
        mine = [p for p in pts if p.group == g]
        if not mine:
            continue
        if g in ("pf", "sppf", "gmsppf"):
            mine = sorted(mine, key=lambda p: (p.option("particles", 0), p.option("components", 0)))
        x = np.array([_cost(front, p, cost) for p in mine])
        y = np.array([front.common(p) for p in mine])
        # the reference's own interval is run-to-run spread, not its uncertainty relative to itself
        y[:, 1] = [0.0 if p == front.reference and front.settings.crn else v for p, v in zip(mine, y[:, 1])]
        st = dict(GROUP_STYLES[g])
        ms = st.pop("ms", 6)
        ax.errorbar(x, y[:, 0], yerr=y[:, 1], ls="-" if g in ("pf", "sppf") else "none", lw=0.8, ms=ms, capsize=2,
                    label=_GROUP_NAMES[g], **st)
        below = g in ("gmsppf", "variant")            # their labels would sit on the PF's largest N
        for p, xi, yi in zip(mine, x, y[:, 0]):
            ax.annotate(_short(p), (xi, yi), xytext=(4, -9 if below else 3), textcoords="offset points", fontsize=6.5)
    on = front.on_front(cost, particle, gaussian)
    if on:
        on = sorted(on, key=lambda p: _cost(front, p, cost))
        x = [_cost(front, p, cost) for p in on]
        y = [front.common(p)[0] for p in on]
        ax.step(x, y, where="post", color="k", lw=1.2, alpha=0.6, label="Pareto front", zorder=0)
        ax.plot(x, y, "o", ms=11, mfc="none", mec="k", alpha=0.6)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("single run [µs/step]" if cost == "single" else "batched [µs per run and step]")
    ax.set_ylabel("position RMSE, 4 frames ahead [m]")
    return pts


def front_figure(fronts: dict, costs=("single", "batched"), groups=("pf", "sppf", "gmsppf", "gaussian")):
    """One panel per (cost, front): RMSE 4 frames ahead against cost, log axes, each point labelled,
    the Pareto front drawn. ``fronts``: {title: Front}. The RMSE is on the scale of all runs with the
    95 % interval of the paired difference from the EKF + IF as error bar
    (:meth:`~paperkit.beyond_front.Front.common`); the EKF + IF itself has none."""
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(costs), len(fronts), figsize=(5.2 * len(fronts), 4.2 * len(costs)), squeeze=False,
                             layout="constrained")
    for j, (title, front) in enumerate(fronts.items()):
        for i, cost in enumerate(costs):
            ax = axes[i, j]
            pts = _panel(ax, front, cost, groups)
            backend = front.single_backend(pts[0]) if cost == "single" and pts else "each filter's default backend"
            ax.set_title(f"{title} — {cost} cost ({backend})", fontsize=8.5)
    axes[0, 0].legend(fontsize=7, loc="best")
    return fig


def variant_figure(front, costs=("single", "batched")):
    """The resampling schemes and the floor at one N: RMSE (on the all-runs scale, paired error bars)
    against each cost (single run: timed together, on one backend)."""
    return front_figure({"variants": front}, costs=costs, groups=("variant",))
