"""Pieces every command shares: error mapping, common options, progress bars.

Only ``vscli.cli`` imports typer and rich. Library code reports progress through a plain callback
``progress(done, total)`` that the CLI turns into a progress bar.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Annotated

import typer

from vscli.errors import VscliError

__all__ = [
    "ConfigArg",
    "OutOption",
    "ProgressCallback",
    "SetOption",
    "fail",
    "progress_bar",
    "user_errors",
]

ProgressCallback = Callable[[int, int], None]

OutOption = Annotated[
    Path,
    typer.Option(
        "--out", "-o", help="Run folder to write (created; an earlier run folder there is replaced)."
    ),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override a config key, e.g. --set controller.t_f=6 (repeatable; values are YAML).",
        metavar="KEY=VALUE",
    ),
]
ConfigArg = Annotated[
    Path | None,
    typer.Argument(help="YAML config file; the built-in defaults when omitted.", show_default=False),
]


def fail(message: str) -> typer.Exit:
    """Print a one-line user error and return the exit to raise."""
    typer.echo(f"error: {' '.join(message.split())}", err=True)  # one line, whatever the message
    return typer.Exit(1)


@contextlib.contextmanager
def user_errors(inputs: Iterable[Path | None] = ()) -> Iterator[None]:
    """Map :class:`VscliError` to one line on stderr and exit code 1; other errors propagate.

    ``inputs`` are the files and folders the command was given: no run folder written inside the
    block may be, contain or lie inside one of them (:func:`vscli.runs.declared_inputs`).
    """
    from vscli.runs import declared_inputs

    try:
        with declared_inputs(inputs):
            yield
    except VscliError as err:
        raise fail(str(err)) from None


@contextlib.contextmanager
def progress_bar(description: str, *, enabled: bool | None = None) -> Iterator[ProgressCallback]:
    """A rich progress bar on stderr, driven by a ``progress(done, total)`` callback.

    Disabled (the callback does nothing) when stderr is not a terminal, unless ``enabled``.
    """
    show = sys.stderr.isatty() if enabled is None else enabled
    if not show:
        yield lambda done, total: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        transient=True,
    ) as bar:
        task = bar.add_task(description, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update
