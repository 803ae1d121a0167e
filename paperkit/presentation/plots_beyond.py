"""The figures of the "beyond the paper" notebooks.

The gate part (notebook 07): the gates' ROC per outlier model and rate, and the prediction RMSE of
every configuration against the outlier rate. Each function takes a
:class:`paperkit.beyond_gate.GateStudy` and returns a matplotlib figure; nothing here filters.
"""

from __future__ import annotations

import numpy as np

from .. import metrics
from .tables_beyond import gate_label

__all__ = ["gate_roc_figure", "gate_rmse_figure"]


def gate_roc_figure(gs):
    """One panel per outlier model: outliers rejected against inliers rejected, the fixed quantiles as a
    curve per rate, the automatic gate as a star of the same colour."""
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(gs.models), figsize=(3.2 * len(gs.models), 3.3), sharey=True, squeeze=False)
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(gs.rates)))
    for ax, m in zip(axes[0], gs.models):
        for col, r in zip(colors, gs.rates):
            cs = [gs.cells[(m, r, q)] for q in gs.quantiles]
            ax.plot([100 * c.inliers_rejected for c in cs], [100 * c.outliers_rejected for c in cs], "o-",
                    color=col, ms=3, lw=1, label=f"{r:g}")
            a = gs.cells[(m, r, "auto")]
            ax.plot([100 * a.inliers_rejected], [100 * a.outliers_rejected], "*", color=col, ms=11, mec="k", mew=0.5)
        ax.set_xscale("symlog", linthresh=0.01)
        ax.set_title(m, fontsize=9)
        ax.set_xlabel("inliers rejected [%]")
    axes[0][0].set_ylabel("outliers rejected [%]")
    axes[0][-1].legend(title="rate (★ auto)", fontsize=7, title_fontsize=7)
    fig.tight_layout()
    return fig


def gate_rmse_figure(gs, h: int = 1, gates=None):
    """One panel per outlier model: the h-frame position RMSE (mean ± 95% CI over runs) against the
    outlier rate, one line per configuration (``gates``: a subset; default all but 'no gate')."""
    import matplotlib.pyplot as plt
    gates = [g for g in gs.gates if g != "none"] if gates is None else list(gates)
    fig, axes = plt.subplots(1, len(gs.models), figsize=(3.2 * len(gs.models), 3.3), sharey=False, squeeze=False)
    for ax, m in zip(axes[0], gs.models):
        for g in gates:
            mc = [metrics.mean_ci(gs.cells[(m, r, g)].pos[h]) for r in gs.rates]
            mean = 1000 * np.array([x[0] for x in mc])
            half = 1000 * np.nan_to_num(np.array([x[1] for x in mc]))
            style = "*-" if g == "auto" else ("s--" if g in ("huber", "student-t") else ".-")
            ax.errorbar(gs.rates, mean, yerr=half, fmt=style, ms=5 if g == "auto" else 3, lw=1, capsize=2,
                        label=gate_label(g))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(m, fontsize=9)
        ax.set_xlabel("outlier rate")
    axes[0][0].set_ylabel(f"{h}-frame position RMSE [mm]")
    axes[0][-1].legend(fontsize=6)
    fig.tight_layout()
    return fig
