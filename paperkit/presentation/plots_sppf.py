"""Figures of the SPPF's diagnostics (notebook 04, "Why the SPPF trails the SR-UKF").

Each function takes what :mod:`paperkit.experiments` computed (:class:`~paperkit.experiments.SPPFDiagnostics`,
:class:`~paperkit.experiments.ParticleSweep`) and returns a matplotlib figure; nothing here filters.
"""

from __future__ import annotations

import numpy as np

from .. import metrics

__all__ = ["ess_figure", "particles_figure"]


def ess_figure(diag, mask):
    """Left: N_eff before resampling against the frame, median and quartiles across runs (the frames
    outside ``mask`` (R, K) left out); right: its distribution over all masked frames, with N."""
    import matplotlib.pyplot as plt
    N = diag.particles
    v = np.where(mask, diag.neff, np.nan)
    k = np.arange(v.shape[1])
    seen = np.isfinite(v).any(axis=0)
    fig, (a, b) = plt.subplots(1, 2, figsize=(9.5, 3.4), gridspec_kw={"width_ratios": [2, 1]})
    with np.errstate(all="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            lo, med, hi = np.nanpercentile(v[:, seen], [25, 50, 75], axis=0)
    a.fill_between(k[seen], lo, hi, color="C0", alpha=0.3, lw=0, label="quartiles across runs")
    a.plot(k[seen], med, color="C0", lw=1, label="median across runs")
    a.axhline(N, color="k", ls="--", lw=0.8, label=f"N = {N}")
    from matplotlib.ticker import ScalarFormatter
    a.set_yscale("log")                 # N_eff lies between 1 and N: a log axis shows both ends
    a.set_ylim(0.9, 2.5 * N)            # room for the legend above the N line
    a.yaxis.set_major_formatter(ScalarFormatter())
    a.set_xlabel("frame k")
    a.set_ylabel("N_eff before resampling")
    a.set_title(f"effective sample size ({v.shape[0]} runs)")
    a.legend(fontsize=7, loc="upper center", ncol=3)
    vals = v[np.isfinite(v)]
    b.hist(vals, bins=np.linspace(1, N, min(N, 40) + 1), color="C0", alpha=0.8)
    b.axvline(np.median(vals), color="C3", lw=1, label=f"median {np.median(vals):.2f}")
    b.set_xlabel("N_eff")
    b.set_ylabel("frames")
    b.set_title("distribution over all frames")
    b.legend(fontsize=7)
    return fig


def particles_figure(sweep, gates=(True,)):
    """Position RMSE against N (log axes) per horizon, mean ± 95% CI over runs, for each IF setting of
    ``gates`` (default: with the IF; without it the outliers dominate at every N, see the table); the
    SR-UKF's RMSE on all runs (the limit) as a horizontal band (mean ± 95% CI)."""
    import matplotlib.pyplot as plt
    H = sweep.horizons
    fig, axes = plt.subplots(1, len(H), figsize=(3.3 * len(H), 3.4), squeeze=False)
    Ns = np.array(sweep.particles, float)
    for ax, h in zip(axes[0], H):
        for j, gate in enumerate(g for g in gates if g in sweep.gates):
            c, tag = f"C{j}", "with IF" if gate else "without IF"
            m, ci = np.array([metrics.mean_ci(sweep.rmse[gate, N][h]) for N in sweep.particles]).T
            ax.errorbar(Ns, 1e3 * m, yerr=1e3 * np.nan_to_num(ci), color=c, marker="o", ms=3, lw=1, capsize=2,
                        label=f"SPPF {tag}")
            lm, lci = metrics.mean_ci(sweep.limit[gate][h])
            ax.axhspan(1e3 * (lm - np.nan_to_num(lci)), 1e3 * (lm + np.nan_to_num(lci)), color=c, alpha=0.2, lw=0)
            ax.axhline(1e3 * lm, color=c, ls="--", lw=0.8, label=f"SR-UKF {tag}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("particles N")
        ax.set_ylabel(f"position RMSE {h} frame{'s' if h > 1 else ''} ahead [mm]")
        ax.set_title(f"{h}-frame prediction")
    axes[0, 0].legend(fontsize=7)
    return fig
