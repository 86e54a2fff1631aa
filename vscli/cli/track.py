"""``vscli track``: homography tracking and 3D features."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vscli.cli.common import OutOption, SetOption, fail


def track(
    sequence: Annotated[Path, typer.Argument(help="A sequence (TUM folder, bag or MCAP file).")],
    out: OutOption = Path("reports/track"),
    set_: SetOption = None,
) -> None:
    """Track the target template through SEQUENCE; writes tracking.csv, metrics.json and a picture strip."""
    raise fail("track is not available yet")
