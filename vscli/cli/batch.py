"""``vscli batch``: run a sweep of configs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from vscli.cli.common import OutOption, progress_bar, user_errors
from vscli.cli.help import SetBatch


def batch(
    sweep: Annotated[
        Path,
        typer.Argument(help="A sweep YAML file (kind, base, grid, zip, seeds) or a shipped sweep's name."),
    ],
    out: OutOption = Path("reports/batch"),
    jobs: Annotated[
        int, typer.Option("--jobs", "-j", min=1, help="Parallel processes (or Dask workers).")
    ] = 1,
    executor: Annotated[
        str, typer.Option("--executor", help="local (processes on this machine) or dask (a Dask cluster).")
    ] = "local",
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Dask scheduler address, e.g. tcp://10.0.0.5:8786 (with --executor dask; a local "
            "Dask cluster of --jobs workers when omitted). Workers must see --out at the same path.",
        ),
    ] = None,
    set_: SetBatch = None,
) -> None:
    """Run every run of a sweep (resumable); writes one run folder per run and summary.csv. Exit
    code 1 when a run failed (an error inside it: listed on stderr, retried by the next
    invocation); runs that diverged or stopped are verdicts, not failures."""
    from vscli.batch import load_sweep, run_sweep, sweep_verdicts
    from vscli.errors import BatchError

    with user_errors(inputs=[sweep]):
        if executor not in ("local", "dask"):
            raise BatchError(f"--executor {executor}: expected local or dask")
        if scheduler is not None and executor != "dask":
            raise BatchError("--scheduler: only with --executor dask")
        config = load_sweep(sweep, set_ or [])
        with progress_bar(f"sweep {sweep.name}") as progress:
            table = run_sweep(
                config,
                out,
                jobs=jobs,
                executor="dask" if executor == "dask" else "local",
                scheduler=scheduler,
                progress=progress,
                origin=str(sweep),
            )
    failed = table[table["status"] != "ok"] if "status" in table else table.iloc[0:0]
    executed, skipped = len(table.attrs.get("executed", [])), len(table.attrs.get("skipped", []))
    # "0 failed" only says every run finished: the outcomes and checks say whether they did the task
    verdicts = sweep_verdicts(table)
    outcomes = ", ".join(f"{n} {k}" for k, n in verdicts["outcomes"].items())
    checks = f", {len(verdicts['failed_checks'])} with a failed check" if verdicts["outcomes"] else ""
    consistency = ", ".join(f"{n} {k}" for k, n in verdicts["consistency"].items())
    typer.echo(
        f"{len(table)} runs: {executed} ran, {skipped} already done, {len(failed)} failed"
        + (f"; outcomes: {outcomes}{checks}" if outcomes else "")
        + (f"; consistency: {consistency}" if consistency else "")
        + f"; summary: {out / 'summary.csv'}"
    )
    for _, row in failed.iterrows():
        typer.echo(
            f"failed: {row['run_id']}: {row['error']} (see {out / row['run_id'] / 'error.txt'})", err=True
        )
    for run_id, outcome, cause in verdicts["bad"]:
        typer.echo(f"{outcome}: {run_id}" + (f": {cause}" if cause else ""), err=True)
    by_check: dict[str, list[str]] = {}
    for run_id, names in verdicts["failed_checks"]:
        for name in names:
            by_check.setdefault(name, []).append(run_id)
    for name, ids in by_check.items():
        more = f" and {len(ids) - 1} more" if len(ids) > 1 else ""
        where = _where(table, name, ids)
        typer.echo(f"check {name} false in {len(ids)} run(s): {ids[0]}{more}{where}", err=True)
    if len(failed):
        # a run that raised (a bad input or a bug) is not a result: the sweep is not done; the runs
        # that diverged or stopped are results (their verdicts above) and leave the exit code at 0
        raise typer.Exit(1)


def _where(table: Any, check: str, ids: list[str]) -> str:
    """How many of the runs whose ``check`` is false broke it only while the object moved (their
    summary's ``check_notes``; the ΔV bound (34) assumes the object's motion compensated)."""
    column = f"check_notes.{check}"
    if column not in table.columns or "run_id" not in table.columns:
        return ""
    from vscli.evaluation.verdicts import DV_MOVING_ONLY

    notes = table.set_index("run_id")[column]
    moving = sum(1 for i in ids if i in notes.index and DV_MOVING_ONLY in str(notes[i]))
    return f" ({moving} of them only while the object moves: check_notes.{check})" if moving else ""
