"""Reports: run folders in, a self-contained ``report.html`` with figures and tables out.

:func:`make_report` detects what each run folder holds (``tracking.csv``, ``estimate.csv``,
``timeseries.csv`` or a batch's ``summary.csv``) and writes tracking accuracy, velocity estimates,
stability margins, comparisons of several runs and sweep summaries. Figures are drawn with
matplotlib without pyplot (headless) and saved as PNG and SVG; tables as CSV and Markdown.
"""

from vscli.report.build import make_report, markdown_table
from vscli.report.figures import precision_curve, tracking_errors
from vscli.report.runs import RESULT_FILES, Run, load_run

__all__ = [
    "RESULT_FILES",
    "Run",
    "load_run",
    "make_report",
    "markdown_table",
    "precision_curve",
    "tracking_errors",
]
