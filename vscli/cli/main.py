"""The ``vscli`` command: one sub-command per module of this package."""

from __future__ import annotations

import gc
import os
import sys
from typing import Annotated

import typer

import vscli
from vscli._heap import start_up
from vscli.cli import batch, config, dataset, demo, estimate, export, report, simulate, track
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


# BLAS (OpenBLAS, MKL, OpenMP) and OpenCV thread counts, read when the libraries load
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OPENCV_FOR_THREADS_NUM")


def one_thread_per_process() -> None:
    """Run BLAS and OpenCV on one thread in this process and in every process it starts (batch jobs
    inherit the environment: one thread per job), unless the user set the variable.

    The work is many small products and warps per vision period: on the 2-core machine class a
    second thread only adds hand-offs, and with several processes the threads fight for the cores
    (docs/performance.md). Libraries already loaded (a caller importing the app) are set directly.
    """
    chosen = {var: os.environ.get(var) for var in THREAD_VARIABLES}
    for var in THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    if "cv2" in sys.modules and chosen["OPENCV_FOR_THREADS_NUM"] is None:
        sys.modules["cv2"].setNumThreads(1)
    if "numpy" in sys.modules and all(chosen[v] is None for v in THREAD_VARIABLES[:3]):
        from threadpoolctl import threadpool_limits

        threadpool_limits(1, user_api="blas")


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
    one_thread_per_process()


app.add_typer(dataset.app, name="dataset")
app.add_typer(config.app, name="config")
app.command("track")(track.track)
app.command("estimate")(estimate.estimate)
app.command("simulate")(simulate.simulate)
app.command("report")(report.report)
app.command("batch")(batch.batch)
app.command("demo")(demo.demo)
app.command("export")(export.export)
help_texts.tidy(app)  # docstring paragraphs on one line each
help_texts.install()  # no <bool> beside flags


def main() -> None:
    """Console-script entry point."""
    start_up()  # few collections while the command imports (vscli._heap)
    one_thread_per_process()  # before the commands import numpy and OpenCV
    try:
        app()
    finally:
        # The process ends here. Its finalisation would run the cyclic collector over every object
        # of matplotlib, pandas, numpy... (0.2-0.25 s after a report, docs/performance.md round 4);
        # frozen, they are left to the OS. Files are closed by the commands themselves.
        gc.freeze()
