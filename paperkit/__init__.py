"""paperkit: a literate, tested reproduction of Peralta-Cabezas, Torres-Torriti & Guarini-Hermann,
"A Comparison of Bayesian Prediction Techniques for Mobile Robot Trajectory Tracking",
Robotica 26(5), 2008.

    import paperkit as pk
    model = pk.omni_robot()
    sim = pk.simulate(model, trajectory=2, runs=20, seed=0)
"""

from .model import StateSpaceModel, linear_gaussian_model, omni_robot, robot_limits
from .params import (ASSUMPTIONS, PAPER, Assumption, NoiseParams, RobotParams, StudyParams,
                     assumptions)
from .simulation import Simulation, simulate
from .trajectories import TRAJECTORIES

__version__ = "0.1.0"

from .filters import FILTERS, REGISTRY, Filter, FilterResult, describe, make_filter, register
from . import metrics
from .tracker import Tracker, TrackerOutput

__all__ = ["StateSpaceModel", "omni_robot", "linear_gaussian_model", "robot_limits", "Assumption",
           "ASSUMPTIONS", "PAPER", "NoiseParams", "RobotParams", "StudyParams", "assumptions",
           "Simulation", "simulate", "TRAJECTORIES", "FILTERS", "REGISTRY", "Filter", "FilterResult",
           "describe", "make_filter", "register", "metrics", "Tracker", "TrackerOutput"]

# the presentation modules moved to paperkit.presentation; `from paperkit import report` (and tables,
# plots, plots_filters, report_html) keeps working for code written against the old layout
_MOVED = ("plots", "plots_filters", "report", "report_html", "tables")


def __getattr__(name):
    if name in _MOVED:
        import importlib
        return importlib.import_module(f"{__name__}.presentation.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
