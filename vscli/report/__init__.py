"""Reports: run folders in, a self-contained ``report.html`` with figures and tables out.

:func:`make_report` detects what each run folder holds (``tracking.csv``, ``estimate.csv``,
``timeseries.csv`` or a batch's ``summary.csv``) and writes tracking accuracy, velocity estimates,
stability margins, comparisons of several runs and sweep summaries. Figures are drawn with
matplotlib without pyplot (headless) and saved as PNG (SVG on request); tables as CSV and Markdown.
"""

from vscli.report._gc import collector_paused

# matplotlib and pandas make ~100 000 long-lived objects on import, and the cyclic collector walked
# them again and again while they were made: 0.1-0.2 s of the report's 1.3 s of imports
# (docs/performance.md, round 4). Paused for the import only.
with collector_paused(collect_young=False):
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
