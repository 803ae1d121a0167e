"""Plotting helpers for the notebooks (kept out of them, as in Labbe's book): each returns a figure."""

from __future__ import annotations

import numpy as np

__all__ = ["court_axes", "wrap_heading", "trajectory_grid", "noisy_grid", "path_figure", "prediction_figure",
           "components_figure", "decoy_figure", "rmse_horizon_figure", "trajectory_heatmap", "atlas_distance_figure",
           "ours_vs_paper_figure", "replication_figure"]


COURT_FACE, COURT_EDGE = "#eef5ea", "#7fa877"     # the court: a pale green field, not a grey that data lines use


def court_axes(ax, court=(4.9, 3.4)):
    """Square axes showing the court (metres) as a pale green field with a green outline."""
    from matplotlib.patches import Rectangle
    L, W = court
    ax.add_patch(Rectangle((-L / 2, -W / 2), L, W, facecolor=COURT_FACE, edgecolor=COURT_EDGE, lw=1.0, zorder=0))
    ax.set_aspect("equal")
    ax.set_xlim(-L / 2 - 0.1, L / 2 + 0.1)
    ax.set_ylim(-W / 2 - 0.1, W / 2 + 0.1)
    ax.set_xlabel("$x^w$ [m]")
    ax.set_ylabel("$y^w$ [m]")
    return ax


def _include(ax, *arrays, margin=0.1):
    """Widen the limits of ``ax`` (never narrow them) to show every finite point of ``arrays`` (…, ≥2)."""
    pts = np.concatenate([np.asarray(a, float)[..., :2].reshape(-1, 2) for a in arrays])
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    ax.set_xlim(min(x0, pts[:, 0].min() - margin), max(x1, pts[:, 0].max() + margin))
    ax.set_ylim(min(y0, pts[:, 1].min() - margin), max(y1, pts[:, 1].max() + margin))


def wrap_heading(theta):
    """θ wrapped to (−π, π], with NaN inserted where it jumps by a turn (so a line does not draw the jump);
    returns (index positions with the NaNs, wrapped values)."""
    w = np.angle(np.exp(1j * np.asarray(theta, float)))
    jumps = np.flatnonzero(np.abs(np.diff(w)) > np.pi) + 1
    return np.insert(np.arange(len(w), dtype=float), jumps, np.nan), np.insert(w, jumps, np.nan)


def _heading_ticks(ax, x, every=30, scale=0.12, **kw):
    idx = np.arange(0, x.shape[0], every)
    ax.quiver(x[idx, 0], x[idx, 1], np.cos(x[idx, 2]), np.sin(x[idx, 2]), angles="xy", scale_units="xy",
              scale=1 / scale, width=0.004, **kw)


def trajectory_grid(refs: dict, names: dict, court=(4.9, 3.4)):
    """The six references in a 3×2 grid (paper figure diff_traj); arrows show the heading."""
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 2, figsize=(7.5, 8.5))
    for ax, (num, x) in zip(axes.flat, sorted(refs.items())):
        court_axes(ax, court)
        ax.plot(x[:, 0], x[:, 1], lw=1.2)
        ax.plot(*x[0, :2], "go", ms=4)
        _heading_ticks(ax, x, color="C3")
        ax.set_title(f"{num}: {names[num]}")
    return fig


def noisy_grid(sim, runs=(0, 1, 2, 3), court=(4.9, 3.4)):
    """Measured positions of several runs of one trajectory (paper figure Ntrj), the reference drawn
    over them in black."""
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(7.5, 5.9))
    for ax, r in zip(axes.flat, runs):
        court_axes(ax, court)
        ax.plot(sim.y[r, :, 0], sim.y[r, :, 1], ".", ms=2.5, color="C0", alpha=0.6, zorder=2, label="measured")
        ax.plot(sim.x_true[r, :, 0], sim.x_true[r, :, 1], color="k", lw=0.6, zorder=3, label="reference")
        o = sim.outlier[r]
        ax.plot(sim.y[r, o, 0], sim.y[r, o, 1], "x", ms=5, mew=1.3, color="C3", zorder=4, label="relocations")
        ax.set_title(f"run {r + 1}: {o.sum()} relocations")
    for ax in axes.flat[len(list(runs)):]:
        ax.set_visible(False)
    fig.legend(*axes.flat[0].get_legend_handles_labels(), loc="outside upper center", ncol=3, fontsize=8)
    return fig


def path_figure(x, title="", court=(4.9, 3.4), style="-", label=None, ax=None):
    """One path in the court (figures cln_trj, noisy_trj)."""
    import matplotlib.pyplot as plt
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(5.5, 4.0))
    court_axes(ax, court)
    ax.plot(x[:, 0], x[:, 1], style, ms=2, lw=1.0, label=label)
    ax.set_title(title)
    return fig if fig is not None else ax.figure


def components_figure(t, series: dict, labels=("$x^w$ [m]", "$y^w$ [m]", r"$\theta$ [rad]"), title="",
                      wrap: bool = True):
    """Time series of x^w, y^w, θ for several named (K, ≥3) arrays or (style, array) pairs; with
    ``wrap`` the heading of every series is drawn wrapped to (−π, π] (as a camera measures it)."""
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 6.2), sharex=True)
    t = np.asarray(t, float)
    for name, val in series.items():
        style, arr = val if isinstance(val, tuple) else ("-", val)
        for i, ax in enumerate(axes):
            if i == 2 and wrap:
                idx, th = wrap_heading(arr[:, 2])
                tt = np.interp(idx, np.arange(len(t)), t)
                tt[np.isnan(idx)] = np.nan
                ax.plot(tt, th, style, ms=2, lw=1.0, label=name)
            else:
                ax.plot(t, arr[:, i], style, ms=2, lw=1.0, label=name)
    for ax, lab in zip(axes, labels):
        ax.set_ylabel(lab)
    if wrap:
        axes[2].set_ylim(-3.4, 3.4)
        axes[2].set_yticks([-np.pi, 0, np.pi], [r"$-\pi$", "0", r"$\pi$"])
        axes[2].set_ylabel(r"$\theta$ [rad], wrapped")
    axes[-1].set_xlabel("t [s]")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def prediction_figure(sim, res, horizon: int, run: int = 0, title="", court=(4.9, 3.4)):
    """Reference, measurements and the h-frame prediction of one run (figures EKF_woIF, EKF_wIF, PF_4fr).

    The prediction made at frame k is drawn at frame k + h, where it is compared with the reference.
    The axes cover the court and the whole prediction, however far it strays.
    """
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 4.2), gridspec_kw={"width_ratios": [1.25, 1]})
    ax = court_axes(axes[0], court)
    ax.plot(sim.y[run, :, 0], sim.y[run, :, 1], ".", ms=2, color="0.55", zorder=2, label="measured")
    ax.plot(sim.x_true[run, :, 0], sim.x_true[run, :, 1], color="k", lw=1.0, zorder=3, label="reference")
    p = res.pred[horizon][run, :-horizon]
    ax.plot(p[:, 0], p[:, 1], color="C3", lw=1.0, zorder=4, label=f"{horizon}-frame prediction")
    if res.rejected[run].any():
        rj = res.rejected[run]
        ax.plot(sim.y[run, rj, 0], sim.y[run, rj, 1], "x", ms=4, color="C0", zorder=5, label="rejected by IF")
    _include(ax, p, sim.x_true[run])
    err = np.linalg.norm(p[:, :2] - sim.x_true[run, horizon:, :2], axis=-1)
    axes[1].semilogy(sim.t[horizon:], np.maximum(err, 1e-5), lw=0.8, color="C3")
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("position error [m]")
    axes[1].set_title(f"RMSE {np.sqrt(np.mean(err**2)):.4f} m", fontsize=9)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=4, fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def decoy_figure(sim, res, horizon: int = 4, run: int = 0, title: str = ""):
    """Figure Cpp1: x^w(t) and y^w(t) of the reference, the measurements (decoy frames marked, and
    those the IF rejected) and the ``horizon``-frame prediction, drawn at the frame it predicts."""
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.2), sharex=True)
    t = sim.t
    dec = sim.outlier[run]
    rej = res.rejected[run]
    pred = res.pred[horizon][run, :-horizon]
    for i, (ax, lab) in enumerate(zip(axes, ("$x^w$ [m]", "$y^w$ [m]"))):
        ax.plot(t, sim.decoy[:, i], color="0.8", lw=1.0, ls="--", label="decoy")
        ax.plot(t, sim.y[run, :, i], ".", ms=2.5, color="0.55", label="measured")
        ax.plot(t[dec], sim.y[run, dec, i], "o", ms=5, mfc="none", color="C1", label="decoy frames")
        ax.plot(t[rej], sim.y[run, rej, i], "x", ms=4, color="C0", label="rejected by IF")
        ax.plot(t, sim.x_true[run, :, i], color="k", lw=1.0, label="reference")
        ax.plot(t[horizon:], pred[:, i], color="C3", lw=1.0, label=f"{horizon}-frame prediction")
        ax.set_ylabel(lab)
    lo = min(sim.x_true[run, :, :2].min(), sim.decoy[:, :2].min()) - 0.15
    hi = max(sim.x_true[run, :, :2].max(), sim.decoy[:, :2].max()) + 0.15
    for ax in axes:
        ax.set_ylim(lo, hi)
    axes[-1].set_xlabel("t [s]")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=6, fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


# ---- the study (notebook 05) -------------------------------------------------------------------
def rmse_horizon_figure(results):
    """Mean position RMSE (95% CI over runs) against the horizon, per filter, with and without the IF.

    A filter run only without the IF (the PF, ``paper_gate`` False) appears in both panels, marked
    "(no IF)" in the w/IF panel.
    """
    import matplotlib.pyplot as plt
    from ..filters import filter_class
    from ..paper import FILTER_ORDER, LABELS
    H = results.settings.horizons
    order = [n for n in FILTER_ORDER if n in results.settings.filters]
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.8), sharey=True)
    for ax, gate, title in ((axes[0], True, "with the IF"), (axes[1], False, "without the IF")):
        for i, n in enumerate(order):
            g = gate if (n, gate) in results.cells else False
            if (n, g) not in results.cells or (g != gate and filter_class(n).paper_gate):
                continue
            m, ci = np.array([results.summary(n, g, h, "pos") for h in H]).T
            ax.errorbar(np.array(H) * (1 + 0.025 * (i - len(order) / 2)), m, yerr=ci, marker="o", ms=3, lw=1,
                        capsize=2, label=LABELS[n] + ("" if g == gate else " (no IF)"))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(H)
        ax.set_xticklabels([str(h) for h in H])
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
        ax.set_xlabel("prediction horizon [frames]")
        ax.set_title(title)
    axes[0].set_ylabel("position RMSE [m]")
    axes[1].legend(fontsize=7, ncol=2)
    return fig


def trajectory_heatmap(results, horizon: int):
    """Mean position RMSE ``horizon`` frames ahead per configuration (rows) and trajectory (columns),
    colour on a log scale, the value printed in each cell."""
    import matplotlib.pyplot as plt
    from ..trajectories import TRAJECTORIES
    from .tables import config_label
    s = results.settings
    configs = [c for c in s.configs() if c in results.cells]
    labels = [config_label(n, g) for n, g in configs]
    grid = np.array([results.rmse_by_trajectory(n, g, horizon).mean(axis=1) for n, g in configs])
    fig, ax = plt.subplots(figsize=(1.6 + 0.9 * len(s.trajectories), 0.5 + 0.28 * len(labels)))
    im = ax.imshow(np.log10(grid), aspect="auto", cmap="viridis")
    ax.set_xticks(range(len(s.trajectories)))
    ax.set_xticklabels([f"{t}: {TRAJECTORIES[t].name}" for t in s.trajectories], rotation=30, ha="right")
    ax.set_yticks(range(len(labels)))
    ax.set_yticklabels(labels)
    dark = np.log10(grid) < np.log10(grid).mean()
    for i, j in np.ndindex(grid.shape):
        ax.text(j, i, f"{grid[i, j]:.3f}", ha="center", va="center", fontsize=6, color="w" if dark[i, j] else "k")
    ax.grid(False)
    fig.colorbar(im, ax=ax, label=f"log10 position RMSE [m], {horizon} frames")
    return fig


def atlas_distance_figure(rows: list[dict]):
    """The distance to the paper d of every reading (rows of :meth:`paperkit.atlas.Atlas.rows`), overall
    and per column, lowest first."""
    import matplotlib.pyplot as plt
    rows = sorted(rows, key=lambda r: r["d"])
    fig, ax = plt.subplots(figsize=(7.5, 0.32 * len(rows) + 1.2))
    y = np.arange(len(rows))
    ax.barh(y, [r["d"] for r in rows], color="0.75", label="all cells")
    for i, (key, mk) in enumerate((("d pos_if", "o"), ("d head_if", "s"), ("d pos", "^"), ("d head", "v"))):
        ax.plot([r[key] for r in rows], y, mk, ms=4, ls="none", color=f"C{i}", label=key[2:])
    ax.set_yticks(y, [r["reading"] for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel(r"$d$ = median $|\ln(\mathrm{ours}/\mathrm{paper})|$")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig


def ours_vs_paper_figure(results_by_label: dict, horizons=(1, 4, 8)):
    """Ours against the paper's position and heading RMSE, every filter, horizon and IF setting, on log
    axes, for each labelled study ({label: Results}); the diagonal is perfect agreement."""
    import matplotlib.pyplot as plt
    from .. import paper
    fig, axes = plt.subplots(1, 2, figsize=(8.5, 4.2))
    for ax, (what, title) in zip(axes, (("pos", "position RMSE [m]"), ("head", "heading RMSE [rad]"))):
        lo, hi = np.inf, 0.0
        for j, (label, res) in enumerate(results_by_label.items()):
            xs, ys = [], []
            for h in horizons:
                for n in paper.FILTER_ORDER:
                    for gate, key in ((True, f"{what}_if"), (False, what)):
                        v = paper.TABLES[h][n][key].value
                        if v is not None and (n, gate) in res.cells:
                            xs.append(v)
                            ys.append(res.summary(n, gate, h, what)[0])
            ax.loglog(xs, ys, "o" if j == 0 else "x", ms=4, alpha=0.8, label=label)
            if xs:
                lo, hi = min(lo, *xs, *ys), max(hi, *xs, *ys)
        if np.isfinite(lo):
            ax.plot([lo, hi], [lo, hi], color="0.5", lw=0.8)
        ax.set_xlabel(f"paper's {title}")
        ax.set_ylabel(f"our {title}")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def replication_figure(rep):
    """The replications' distributions of the paper's spread statistics (range across the Gaussian
    filters of the position RMSE with the IF at 1, 4, 8 frames), with the paper's values marked."""
    import matplotlib.pyplot as plt
    keys = [k for k in rep.paper if k.startswith("range_")]
    fig, axes = plt.subplots(1, len(keys), figsize=(3 * len(keys), 2.8))
    for ax, k in zip(np.atleast_1d(axes), keys):
        v = rep.distribution(k)
        ax.hist(v, bins=15, color="0.7")
        ax.axvline(rep.paper[k], color="C3", lw=1.5, label=f"paper {rep.paper[k]:.1f}x")
        ax.set_xscale("log")
        ax.set_xlabel(f"max/min across filters, {k.split('_')[1]} frames")
        ax.legend(fontsize=7)
    np.atleast_1d(axes)[0].set_ylabel(f"replications (of {len(rep.stats)})")
    fig.tight_layout()
    return fig


def smoothness_figure(predictions: dict, horizon: int = 4, run: int = 0, T: float = 1 / 30,
                      start: int | None = None, width: int = 45):
    """The roughness behind the smoothness claim (figure PF_4fr): left, x^w(t) of the true trajectory and
    of the ``horizon``-frame predictions (each drawn at the frame it predicts) over a window of ``width``
    frames from ``start`` (default: a third of the way in), zoomed so that the jitter shows; right, the
    norm of the second difference ‖p_(k+1) − 2p_k + p_(k−1)‖ over the whole run, log scale
    (``predictions``: :func:`paperkit.claims.smoothness_predictions`)."""
    import matplotlib.pyplot as plt
    from .. import paper
    truth = np.asarray(predictions["truth"])[run]
    K = truth.shape[0]
    start = K // 3 if start is None else int(start)
    if not 0 <= start < K - horizon - 2:
        raise ValueError(f"start={start!r}: expected a frame in [0, {K - horizon - 3}]")
    sl = slice(start, min(K, start + width))
    t = np.arange(K) * T
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.4))
    axes[0].plot(t[sl], truth[sl, 0], color="k", lw=1.2, label="true trajectory")
    axes[1].semilogy(t[1:-1], np.maximum(np.linalg.norm(truth[2:, :2] - 2 * truth[1:-1, :2] + truth[:-2, :2], axis=-1),
                                         1e-9), color="k", lw=0.8, label="true trajectory")
    for i, key in enumerate(k for k in (("pf", False), ("ekf", True), ("ekf", False)) if k in predictions):
        label = paper.LABELS[key[0]] + (" + IF" if key[1] else "")
        p = np.full_like(truth, np.nan)
        p[horizon:] = np.asarray(predictions[key])[run, : K - horizon]      # the prediction made at k, drawn at k + h
        ls = "--" if not key[1] and key[0] != "pf" else "-"      # the EKF without the IF dashed: where no outlier
        axes[0].plot(t[sl], p[sl, 0], ".", ls=ls, ms=3, lw=0.8, color=f"C{i}",      # came, it lies on the EKF + IF
                     label=f"{label}, {horizon} frames")
        d2 = np.linalg.norm(p[2:, :2] - 2 * p[1:-1, :2] + p[:-2, :2], axis=-1)
        axes[1].semilogy(t[1:-1], np.maximum(d2, 1e-9), lw=0.6, ls=ls, color=f"C{i}", alpha=0.8, label=label)
    axes[0].set_xlabel("t [s]")
    axes[0].set_ylabel("$x^w$ [m]")
    axes[0].set_title(f"zoom: frames {sl.start}–{sl.stop - 1}", fontsize=9)
    axes[0].legend(fontsize=7)
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel(r"$\|p_{k+1} - 2p_k + p_{k-1}\|$ [m]")
    axes[1].legend(fontsize=7)
    return fig


def ours_vs_paper_dots(results_by_label: dict, what: str = "pos", horizons=(1, 4, 8)):
    """Ours against the paper's RMSE (``what``: 'pos' or 'head') for every configuration (rows, the paper's
    order) and horizon (panels), log scale: the paper's value as a black bar, each labelled study's
    ({label: Results}) mean as a marker with its 95% interval (an interval reaching below 0 runs to the
    panel's edge)."""
    import matplotlib.pyplot as plt
    from .. import paper
    if what not in ("pos", "head"):
        raise ValueError(f"what={what!r}: expected 'pos' or 'head'")
    rows = [(n, g) for n in paper.FILTER_ORDER for g in (True, False) if paper.TABLES[1][n][f"{what}_if" if g else what].value is not None]
    fig, axes = plt.subplots(1, len(horizons), figsize=(3.0 * len(horizons) + 1.2, 0.24 * len(rows) + 1.3), sharey=True)
    axes = np.atleast_1d(axes)
    y = np.arange(len(rows))
    for ax, h in zip(axes, horizons):
        pv = [paper.TABLES[h][n][f"{what}_if" if g else what].value for n, g in rows]
        ax.plot(pv, y, "|", ms=9, mew=2, color="k", label="paper")
        for j, (label, res) in enumerate(results_by_label.items()):
            m = np.full(len(rows), np.nan)
            ci = np.zeros(len(rows))
            for i, (n, g) in enumerate(rows):
                if (n, g) in res.cells and h in res.settings.horizons:
                    m[i], ci[i] = res.summary(n, g, h, what)
            off = 0.18 * (j - (len(results_by_label) - 1) / 2)
            ax.errorbar(m, y + off, xerr=ci, fmt="o" if j == 0 else "s", ms=3.5, lw=0.8, color=f"C{j}", label=label)
        ax.set_xscale("log")
        ax.set_title(f"{h} frame{'s' if h > 1 else ''}", fontsize=9)
        ax.set_xlabel(f"{'position' if what == 'pos' else 'heading'} RMSE [{'m' if what == 'pos' else 'rad'}]")
    axes[0].set_yticks(y, [paper.LABELS[n] + (" + IF" if g else "") for n, g in rows], fontsize=7)
    axes[0].invert_yaxis()
    fig.legend(*axes[-1].get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=8)
    return fig
