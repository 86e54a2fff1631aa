"""``vscli estimate``: the sampled-data EKF of the object velocity."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vscli.cli.common import OutOption, SetOption, fail


def estimate(
    input_: Annotated[Path, typer.Argument(metavar="INPUT", help="A tracking run folder or a sequence.")],
    out: OutOption = Path("reports/estimate"),
    set_: SetOption = None,
) -> None:
    """Estimate the object's relative velocity v_d; writes estimate.csv and metrics.json."""
    raise fail("estimate is not available yet")
