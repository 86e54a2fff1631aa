"""The ``vscli`` command: one sub-command per module of this package."""

from __future__ import annotations

from typing import Annotated

import typer

import vscli
from vscli.cli import batch, config, dataset, demo, estimate, report, simulate, track
from vscli.cli import help as help_texts

app = typer.Typer(
    name="vscli",
    help=(
        "Offline implementation and evaluation of 3D feature-based sampled-data visual tracking: "
        "tracking, velocity estimation, closed-loop simulation and reports."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"vscli {vscli.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """vscli: sampled-data visual tracking for RGB-D sequences."""


app.add_typer(dataset.app, name="dataset")
app.add_typer(config.app, name="config")
app.command("track")(track.track)
app.command("estimate")(estimate.estimate)
app.command("simulate")(simulate.simulate)
app.command("report")(report.report)
app.command("batch")(batch.batch)
app.command("demo")(demo.demo)
help_texts.tidy(app)  # docstring paragraphs on one line each
help_texts.install()  # no <bool> beside flags


def main() -> None:
    """Console-script entry point."""
    app()
