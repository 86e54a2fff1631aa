"""``vscli simulate``: the closed loop on a simulated robot."""

from __future__ import annotations

from pathlib import Path

from vscli.cli.common import ConfigArg, OutOption, SetOption, fail


def simulate(config: ConfigArg = None, out: OutOption = Path("reports/simulate"), set_: SetOption = None) -> None:
    """Run the closed-loop visual tracking task; writes timeseries.csv and summary.json."""
    raise fail("simulate is not available yet")
