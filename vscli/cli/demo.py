"""``vscli demo``: the whole pipeline on built-in synthetic data."""

from __future__ import annotations

from pathlib import Path

import typer

from vscli.cli.common import OutOption, progress_bar, user_errors


def demo(out: OutOption = Path("reports/demo")) -> None:
    """Synthesise a sequence, track it, estimate the velocity, close the loop, write the report."""
    from vscli.report.demo import run_demo

    with user_errors(), progress_bar("demo") as progress:
        summary = run_demo(out, progress=progress)
    typer.echo(f"demo finished in {summary['total_wall_s']:.1f} s; open {summary['report']}")
