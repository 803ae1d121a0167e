"""The paper's figures: number, label and caption as printed, so the report can put each beside ours.

The captions are copied from the paper's LaTeX source (``\\caption{…}`` before ``\\label{fig:…}``);
a test compares them with the source when it is available. Figures 1–4 are drawings and a photo
of the robot and the team's system: they carry no data and are not reproduced. Figures 5–12 are
made by the notebooks under the same names (``figures/<label>.png``); Cpp1 shows a real robot in
the paper and a simulated decoy crossing here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["PaperFigure", "PAPER_FIGURES", "REPRODUCED", "by_label", "caption_text"]


@dataclass(frozen=True)
class PaperFigure:
    number: int
    label: str          # the paper's fig:<label>; our figure file stem when reproduced
    latex: str          # the caption exactly as in the LaTeX source
    reproduced: bool = True

    @property
    def text(self) -> str:
        """The caption for the report pages: references resolved, math kept as ``$…$``."""
        return caption_text(self.latex)


PAPER_FIGURES = (
    PaperFigure(1, "robot_lcs", r"Robot coordinate frame $\left \{\mathbf{x^r},\mathbf{x^r}\right \}$ fixed to the "
                r"robot's body (local coordiantes) and the traction forces $f_1$, $f_2$ and $f_3$ of the wheels.", False),
    PaperFigure(2, "robot_gcs", r"World coordinate frame $\left \{\mathbf{x^w},\mathbf{y^w}\right \}$ fixed to the "
                r"court (global coordinates) and two teams of RoboCup F-180 robots.", False),
    PaperFigure(3, "robot_forces", r"Forces acting on the robot and velocity components (see "
                r"Table~\ref{tab:symbol} for notation details).", False),
    PaperFigure(4, "predsys", r"PUC's RoboCup F-180 system architecture.", False),
    PaperFigure(5, "diff_traj", r"Six different reference trajectories employed in the simulations."),
    PaperFigure(6, "Ntrj", r"Examples of the measured noisy trajectory corresponding to trajectory in the first row, "
                r"second column of fig.~\ref{fig:diff_traj} for different noise realizations."),
    PaperFigure(7, "cln_trj", r"Noise-free reference trajectory."),
    PaperFigure(8, "noisy_trj", r"Measured trajectory."),
    PaperFigure(9, "EKF_woIF", r"Predicted trajectory 4-frames ahead using the EKF without the IF."),
    PaperFigure(10, "EKF_wIF", r"Predicted trajectory 4-frames ahead using the EKF with the IF."),
    PaperFigure(11, "PF_4fr", r"Predicted trajectory 4-frames ahead using the PF."),
    PaperFigure(12, "Cpp1", r"Trajectory components $x^w$ and $y^w$ of a real F-180 robot predicted 4-frames ahead "
                r"using the EKF with the IF."),
)

#: the paper's figures that the notebooks make, in the paper's order
REPRODUCED = tuple(f for f in PAPER_FIGURES if f.reproduced)

_TABLES = {"tab:filt": "1", "tab:symbol": "2"}


def by_label(label: str) -> PaperFigure | None:
    return next((f for f in PAPER_FIGURES if f.label == label), None)


def caption_text(latex: str) -> str:
    """``fig.~\\ref{fig:diff_traj}`` → ``fig. 5``, ``Table~\\ref{tab:symbol}`` → ``Table 1``; math untouched."""
    def ref(m):
        key = m.group(1)
        f = by_label(key[4:]) if key.startswith("fig:") else None
        return str(f.number) if f else _TABLES.get(key, key)
    s = re.sub(r"\\ref\{([^}]*)\}", ref, latex)
    return s.replace("~", "\u00a0")
