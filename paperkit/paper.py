"""The paper's published results (tables tab:result1–3), used ONLY as the reference column.

Nothing in paperkit computes a result from these numbers: the report puts them beside the values the
pipeline computes, and compares ranks. Transcribed from the paper's LaTeX source; ``None`` where the
paper prints "---" (the PF was not run with the IF). The superscripts a/b/c (best, second, third)
are kept as ranks.
"""

from __future__ import annotations

from dataclasses import dataclass

from .filters import REGISTRY as _REGISTRY

__all__ = ["Cell", "TABLES", "FILTER_ORDER", "LABELS", "value", "TextValue", "TEXT_VALUES", "text_value",
           "TEXT_CLAIMS"]


@dataclass(frozen=True)
class Cell:
    value: float | None
    rank: str = ""          # "a", "b", "c" or ""


def _row(*cells):
    out = []
    for c in cells:
        if c is None:
            out.append(Cell(None))
        elif isinstance(c, str):
            v, _, r = c.partition("^")
            out.append(Cell(float(v), r))
        else:
            out.append(Cell(float(c)))
    return out


# columns: pos w/IF, head w/IF, pos wo/IF, head wo/IF, Tc/Tcmin w/IF, Tc/Tcmin wo/IF
_COLUMNS = ("pos_if", "head_if", "pos", "head", "tc_if", "tc")

_T1 = {
    "ekf": _row("0.0048^b", 0.2326, "0.0229^b", 0.2674, 1.000, 1.000),
    "dd1": _row(0.0434, 0.1386, "0.0491^c", 0.1951, 3.566, 3.729),
    "dd2": _row(0.0342, 0.1363, 0.0491, 0.1947, 3.566, 3.729),
    "ukf": _row(0.0379, "0.0398^c", 0.1101, "0.1399^c", 3.758, 3.971),
    "cdkf": _row("0.0105^c", 0.0518, 0.1100, "0.1398^b", 3.727, 3.960),
    "srukf": _row(0.0397, "0.0364^a", 0.1099, "0.1399^c", 3.872, 3.956),
    "srcdkf": _row(0.1656, 0.0941, 0.1099, 0.1402, 3.734, 3.956),
    "pf": _row(None, None, "0.0014^a", "0.0327^a", None, 4.901),
    "gmsppf": _row("0.0034^a", "0.0392^b", 0.0637, 1.0703, 31.973, 33.855),
    "sppf": _row(0.0690, 0.1042, 0.1103, 0.1404, 42.687, 45.996),
}
_T2 = {
    "ekf": _row("0.0234^b", 0.2078, "0.0478^b", 0.2510, 1.000, 1.000),
    "dd1": _row(0.0548, 0.1504, 0.1232, 0.1351, 2.499, 2.566),
    "dd2": _row(0.0658, 0.1535, 0.1232, "0.1360^b", 1.749, 2.751),
    "ukf": _row(0.1187, 0.0541, "0.0617^c", 0.2108, 3.790, 3.965),
    "cdkf": _row(0.0561, "0.0325^a", 0.0617, 0.2115, 3.594, 3.756),
    "srukf": _row("0.0515^c", "0.0363^c", 0.1232, 0.1356, 3.582, 3.736),
    "srcdkf": _row(0.0618, "0.0333^b", 0.1231, "0.1361^c", 3.582, 3.736),
    "pf": _row(None, None, "0.0191^a", "0.1189^a", None, 20.424),
    "gmsppf": _row(0.0927, 0.1353, 0.1157, 0.2110, 112.630, 116.457),
    "sppf": _row("0.0192^a", 0.1483, 0.1160, 0.2137, 145.480, 157.970),
}
_T3 = {
    "ekf": _row("0.0611^c", 0.2138, "0.0828^b", 0.2577, 1.000, 1.000),
    "dd1": _row(0.0884, 0.1541, 0.0928, 0.2145, 2.220, 2.261),
    "dd2": _row("0.0582^b", 0.1373, "0.0927^c", 0.2143, 2.210, 2.261),
    "ukf": _row(0.0812, 0.0784, 0.1549, "0.1402^c", 3.874, 4.024),
    "cdkf": _row(0.1208, "0.0400^a", 0.1549, "0.1395^b", 3.561, 3.696),
    "srukf": _row(0.1151, "0.0438^b", 0.1548, "0.1389^a", 3.569, 3.670),
    "srcdkf": _row(0.1468, "0.0704^c", 0.1549, 0.1404, 3.569, 3.670),
    "pf": _row(None, None, "0.0416^a", 0.3107, None, 28.757),
    "gmsppf": _row(0.2269, 0.4195, 0.1316, 0.4340, 159.053, 162.990),
    "sppf": _row("0.0308^a", 0.3835, 0.1318, 0.4364, 204.304, 221.425),
}

TABLES = {h: {name: dict(zip(_COLUMNS, cells)) for name, cells in t.items()}
          for h, t in ((1, _T1), (4, _T2), (8, _T3))}

# The table order and the labels are the registry's (the filter classes carry them); the registry
# lists the paper's filters in the order of its tables.
FILTER_ORDER = tuple(n for n in _REGISTRY if n in _T1)
LABELS = {n: c.label for n, c in _REGISTRY.items()}


def value(horizon: int, filter_name: str, column: str) -> float | None:
    """A published value: horizon 1/4/8, a filter name, a column of ``_COLUMNS``."""
    return TABLES[horizon][filter_name][column].value


@dataclass(frozen=True)
class TextValue:
    """A number the paper states in its text (not in a table), with where it says it."""

    value: float
    unit: str
    section: int           # the paper's section: 5 (Experimental Results) or 6 (Conclusions)
    quote: str             # the words around it, exactly as in the LaTeX source
    printed: str = ""      # the number as the text prints it, when that is not f"{value:g}" (a word)


# Every number of the text that paperkit quotes or checks against (claims.py reads them here); the
# transcription test finds each quote in its section of the LaTeX source and the number in the quote.
TEXT_VALUES = {
    "pf_particles": TextValue(600, "particles", 5, "The PF was implemented with 600 particles."),
    "pf_over_ekf_if_tc_4": TextValue(
        20.4, "×", 5, "took on average approximately 20.4 times longer than the same 4-frame ahead predictions "
        "using the EKF with the IF"),
    "ekf_points": TextValue(601, "points", 5, "the EKF 4-frame ahead prediction of the total 601 points"),
    "ekf_4_frame_ms": TextValue(789.84, "ms", 5, "of the robot's trajectory took on average 789.84 ms running in Matlab 7.0"),
    "ekf_ms_per_cycle": TextValue(1.31, "ms", 5, "each 4-frames ahead prediction using the EKF takes approximately 1.31 ms"),
    "frame_period_ms": TextValue(33.33, "ms", 5, "Since this value is smaller than the 33.33 ms acquisition period"),
    "if_overhead_ekf_1": TextValue(8.9, "%", 5, r"there is an extra 8.9\% computational cost in the 1-frame ahead "
                                   "prediction when the EKF is used together with the IF"),
    "if_overhead_ekf_4": TextValue(6.3, "%", 5, r"This extra computational cost decreases to 6.3\% and 5.3\% for "
                                   "the 4 and 8-frame prediction horizons"),
    "if_overhead_ekf_8": TextValue(5.3, "%", 5, r"This extra computational cost decreases to 6.3\% and 5.3\% for "
                                   "the 4 and 8-frame prediction horizons"),
    "if_overhead_sppf": TextValue(2.7, "%", 5, r"the additional computational cost introduced by the IF is negligible "
                                  r"and around 2.7\% for the three prediction horizons"),
    "sppf_if_over_pf_tc_8": TextValue(7.1, "×", 5, "the SPPF with IF is 7.1 times computationally more demanding "
                                      "than the PF"),
    "pf_over_ekf_if_per_cycle": TextValue(5, "×", 5, "the computational demand of the PF is about five times greater "
                                          "per prediction cycle than that of the simpler EKF with IF", "five"),
    "pf_over_ekf_if_per_period": TextValue(5, "×", 6, "the PF was about 5 times slower than the EKF with IF per "
                                           "sampling period"),
}


def text_value(key: str) -> float:
    """A number of the paper's text: :data:`TEXT_VALUES` [key].value."""
    return TEXT_VALUES[key].value


_T = text_value

# Statements of §5 and §6 that the report checks, each with the paper's own numbers.
TEXT_CLAIMS = {
    "pf_best_1_4": "The PF has the smallest position RMSE for the 1- and 4-frame predictions (tables 1, 2).",
    "sppf_if_best_8": "For 8 frames the SPPF with the IF is slightly better than the PF (table 3).",
    "ekf_if_tradeoff": "The EKF with the IF offers the best trade-off between accuracy and speed: ranked second or "
                       "third in position RMSE and first in speed.",
    "if_improves_gaussian": "The IF significantly improves every filter that assumes Gaussian noise.",
    "pf_5x_ekf_if": f"The PF costs about {_T('pf_over_ekf_if_per_period'):g} times the EKF with the IF per sampling period.",
    "sppf_gmsppf_costliest": "The GMSPPF and SPPF are the most expensive filters.",
    "if_overhead_ekf": f"The IF adds {_T('if_overhead_ekf_1'):g}%, {_T('if_overhead_ekf_4'):g}% and "
                       f"{_T('if_overhead_ekf_8'):g}% to the EKF's cost at 1, 4 and 8 frames.",
    "if_overhead_sppf": f"The IF adds about {_T('if_overhead_sppf'):g}% to the SPPF's cost.",
    "pf_not_smooth": "The PF does not generate reasonably smoothed trajectories (figure PF_4fr).",
    "sppf_gmsppf_heading": "The GMSPPF and SPPF predict the heading worse than the CDKF, SR-UKF or SR-CDKF at 4 and 8 frames.",
    "ekf_realtime": f"The EKF predicts {_T('ekf_points'):g} points 4 frames ahead in {_T('ekf_4_frame_ms'):g} ms in "
                    f"Matlab ({_T('ekf_ms_per_cycle'):g} ms per cycle), well within the {_T('frame_period_ms'):.1f} ms "
                    "frame period.",
}
