"""``vscli dataset info``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vscli.cli.common import fail


def info(path: Annotated[Path, typer.Argument(help="A TUM folder, ROS 1 bag, ROS 2 bag or MCAP file.")]) -> None:
    """Print the streams, rates, durations, resolution and ground-truth coverage of a sequence."""
    raise fail("dataset info is not available yet")
