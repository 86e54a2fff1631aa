"""``vscli report``: turn run folders into a report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vscli.cli.common import OutOption, progress_bar, user_errors


def report(
    runs: Annotated[list[Path], typer.Argument(help="Run folders (track, estimate, simulate or batch).")],
    out: OutOption = Path("reports/report"),
) -> None:
    """Write report.html with figures (PNG, SVG) and tables (CSV, Markdown) from run folders."""
    from vscli.report import make_report

    with user_errors(inputs=runs), progress_bar("report") as progress:
        page = make_report(runs, out, progress=progress)
    typer.echo(f"report: {page}")
