"""``vscli report``: turn run folders into a report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vscli.cli.common import OutOption, fail


def report(
    runs: Annotated[list[Path], typer.Argument(help="Run folders (track, estimate, simulate or batch).")],
    out: OutOption = Path("reports/report"),
) -> None:
    """Write report.html with figures (PNG, SVG) and tables (CSV, Markdown) from run folders."""
    raise fail("report is not available yet")
