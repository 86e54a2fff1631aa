"""``vscli batch``: run a sweep of configs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vscli.cli.common import OutOption, fail


def batch(
    sweep: Annotated[Path, typer.Argument(help="A sweep YAML file.")],
    out: OutOption = Path("reports/batch"),
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Parallel processes.")] = 1,
) -> None:
    """Run every run of a sweep (resumable); writes one run folder per run and summary.csv."""
    raise fail("batch is not available yet")
