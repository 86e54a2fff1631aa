"""``vscli dataset``: inspect and synthesise sequences."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vscli.cli.common import ConfigArg, OutOption, SetOption, fail

app = typer.Typer(help="Sequences: print what a recording holds, or synthesise one with ground truth.",
                  no_args_is_help=True)


@app.command("info")
def info(path: Annotated[Path, typer.Argument(help="A TUM folder, ROS 1 bag, ROS 2 bag or MCAP file.")]) -> None:
    """Print the streams, rates, durations, resolution and ground-truth coverage of a sequence."""
    raise fail("dataset info is not available yet")


@app.command("synth")
def synth(config: ConfigArg = None, out: OutOption = Path("datasets/synth"), set_: SetOption = None) -> None:
    """Render a synthetic RGB-D sequence with ground truth (camera and object poses, homographies, v_d)."""
    raise fail("dataset synth is not available yet")
