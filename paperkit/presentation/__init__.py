"""Presentation: everything that turns computed results into tables, figures and report pages.

Nothing here computes a number of the study (the study's cache key leaves this folder out):

* :mod:`.report` — the output directories, the figure style, saving figures and tables with their
  provenance stamp, and the one Markdown table renderer (:func:`.report.markdown_table`);
* :mod:`.tables` — tables 1–3 beside the paper's, and the other tables of the study;
* :mod:`.tables_filters` — the tables of the filter notebooks (02–04);
* :mod:`.plots`, :mod:`.plots_filters`, :mod:`.plots_sppf` — figures (each function returns a matplotlib
  figure; :mod:`.plots_sppf`: the SPPF's diagnostics of notebook 04);
* :mod:`.tables_beyond`, :mod:`.plots_beyond` — the gate study (notebook 07); :mod:`.tables_front`,
  :mod:`.plots_front` — the particle filters' accuracy–cost front (notebook 08);
* :mod:`.report_html` — the report pages (self-contained HTML and Markdown); :mod:`.summary` — the report's
  bottom line and its sections (atlas, sensitivity, consistency, the SPPF, beyond the paper);
* :mod:`.findings` — the numbers the notebooks' computed sentences state (and assert).
"""

__all__ = ["findings", "plots", "plots_beyond", "plots_filters", "plots_front", "plots_sppf", "report", "report_html",
           "summary", "tables", "tables_beyond", "tables_filters", "tables_front"]
