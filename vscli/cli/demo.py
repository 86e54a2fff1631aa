"""``vscli demo``: the whole pipeline on built-in synthetic data."""

from __future__ import annotations

from pathlib import Path

import typer

from vscli.cli.common import OutOption, progress_bar, user_errors


def demo(out: OutOption = Path("reports/demo")) -> None:
    """Synthesise a sequence, track it, estimate the velocity, close the loop, write the report.

    Prints what each run says (tracked fraction, the EKF's consistency, each closed loop's outcome);
    exit code 2 when a closed-loop run diverged or stopped, as `vscli simulate`. Meanwhile, in
    another process, numba compiles the closed loop's kernels (once after an install, ~10 s), so
    that `vscli simulate` finds them ready.
    """
    from vscli.report.demo import run_demo

    with user_errors(), progress_bar("demo") as progress:
        summary = run_demo(out, progress=progress, prepare_kernels=True)
    verdict = summary["verdict"]
    for line in verdict["lines"]:  # what the runs say, not only that they ran
        typer.echo(line)
    failing = f", but {'; '.join(verdict['bad'])}" if verdict["bad"] else ""
    typer.echo(f"demo finished in {summary['total_wall_s']:.1f} s{failing}; open {summary['report']}")
    if verdict["bad"]:
        raise typer.Exit(2)
