"""Plotting helpers for the filter notebooks (02 the tracker, 03 sigma-point filters, 04 particle filters).

Each function takes arrays the library computed and returns a matplotlib figure; nothing here
filters or estimates anything.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cov_ellipse", "sigma_point_figure", "point_set_figure", "offspring_figure", "weights_figure",
           "tracker_figure"]


def cov_ellipse(ax, mean, cov, nsig: float = 2.0, **kw):
    """Draw the nsig-σ ellipse {x : (x−m)ᵀ P⁻¹ (x−m) = nsig²} of a 2-D Gaussian on ``ax``."""
    vals, vecs = np.linalg.eigh(np.asarray(cov, float))
    t = np.linspace(0.0, 2.0 * np.pi, 181)
    circle = np.stack([np.cos(t), np.sin(t)])
    pts = np.asarray(mean, float)[:, None] + nsig * vecs @ (np.sqrt(np.maximum(vals, 0.0))[:, None] * circle)
    return ax.plot(pts[0], pts[1], **kw)[0]


def sigma_point_figure(Z_mc, Y_mc, point_sets: dict, estimates: dict, in_labels=("z1", "z2"),
                       out_labels=("y1", "y2"), nsig=2.0, max_cloud=4000):
    """Two panels: the input Gaussian with the point sets, and their images under the map.

    ``point_sets``: name -> (Z (P, 2) input points, Y (P, 2) mapped points, style dict);
    ``estimates``: name -> (mean (2,), cov (2, 2), style dict) of the mapped distribution, drawn as
    nsig-σ ellipses over a sub-sample of the Monte Carlo cloud ``Y_mc``.
    """
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 4.2))
    sub = slice(0, min(max_cloud, len(Z_mc)))
    axes[0].plot(Z_mc[sub, 0], Z_mc[sub, 1], ".", ms=1, color="0.75", label="samples")
    axes[1].plot(Y_mc[sub, 0], Y_mc[sub, 1], ".", ms=1, color="0.75", label="Monte Carlo")
    for name, (Z, Y, st) in point_sets.items():
        axes[0].plot(Z[:, 0], Z[:, 1], ls="none", label=name, **st)
        axes[1].plot(Y[:, 0], Y[:, 1], ls="none", label=f"{name} points", **st)
    for name, (m, P, st) in estimates.items():
        cov_ellipse(axes[1], m, P, nsig, label=f"{name} ({nsig:g}σ)", **st)
        axes[1].plot(*m, marker="+", ms=9, color=st.get("color", "k"))
    axes[0].set_xlabel(in_labels[0])
    axes[0].set_ylabel(in_labels[1])
    axes[0].set_title("input Gaussian and point sets")
    axes[1].set_xlabel(out_labels[0])
    axes[1].set_ylabel(out_labels[1])
    axes[1].set_title("mapped points and moment estimates")
    axes[1].set_aspect("equal", adjustable="datalim")
    for ax in axes:
        ax.legend(fontsize=7, loc="best")
    return fig


# line styles of the moment estimates of paperkit.experiments.point_set_moments, and marker styles of its point sets
_ESTIMATE_STYLES = {"UT α=1, β=2, κ=0": dict(color="C0"), "UT α=1, β=2, κ=1": dict(color="C2", ls="--"),
                    "CD h=√3 (CDKF, DD2)": dict(color="C1"), "DD1 (first order)": dict(color="C4", ls=":"),
                    "linearization (EKF)": dict(color="C3", ls="-."), "Monte Carlo": dict(color="k", lw=1.5)}
_POINT_STYLES = {"UT (κ=0)": dict(marker="o", ms=7, mfc="none", color="C0"), "CD (h=√3)": dict(marker="s", ms=4, color="C1")}


def point_set_figure(demo, **kw):
    """:func:`sigma_point_figure` of a :class:`paperkit.experiments.PointSetMoments`, with the Monte
    Carlo moments as one more ellipse; ``kw`` goes to :func:`sigma_point_figure` (axis labels)."""
    points = {name: (Z, Y, _POINT_STYLES.get(name, {})) for name, (Z, Y) in demo.points.items()}
    estimates = {name: (m, P, _ESTIMATE_STYLES.get(name, {})) for name, (m, P) in demo.estimates.items()}
    estimates["Monte Carlo"] = (demo.mc_mean, demo.mc_cov, _ESTIMATE_STYLES["Monte Carlo"])
    return sigma_point_figure(demo.Z_mc, demo.Y_mc, points, estimates, **kw)


def offspring_figure(w, counts: dict):
    """Mean ± std of the offspring count of every particle per resampling scheme, and the std alone.

    ``w`` (N,) the fixed weights; ``counts``: scheme -> (repetitions, N) offspring counts.
    """
    import matplotlib.pyplot as plt
    N = len(w)
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.4))
    i = np.arange(N)
    k = len(counts)
    width = 0.8 / max(k, 1)
    axes[0].plot(i, N * np.asarray(w), "k_", ms=12, mew=2, label="N·w (expected)")
    for j, (name, c) in enumerate(counts.items()):
        axes[0].errorbar(i + (j - (k - 1) / 2) * width, c.mean(0), yerr=c.std(0), fmt=".", ms=3,
                         lw=0.8, label=name)
        axes[1].bar(i + (j - (k - 1) / 2) * width, c.std(0), width=width, label=name)
    axes[0].set_xlabel("particle i")
    axes[0].set_ylabel("offspring count $c_i$")
    axes[0].set_title("mean ± std over repetitions")
    axes[1].set_xlabel("particle i")
    axes[1].set_ylabel("std of $c_i$")
    axes[1].set_title("offspring-count spread")
    for ax in axes:
        ax.legend(fontsize=7)
    return fig


def weights_figure(panels: dict, truth=None, measurement=None):
    """Particle clouds coloured by weight, one panel per case.

    ``panels``: title -> (particles (N, ≥2), weights (N,), estimate (≥2,)); ``truth`` and
    ``measurement`` (≥2,) are marked in every panel. A measurement outside the view is an arrow on the
    panel's edge pointing at it, its distance in the panel's title, so no label covers the cloud; the
    legend sits under the panels.
    """
    import matplotlib.pyplot as plt
    n = len(panels)
    fig, axes = plt.subplots(1, n, figsize=(3.3 * n, 3.9), squeeze=False)
    for ax, (title, (X, w, est)) in zip(axes[0], panels.items()):
        order = np.argsort(w)
        sc = ax.scatter(X[order, 0], X[order, 1], c=np.log10(np.maximum(w[order], 1e-300)), s=6,
                        cmap="viridis", vmin=-8, vmax=0, zorder=2)
        if truth is not None:
            ax.plot(*truth[:2], "r*", ms=10, zorder=4, label="true position")
        ax.plot(*est[:2], "kx", ms=8, mew=2, zorder=4, label="estimate")
        span = np.ptp(X[:, :2], axis=0).max() * 0.6 + 1e-3
        c = np.median(X[:, :2], axis=0)
        ax.set_xlim(c[0] - span, c[0] + span)
        ax.set_ylim(c[1] - span, c[1] + span)
        if measurement is not None:
            m = np.asarray(measurement)[:2]
            d = m - c
            if np.all(np.abs(d) < span):
                ax.plot(*m, "bs", ms=6, zorder=4, label="measurement")
            else:
                u = d / np.abs(d).max()                     # on the square's edge, towards the measurement
                ax.annotate("", xy=c + 0.98 * span * u, xytext=c + 0.78 * span * u, zorder=5,
                            arrowprops=dict(arrowstyle="-|>", color="b", lw=1.5))
                ax.plot([], [], color="b", marker=r"$\rightarrow$", ls="none", ms=9, label="towards the measurement")
                title = f"{title}\nmeasurement {np.linalg.norm(d):.2f} m away"
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=8)
        ax.set_xlabel("$x^w$ [m]")
    axes[0][0].set_ylabel("$y^w$ [m]")
    handles = {}
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=len(handles), fontsize=7)
    fig.colorbar(sc, ax=axes[0].tolist(), label="log10 weight", shrink=0.85)
    return fig


def tracker_figure(rep, x_true, y, horizon: int, labels=None, every: int = 15, budget: float | None = None,
                   court=(4.9, 3.4)):
    """A :class:`paperkit.tracker.Replay` of R robots. Left: on the court, each robot's reference,
    measurements (frames without one marked on the reference) and, every ``every`` frames, its
    ``horizon``-frame prediction as an arrow from the estimate x̂_k|k to x̂_(k+h)|k. Right: the time of
    every update after the first, in ms, against the frame budget ``budget`` (seconds).

    ``x_true`` (R, K, ≥2) and ``y`` (R, K, ≥2) are what the tracker was fed; ``labels`` name the robots.
    """
    import matplotlib.pyplot as plt
    from .plots import _include, court_axes
    R, K = y.shape[:2]
    labels = labels or [f"robot {i + 1}" for i in range(R)]
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 4.2), gridspec_kw={"width_ratios": [1.35, 1]})
    ax = court_axes(axes[0], court)
    p = rep.pred[horizon]
    for i in range(R):
        c = f"C{i}"
        ax.plot(y[i, :, 0], y[i, :, 1], ".", ms=1.5, color=c, alpha=0.35, zorder=2)
        ax.plot(x_true[i, :, 0], x_true[i, :, 1], color="k", lw=0.7, zorder=3)
        unseen = ~np.isfinite(y[i]).all(-1)
        if unseen.any():
            ax.plot(x_true[i, unseen, 0], x_true[i, unseen, 1], "o", ms=3, mfc="none", color="C3", zorder=4)
        ks = np.arange(0, K - horizon, every)
        a, b = rep.x[i, ks, :2], p[i, ks, :2]
        ax.quiver(a[:, 0], a[:, 1], b[:, 0] - a[:, 0], b[:, 1] - a[:, 1], angles="xy", scale_units="xy", scale=1,
                  color=c, width=0.004, zorder=5)
        ax.plot([], [], color=c, lw=2, label=f"{labels[i]}: {horizon}-frame predictions")
        _include(ax, b, x_true[i])
    ax.plot([], [], color="k", lw=0.7, label="reference")
    ax.plot([], [], "o", ms=3, mfc="none", color="C3", label="not seen")
    ms = 1e3 * np.asarray(rep.seconds[1:])
    axes[1].semilogy(np.arange(1, K), ms, ".", ms=2, color="0.3")
    if budget is not None:
        axes[1].axhline(1e3 * budget, color="C3", lw=1.0, label=f"frame budget {1e3 * budget:.1f} ms")
        axes[1].legend(loc="center right", fontsize=8)
    axes[1].set_xlabel("frame k")
    axes[1].set_ylabel("update time [ms]")
    axes[1].set_title(f"median {np.median(ms):.2f} ms, max {ms.max():.1f} ms", fontsize=9)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=8)
    return fig
