"""Pieces every command shares: error mapping, common options, progress bars.

Only ``vscli.cli`` imports typer and rich. Library code reports progress through a plain callback
``progress(done, total)`` that the CLI turns into a progress bar.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sys
import warnings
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

# A full disk, a quota, a read-only file system, a file-size limit: the user's to fix.
_DISK_ERRORS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG}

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

    with _library_chatter() as chatter:
        try:
            with declared_inputs(inputs):
                yield
        except VscliError as err:
            chatter.drop()
            raise fail(str(err)) from None
        except OSError as err:
            if err.errno not in _DISK_ERRORS:
                raise
            chatter.drop()
            where = Path(err.filename).parent if err.filename else None  # not the temporary name
            place = f"{where}: " if where is not None else ""
            raise fail(f"{place}cannot write: {os.strerror(err.errno).lower()}") from None


class _Chatter:
    """What C libraries (libpng, urdfdom) and Python warnings (mcap_ros2) wrote while a command ran."""

    def __init__(self) -> None:
        self.dropped = False

    def drop(self) -> None:
        """Forget it: the command failed with a user error, whose one line says what matters."""
        self.dropped = True


@contextlib.contextmanager
def _library_chatter() -> Iterator[_Chatter]:
    """Hold back what libraries print on the process's stderr (file descriptor 2) and the Python
    warnings raised while the block runs: shown after the block, unless it ended in a user error,
    so that a failure is exactly one ``error:`` line. Output through ``sys.stderr`` (progress bars,
    messages) still goes straight to the terminal. Only when stderr is the real file descriptor 2
    (not under a test runner that captures it).
    """
    import tempfile

    chatter = _Chatter()
    try:
        real_fd = sys.stderr.fileno() == 2
    except (AttributeError, OSError, ValueError):
        real_fd = False
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        if not real_fd:
            try:
                yield chatter
            finally:
                _replay(chatter, caught, b"")
            return
        sys.stderr.flush()
        with tempfile.TemporaryFile() as held:
            saved = os.dup(2)
            original = sys.stderr
            os.dup2(held.fileno(), 2)
            sys.stderr = open(  # noqa: SIM115 - closed below, after the block
                os.dup(saved), "w", buffering=1, encoding=original.encoding, errors="replace"
            )
            try:
                yield chatter
            finally:
                sys.stderr.flush()
                os.dup2(saved, 2)
                os.close(saved)
                sys.stderr.close()
                sys.stderr = original
                held.seek(0)
                _replay(chatter, caught, held.read(1 << 20))


def _replay(chatter: _Chatter, caught: list[warnings.WarningMessage], data: bytes) -> None:
    if chatter.dropped:
        return
    if data:
        sys.stderr.write(data.decode("utf-8", errors="replace"))
        sys.stderr.flush()
    for item in caught:
        warnings.showwarning(item.message, item.category, item.filename, item.lineno)


@contextlib.contextmanager
def progress_bar(description: str, *, enabled: bool | None = None) -> Iterator[ProgressCallback]:
    """A rich progress bar on stderr, driven by a ``progress(done, total)`` callback.

    Disabled (the callback does nothing) when stderr is not a terminal, unless ``enabled``.
    """
    show = sys.stderr.isatty() if enabled is None else enabled
    if not show:
        yield lambda done, total: None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),  # (rich's default console is stdout's)
        transient=True,
    ) as bar:
        task = bar.add_task(description, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update
